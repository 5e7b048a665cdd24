"""The source paper's Tables 1-4, recomputed, and which printed numbers they reproduce.

Source: M. D. Obidnyk, O. N. Romanyuk, "Accelerated normalization of vectors for
rendering high-polygon scenes" (Прискорена нормалізація векторів для формування
зображень високополігональних сцен), Vinnytsia National Technical University, received
2013-02-27. ``data/paper_tables.csv`` holds its tables verbatim, as printed (errors in %).

What the recomputation found (``compare()`` checks each claim afresh):

- The fits use the *printed* lower ends of the d range (0.874, 0.937, 0.968, 0.984),
  not ``(1+Θ)/2`` (0.875, 0.9375, 0.96875, 0.984375): the last three are truncated to
  three decimals, and 0.874 is neither a rounding nor a truncation of 0.875. With the
  exact ends several printed coefficients are off by one in the last digit.
- Table 1 (linear) is Chebyshev interpolation of ``1/sqrt(d)`` at the two zeros of T2
  (method ``chebyshev``). Table 2 (quadratic) is not interpolation at three nodes but the
  truncated Chebyshev series of ``1/sqrt(d)`` (method ``chebyshev-series``).
- Their "maximal relative error" is the maximum of ``|1 - sqrt(d) P(d)|`` over
  ``[d½, 1)``, computed with unrounded coefficients: d = 1 itself (the vertices, where
  the normal is already unit) is left out. (For these fits that is also the largest
  positive value of the error.) For the quadratic at Θ = 0 the true maximum is 0.326 %,
  at d = 1, not the printed 0.323 %.
- Table 3 repeats Tables 1 and 2 and adds ``1 - sqrt((1+Θ)/2)``.
- Table 4 uses the coefficients *as printed*, rounded to three decimals, on the printed
  range; the rounding (``P(1) = a+b+c`` is up to 1.003) swamps the approximation error,
  which is why its quadratic column disagrees with Table 2. Eleven of its twelve entries
  are the maximum of ``|e|`` over ``[d½, 1)``, i.e. leaving out d = 1 (where the
  quadratics at Θ = 1/2, 7/8, 31/32 are 0.1 % off); the twelfth, the quadratic at
  Θ = 1/2 (0.026 %), is only the paper's formula ``|1 - sqrt(d½) P(d½)|`` at the lower
  end and misses the interior extremum 0.078 % near d = 0.816.
"""

from __future__ import annotations

import csv
import io
import math
from importlib import resources

import numpy as np

from meshprep import approx

SOURCE = (
    "M. D. Obidnyk, O. N. Romanyuk, Accelerated normalization of vectors for rendering "
    "high-polygon scenes, Vinnytsia National Technical University, 2013"
)

#: The paper's method for each degree: (meshprep method, description).
PAPER_METHODS: dict[int, tuple[str, str]] = {
    1: ("chebyshev", "Chebyshev interpolation at the zeros of T2"),
    2: ("chebyshev-series", "truncated Chebyshev series"),
}

_COEFFICIENT_COLUMNS = {1: ("linear_p", "linear_k"), 2: ("quad_c", "quad_b", "quad_a")}
_ERROR_COLUMNS = {1: "linear_max_rel_error_pct", 2: "quad_max_rel_error_pct"}
_TABLE4_COLUMNS = {1: "intensity_linear_pct", 2: "intensity_quad_pct"}


def load_tables() -> list[dict[str, str]]:
    """The packaged ``paper_tables.csv``: one dict per Θ, every value the printed string."""
    text = resources.files("meshprep").joinpath("data/paper_tables.csv").read_text("utf-8")
    return list(csv.DictReader(io.StringIO(text)))


def matches_printed(value: float, printed: str) -> bool:
    """Whether ``value`` rounds to ``printed`` at its printed number of decimals."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return abs(value - float(printed)) <= 0.5 * 10.0**-decimals * (1 + 1e-9)


def _percent(x: float) -> float:
    return 100.0 * x


def _degree_row(row: dict[str, str], degree: int) -> dict:
    theta = float(row["theta"])
    lo = float(row["d_range_low"])
    method = PAPER_METHODS[degree][0]
    printed = [float(row[k]) for k in _COEFFICIENT_COLUMNS[degree]]
    recomputed = approx.fit_interval(lo, 1.0, degree, method)
    exact_ends = approx.fit_interval(approx.d_min(theta, "edge"), 1.0, degree, method)
    _, e = approx.error_extrema(recomputed, lo)
    out = {
        "printed": printed,
        "recomputed": list(recomputed),
        "coefficients_reproduced": all(
            matches_printed(v, row[k])
            for v, k in zip(recomputed, _COEFFICIENT_COLUMNS[degree])
        ),
        "exact_range_reproduces": all(
            matches_printed(v, row[k])
            for v, k in zip(exact_ends, _COEFFICIENT_COLUMNS[degree])
        ),
        "printed_error_pct": float(row[_ERROR_COLUMNS[degree]]),
        "paper_error_pct": _percent(float(np.max(np.abs(e[:-1])))),
        "true_error_pct": _percent(float(np.max(np.abs(e)))),
    }
    out["error_reproduced"] = matches_printed(out["paper_error_pct"], row[_ERROR_COLUMNS[degree]])
    out["true_error_matches"] = matches_printed(out["true_error_pct"], row[_ERROR_COLUMNS[degree]])
    for domain in approx.DOMAINS:
        d0 = approx.d_min(theta, domain)
        paper_fit = approx.fit_interval(d0, 1.0, degree, method)
        best = approx.fit_interval(d0, 1.0, degree, "minimax")
        out[domain] = {
            "printed_error_pct": _percent(approx.max_rel_error(printed, d0)),
            "paper_method": list(paper_fit),
            "paper_method_error_pct": _percent(approx.max_rel_error(paper_fit, d0)),
            "minimax": list(best),
            "minimax_error_pct": _percent(approx.max_rel_error(best, d0)),
        }
    # Table 4: the printed coefficients on the printed range.
    d, e = approx.error_extrema(printed, lo)
    candidates = {
        "at d_1/2": _percent(abs(float(e[0]))),
        "max over [d_1/2, 1)": _percent(float(np.max(np.abs(e[:-1])))),
        "with d = 1": _percent(float(np.max(np.abs(e)))),
    }
    column = _TABLE4_COLUMNS[degree]
    rules = [name for name, v in candidates.items() if matches_printed(v, row[column])]
    out["table4"] = {"printed_pct": float(row[column]), "candidates_pct": candidates,
                     "rules": rules, "reproduced": bool(rules)}
    return out


def compare() -> dict:
    """Recompute every table and say what is reproduced.

    Returns
    -------
    dict with ``source``, ``rows`` (one per Θ: ``theta``, ``label``, ``d_range_low``,
    ``linear`` and ``quadratic`` (see the module docstring for the keys' meaning),
    ``no_norm_pct``, ``no_norm_reproduced``) and ``findings`` (list of str).
    """
    rows = []
    for row in load_tables():
        theta = float(row["theta"])
        no_norm = _percent(1.0 - math.sqrt((1.0 + theta) / 2.0))
        rows.append(
            {
                "theta": theta,
                "label": row["theta_label"],
                "d_range_low": float(row["d_range_low"]),
                "linear": _degree_row(row, 1),
                "quadratic": _degree_row(row, 2),
                "no_norm_pct": no_norm,
                "no_norm_reproduced": matches_printed(no_norm, row["no_norm_error_pct"])
                and matches_printed(no_norm, row["intensity_no_norm_pct"]),
            }
        )
    return {"source": SOURCE, "rows": rows, "findings": _findings(rows)}


def _labels(rows: list[dict], test) -> str:
    picked = [r["label"] for r in rows if test(r)]
    return ", ".join(picked) if picked else "none"


def _findings(rows: list[dict]) -> list[str]:
    out = []
    for degree, key in ((1, "linear"), (2, "quadratic")):
        table = degree
        method = PAPER_METHODS[degree][1]
        out.append(
            f"Table {table} coefficients reproduced ({method} on the printed d range) "
            f"for theta = {_labels(rows, lambda r, k=key: r[k]['coefficients_reproduced'])}; "
            f"with the exact range (1+theta)/2 only for "
            f"{_labels(rows, lambda r, k=key: r[k]['exact_range_reproduces'])}."
        )
        out.append(
            f"Table {table} errors reproduced as max |1 - sqrt(d)P(d)| over [d_1/2, 1) for "
            f"theta = {_labels(rows, lambda r, k=key: r[k]['error_reproduced'])}; the true "
            f"max |e| differs at the printed precision for "
            f"{_labels(rows, lambda r, k=key: not r[k]['true_error_matches'])} "
            f"(the overshoot at d = 1 is left out)."
        )
    out.append(
        "Table 3 (and 4) no-normalization column 1 - sqrt((1+theta)/2) reproduced for "
        f"theta = {_labels(rows, lambda r: r['no_norm_reproduced'])}; its other columns "
        "repeat Tables 1 and 2."
    )
    for key in ("linear", "quadratic"):
        for rule in ("at d_1/2", "max over [d_1/2, 1)"):
            out.append(
                f"Table 4 {key} column equals |e| {rule} of the 3-decimal printed "
                f"coefficients for theta = "
                f"{_labels(rows, lambda r, k=key, u=rule: u in r[k]['table4']['rules'])}."
            )
        out.append(
            f"Table 4 {key} column not reproduced by either for theta = "
            f"{_labels(rows, lambda r, k=key: not r[k]['table4']['reproduced'])}."
        )
    out.append(
        "Table 2 and Table 4 quadratic columns disagree because Table 4 evaluates the "
        "coefficients rounded to 3 decimals (P(1) = a+b+c = "
        + ", ".join(f"{sum(r['quadratic']['printed']):.3f}" for r in rows)
        + "), whose rounding error dwarfs the approximation error."
    )
    return out
