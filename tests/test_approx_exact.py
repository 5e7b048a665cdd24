"""``max_rel_error`` against an independent high-precision maximum (issue 14, part 1).

The reference works on d itself, not on approx's scaled variable: d_min from Θ in
mpmath, ``e(d) = 1 - sqrt(d) P(d)`` sampled densely, and the interior extrema found by
bisection on the sign changes of ``D(d) = Σ (2k+1) b_k d^k`` (``e'(d) = -D(d) / (2
sqrt(d))``). The claim must be an upper bound and within 1e-9 relative of the maximum.
"""

from __future__ import annotations

import math

import mpmath
import pytest

from meshprep import approx


def reference_max(coefficients: tuple[float, ...], theta: float, domain: str) -> mpmath.mpf:
    """The true ``max |e|`` over [d_min, 1], in mpmath at a precision set by the width."""
    with mpmath.workdps(60):
        t = mpmath.mpf(theta)
        d_min = (1 + 2 * t) / 3 if domain == "triangle" else (1 + t) / 2
        width = 1 - d_min
    digits = 60 + len(coefficients) * max(0, int(-mpmath.log10(width))) if width else 60
    with mpmath.workdps(digits):
        t = mpmath.mpf(theta)
        d_min = (1 + 2 * t) / 3 if domain == "triangle" else (1 + t) / 2
        b = [mpmath.mpf(x) for x in coefficients]

        def error(d):
            return 1 - mpmath.sqrt(d) * mpmath.fsum(bk * d**k for k, bk in enumerate(b))

        def slope(d):  # proportional to -e'(d)
            return mpmath.fsum((2 * k + 1) * bk * d**k for k, bk in enumerate(b))

        if width == 0:
            return abs(error(mpmath.mpf(1)))
        grid = [d_min + (1 - d_min) * (1 - mpmath.cos(mpmath.pi * i / 600)) / 2 for i in range(601)]
        best = max(abs(error(d)) for d in grid)
        values = [slope(d) for d in grid]
        for lo, hi, f_lo, f_hi in zip(grid, grid[1:], values, values[1:]):
            if f_lo * f_hi < 0:
                for _ in range(3 * mpmath.mp.prec // 4):  # bisection to ~3/4 of the precision
                    mid = (lo + hi) / 2
                    f_mid = slope(mid)
                    if f_mid * f_lo > 0:
                        lo, f_lo = mid, f_mid
                    else:
                        hi = mid
                best = max(best, abs(error((lo + hi) / 2)))
        return best


THETAS = {
    "triangle": [-0.5 + 1e-6, -0.2, 0.5, 0.96875, 0.999999, 0.9999999999987143, 1 - 1e-15],
    "edge": [-1 + 1e-6, -0.5, 0.5, 0.96875, 0.999999, 0.9999999999987143, 1 - 1e-15],
}


@pytest.mark.parametrize("domain", approx.DOMAINS)
@pytest.mark.parametrize("method", ["minimax", "chebyshev"])
@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_max_rel_error_is_a_tight_upper_bound(domain, method, degree):
    for theta in THETAS[domain]:
        fit = approx.fit(theta, degree, method, domain)
        truth = reference_max(fit.coefficients, theta, domain)
        assert fit.max_rel_error >= truth, (theta, fit.max_rel_error, truth)
        assert fit.max_rel_error <= truth * (1 + 1e-9), (theta, fit.max_rel_error, truth)


@pytest.mark.parametrize(
    "theta, degree, method, domain, truth",
    [
        (0.999999, 1, "chebyshev", "triangle", 2.0872197507427e-14),
        (0.9999999999987143, 2, "minimax", "edge", 1.4274685e-28),
    ],
)
def test_the_cases_quoted_in_issue_14(theta, degree, method, domain, truth):
    """Claimed 2.0872197498175395e-14 and 1.4273452e-28 before: below the truth."""
    fit = approx.fit(theta, degree, method, domain)
    reference = float(reference_max(fit.coefficients, theta, domain))
    assert reference == pytest.approx(truth, rel=1e-7)
    assert reference <= fit.max_rel_error <= reference * (1 + 1e-9)


def test_theta_next_to_one_is_not_overstated():
    """At Θ = 1 - 2^-53 the old claims were 2.25-11.4× the truth (d_min rounded to float64)."""
    theta = 0.9999999999999999
    for domain in approx.DOMAINS:
        for degree in (1, 2, 3):
            fit = approx.fit(theta, degree, "minimax", domain)
            truth = reference_max(fit.coefficients, theta, domain)
            assert truth <= fit.max_rel_error <= truth * (1 + 1e-9)


def test_free_function_is_an_upper_bound_on_an_explicit_interval():
    fit = approx.fit(0.9, 3, "chebyshev", "edge")
    claimed = approx.max_rel_error(fit.coefficients, fit.d_min)
    truth = reference_max(fit.coefficients, 0.9, "edge")
    assert truth <= claimed <= truth * (1 + 1e-9)
    assert math.isfinite(claimed)
