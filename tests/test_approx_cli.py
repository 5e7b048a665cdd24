"""``meshprep coeffs``, ``tables`` and ``plan`` through click."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from meshprep_cli import approx_cmd, plan_cmd  # noqa: F401  (register the commands)
from meshprep_cli.app import main

from meshprep import approx


def run(*args: str):
    return CliRunner().invoke(main, list(args))


def test_coeffs_json():
    result = run("coeffs", "--theta", "31/32", "--degree", "2", "--format", "json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    fit = approx.fit(0.96875, 2)
    assert data["theta"] == 0.96875 and data["domain"] == "triangle"
    assert data["method"] == "minimax" and data["degree"] == 2
    assert data["coefficients"] == list(fit.coefficients)
    assert data["d_min"] == fit.d_min
    assert data["max_rel_error"] == fit.max_rel_error
    assert data["max_rel_error_f32"] == fit.max_rel_error_f32
    names = [row["name"] for row in data["alternatives"]]
    assert "Newton step (correct)" in names and "Newton step (as printed)" in names
    assert "fast inverse sqrt + Newton" in names and "Lyon Taylor, 3 terms" in names


def test_coeffs_options():
    result = run("coeffs", "--theta", "0.5", "--degree", "1", "--method", "chebyshev",
                 "--domain", "edge", "--format", "json")
    data = json.loads(result.output)
    assert data["d_min"] == 0.75 and data["method"] == "chebyshev"
    assert round(data["coefficients"][1], 3) == -0.615


def test_coeffs_table():
    result = run("coeffs", "--theta", "0.9")
    assert result.exit_code == 0
    assert "max_rel_error_f32" in result.output and "alternatives" in result.output
    assert "d^2" in result.output


@pytest.mark.parametrize("language, head", [("glsl", "vec3 fastNormalize(vec3 n)"),
                                            ("hlsl", "float3 fastNormalize(float3 n)"),
                                            ("wgsl", "fn fastNormalize(n: vec3<f32>)")])
def test_coeffs_shader_formats(language, head):
    result = run("coeffs", "--theta", "0.96875", "--format", language)
    assert result.exit_code == 0
    assert head in result.output and "theta = 0.96875" in result.output


@pytest.mark.parametrize(
    "args, message, code",
    [
        (["coeffs", "--theta", "nan"], "finite", 2),  # out of range: a usage error
        (["coeffs", "--theta", "inf"], "finite", 2),
        (["coeffs", "--theta", "1.5"], "[-1, 1]", 2),
        (["coeffs", "--theta", "-0.5"], "limit -0.5", 1),
        (["coeffs", "--theta", "-1", "--domain", "edge"], "limit -1.0", 1),
    ],
)
def test_errors_are_one_line(args, message, code):
    result = run(*args)
    assert result.exit_code == code
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert lines[0].startswith("meshprep: error: ") and message in lines[0]
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    "args, option, message",
    [
        (["coeffs", "--theta", "abc"], "--theta", "'abc' is not a number"),
        (["coeffs", "--theta", "1/0"], "--theta", "'1/0' is not a number"),
        (["coeffs", "--theta", "4%"], "--theta", "'4%' is not a number"),  # no percent Θ
        (["coeffs", "--theta", "0.9", "--degree", "9"], "--degree", "0<=x<=8"),
        (["coeffs", "--theta", "0.9", "--degree", "two"], "--degree", "not a valid integer"),
        (["coeffs", "--theta", "0.9", "--method", "taylor"], "--method", "minimax"),
        (["coeffs", "--theta", "0.9", "--domain", "quad"], "--domain", "triangle"),
        (["coeffs", "--theta", "0.9", "--format", "metal"], "--format", "glsl"),
        (["plan", "--max-error", "0"], "--max-error", "positive"),
        (["plan", "--max-error", "-1%"], "--max-error", "positive"),
        (["plan", "--max-error", "x"], "--max-error", "'x' is not a number"),
        (["plan", "--max-error", "0.04", "--domain", "quad"], "--domain", "triangle"),
        (["plan", "--max-error", "0.04", "--max-degree", "99"], "--max-degree", "0<=x<=8"),
        (["tables", "--format", "csv"], "--format", "text"),
    ],
)
def test_bad_option_values_are_usage_errors_naming_the_option(args, option, message):
    result = run(*args)
    assert result.exit_code == 2
    assert f"Invalid value for '{option}'" in result.output and message in result.output
    assert "Traceback" not in result.output


def test_tables_text():
    result = run("tables")
    assert result.exit_code == 0
    out = result.output
    for needle in ("Table 1", "Table 2", "Table 3", "Table 4", "Findings",
                   "minimax", "triangle", "truncated Chebyshev series"):
        assert needle in out


def test_tables_json():
    data = json.loads(run("tables", "--format", "json").output)
    assert len(data["rows"]) == 6 and data["findings"]


def test_plan_json_matches_the_library():
    result = run("plan", "--max-error", "4%", "--domain", "edge", "--format", "json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["max_error"] == 0.04
    assert [row["degree"] for row in data["degrees"]] == [0, 1, 2, 3, 4]
    for row in data["degrees"]:
        assert row["theta"] == approx.loosest_theta(0.04, row["degree"], "edge")
        assert row["max_rel_error_f32"] <= 0.04


def test_plan_table_half_an_8_bit_level():
    result = run("plan", "--max-error", "0.5/255", "--max-degree", "2")
    assert result.exit_code == 0
    assert "0.001961" in result.output
    assert len(result.output.strip().splitlines()) == 2 + 3


def test_plan_unreachable():
    result = run("plan", "--max-error", "1e-9", "--max-degree", "1")
    assert result.exit_code == 0 and "unreachable" in result.output


def test_theta_fraction_and_decimal_give_the_same_fit():
    by_fraction = json.loads(run("coeffs", "--theta", "31/32", "--format", "json").output)
    by_decimal = json.loads(run("coeffs", "--theta", "0.96875", "--format", "json").output)
    assert by_fraction == by_decimal and by_fraction["theta"] == 0.96875


@pytest.mark.parametrize("text", ["4%", "0.04", "1/25", " 4 % ", "2/50"])
def test_plan_budget_spellings_agree(text):
    result = run("plan", "--max-error", text, "--max-degree", "1", "--format", "json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["max_error"] == pytest.approx(0.04, rel=1e-15)


def test_coeffs_json_bound_for_the_case_quoted_in_issue_14():
    """It claimed 2.0872197498175395e-14, below the true 2.0872197507427e-14."""
    result = run("coeffs", "--theta", "0.999999", "--degree", "1", "--method", "chebyshev",
                 "--format", "json")
    claimed = json.loads(result.output)["max_rel_error"]
    assert 2.0872197507427e-14 <= claimed <= 2.0872197507427e-14 * (1 + 1e-9)
