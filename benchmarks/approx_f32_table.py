"""The float32-bound table of docs/figures.md: ``python benchmarks/approx_f32_table.py``.

Per paper Θ and degree 1-4 (triangle domain, minimax): the float32 bound before issue 14
(``meshprep/approx.py`` at commit fdfedbe, a worst-case Horner term), the bound now, the
worst error found by the float32 pipeline of tests/test_approx_f32.py (random triangles
and vectors aimed at the worst float32 d), and their ratio; then the loosest Θ that
``plan`` affords per degree for a few budgets, before and now.
"""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_approx_f32 import PAPER_THETAS, aimed_pipeline_error, random_pipeline_error  # noqa: E402

from meshprep import approx  # noqa: E402

OLD_COMMIT = "fdfedbe"


def old_module() -> types.ModuleType:
    source = subprocess.run(["git", "show", f"{OLD_COMMIT}:meshprep/approx.py"], cwd=ROOT,
                            check=True, capture_output=True, text=True).stdout
    module = types.ModuleType("approx_before_issue_14")
    sys.modules[module.__name__] = module  # dataclasses look their module up
    exec(compile(source, "approx_before_issue_14", "exec"), module.__dict__)  # noqa: S102
    return module


def _theta(theta: float | None) -> str:
    return "unreachable" if theta is None else f"{theta:.6f}"


def main() -> None:
    old = old_module()
    print("| Θ | degree | old bound | new bound | worst found | new / worst | old / new |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for theta in PAPER_THETAS:
        for degree in (1, 2, 3, 4):
            fit = approx.fit(theta, degree)
            before = old.fit(theta, degree).max_rel_error_f32
            rng = np.random.default_rng(degree)
            worst = max(random_pipeline_error(fit, rng, 100_000), aimed_pipeline_error(fit, rng))
            print(f"| {theta:g} | {degree} | {before:.3g} | {fit.max_rel_error_f32:.3g} | "
                  f"{worst:.3g} | {fit.max_rel_error_f32 / worst:.3f} | "
                  f"{before / fit.max_rel_error_f32:.2f} |", flush=True)
    print("\n| budget | degree | loosest Θ before | loosest Θ now |")
    print("|---:|---:|---:|---:|")
    for budget in (1e-6, 5e-7):
        for degree in (1, 2, 3, 4):
            before = old.loosest_theta(budget, degree)
            now = approx.loosest_theta(budget, degree)
            print(f"| {budget:g} | {degree} | {_theta(before)} | {_theta(now)} |", flush=True)


if __name__ == "__main__":
    main()
