"""The paper's Tables 1-4 (packaged copy): what is reproduced, what is not, and why."""

from __future__ import annotations

import pytest
from meshprep_cli.approx_cmd import format_tables

from meshprep import approx, paper

LABELS = ["0", "1/2", "3/4", "7/8", "15/16", "31/32"]


@pytest.fixture(scope="module")
def result() -> dict:
    return paper.compare()


def by_label(result: dict) -> dict[str, dict]:
    return {row["label"]: row for row in result["rows"]}


def test_packaged_csv_is_the_paper_as_printed():
    rows = paper.load_tables()
    assert [r["theta_label"] for r in rows] == LABELS
    assert [r["d_range_low"] for r in rows] == ["0.5", "0.75", "0.874", "0.937", "0.968", "0.984"]
    first = rows[0]
    assert (first["linear_k"], first["linear_p"], first["linear_max_rel_error_pct"]) == (
        "-0.798", "1.778", "2.475")
    assert (first["quad_a"], first["quad_b"], first["quad_c"]) == ("0.838", "-2.07", "2.235")
    assert [r["intensity_quad_pct"] for r in rows] == ["0.35", "0.026", "0.012", "0.09",
                                                      "0.0026", "0.098"]


def test_matches_printed():
    assert paper.matches_printed(2.4746, "2.475")
    assert not paper.matches_printed(2.4734, "2.475")
    assert paper.matches_printed(0.0399, "0.04")
    assert not paper.matches_printed(0.3259, "0.323")


@pytest.mark.parametrize("key", ["linear", "quadratic"])
def test_tables_1_and_2_are_reproduced_in_full(result, key):
    for row in result["rows"]:
        assert row[key]["coefficients_reproduced"], (key, row["label"])
        assert row[key]["error_reproduced"], (key, row["label"])


def test_the_fits_use_the_printed_range_ends(result):
    rows = by_label(result)
    linear_exact = [lab for lab in LABELS if rows[lab]["linear"]["exact_range_reproduces"]]
    quad_exact = [lab for lab in LABELS if rows[lab]["quadratic"]["exact_range_reproduces"]]
    assert linear_exact == ["0", "1/2", "3/4", "15/16", "31/32"]  # 7/8: p = 1.524, printed 1.525
    assert quad_exact == ["0", "1/2"]


def test_quadratic_is_the_truncated_series_not_three_point_interpolation():
    interpolated = approx.fit_interval(0.5, 1.0, 2, "chebyshev")
    assert round(interpolated[0], 3) != 2.235  # 2.226
    series = approx.fit_interval(0.5, 1.0, 2, "chebyshev-series")
    assert [round(c, 3) for c in series] == [2.235, -2.070, 0.838]
    linear_series = approx.fit_interval(0.5, 1.0, 1, "chebyshev-series")
    assert round(linear_series[0], 3) != 1.778  # 1.790: Table 1 is interpolation


def test_printed_error_leaves_out_the_overshoot_at_d_1(result):
    rows = by_label(result)
    quad0 = rows["0"]["quadratic"]
    assert round(quad0["paper_error_pct"], 3) == 0.323
    assert round(quad0["true_error_pct"], 3) == 0.326
    assert not quad0["true_error_matches"]
    others = [lab for lab in LABELS if not rows[lab]["quadratic"]["true_error_matches"]]
    assert others == ["0"]
    assert all(rows[lab]["linear"]["true_error_matches"] for lab in LABELS)


def test_table_3_no_normalization(result):
    assert all(row["no_norm_reproduced"] for row in result["rows"])
    assert round(by_label(result)["0"]["no_norm_pct"], 2) == 29.29


def test_table_4_is_the_rounded_coefficients_without_d_1(result):
    rows = by_label(result)
    rules = {
        (key, lab): rows[lab][key]["table4"]["rules"]
        for key in ("linear", "quadratic")
        for lab in LABELS
    }
    open_end = [k for k, r in rules.items() if "max over [d_1/2, 1)" in r]
    assert len(open_end) == 11 and ("quadratic", "1/2") not in open_end
    assert rules[("quadratic", "1/2")] == ["at d_1/2"]
    quad_half = rows["1/2"]["quadratic"]["table4"]["candidates_pct"]
    assert round(quad_half["max over [d_1/2, 1)"], 3) == 0.078
    # Leaving out d = 1 matters where the rounded quadratics are 0.1 % off there:
    for lab in ("1/2", "7/8", "31/32"):
        assert "with d = 1" not in rules[("quadratic", lab)]
        assert round(rows[lab]["quadratic"]["table4"]["candidates_pct"]["with d = 1"], 3) == 0.1
    assert all(rows[lab][key]["table4"]["reproduced"] for key in ("linear", "quadratic")
               for lab in LABELS)


def test_table_2_and_4_disagree_because_of_three_decimal_rounding(result):
    rows = by_label(result)
    sums = [round(sum(rows[lab]["quadratic"]["printed"]), 3) for lab in LABELS]
    assert sums == [1.003, 1.001, 1.0, 1.001, 1.0, 1.001]
    for lab in LABELS:
        quad = rows[lab]["quadratic"]
        assert quad["table4"]["printed_pct"] >= quad["printed_error_pct"]
    assert any("3 decimals" in f for f in result["findings"])


def test_printed_coefficients_true_error_on_both_domains(result):
    rows = by_label(result)
    # The printed quadratic for 1/2 is 0.1 % off at d = 1 on any domain.
    assert round(rows["1/2"]["quadratic"]["edge"]["printed_error_pct"], 3) == 0.1
    for lab in LABELS:
        for key in ("linear", "quadratic"):
            x = rows[lab][key]
            assert x["triangle"]["minimax_error_pct"] > x["edge"]["minimax_error_pct"]
            for domain in approx.DOMAINS:
                assert x[domain]["minimax_error_pct"] <= x[domain]["paper_method_error_pct"]


def test_text_report_names_the_findings(result):
    text = format_tables(result)
    assert "Findings:" in text and "truncated Chebyshev series" in text
    assert "printed d range" in text
