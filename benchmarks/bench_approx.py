"""Timings of the approximation core: ``python benchmarks/bench_approx.py [--check]``.

Prints the median of repeated runs for one fit with both bounds (cold: cache cleared;
warm: cached), over the paper's Θ and degrees 1-4 (triangle domain: issue 14's target)
and over a wider spread of cases; the comparison alternatives, ``paper.compare`` and the
whole ``meshprep tables`` command in a fresh process, and ``plan``. ``--check`` exits 1
if a paper-case fit takes 100 ms or more, or ``meshprep tables`` 2 s or more.
"""

from __future__ import annotations

import statistics
import subprocess
import sys

from approx_f32_table import OLD_COMMIT, old_module
from timing import median_seconds

from meshprep import approx, paper

PAPER_CASES = [
    (theta, degree, "minimax", "triangle")
    for theta in (1 / 2, 3 / 4, 7 / 8, 15 / 16, 31 / 32, 0.999)
    for degree in (1, 2, 3, 4)
]
FIT_CASES = [
    (theta, degree, method, domain)
    for domain in approx.DOMAINS
    for method in approx.METHODS
    for theta in (0.0, 0.9, 0.96875, 1 - 1e-12)
    for degree in (1, 2, 4, 8)
]


def cold_fit(case: tuple, module=approx) -> None:
    module._fit_cached.cache_clear()
    module.fit(*case)


def main() -> int:
    check = "--check" in sys.argv[1:]
    approx.fit(0.5, 2)  # imports and first-call set-up out of the way
    old = old_module()
    old.fit(0.5, 2)
    paper_cold, paper_old = {}, {}
    for case in PAPER_CASES:  # interleaved, so that load from other jobs hits both alike
        paper_old[case] = median_seconds(lambda c=case: cold_fit(c, old), 3)
        paper_cold[case] = median_seconds(lambda c=case: cold_fit(c), 3)
    slowest_paper = max(paper_cold, key=paper_cold.get)
    print(f"fit, cold, median over the {len(PAPER_CASES)} paper cases: "
          f"{1000 * statistics.median(paper_cold.values()):.1f} ms (before issue 14, commit "
          f"{OLD_COMMIT}: {1000 * statistics.median(paper_old.values()):.1f} ms); slowest "
          f"{slowest_paper}: {1000 * paper_cold[slowest_paper]:.1f} ms "
          f"(before: {1000 * paper_old[slowest_paper]:.1f} ms)")
    cold = {case: median_seconds(lambda c=case: cold_fit(c), 3) for case in FIT_CASES}
    worst_case = max(cold, key=cold.get)
    warm = median_seconds(lambda: approx.fit(0.96875, 2), 50)
    print(f"fit, cold, median over {len(FIT_CASES)} wider cases: "
          f"{1000 * statistics.median(cold.values()):.1f} ms; slowest case {worst_case}: "
          f"{1000 * cold[worst_case]:.1f} ms")
    print(f"fit, warm (cached): {1e6 * warm:.1f} us")
    narrow = median_seconds(lambda: approx.alternatives(0.96875, "triangle"), 3)
    approx._fast_inverse_sqrt_error.cache_clear()
    wide = median_seconds(lambda: (approx._fast_inverse_sqrt_error.cache_clear(),
                                   approx.alternatives(0.0, "triangle")), 3)
    print(f"alternatives: theta 0.96875 {1000 * narrow:.0f} ms, theta 0 (exhaustive "
          f"fast inverse sqrt over ~14M floats) {1000 * wide:.0f} ms")
    compare = median_seconds(lambda: (approx._fit_cached.cache_clear(), paper.compare()), 3)
    command = [sys.executable, "-c", "from meshprep_cli.commands import main; main()", "tables"]
    tables = median_seconds(lambda: subprocess.run(command, check=True, capture_output=True), 3)
    print(f"paper.compare: {1000 * compare:.0f} ms; `meshprep tables` (fresh process): "
          f"{1000 * tables:.0f} ms")
    plan = median_seconds(
        lambda: (approx._fit_cached.cache_clear(),
                 [approx.loosest_theta(0.5 / 255, n, "triangle") for n in range(5)]),
        3,
    )
    print(f"plan, degrees 0-4, cold: {1000 * plan:.0f} ms")
    if check and (paper_cold[slowest_paper] >= 0.1 or tables >= 2.0):
        print("FAILED: over the issues' targets (paper-case fit < 100 ms, tables < 2 s)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
