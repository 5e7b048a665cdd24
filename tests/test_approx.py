"""The approximation core: domains, fits, rigorous and float32 bounds, extremes, plan."""

from __future__ import annotations

import json
import math

import mpmath
import numpy as np
import pytest

from meshprep import approx
from meshprep.errors import MeshprepError

TAYLOR = {
    1: (1.5, -0.5),
    2: (1.875, -1.25, 0.375),
    4: (2.4609375, -3.28125, 2.953125, -1.40625, 0.2734375),
}


# ----------------------------------------------------------------------------- domains


def test_d_min_formulas():
    assert approx.d_min(0.5, "edge") == 0.75
    assert approx.d_min(0.5, "triangle") == pytest.approx(2 / 3, rel=1e-15)
    assert approx.d_min(1.0, "edge") == approx.d_min(1.0, "triangle") == 1.0
    for theta in (-0.4, 0.0, 0.9, 0.999):
        assert approx.d_min(theta, "triangle") < approx.d_min(theta, "edge")


@pytest.mark.parametrize(
    "theta, domain, limit",
    [(-0.5, "triangle", "-0.5"), (-0.7, "triangle", "-0.5"), (-1.0, "edge", "-1.0")],
)
def test_theta_at_or_past_the_limit_is_refused_with_the_limit(theta, domain, limit):
    with pytest.raises(MeshprepError, match=f"limit {limit}") as info:
        approx.fit(theta, 2, domain=domain)
    assert "\n" not in str(info.value)
    with pytest.raises(MeshprepError, match="limit"):
        approx.d_min(theta, domain)


@pytest.mark.parametrize("theta", [math.nan, math.inf, -math.inf, 1.0000001, -1.5, 2, "x", True])
def test_theta_outside_range_or_not_finite_is_refused(theta):
    with pytest.raises(MeshprepError, match=r"theta must be|Θ must be finite"):
        approx.fit(theta, 1)


@pytest.mark.parametrize("degree", [-1, approx.MAX_DEGREE + 1, 2.5, True, "2"])
def test_bad_degree_is_refused(degree):
    with pytest.raises(MeshprepError, match="degree"):
        approx.fit(0.9, degree)


def test_bad_method_and_domain_are_refused():
    with pytest.raises(MeshprepError, match="method"):
        approx.fit(0.9, 2, method="taylor")
    with pytest.raises(MeshprepError, match="domain"):
        approx.fit(0.9, 2, domain="quad")


def normals_at_threshold(theta: float, rng: np.random.Generator) -> np.ndarray:
    """Three unit normals with all pairwise dot products exactly Θ, randomly rotated."""
    gram = np.full((3, 3), theta) + (1 - theta) * np.eye(3)
    n = np.linalg.cholesky(gram)  # rows: vectors with n @ n.T == gram
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return n @ q


def barycentric(rng: np.random.Generator, count: int) -> np.ndarray:
    lam = rng.dirichlet(np.ones(3), size=count)
    specials = np.array([[1, 0, 0], [0.5, 0.5, 0], [1 / 3, 1 / 3, 1 / 3], [0, 0.5, 0.5]])
    return np.vstack([lam, specials])


@pytest.mark.parametrize("theta", [-0.45, 0.0, 0.5, 0.9, 0.96875, 0.999])
def test_triangle_d_min_holds_and_is_attained_on_threshold_triangles(theta):
    rng = np.random.default_rng(1)
    n = normals_at_threshold(theta, rng)
    assert np.allclose(n @ n.T, np.full((3, 3), theta) + (1 - theta) * np.eye(3))
    lam = barycentric(rng, 20000)
    d = np.einsum("ij,ij->i", lam @ n, lam @ n)
    dmin = approx.d_min(theta, "triangle")
    assert d.min() >= dmin - 1e-14
    assert d.min() == pytest.approx(dmin, abs=1e-14)  # the centroid attains it
    assert d.max() <= 1 + 1e-14
    # The paper's edge range does not hold inside the triangle:
    assert (d < approx.d_min(theta, "edge") - 1e-9).any()


def test_triangle_d_min_holds_on_random_triangles():
    rng = np.random.default_rng(2)
    for _ in range(300):
        spread = rng.uniform(0.05, 1.2)
        axis = rng.normal(size=3)
        n = axis / np.linalg.norm(axis) + spread * rng.normal(size=(3, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        theta = min(n[0] @ n[1], n[1] @ n[2], n[0] @ n[2])
        if theta <= -0.5:
            continue
        lam = barycentric(rng, 500)
        d = np.einsum("ij,ij->i", lam @ n, lam @ n)
        assert d.min() >= approx.d_min(theta, "triangle") - 1e-12


@pytest.mark.parametrize("theta", [0.0, 0.75, 0.96875])
@pytest.mark.parametrize("degree", [1, 2, 4])
def test_fit_bounds_hold_on_sampled_threshold_triangles(theta, degree):
    rng = np.random.default_rng(3)
    fit = approx.fit(theta, degree)
    n = normals_at_threshold(theta, rng)
    lam = barycentric(rng, 50000)
    vec = lam @ n
    d = np.einsum("ij,ij->i", vec, vec)
    p = np.polynomial.polynomial.polyval(d, fit.coefficients)
    assert np.abs(1 - np.sqrt(d) * p).max() <= fit.max_rel_error * (1 + 1e-9) + 1e-15
    # The shader, in float32 throughout.
    n32 = vec.astype(np.float32)
    exact_d = np.einsum("ij,ij->i", n32.astype(np.float64), n32.astype(np.float64))
    keep = (exact_d >= fit.d_min) & (exact_d <= 1.0)  # the bound's premise
    d32 = np.einsum("ij,ij->i", n32, n32, dtype=np.float32)
    out = n32 * horner32(fit.coefficients_f32, d32)[:, None]
    length = np.linalg.norm(out.astype(np.float64), axis=1)
    assert np.abs(1 - length[keep]).max() <= fit.max_rel_error_f32


# --------------------------------------------------------------------------------- fits


def test_paper_linear_row_comes_out_of_chebyshev_interpolation():
    fit = approx.fit(0.0, 1, method="chebyshev", domain="edge")
    assert round(fit.coefficients[1], 3) == -0.798 and round(fit.coefficients[0], 3) == 1.778
    assert round(100 * fit.max_rel_error, 3) == 2.475


def test_ascending_powers():
    fit = approx.fit(0.5, 2, domain="edge")
    d = 0.8
    assert sum(c * d**i for i, c in enumerate(fit.coefficients)) == pytest.approx(d**-0.5, rel=1e-3)
    assert fit.coefficients[2] > 0 > fit.coefficients[1]


@pytest.mark.parametrize("domain", approx.DOMAINS)
@pytest.mark.parametrize("theta", [-0.3, 0.0, 0.5, 0.9, 0.99, 0.999999])
@pytest.mark.parametrize("degree", [1, 2, 3, 5, 8])
def test_minimax_equioscillates(domain, theta, degree):
    fit = approx.fit(theta, degree, "minimax", domain)
    d, e = approx.error_extrema(fit.coefficients, fit.d_min)
    rounding = 64 * 2.0**-53 * sum(abs(c) for c in fit.coefficients)
    if fit.max_rel_error < 10 * rounding:
        return  # the float64 rounding of the coefficients is all that is left of the error
    big = np.abs(e) > 0.5 * np.abs(e).max()
    assert big.sum() == degree + 2
    assert np.all(np.diff(np.sign(e[big])) != 0)
    # Equal to 1e-6, up to the float64 rounding of the power coefficients themselves.
    assert np.ptp(np.abs(e[big])) <= 1e-6 * np.abs(e).max() + 2 * rounding
    assert d[0] == pytest.approx(fit.d_min) and d[-1] == pytest.approx(1.0)


@pytest.mark.parametrize("domain", approx.DOMAINS)
def test_minimax_is_no_worse_than_chebyshev(domain):
    for theta in (0.0, 0.5, 0.9):
        for degree in (1, 2, 4):
            best = approx.fit(theta, degree, "minimax", domain).max_rel_error
            for method in ("chebyshev", "chebyshev-series"):
                assert best <= approx.fit(theta, degree, method, domain).max_rel_error


def test_max_rel_error_is_the_true_maximum_not_a_grid_value():
    for theta, degree, method, domain in [
        (0.0, 2, "chebyshev", "edge"),
        (0.5, 3, "minimax", "triangle"),
        (-0.4, 5, "chebyshev-series", "triangle"),
        (0.9, 1, "minimax", "edge"),
    ]:
        fit = approx.fit(theta, degree, method, domain)
        with mpmath.workdps(30):
            grid = np.linspace(fit.d_min, 1.0, 20001)
            dense = max(
                abs(1 - mpmath.sqrt(x) * mpmath.fsum(c * x**k for k, c in enumerate(fit.coefficients)))
                for x in map(mpmath.mpf, grid)
            )
        assert float(dense) <= fit.max_rel_error * (1 + 1e-10)
        assert float(dense) >= fit.max_rel_error * (1 - 1e-5)


def test_degree_zero_is_no_normalization():
    fit = approx.fit(0.75, 0, domain="edge")
    assert fit.coefficients == (1.0,) and fit.method == "none"
    assert fit.max_rel_error == pytest.approx(1 - math.sqrt(0.875), rel=1e-12)


def test_high_degrees_do_not_blow_up():
    for domain in approx.DOMAINS:
        errors = []
        for degree in range(approx.MAX_DEGREE + 1):
            fit = approx.fit(0.5, degree, domain=domain)
            assert all(math.isfinite(c) for c in fit.coefficients)
            errors.append(fit.max_rel_error)
        assert all(b < a for a, b in zip(errors, errors[1:]))
    near_limit = approx.fit(-0.5 + 1e-9, approx.MAX_DEGREE, domain="triangle")
    assert all(math.isfinite(c) for c in near_limit.coefficients)
    assert 0 < near_limit.max_rel_error < 1


def test_to_dict_is_json_ready():
    data = json.loads(json.dumps(approx.fit(0.9, 2).to_dict()))
    for key in ("theta", "domain", "d_min", "degree", "method", "coefficients",
                "max_rel_error", "max_rel_error_f32"):
        assert key in data
    assert len(data["coefficients"]) == 3


# ----------------------------------------------------------------------------- extremes


@pytest.mark.parametrize("degree", sorted(TAYLOR))
@pytest.mark.parametrize("domain", approx.DOMAINS)
def test_theta_one_gives_the_taylor_coefficients(degree, domain):
    fit = approx.fit(1.0, degree, domain=domain)
    assert fit.coefficients == TAYLOR[degree]
    assert fit.max_rel_error == 0.0
    assert 0 < fit.max_rel_error_f32 < 1e-5


@pytest.mark.parametrize("theta", [0.999999, 1 - 1e-12])
@pytest.mark.parametrize("degree", sorted(TAYLOR))
@pytest.mark.parametrize("method", approx.METHODS)
def test_theta_near_one_tends_to_taylor(theta, degree, method):
    fit = approx.fit(theta, degree, method)
    scale = 1 - theta
    for c, t in zip(fit.coefficients, TAYLOR[degree]):
        assert abs(c - t) <= 50 * scale * max(1, abs(t)) + 1e-15
    # ~ε^(n+1), until the float64 rounding of the coefficients is all that is left
    assert fit.max_rel_error <= scale ** (degree + 1) + 1e-15


def chebyshev_reference(lo: float, degree: int) -> list[float]:
    """Chebyshev interpolation of 1/sqrt(d) on [lo, 1] in 100-digit arithmetic, power basis."""
    with mpmath.workdps(100):
        lo = mpmath.mpf(lo)
        nodes = [
            (1 + lo) / 2 + (1 - lo) / 2 * mpmath.cos((2 * i + 1) * mpmath.pi / (2 * degree + 2))
            for i in range(degree + 1)
        ]
        matrix = mpmath.matrix([[x**j for j in range(degree + 1)] for x in nodes])
        return [float(v) for v in mpmath.lu_solve(matrix, mpmath.matrix([1 / mpmath.sqrt(x) for x in nodes]))]


@pytest.mark.parametrize("theta", [0.5, 0.999, 0.999999, 1 - 1e-12])
@pytest.mark.parametrize("degree", [1, 2, 4])
def test_no_accuracy_lost_to_conditioning(theta, degree):
    fit = approx.fit(theta, degree, "chebyshev", "edge")
    reference = chebyshev_reference(fit.d_min, degree)
    total = sum(abs(x) for x in reference)
    for c, r in zip(fit.coefficients, reference):
        assert abs(c - r) <= 1e-13 * total


# ------------------------------------------------------------------------------ float32


def horner32(coefficients, d, fma: bool = False) -> np.ndarray:
    """The shader's Horner rule in float32; ``fma`` fuses each step (one rounding)."""
    d = np.asarray(d, dtype=np.float32)
    c = [np.float32(x) for x in coefficients]
    p = np.full(d.shape, c[-1], dtype=np.float32)
    for x in c[-2::-1]:
        if fma:  # float32 * float32 is exact in float64; one rounding of the sum (to f64)
            p = (p.astype(np.float64) * d.astype(np.float64) + np.float64(x)).astype(np.float32)
        else:
            p = p * d + x
    return p


def float32_domain(lo: float, hi: float) -> np.ndarray:
    start = np.float32(lo)
    if float(start) < lo:
        start = np.nextafter(start, np.float32(2))
    stop = np.float32(hi)
    bits = np.arange(np.array([start]).view(np.int32)[0], np.array([stop]).view(np.int32)[0] + 1,
                     dtype=np.int32)
    return bits.view(np.float32)


def observed_error(fit: approx.Approximation, d32: np.ndarray) -> float:
    worst = 0.0
    for fma in (False, True):
        y = horner32(fit.coefficients_f32, d32, fma).astype(np.float64)
        worst = max(worst, float(np.abs(1 - np.sqrt(d32.astype(np.float64)) * y).max()))
    return worst


def test_coefficients_f32_are_float32_values():
    fit = approx.fit(0.9, 4)
    for c, c32 in zip(fit.coefficients, fit.coefficients_f32):
        assert float(np.float32(c32)) == c32
        assert c32 == float(np.float32(c))


@pytest.mark.parametrize("domain", approx.DOMAINS)
@pytest.mark.parametrize("theta", [0.0, 0.5, 0.9, 0.96875, 0.999999, 1.0])
@pytest.mark.parametrize("degree", [0, 1, 2, 3, 4, 6, 8])
def test_f32_bound_is_never_beaten_by_sampled_float32_evaluation(domain, theta, degree):
    fit = approx.fit(theta, degree, domain=domain)
    rng = np.random.default_rng(degree)
    d32 = np.concatenate([
        np.linspace(fit.d_min, 1.0, 100001),
        rng.uniform(fit.d_min, 1.0, 50000),
    ]).astype(np.float32)
    d32 = d32[(d32 >= fit.d_min) & (d32 <= 1.0)]
    assert observed_error(fit, d32) <= fit.max_rel_error_f32
    assert fit.max_rel_error_f32 >= fit.max_rel_error


@pytest.mark.parametrize("degree", [1, 2, 4])
def test_f32_bound_exhaustively_over_a_whole_domain(degree):
    fit = approx.fit(0.96875, degree, domain="edge")
    d32 = float32_domain(fit.d_min, 1.0)
    assert len(d32) > 250000
    assert observed_error(fit, d32) <= fit.max_rel_error_f32


def test_f32_bound_exhaustively_near_the_ends_of_a_wide_domain():
    fit = approx.fit(0.0, 3, domain="triangle")
    lo = float32_domain(fit.d_min, fit.d_min + 2**16 * 2**-25)
    hi = float32_domain(1.0 - 2**17 * 2**-24, 1.0)
    for d32 in (lo, hi):
        assert observed_error(fit, d32) <= fit.max_rel_error_f32


def test_f32_bound_covers_rounding_of_dot_n_n():
    fit = approx.fit(0.75, 2, domain="triangle")
    rng = np.random.default_rng(5)
    n = normals_at_threshold(0.75, rng)
    vec = (barycentric(rng, 200000) @ n).astype(np.float32)
    exact = np.einsum("ij,ij->i", vec.astype(np.float64), vec.astype(np.float64))
    vec = vec[(exact >= fit.d_min) & (exact <= 1)]
    d32 = np.einsum("ij,ij->i", vec, vec, dtype=np.float32)
    for fma in (False, True):
        out = vec * horner32(fit.coefficients_f32, d32, fma)[:, None]
        assert np.abs(1 - np.linalg.norm(out.astype(np.float64), axis=1)).max() <= fit.max_rel_error_f32


def test_high_degree_float32_rounding_is_reported_not_hidden():
    fit = approx.fit(0.9, 8)
    assert fit.f32_rounding_bound > 1000 * fit.max_rel_error
    assert fit.max_rel_error_f32 > fit.f32_rounding_bound
    assert approx.fit(0.9, 8).max_rel_error_f32 > approx.fit(0.9, 4).max_rel_error_f32


def test_free_functions_agree_with_fit():
    fit = approx.fit(0.8, 3, domain="edge")
    assert approx.max_rel_error(fit.coefficients, fit.d_min) == pytest.approx(fit.max_rel_error)
    assert approx.max_rel_error_f32(fit.coefficients, fit.d_min) == pytest.approx(
        fit.max_rel_error_f32)
    with pytest.raises(MeshprepError):
        approx.error_extrema((1.0,), 0.0)


# ------------------------------------------------------------------------- alternatives


def test_alternatives():
    rows = {r["name"]: r for r in approx.alternatives(0.5, "edge")}
    dmin = 0.75
    assert rows["no normalization"]["max_rel_error"] == pytest.approx(1 - math.sqrt(dmin))
    newton = 1 - math.sqrt(dmin) * (3 - dmin) / 2
    assert rows["Newton step (correct)"]["max_rel_error"] == pytest.approx(newton)
    assert rows["Newton step (correct)"]["coefficients"] == [1.5, -0.5]
    assert rows["Newton step (as printed)"]["max_rel_error"] >= 1 / 3  # 2/3 at d = 1
    assert rows["Lyon Taylor, 3 terms"]["coefficients"] == list(approx.fit(1.0, 2).coefficients)
    fast = rows["fast inverse sqrt + Newton"]
    assert 1.6e-3 < fast["max_rel_error"] < 1.8e-3
    d = float32_domain(dmin, 1.0)
    y = approx._fast_inverse_sqrt(d).astype(np.float64)
    assert fast["max_rel_error"] == np.abs(1 - np.sqrt(d.astype(np.float64)) * y).max()
    for row in rows.values():
        assert row["max_rel_error_f32"] >= row["max_rel_error"]


def test_fast_inverse_sqrt_error_repeats_with_period_four():
    d = float32_domain(0.25, 1.0)[::97]
    y = approx._fast_inverse_sqrt(d)
    for k in (1, 2, 5):
        assert np.array_equal(approx._fast_inverse_sqrt(d / np.float32(4**k)), y * np.float32(2**k))


# ---------------------------------------------------------------------------------- plan


@pytest.mark.parametrize("budget", [0.04, 0.5 / 255])
@pytest.mark.parametrize("domain", approx.DOMAINS)
def test_loosest_theta_is_tight(budget, domain):
    answers = []
    for degree in range(5):
        theta = approx.loosest_theta(budget, degree, domain)
        assert theta is not None
        assert approx.fit(theta, degree, domain=domain).max_rel_error_f32 <= budget
        looser = theta - 1e-3 * (1 - theta)
        if looser > approx.THETA_LIMIT[domain]:
            assert approx.fit(looser, degree, domain=domain).max_rel_error_f32 > budget
        answers.append(theta)
    assert all(b < a for a, b in zip(answers, answers[1:]))


def test_loosest_theta_degree_zero_matches_closed_form():
    # 1 - sqrt((1+2Θ)/3) = E, up to the float32 slack.
    theta = approx.loosest_theta(0.04, 0, "triangle")
    assert theta == pytest.approx((3 * 0.96**2 - 1) / 2, abs=1e-5)


def test_loosest_theta_unreachable_and_bad_budget():
    assert approx.loosest_theta(1e-9, 2) is None
    for bad in (0, -1, math.nan, math.inf):
        with pytest.raises(MeshprepError, match="budget"):
            approx.loosest_theta(bad, 2)
