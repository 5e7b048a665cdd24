"""``max_rel_error_f32`` is never beaten and is tight (issue 14, part 2).

The shader is simulated here independently of approx's code: float32 numpy for the
unfused steps, a fused multiply-add by TwoSum and round-to-odd, float32 interpolation of
float32 unit normals, ``dot(N, N)`` in two orders, Horner fused or not, ``N * p`` in
float32 and the length of the result in float64. "Worst found" is the largest error of
that pipeline over random triangles and over vectors N aimed at the float32 d where
Horner errs most, with ``|N|²`` pushed to the bad side of the dot product's rounding.
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest

from meshprep import approx

U = 2.0**-24
PAPER_THETAS = [1 / 2, 3 / 4, 7 / 8, 15 / 16, 31 / 32, 0.999]


def fma_round_to_odd(a: np.ndarray, b: np.ndarray, c) -> np.ndarray:
    """``fl32(a*b + c)`` by round-to-odd: the float64 sum, made odd when inexact, rounds
    to float32 exactly as the exact sum does (53 >= 24 + 2 bits)."""
    product = a.astype(np.float64) * b.astype(np.float64)  # exact: 24 + 24 bits
    addend = np.asarray(c, dtype=np.float64)
    total = product + addend
    back = total - product
    rest = (product - (total - back)) + (addend - back)
    even = (total.view(np.int64) & 1) == 0
    fix = (rest != 0) & even
    total[fix] = np.nextafter(total[fix], np.where(rest[fix] > 0, np.inf, -np.inf))
    return total.astype(np.float32)


def horner(coefficients, d: np.ndarray, fused: tuple[bool, ...]) -> np.ndarray:
    """Float32 Horner; ``fused[i]`` says whether step i (from the top) is one FMA."""
    c = [np.float32(x) for x in coefficients]
    p = np.full(d.shape, c[-1], dtype=np.float32)
    for step, ck in enumerate(c[-2::-1]):
        p = fma_round_to_odd(p, d, ck) if fused[step] else (p * d + ck).astype(np.float32)
    return p


def float32_range(lo: float, hi: float) -> np.ndarray:
    first, last = np.float32(lo), np.float32(hi)
    if float(first) < lo:
        first = np.nextafter(first, np.float32(2))
    if float(last) > hi:
        last = np.nextafter(last, np.float32(0))
    bits = np.arange(np.array([first]).view(np.int32)[0], np.array([last]).view(np.int32)[0] + 1)
    return bits.astype(np.int32).view(np.float32)


def shade(coefficients, normals: np.ndarray, fused: tuple[bool, ...]) -> np.ndarray:
    """The shader on float32 normals (m, 3): |1 - |N * P(dot(N, N))||, both dot orders."""
    x, y, z = normals.T
    worst = np.zeros(len(normals))
    for d in ((x * x + y * y) + z * z, fma_round_to_odd(z, z, fma_round_to_odd(y, y, x * x))):
        p = horner(coefficients, d, fused)
        out = (normals * p[:, None]).astype(np.float32).astype(np.float64)
        worst = np.maximum(worst, np.abs(1 - np.sqrt(np.einsum("ij,ij->i", out, out))))
    return worst


def threshold_triangle(theta: float, rng: np.random.Generator) -> np.ndarray:
    """Three unit normals with pairwise dot products Θ, randomly rotated (float64)."""
    n = np.linalg.cholesky(np.full((3, 3), theta) + (1 - theta) * np.eye(3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return n @ q


def random_pipeline_error(fit: approx.Approximation, rng: np.random.Generator, count: int) -> float:
    """Random threshold triangles and barycentric points, all in float32 after the normals."""
    worst = 0.0
    for _ in range(count // 50_000):
        n = threshold_triangle(fit.theta, rng).astype(np.float32)
        lam = rng.dirichlet(np.ones(3), size=50_000).astype(np.float32)
        normals = ((lam[:, :1] * n[0] + lam[:, 1:2] * n[1]) + lam[:, 2:] * n[2]).astype(np.float32)
        exact = np.einsum("ij,ij->i", normals.astype(np.float64), normals.astype(np.float64))
        normals = normals[(exact >= fit.d_min) & (exact <= 1.0)]  # the bound's premise
        for fused in (False, True):
            worst = max(worst, float(shade(fit.coefficients_f32, normals, (fused,) * fit.degree).max()))
    return worst


def aimed_pipeline_error(fit: approx.Approximation, rng: np.random.Generator,
                         targets: int = 12, per_target: int = 8_000) -> float:
    """Vectors N aimed at the float32 d where Horner errs most in each direction (among
    at most a million of them, evenly spread)."""
    d = float32_range(fit.d_min, 1.0)
    d = d[::max(1, len(d) // 1_000_000)]
    root = np.sqrt(d.astype(np.float64))
    worst = 0.0
    for fused in (False, True):
        pattern = (fused,) * fit.degree
        signed = root * horner(fit.coefficients_f32, d, pattern).astype(np.float64) - 1
        for side in (1, -1):  # too long: |N|² above d; too short: below
            for target in d[np.argsort(-side * signed)[:targets]]:
                direction = rng.normal(size=(per_target, 3))
                direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                x = float(target) * (1 + side * rng.uniform(0, 2.5 * U, size=per_target))
                normals = (direction * np.sqrt(x)[:, None]).astype(np.float32)
                exact = np.einsum("ij,ij->i", normals.astype(np.float64), normals.astype(np.float64))
                normals = normals[(exact >= fit.d_min) & (exact <= 1.0)]
                worst = max(worst, float(shade(fit.coefficients_f32, normals, pattern).max()))
    return worst


def test_fma_is_one_rounding_even_where_double_rounding_would_fail():
    # a*b = 2^-24 - 2^-70: the float64 sum lands on the float32 midpoint 1 + 3*2^-24.
    a = np.array([(1 + 2.0**-23) * 2.0**-12], np.float32)
    b = np.array([(1 - 2.0**-23) * 2.0**-12], np.float32)
    c = np.float32(1 + 2.0**-23)
    naive = (a.astype(np.float64) * b.astype(np.float64) + np.float64(c)).astype(np.float32)
    assert naive[0] == np.float32(1 + 2.0**-22)  # rounded twice: wrong
    assert approx.fma32(a, b, c)[0] == np.float32(1 + 2.0**-23) == fma_round_to_odd(a, b, c)[0]


def test_fma_matches_exact_rational_rounding():
    rng = np.random.default_rng(7)
    a = rng.uniform(-4, 4, 3000).astype(np.float32)
    b = rng.uniform(0, 1, 3000).astype(np.float32)
    c = rng.uniform(-3, 3, 3000).astype(np.float32)
    got = np.concatenate([approx.fma32(a[i:i + 1], b[i:i + 1], c[i]) for i in range(len(a))])
    for ai, bi, ci, gi in zip(a, b, c, got):
        exact = Fraction(float(ai)) * Fraction(float(bi)) + Fraction(float(ci))
        below = np.float32(float(exact))
        neighbours = [np.nextafter(below, np.float32(-np.inf)), below,
                      np.nextafter(below, np.float32(np.inf))]
        best = min(neighbours, key=lambda v: (abs(Fraction(float(v)) - exact),
                                              int(np.array([v]).view(np.int32)[0]) & 1))
        assert gi == best


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_horner_range_is_the_least_and_greatest_over_every_fusing(degree):
    fit = approx.fit(0.875, degree)
    d = float32_range(fit.d_min, 1.0)[::7]
    lo, hi = approx.horner32_range(fit.coefficients_f32, d)
    results = np.array([horner(fit.coefficients_f32, d, fused)
                        for fused in itertools.product((False, True), repeat=degree)])
    assert np.array_equal(lo, results.min(axis=0)) and np.array_equal(hi, results.max(axis=0))
    assert (lo != hi).any()  # fusing matters somewhere


@pytest.mark.parametrize("domain", approx.DOMAINS)
@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_bound_is_never_beaten_exhaustively(domain, degree):
    """Every float32 d of the domain, with |N|² = d, fused and unfused."""
    fit = approx.fit(31 / 32, degree, domain=domain)
    d = float32_range(fit.d_min, 1.0)
    root = np.sqrt(d.astype(np.float64))
    for fused in (False, True):
        p = horner(fit.coefficients_f32, d, (fused,) * degree).astype(np.float64)
        assert np.abs(1 - root * p).max() <= fit.max_rel_error_f32


@pytest.mark.parametrize("theta", PAPER_THETAS)
@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_bound_is_never_beaten_and_within_a_quarter_of_the_worst_found(theta, degree):
    fit = approx.fit(theta, degree)
    rng = np.random.default_rng(degree)
    worst = max(random_pipeline_error(fit, rng, 100_000), aimed_pipeline_error(fit, rng))
    assert worst <= fit.max_rel_error_f32
    assert fit.max_rel_error_f32 <= 1.25 * worst, fit.max_rel_error_f32 / worst


@pytest.mark.parametrize("theta", [0.5, 0.96875])
def test_edge_domain_bound_is_never_beaten(theta):
    for degree in (1, 3):
        fit = approx.fit(theta, degree, domain="edge")
        rng = np.random.default_rng(11)
        assert aimed_pipeline_error(fit, rng, targets=8, per_target=5_000) <= fit.max_rel_error_f32


def test_new_bound_is_far_below_the_old_one_where_rounding_dominates():
    """Issue 14: Θ = 31/32 degree 2 was bounded by 1.12e-6, degree 3 by 2.3e-6."""
    assert approx.fit(31 / 32, 2).max_rel_error_f32 < 0.45e-6
    assert approx.fit(31 / 32, 3).max_rel_error_f32 < 0.4e-6


def test_bound_stays_finite_next_to_the_domain_limit():
    """There P is near 0 somewhere; the chunk bounds are absolute, so no division blows up
    (the bound before issue 14 was 2.64 here)."""
    fit = approx.fit(-0.5 + 1e-9, 8)
    assert fit.max_rel_error <= fit.max_rel_error_f32 < 1.1
