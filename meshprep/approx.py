r"""Coefficients of ``P(d) ≈ 1/sqrt(d)`` and error bounds that hold.

A shader replaces ``normalize(N)`` of an interpolated vertex normal by ``N * P(d)``
with ``d = dot(N, N)``. The relative error of the result's length,
``e(d) = 1 - sqrt(d) * P(d)``, is also the worst relative error of the diffuse
intensity ``L·N`` (Obidnyk & Romanyuk 2013). This module fits ``P`` and bounds ``|e|``.

Domains: where ``d`` can lie
----------------------------
Let the unit vertex normals ``n1, n2, n3`` of a triangle satisfy ``ni·nj >= Θ`` for
every pair (the triangle meets the convexity level Θ). Always ``d <= 1`` (``|Σ λi ni|
<= Σ λi |ni| = 1``), with ``d = 1`` at the vertices.

``edge`` (the paper's range): on an edge, ``N = (1-w) n1 + w n2`` and
``d = 1 - 2w(1-w)(1 - n1·n2) >= (1 + Θ)/2``, the midpoint of an edge whose end normals
have dot product exactly Θ. ``d_min = (1 + Θ)/2``; it reaches 0 at Θ = -1.

``triangle`` (what a rasterizer does): it interpolates barycentrically over the whole
triangle, ``N = Σ λi ni`` with ``λi >= 0``, ``Σ λi = 1``. Then

    d = Σ λi² + 2 Σ_{i<j} λi λj (ni·nj)
      >= Σ λi² + 2Θ Σ_{i<j} λi λj            (λi λj >= 0, ni·nj >= Θ)
      =  Σ λi² + Θ (1 - Σ λi²)               ((Σ λi)² = 1)
      =  (1 - Θ) Σ λi² + Θ
      >= (1 - Θ)/3 + Θ = (1 + 2Θ)/3          (Σ λi² >= 1/3, equality at the centroid).

The bound is attained: three unit normals with all pairwise dot products equal to Θ
exist exactly when their Gram matrix ``[[1,Θ,Θ],[Θ,1,Θ],[Θ,Θ,1]]`` (eigenvalues
``1+2Θ``, ``1-Θ``, ``1-Θ``) is positive semidefinite, i.e. Θ >= -1/2, and their centroid
has ``d = (1+2Θ)/3``. So ``d_min = (1 + 2Θ)/3``, which reaches 0 at Θ = -1/2 (three
coplanar normals 120° apart sum to zero). It is below the edge value for every Θ < 1:
the centroid is further from the unit sphere than any edge midpoint.

Fitting without losing accuracy
-------------------------------
On ``[d_lo, d_hi]`` write ``c = (d_lo + d_hi)/2``, ``ε = (d_hi - d_lo)/(d_hi + d_lo)``,
``d = c(1 + s)``, ``s = ε t`` with ``t ∈ [-1, 1]``, and ``Q(s) = sqrt(c) P(d)``, so that
``e = 1 - sqrt(1+s) Q(s)``. Split ``Q`` as the degree-n Taylor polynomial ``T_n`` of
``(1+s)^(-1/2)`` plus ``ε^(n+1) R(t)``:

    e = ε^(n+1) · sqrt(1 + ε t) · (F(t) - R(t)),
    F(t) = ((1+εt)^(-1/2) - T_n(εt)) / ε^(n+1) = Σ_{m>n} binom(-1/2, m) ε^(m-n-1) t^m.

``F`` is O(1) for every ε (summed as a series for ε <= 1/2, directly above), so the
fit is done in float64 on this scaled problem: Chebyshev interpolation or the Remez
exchange for the weighted minimax of ``sqrt(1+εt)(F - R)``, in the Chebyshev basis in
t. The power coefficients follow as ``q_k = τ_k + ε^(n+1-k) r_k`` (``τ`` Taylor), with
only positive powers of ε: as Θ -> 1 they tend to the Taylor coefficients about d = 1,
and Θ = 1 gives them exactly. No coefficient is ever divided by a power of the
interval's width.

Error bounds
------------
``max_rel_error`` is the maximum of ``|e|`` for the reported float64 coefficients,
rounded up to the next float64: an upper bound within 2.3e-16 relative. The
coefficients are converted, in mpmath at a precision that leaves 30 digits beyond the
cancellation in ``1 - sqrt(d) P(d)``, into ``Q(s)``; the interior extrema of ``e`` are the
real roots in [-1, 1] of the degree-n polynomial ``Q(εt) + 2(1+εt) Q'(εt)`` (float64
roots polished by Newton's method in mpmath), evaluated there and at the endpoints. The
interval itself is held in mpmath (d_min is never rounded to float64), so the bound
holds up to Θ = 1 - 2^-53.

``max_rel_error_f32`` bounds what a shader computes in IEEE binary32 (round to nearest,
any step of Horner's rule fused into a multiply-add or not), assuming the rasterizer
delivers a float32 ``N`` with ``|N|² ∈ [d_min, 1]``. The polynomial's input is a float32,
so every input it can see is enumerated rather than bounded:

- ``d̂ = fl(dot(N, N))`` is within ``Δ(d̂) = u X + h(X(1+3u)) + h(d̂)`` of ``|N|²``
  (``u = 2^-24``, ``h`` half a float32 ulp in a value's binade, ``X`` a bound on ``|N|²``;
  the three squares err by ``u x_i²`` at most, the two sums by half an ulp of their
  result), in any order, fused or not; so the candidates are the float32 in
  ``[d_min - Δ, 1 + Δ]``, and each ``d̂`` comes from ``|N|² ∈ [d̂ - Δ, d̂ + Δ] ∩ [d_min, 1]``;
- for each ``d̂`` the least and greatest float32 Horner value over all ``2^n`` ways of
  fusing the steps (:func:`horner32_range`; exact, each step being monotone);
- ``N * p`` rounds each component by a relative ``u`` at most, so the length is
  ``|N| p (1 ± u)``.

The bound is the largest ``|1 - sqrt(|N|²) p (1 ± u)|`` over all of these. The float32
``d̂`` are taken in chunks; a chunk is skipped when a cheap rigorous upper bound on it
(the exact error of the float32 coefficients there, from its extrema, plus running-error
bounds of Horner) is already below the largest error found (:func:`_f32_bound`). Only
the rounding of ``dot(N, N)`` (as ``Δ``) and of the final product (as ``1 ± u``) are
worst cases rather than enumerated; where float32 rounding dominates, the bound is within
1.2× of the worst error a float32 pipeline was found to reach (tests/test_approx_f32.py).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from meshprep import analysis
from meshprep.errors import MeshprepError
from meshprep.lazy import lazy_module

mpmath = lazy_module("mpmath")  # imported at first use: `meshprep --help` need not pay for it

#: Where d can lie: the paper's edge range, or the whole barycentric triangle.
DOMAINS: tuple[str, ...] = ("triangle", "edge")
#: ``minimax``: Remez; ``chebyshev``: interpolation at the Chebyshev nodes (the paper's
#: linear table); ``chebyshev-series``: truncated Chebyshev series (the paper's quadratic).
METHODS: tuple[str, ...] = ("minimax", "chebyshev", "chebyshev-series")
#: Highest supported degree of P.
MAX_DEGREE = 8

#: Θ at or below which a domain's d_min reaches 0.
THETA_LIMIT: dict[str, float] = {"edge": -1.0, "triangle": -0.5}

_U = 2.0**-24
#: The 29 float64 fraction bits below float32's 23, and their pattern halfway between two
#: float32.
_DROPPED_BITS = np.int64((1 << 29) - 1)
_HALFWAY_BITS = np.int64(1 << 28)
_EXPONENT_BITS = np.int64(0x7FF0000000000000)
#: Consecutive float32 d per chunk of the float32 bound, and chunks evaluated per pass.
_CHUNK = 4096
_CHUNKS_PER_PASS = 4
#: Float32 d evaluated exactly by the float32 bound, at most (a fraction of a second;
#: reached only where rounding dominates a wide domain, e.g. Θ <= 0.5 at degree >= 6).
_MAX_EVALUATED = 2_000_000
_GRID = 2049
_REMEZ_ITERATIONS = 40
_REMEZ_TOLERANCE = 1e-12
#: Equioscillation: the reference errors agree to this relative spread at convergence.
EQUIOSCILLATION_TOLERANCE = 1e-9


def _gamma(k: int) -> float:
    return k * _U / (1.0 - k * _U)


@dataclass(frozen=True)
class Approximation:
    """One fitted ``P(d) = Σ coefficients[i] d**i`` and its proven error bounds.

    Attributes
    ----------
    theta : the convexity threshold Θ
    domain : ``"triangle"`` or ``"edge"``
    d_min : float, the smallest d on the domain (d ranges over ``[d_min, 1]``)
    degree : int, the degree n of P (0: no normalization, ``P = 1``)
    method : ``"minimax"``, ``"chebyshev"``, ``"chebyshev-series"``, or ``"none"`` (n = 0)
    coefficients : (n+1,) tuple of float64, ascending powers of d
    coefficients_f32 : (n+1,) tuple of floats exactly representable in float32 (the
        ones the shader snippets print)
    max_rel_error : max over the domain of ``|1 - sqrt(d) P(d)|`` (float64 coefficients,
        exact arithmetic)
    max_rel_error_f32 : upper bound of the same for the float32 coefficients evaluated
        by Horner's rule in float32, fused or not (see the module docstring)
    f32_rounding_bound : what float32 arithmetic (Horner, ``dot(N, N)``, the final
        product) adds to the exact error of the float32 coefficients in
        ``max_rel_error_f32``
    """

    theta: float
    domain: str
    d_min: float
    degree: int
    method: str
    coefficients: tuple[float, ...]
    coefficients_f32: tuple[float, ...]
    max_rel_error: float
    max_rel_error_f32: float
    f32_rounding_bound: float

    def to_dict(self) -> dict:
        """A JSON-ready dict of every field (tuples become lists)."""
        out = asdict(self)
        out["coefficients"] = list(self.coefficients)
        out["coefficients_f32"] = list(self.coefficients_f32)
        return out


# --------------------------------------------------------------------------- validation


def check_theta(theta: float, domain: str = "triangle") -> float:
    """Θ as a float, or :class:`MeshprepError` if it is not finite, outside [-1, 1], or at
    or below the domain's limit (where d_min reaches 0 and 1/sqrt(d) is unbounded)."""
    if domain not in DOMAINS:
        raise MeshprepError(f"unknown domain {domain!r}; choose one of {', '.join(DOMAINS)}")
    value = analysis.check_theta(theta)
    limit = THETA_LIMIT[domain]
    if value <= limit:
        formula = "(1+2Θ)/3" if domain == "triangle" else "(1+Θ)/2"
        raise MeshprepError(
            f"theta = {value!r} is at or below the {domain} domain's limit {limit!r}: "
            f"d_min = {formula} reaches 0 there and 1/sqrt(d) is unbounded; "
            f"use theta > {limit!r}"
        )
    return value


def _check_degree(degree: int) -> int:
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
        raise MeshprepError(f"degree must be an integer from 0 to {MAX_DEGREE}, got {degree!r}")
    if not 0 <= degree <= MAX_DEGREE:
        raise MeshprepError(f"degree must be an integer from 0 to {MAX_DEGREE}, got {degree}")
    return int(degree)


def _check_method(method: str) -> str:
    if method not in METHODS:
        raise MeshprepError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return method


def d_min(theta: float, domain: str = "triangle") -> float:
    """The smallest ``d = |N|²`` of an interpolated normal on a triangle meeting Θ.

    Parameters
    ----------
    theta : convexity threshold Θ, in (limit, 1]; the limit is -1 for ``edge`` and -1/2
        for ``triangle``
    domain : ``"triangle"``: ``(1 + 2Θ)/3``; ``"edge"``: ``(1 + Θ)/2``

    Returns
    -------
    float64, in (0, 1]
    """
    return float(_d_min_mp(check_theta(theta, domain), domain))


def _d_min_mp(theta: float, domain: str) -> mpmath.mpf:
    with mpmath.workdps(60):
        t = mpmath.mpf(theta)
        return (1 + 2 * t) / 3 if domain == "triangle" else (1 + t) / 2


# ------------------------------------------------------------------ the scaled problem


@dataclass(frozen=True)
class _Interval:
    """``[lo, hi]`` held exactly (mpmath) with its centre ``c`` and ratio ``ε``."""

    lo: mpmath.mpf
    hi: mpmath.mpf

    @functools.cached_property
    def c_mp(self) -> mpmath.mpf:
        with mpmath.workdps(80):
            return (self.lo + self.hi) / 2

    @functools.cached_property
    def eps_mp(self) -> mpmath.mpf:
        with mpmath.workdps(80):
            return (self.hi - self.lo) / (self.hi + self.lo)

    @property
    def c(self) -> float:
        return float(self.c_mp)

    @property
    def eps(self) -> float:
        return float(self.eps_mp)

    def d_of_t(self, t: np.ndarray) -> np.ndarray:
        return self.c * (1.0 + self.eps * t)


def _binom_half(count: int) -> np.ndarray:
    """``binom(-1/2, m)`` for m = 0 .. count-1 (Taylor coefficients of (1+s)^(-1/2))."""
    out = np.empty(count)
    out[0] = 1.0
    for m in range(1, count):
        out[m] = out[m - 1] * -(2 * m - 1) / (2 * m)
    return out


def _taylor_mp(n: int) -> list[mpmath.mpf]:
    out = [mpmath.mpf(1)]
    for m in range(1, n + 1):
        out.append(out[-1] * mpmath.mpf(-(2 * m - 1)) / (2 * m))
    return out


def _scaled_target(n: int, eps: float) -> Callable[[np.ndarray], np.ndarray]:
    """``F(t)`` of the module docstring for degree n, vectorized over t in [-1, 1]."""
    if eps <= 0.5:
        terms = 1 if eps == 0.0 else max(1, math.ceil(-62 * math.log(2) / math.log(eps)))
        beta = _binom_half(n + 1 + terms)[n + 1:] * eps ** np.arange(terms)

        def series(t: np.ndarray) -> np.ndarray:
            acc = np.full_like(t, beta[-1])
            for b in beta[-2::-1]:
                acc = acc * t + b
            return acc * t ** (n + 1)

        return series
    taylor = _binom_half(n + 1)
    scale = eps ** (n + 1)

    def direct(t: np.ndarray) -> np.ndarray:
        s = eps * t
        return (1.0 / np.sqrt(1.0 + s) - np.polynomial.polynomial.polyval(s, taylor)) / scale

    return direct


def _local_extrema(f: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Endpoints and refined local maxima of ``|f|`` on [-1, 1].

    Each local maximum of ``|f|`` on a 2049-point Chebyshev grid is bracketed by its grid
    neighbours and refined by repeated 33-point sampling, shrinking the bracket 16-fold
    per round (to below 1e-9 of its width: the value is then exact to double precision,
    the error being quadratic in the distance to the extremum).

    Returns
    -------
    t : (m,) float64, ascending
    values : (m,) float64, ``f(t)``
    """
    grid = -np.cos(np.linspace(0.0, np.pi, _GRID))
    mag = np.abs(f(grid))
    inner = np.flatnonzero((mag[1:-1] > mag[:-2]) & (mag[1:-1] >= mag[2:])) + 1
    lo, hi = grid[inner - 1], grid[inner + 1]
    best = grid[inner]
    steps = np.linspace(0.0, 1.0, 33)
    rows = np.arange(len(inner))
    for _ in range(8):
        points = lo[:, None] + (hi - lo)[:, None] * steps
        best = points[rows, np.argmax(np.abs(f(points)), axis=1)]
        half = (hi - lo) / 32
        lo, hi = np.maximum(best - half, -1.0), np.minimum(best + half, 1.0)
    t = np.concatenate(([-1.0], best, [1.0]))
    return t, f(t)


def _residual(
    target: Callable[[np.ndarray], np.ndarray], eps: float, r_power: np.ndarray
) -> Callable[[np.ndarray], np.ndarray]:
    """``sqrt(1+εt) (F(t) - R(t))`` with R given by power coefficients in t."""
    return lambda t: np.sqrt(1.0 + eps * t) * (
        target(t) - np.polynomial.polynomial.polyval(t, r_power)
    )


# ------------------------------------------------------------------------- the fitters


def _fit_scaled(interval: _Interval, n: int, method: str) -> np.ndarray:
    """Chebyshev coefficients (in t) of R for the scaled problem."""
    cheb = np.polynomial.chebyshev
    target = _scaled_target(n, interval.eps)
    eps = interval.eps
    if method == "chebyshev":
        nodes = np.cos((2 * np.arange(n + 1) + 1) * np.pi / (2 * n + 2))
        return np.linalg.solve(cheb.chebvander(nodes, n), target(nodes))
    if method == "chebyshev-series":
        m = 256
        theta = (np.arange(m) + 0.5) * np.pi / m
        coef = 2.0 / m * np.cos(np.outer(np.arange(n + 1), theta)) @ target(np.cos(theta))
        coef[0] /= 2.0
        return coef
    return _remez(target, eps, n)


def _remez(target: Callable[[np.ndarray], np.ndarray], eps: float, n: int) -> np.ndarray:
    """Weighted minimax of ``sqrt(1+εt)(F - R)`` over [-1, 1] by the Remez exchange.

    Raises :class:`MeshprepError` if the error does not equioscillate at n+2 points.
    """
    cheb = np.polynomial.chebyshev
    ref = -np.cos(np.arange(n + 2) * np.pi / (n + 1))
    signs = (-1.0) ** np.arange(n + 2)
    coef = np.zeros(n + 1)
    spread = math.inf
    for _ in range(_REMEZ_ITERATIONS):
        weight = np.sqrt(1.0 + eps * ref)
        system = np.hstack([cheb.chebvander(ref, n), (signs / weight)[:, None]])
        coef = np.linalg.solve(system, target(ref))[:-1]
        power = cheb.cheb2poly(coef)
        t, v = _local_extrema(_residual(target, eps, power))
        t, v = _alternating(t, v, n + 2)
        if t is None:
            break
        mag = np.abs(v)
        spread = (mag.max() - mag.min()) / mag.max() if mag.max() > 0 else 0.0
        ref = t
        if spread < _REMEZ_TOLERANCE:
            break
    if spread > EQUIOSCILLATION_TOLERANCE:
        raise MeshprepError(
            f"the Remez exchange did not equioscillate for degree {n} "
            f"(spread {spread:.3g}); use the method 'chebyshev' instead"
        )
    return coef


def _alternating(
    t: np.ndarray, v: np.ndarray, count: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The standard exchange: merge same-sign neighbours (keep the larger), then drop the
    smaller end until ``count`` remain. ``(None, None)`` if fewer than ``count`` alternate."""
    keep_t, keep_v = [t[0]], [v[0]]
    for ti, vi in zip(t[1:], v[1:]):
        if np.sign(vi) == np.sign(keep_v[-1]):
            if abs(vi) > abs(keep_v[-1]):
                keep_t[-1], keep_v[-1] = ti, vi
        else:
            keep_t.append(ti)
            keep_v.append(vi)
    while len(keep_v) > count:
        if abs(keep_v[0]) < abs(keep_v[-1]):
            del keep_t[0], keep_v[0]
        else:
            del keep_t[-1], keep_v[-1]
    if len(keep_v) < count:
        return None, None
    return np.array(keep_t), np.array(keep_v)


def _power_coefficients(interval: _Interval, n: int, cheb_coef: np.ndarray) -> np.ndarray:
    """Ascending d-power coefficients of ``P`` from R's Chebyshev coefficients in t."""
    r = np.polynomial.chebyshev.cheb2poly(cheb_coef) if n else np.zeros(1)
    r = np.concatenate([r, np.zeros(n + 1 - len(r))])
    eps, c = interval.eps, interval.c
    q = _binom_half(n + 1) + eps ** (n + 1 - np.arange(n + 1)) * r
    # P(d) = c^(-1/2) Σ q_k (d/c - 1)^k
    b = np.zeros(n + 1)
    for k in range(n + 1):
        for j in range(k + 1):
            b[j] += q[k] * math.comb(k, j) * (-1.0) ** (k - j) * c ** (-j)
    return b / math.sqrt(c)


# -------------------------------------------------------------------- rigorous errors


def _error_extrema(coefficients: Sequence[float], interval: _Interval) -> tuple[np.ndarray, np.ndarray]:
    """Extrema of ``e(d) = 1 - sqrt(d) P(d)`` (exact arithmetic on the given float64
    coefficients) on the interval: ``(d, e)`` arrays, endpoints included.

    With ``d = c(1 + s)``, ``s = εt`` and ``Q(s) = sqrt(c) P(d)``, ``e = 1 - sqrt(1+s) Q(s)``
    and ``de/ds = -(Q + 2(1+s)Q') / (2 sqrt(1+s))``: the interior extrema are the real
    roots in [-1, 1] of the degree-n polynomial ``Q(εt) + 2(1+εt) Q'(εt)``, found in
    float64 and polished by Newton's method in mpmath, and evaluated, like the endpoints,
    in mpmath at a precision that leaves 30 digits beyond the cancellation in
    ``1 - sqrt(1+s) Q(s)``.
    """
    t, e, _ = _extrema_checked(coefficients, interval)
    d = np.array([float(interval.c_mp * (1 + interval.eps_mp * x)) for x in t])
    return d, np.array([float(x) for x in e])


def _max_error(coefficients: Sequence[float], interval: _Interval) -> float:
    """``max |e|`` over the interval, rounded up to a float64 (an upper bound within
    2.3e-16 relative of the exact maximum)."""
    _, e, digits = _extrema_checked(coefficients, interval)
    with mpmath.workdps(digits):
        largest = max(abs(x) for x in e)
        value = float(largest)
        return math.nextafter(value, math.inf) if mpmath.mpf(value) < largest else value


def _extrema_checked(coefficients: Sequence[float], interval: _Interval) -> tuple[list, list, int]:
    """:func:`_extrema_mp` at a precision raised until 30 digits survive the cancellation,
    and that precision (decimal digits)."""
    b = [mpmath.mpf(float(x)) for x in coefficients]
    eps_f = float(interval.eps_mp)
    digits = 40 + int(len(b) * max(0.0, -math.log10(eps_f))) if eps_f > 0 else 40
    for _ in range(4):
        with mpmath.workdps(digits):
            t, e = _extrema_mp(b, interval.c_mp, interval.eps_mp)
            largest = max(abs(x) for x in e)
            lost = -int(mpmath.log10(largest)) if largest else 0
        if lost + 30 <= digits:
            break
        digits = lost + 40
    return t, e, digits


def _extrema_mp(b: list, c: mpmath.mpf, eps: mpmath.mpf) -> tuple[list, list]:
    """``(t, e)`` at the endpoints and the interior extrema, ascending in t (see above)."""
    n = len(b) - 1
    # Q(s) = sqrt(c) P(c(1+s)) = Σ_k q_k s^k
    q = [
        mpmath.sqrt(c) * mpmath.fsum(b[j] * math.comb(j, k) * c**j for j in range(k, n + 1))
        for k in range(n + 1)
    ]
    points = [mpmath.mpf(-1), mpmath.mpf(1)] if eps else [mpmath.mpf(0)]
    if n and eps:
        # Q + 2(1+s)Q' = Σ_k ((2k+1) q_k + 2(k+1) q_{k+1}) s^k, as a polynomial in t
        h = [((2 * k + 1) * q[k] + (2 * (k + 1) * q[k + 1] if k < n else 0)) * eps**k
             for k in range(n + 1)]
        scale = max(abs(x) for x in h)
        while len(h) > 1 and abs(h[-1]) <= scale * mpmath.eps * 2**20:
            h.pop()  # a vanishing leading coefficient: the root went to infinity
        if len(h) > 1:
            points += [_polish_root(h, x) for x in _real_roots_f64(h)]
    points.sort()
    values = [1 - mpmath.sqrt(1 + eps * t) * _mp_horner(q, eps * t)[0] for t in points]
    return points, values


def _mp_horner(ascending: list, x: mpmath.mpf) -> tuple[mpmath.mpf, mpmath.mpf]:
    """``Σ a_k x^k`` and its derivative at ``x`` in mpmath, for coefficients ``a_k`` in
    ascending order: Horner's scheme, the operations of ``mpmath.polyval`` (which takes
    them descending before mpmath 1.4 and deprecates that order since, with no ``asc``
    before it)."""
    value, slope = mpmath.mpf(ascending[-1]), mpmath.mpf(0)
    for c in reversed(ascending[:-1]):
        slope = value + x * slope
        value = c + x * value
    return value, slope


def _real_roots_f64(h: list) -> list[float]:
    """Real parts of the float64 roots of ``Σ h_k t^k`` that are real within 1e-6 and in
    (-1, 1): the starting points for :func:`_polish_root` (a spurious one costs nothing:
    the error at any point of the interval is at most its maximum)."""
    scale = max(abs(x) for x in h)
    roots = np.roots([float(x / scale) for x in h[::-1]])
    return [float(r.real) for r in roots if abs(r.imag) <= 1e-6 and -1 < r.real < 1]


def _polish_root(h: list, t: float) -> mpmath.mpf:
    """Newton's method in mpmath from ``t`` on ``Σ h_k t^k``, kept within [-1, 1]."""
    x = mpmath.mpf(t)
    for _ in range(60):
        value, slope = _mp_horner(h, x)
        if not slope:
            break
        step = value / slope
        x = min(max(x - step, mpmath.mpf(-1)), mpmath.mpf(1))
        if abs(step) <= mpmath.eps * 4:
            break
    return x


def _interval(lo: float | mpmath.mpf, hi: float | mpmath.mpf = 1.0) -> _Interval:
    # At high precision, so that an mpmath d_min is not rounded to float64.
    with mpmath.workdps(80):
        return _Interval(mpmath.mpf(lo), mpmath.mpf(hi))


def error_extrema(
    coefficients: Sequence[float], d_lo: float, d_hi: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Where ``e(d) = 1 - sqrt(d) Σ coefficients[i] d**i`` has its extrema on [d_lo, d_hi].

    Parameters
    ----------
    coefficients : (n+1,) float, ascending powers of d, n <= MAX_DEGREE
    d_lo, d_hi : 0 < d_lo <= d_hi

    Returns
    -------
    d : (m,) float64, ascending, both endpoints included
    e : (m,) float64, the signed error there (``max(abs(e))`` is the maximal error)
    """
    if not 0.0 < d_lo <= d_hi:
        raise MeshprepError(f"need 0 < d_lo <= d_hi, got [{d_lo!r}, {d_hi!r}]")
    return _error_extrema(coefficients, _interval(d_lo, d_hi))


def max_rel_error(coefficients: Sequence[float], d_lo: float, d_hi: float = 1.0) -> float:
    """``max |1 - sqrt(d) P(d)|`` over [d_lo, d_hi], exact arithmetic on the coefficients,
    rounded up to the next float64 (an upper bound within 2.3e-16 relative)."""
    if not 0.0 < d_lo <= d_hi:
        raise MeshprepError(f"need 0 < d_lo <= d_hi, got [{d_lo!r}, {d_hi!r}]")
    return _max_error(coefficients, _interval(d_lo, d_hi))


def fma32(a: np.ndarray, b: np.ndarray, c: np.ndarray | np.float32) -> np.ndarray:
    """``a * b + c`` rounded once to float32 (an IEEE fused multiply-add), elementwise, for
    float32 arrays (``c`` an array or one float32).

    ``a * b`` is exact in float64 (48 significant bits); the float64 sum rounded to odd
    (from its exact rest, TwoSum) and then to float32 is the sum rounded once to float32,
    since 53 ≥ 24 + 2 (Boldo and Melquiond, "Emulation of FMA and correctly rounded sums:
    proved algorithms using rounding to odd", 2008).
    """
    product = a.astype(np.float64) * b.astype(np.float64)
    addend = np.asarray(c, dtype=np.float64)
    total = product + addend
    back = total - product
    rest = (product - (total - back)) + (addend - back)
    even = (total.view(np.int64) & 1) == 0
    odd = np.where((rest != 0) & even, np.nextafter(total, np.where(rest > 0, np.inf, -np.inf)),
                   total)
    return odd.astype(np.float32)


def _fused_and_unfused(product: np.ndarray, addend: np.float64) -> tuple[np.ndarray, np.ndarray]:
    """``fl32(product + addend)`` and ``fl32(fl32(product) + addend)`` for an exact float64
    product of two float32 and a float32 addend.

    Rounding the float64 sum to float32 differs from one rounding of the exact sum only
    when the float64 sum is exactly halfway between two float32 and itself inexact: there
    the exact rest (TwoSum) says which way to go. The sum is exact, and the check skipped,
    when the exponents of ``|addend|`` and ``|product|`` differ by -28 to 4: the product
    has at most 48 significant bits from 2^(e-47) up, the addend 24, so the sum's bits
    then span at most 52 places.
    """
    total = product + addend
    fused = total.astype(np.float32)
    if not _sum_is_exact(product, addend):
        _fix_halfway(total, product, addend, fused)
    unfused = product.astype(np.float32)
    unfused += np.float32(addend)
    return fused, unfused


def _sum_is_exact(product: np.ndarray, addend: np.float64) -> bool:
    """Whether ``product + addend`` is exact in float64 for every entry (see above)."""
    if addend == 0 or not len(product):
        return True
    smallest, largest = float(product.min()), float(product.max())
    if smallest <= 0 <= largest:
        return False
    low, high = sorted((abs(smallest), abs(largest)))
    exponent = math.frexp(float(addend))[1]
    return exponent - math.frexp(high)[1] >= -28 and exponent - math.frexp(low)[1] <= 4


def _fix_halfway(total: np.ndarray, product: np.ndarray, addend: np.float64, fused: np.ndarray) -> None:
    """Round, in ``fused``, the entries whose float64 sum fell exactly halfway between two
    float32 the way the exact sum goes."""
    halfway = np.flatnonzero((total.view(np.int64) & _DROPPED_BITS) == _HALFWAY_BITS)
    if len(halfway):
        s, p = total[halfway], product[halfway]
        back = s - p
        rest = (p - (s - back)) + (addend - back)
        nudged = np.nextafter(s, np.where(rest > 0, np.inf, -np.inf))
        fused[halfway] = np.where(rest != 0, nudged, s).astype(np.float32)


def horner32_range(coefficients_f32: Sequence[float], d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least and greatest float32 Horner value of ``Σ c_k d^k`` at each float32 ``d >= 0``
    over every choice of fusing each step or not (2^n programs).

    A step ``x -> fl(x d + c)`` and ``x -> fl(fl(x d) + c)`` are both nondecreasing in x,
    so the least (greatest) result of a step over the reachable x is the lesser (greater)
    of the two steps applied to the least (greatest) x: exact, not an enclosure.
    """
    c = np.asarray(coefficients_f32, dtype=np.float64)
    d64 = d.astype(np.float64)
    lo = hi = np.full(d.shape, np.float32(c[-1]))
    for ck in c[-2::-1]:
        fused, unfused = _fused_and_unfused(lo * d64, ck)
        split = np.flatnonzero(hi != lo)  # elsewhere the greatest follows the least
        lo, greatest = np.minimum(fused, unfused), np.maximum(fused, unfused)
        if len(split):
            greatest[split] = np.maximum(*_fused_and_unfused(hi[split] * d64[split], ck))
        hi = greatest
    return lo.astype(np.float32), hi.astype(np.float32)


def _half_ulp32(v: np.ndarray) -> np.ndarray:
    """Half a float32 ulp in the binade of each positive float64 ``v`` (its largest
    rounding error to nearest, for normal float32)."""
    return (v.view(np.int64) & _EXPONENT_BITS).view(np.float64) * 2.0**-24


def _dot_slack(d: np.ndarray, x_top: float) -> np.ndarray:
    """Δ with ``|fl(dot(N, N)) - |N|²| <= Δ`` for float32 ``N`` of 3 components and
    ``|N|² <= x_top``, where ``d = fl(dot(N, N))``, in any order, fused or not.

    The three squares err by at most ``u x_i²`` (``u |N|²`` together), the two sums by
    half an ulp of their results: the last one is ``d``, the partial one is at most
    ``|N|² (1+u)²``. With ``|N|² <= d (1 + 4u)`` (Δ < 3u |N|² + rounding), so
    ``Δ = u X + h(X (1+3u)) + h(d)``, ``X = min(x_top, d (1 + 4u))``.
    """
    top = np.minimum(x_top, d * (1 + 4 * _U))
    return _U * top + _half_ulp32(top * (1 + 3 * _U)) + _half_ulp32(d)


def _float32_bits(lo: float, hi: float) -> tuple[int, int]:
    """Bit patterns of the largest float32 <= lo and the smallest float32 >= hi (lo > 0)."""
    first = np.float32(lo)
    if float(first) > lo:
        first = np.nextafter(first, np.float32(0))
    last = np.float32(hi)
    if float(last) < hi:
        last = np.nextafter(last, np.float32(np.inf))
    return int(np.array([first]).view(np.int32)[0]), int(np.array([last]).view(np.int32)[0])


def _shader_error(coefficients_f32: Sequence[float], d32: np.ndarray, sizes: np.ndarray,
                  slack: np.ndarray, x_lo: float, x_hi: float) -> float:
    """The largest ``|1 - |fl(N * p)||`` over every float32 N with ``|N|² ∈ [x_lo, x_hi]``
    and ``fl(dot(N, N))`` among ``d32`` (so ``||N|² - d| <= slack``, see :func:`_dot_slack`),
    every fusing of Horner, and the final product's rounding (the length within
    ``1 ± u``).

    Parameters
    ----------
    d32 : (m,) float32, ascending runs (chunks) of ``sizes`` values each
    sizes : (k,) int, the chunks' lengths; slack : (k,) float64, Δ per chunk
    """
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    p_lo, p_hi = horner32_range(coefficients_f32, d32)
    if not (p_lo > 0).all():  # a sign change: |p| down to 0
        p_lo, p_hi = (np.where(p_lo * p_hi > 0, np.minimum(np.abs(p_lo), np.abs(p_hi)), 0),
                      np.maximum(np.abs(p_lo), np.abs(p_hi)))
    d = d32.astype(np.float64)
    a, b = d[starts], d[starts + sizes - 1]
    if (a - slack >= x_lo).all() and (b + slack <= x_hi).all():
        # |N|² spans [d - Δ, d + Δ]: sqrt(d ± Δ) within sqrt(d) sqrt(1 ± Δ/a) in a chunk
        root = np.sqrt(d)
        shortest = np.minimum.reduceat(root * p_lo, starts) * np.sqrt(1 - slack / a) * (1 - _U)
        longest = np.maximum.reduceat(root * p_hi, starts) * np.sqrt(1 + slack / a) * (1 + _U)
        return float(max((1 - shortest).max(), (longest - 1).max()))
    per_value = np.repeat(slack, sizes)
    low, high = np.maximum(x_lo, d - per_value), np.minimum(x_hi, d + per_value)
    worst = np.maximum(1 - np.sqrt(np.maximum(low, 0.0)) * p_lo * (1 - _U),
                       np.sqrt(high) * p_hi * (1 + _U) - 1)
    return float(np.where(low <= high, worst, 0.0).max())


def _f32_bound(coefficients_f32: Sequence[float], lo: mpmath.mpf, hi: mpmath.mpf) -> tuple[float, float]:
    """(bound, rounding part) of the float32 evaluation; see the module docstring.

    Every float32 ``d`` that ``fl(dot(N, N))`` can return is a candidate; they are taken
    in chunks of consecutive values within one binade. A chunk's cheap upper bound (the
    exact error of the float32 coefficients there, plus running-error bounds of Horner,
    of the dot product and of the final product) orders the chunks; chunks are evaluated
    exactly (:func:`_shader_error`) from the highest upper bound down until the next
    upper bound is at most the largest error found, which is then the bound; after
    :data:`_MAX_EVALUATED` values, the next chunk's upper bound is taken instead.
    """
    x_lo = math.nextafter(float(lo), 0.0)
    x_hi = math.nextafter(float(hi), math.inf)
    start, stop = _float32_bits(x_lo * (1 - 4 * _U), x_hi * (1 + 4 * _U))
    begins = np.arange(start - start % _CHUNK, stop + 1, _CHUNK, dtype=np.int64)
    begins[0] = start
    ends = np.minimum(begins - begins % _CHUNK + _CHUNK - 1, stop)
    a = begins.astype(np.int32).view(np.float32).astype(np.float64)
    b = ends.astype(np.int32).view(np.float32).astype(np.float64)
    slack = _dot_slack(b, x_hi)  # nondecreasing in d: the chunk's largest
    # chunks where a half ulp in it jumps (near the top of a binade) take it per value
    jumps = slack - _dot_slack(a, x_hi) > 2 * _U * (b - a)
    exact_d, exact_e = _error_extrema(coefficients_f32, _interval(float(a[0]), float(b[-1])))
    upper = _chunk_upper_bounds(coefficients_f32, a, b, slack, exact_d, exact_e)
    worst, evaluated = 0.0, 0
    order = np.argsort(-upper)
    for at in range(0, len(order), _CHUNKS_PER_PASS):
        batch = order[at:at + _CHUNKS_PER_PASS]
        if upper[batch[0]] <= worst:
            break
        if evaluated >= _MAX_EVALUATED:
            worst = float(upper[batch[0]])
            break
        sizes = ends[batch] - begins[batch] + 1
        bits = np.concatenate([np.arange(begins[i], ends[i] + 1) for i in batch])
        d32 = bits.astype(np.int32).view(np.float32)
        if jumps[batch].any():  # a jump inside: each value its own chunk
            sizes, batch_slack = np.ones(len(d32), dtype=np.int64), _dot_slack(d32.astype(np.float64), x_hi)
        else:
            batch_slack = slack[batch]
        worst = max(worst, _shader_error(coefficients_f32, d32, sizes, batch_slack, x_lo, x_hi))
        evaluated += len(d32)
    # float64 evaluation of the products and differences: a few ulps of 1 + worst
    bound = worst + 8 * 2.0**-53 * (1 + worst)
    return bound, max(0.0, bound - float(np.max(np.abs(exact_e))))


def _chunk_upper_bounds(coefficients_f32: Sequence[float], a: np.ndarray, b: np.ndarray,
                        slack: np.ndarray, exact_d: np.ndarray, exact_e: np.ndarray) -> np.ndarray:
    """For chunks ``[a_i, b_i]`` of float32 d: an upper bound of :func:`_shader_error` on
    each, from ``max |ẽ|`` there (ẽ the exact error of the float32 coefficients, monotone
    between its extrema ``exact_d``) plus running-error bounds (absolute, so that a P
    near 0 costs nothing)."""
    c = np.asarray(coefficients_f32, dtype=np.float64)
    n = len(c) - 1
    absolute = np.abs(c)

    def exact_error(d: np.ndarray) -> np.ndarray:
        return np.abs(1 - np.sqrt(d) * np.polynomial.polynomial.polyval(d, c))

    # float64 evaluation of ẽ at the ends: a few ulps of sqrt(d) Σ |c_k| d^k
    fuzz = 16 * 2.0**-53 * (1 + np.sqrt(b) * np.polynomial.polynomial.polyval(b, absolute))
    top = np.maximum(exact_error(a), exact_error(b))
    inside = np.searchsorted(a, exact_d[1:-1], side="right") - 1
    for shift in (-1, 0, 1):  # an extremum rounded to float64 may sit across a chunk end
        where = np.clip(inside + shift, 0, len(a) - 1)
        np.maximum.at(top, where, np.abs(exact_e[1:-1]))
    top = top + fuzz
    # |y_k| over the chunk, y_k = Σ_{j>=k} c_j d^(j-k) (Horner's exact intermediates)
    width = b - a
    y = []
    for k in range(n + 1):
        tail = c[k:]
        slope = sum((j * absolute[k + j] * b ** (j - 1) for j in range(1, len(tail))), np.zeros_like(b))
        y.append((np.abs(np.polynomial.polynomial.polyval(a, tail)), width * slope))
    # Horner's rounding, fused or not: each rounding errs by at most half an ulp of the
    # binade of (a bound on) its result
    horner = np.zeros_like(b)
    for k in range(n - 1, -1, -1):
        product = (y[k + 1][0] + y[k + 1][1] + horner) * b
        product_error = _half_ulp32(product * (1 + _U))
        sum_bound = y[k][0] + y[k][1] + horner * b + product_error
        horner = horner * b + product_error + _half_ulp32(sum_bound * (1 + _U))
    horner *= 1 + 1e-10
    # sqrt(|N|²) p (1 ± u) - sqrt(d) P(d), with sqrt(|N|²/d) within 1 ± alpha, |p - P| <= horner
    alpha = slack / (2 * a) * (1 + slack / a)
    grow = (1 + alpha) * (1 + _U)
    return top + np.sqrt(b) * ((y[0][0] + y[0][1]) * (grow - 1) + horner * grow) * (1 + 1e-12) + 1e-15


def max_rel_error_f32(coefficients: Sequence[float], d_lo: float, d_hi: float = 1.0) -> float:
    """Upper bound of the shader's relative length error for these coefficients rounded
    to float32 and evaluated by Horner's rule in float32, for ``|N|² ∈ [d_lo, d_hi]``."""
    rounded = [float(np.float32(x)) for x in coefficients]
    return _f32_bound(rounded, mpmath.mpf(d_lo), mpmath.mpf(d_hi))[0]


# ------------------------------------------------------------------------- public fits


def fit(
    theta: float, degree: int = 2, method: str = "minimax", domain: str = "triangle"
) -> Approximation:
    """Coefficients of ``P(d) ≈ 1/sqrt(d)`` for triangles meeting Θ, and their bounds.

    Parameters
    ----------
    theta : convexity threshold Θ (see :func:`d_min` for the allowed range)
    degree : 0 (``P = 1``, no normalization) to :data:`MAX_DEGREE`
    method : one of :data:`METHODS`
    domain : one of :data:`DOMAINS`

    Returns
    -------
    Approximation
    """
    theta = check_theta(theta, domain)
    return _fit_cached(theta, _check_degree(degree), _check_method(method), domain)


@functools.lru_cache(maxsize=512)
def _fit_cached(theta: float, degree: int, method: str, domain: str) -> Approximation:
    lo = _d_min_mp(theta, domain)
    coefficients = fit_interval(lo, 1.0, degree, method)
    f32 = tuple(float(np.float32(x)) for x in coefficients)
    bound, rounding = _f32_bound(f32, lo, mpmath.mpf(1))
    return Approximation(
        theta=theta,
        domain=domain,
        d_min=float(lo),
        degree=degree,
        method=method if degree else "none",
        coefficients=coefficients,
        coefficients_f32=f32,
        max_rel_error=_max_error(coefficients, _interval(lo)),
        max_rel_error_f32=bound,
        f32_rounding_bound=rounding,
    )


def fit_interval(
    d_lo: float | mpmath.mpf, d_hi: float | mpmath.mpf, degree: int, method: str = "minimax"
) -> tuple[float, ...]:
    """Coefficients of ``P(d) ≈ 1/sqrt(d)`` on an explicit ``[d_lo, d_hi]``, 0 < d_lo.

    Returns
    -------
    (degree+1,) tuple of float64, ascending powers of d (``(1.0,)`` for degree 0)
    """
    degree, method = _check_degree(degree), _check_method(method)
    if not 0 < d_lo <= d_hi:
        raise MeshprepError(f"need 0 < d_lo <= d_hi, got [{d_lo}, {d_hi}]")
    if degree == 0:
        return (1.0,)
    interval = _interval(d_lo, d_hi)
    cheb = _fit_scaled(interval, degree, method) if interval.eps else np.zeros(degree + 1)
    return tuple(float(x) for x in _power_coefficients(interval, degree, cheb))


# ------------------------------------------------------------------------ alternatives


def _fast_inverse_sqrt(d: np.ndarray) -> np.ndarray:
    """Quake's ``0x5f3759df`` estimate and one Newton step, all in float32."""
    d = d.astype(np.float32)
    y = (np.int32(0x5F3759DF) - (d.view(np.int32) >> 1)).view(np.float32)
    half = np.float32(0.5) * d
    return y * (np.float32(1.5) - half * y * y)


@functools.lru_cache(maxsize=64)
def _fast_inverse_sqrt_error(lo: float, hi: float) -> float:
    """Max ``|1 - sqrt(d) y(d)|`` over every float32 d in [lo, hi].

    Scaling d by 4 halves y exactly (the bit trick shifts the exponent by one), so the
    error repeats with period 4 in d: one period covers any longer range.
    """
    lo = max(lo, hi / 4)
    first = np.array([lo], np.float32)
    if float(first[0]) < lo:
        first = np.nextafter(first, np.float32(np.inf))
    last = np.array([hi], np.float32)
    if float(last[0]) > hi:
        last = np.nextafter(last, np.float32(0))
    start, stop = int(first.view(np.int32)[0]), int(last.view(np.int32)[0])
    worst = 0.0
    for begin in range(start, stop + 1, 1 << 21):
        bits = np.arange(begin, min(stop + 1, begin + (1 << 21)), dtype=np.int32)
        d = bits.view(np.float32)
        y = _fast_inverse_sqrt(d).astype(np.float64)
        worst = max(worst, float(np.max(np.abs(1.0 - np.sqrt(d.astype(np.float64)) * y))))
    return worst


#: The classic alternatives: name -> (formula, ascending d-power coefficients or None).
ALTERNATIVES: dict[str, tuple[str, tuple[float, ...] | None]] = {
    "no normalization": ("N", (1.0,)),
    "Newton step (correct)": ("N*(3 - N.N)/2", (1.5, -0.5)),
    "Newton step (as printed)": ("N/3*(3 - N.N)", (1.0, -1.0 / 3.0)),
    "Lyon Taylor, 3 terms": ("N*(1 - (d-1)/2 + 3/8*(d-1)^2)", (1.875, -1.25, 0.375)),
    "fast inverse sqrt + Newton": ("0x5f3759df bit trick, one Newton step (float32)", None),
}


def alternatives(theta: float, domain: str = "triangle") -> list[dict]:
    """The classic normalization shortcuts' error figures over the same domain.

    Returns
    -------
    list of dicts with ``name``, ``formula``, ``coefficients`` (list or None),
    ``max_rel_error`` and ``max_rel_error_f32`` (as for :class:`Approximation`; for the
    fast inverse square root, both are exhaustive over every float32 d, the second on the
    domain widened for the rounding of ``dot(N, N)`` plus the slack of the final product)
    """
    theta = check_theta(theta, domain)
    lo = _d_min_mp(theta, domain)
    rows = []
    for name, (formula, coefficients) in ALTERNATIVES.items():
        if coefficients is None:
            g3 = _gamma(3)
            exact = _fast_inverse_sqrt_error(float(lo), 1.0)
            wide = _fast_inverse_sqrt_error(float(lo) * (1 - g3), 1.0 + g3)
            f32 = (wide + 1.01 * (g3 / 2 + _U) * (1 + wide)) * (1 + 1e-9)
        else:
            exact = _max_error(coefficients, _interval(lo))
            f32 = _f32_bound([float(np.float32(x)) for x in coefficients], lo, mpmath.mpf(1))[0]
        rows.append(
            {
                "name": name,
                "formula": formula,
                "coefficients": list(coefficients) if coefficients else None,
                "max_rel_error": exact,
                "max_rel_error_f32": f32,
            }
        )
    return rows


# ------------------------------------------------------------------------------ plan


def loosest_theta(
    max_error: float, degree: int, domain: str = "triangle", method: str = "minimax"
) -> float | None:
    """The smallest Θ whose :attr:`Approximation.max_rel_error_f32` is within the budget.

    Solved by the Illinois variant of regula falsi on ``log(bound(Θ)) - log(max_error)``,
    bracketed between the domain's limit (where the error tends to 1) and Θ = 1, until the
    bracket is narrower than 1e-10; the Θ returned is the bracket's upper end, which
    itself meets the budget. The bound grows as Θ falls wherever the approximation error
    dominates it; where float32 rounding does (budgets near 1e-6), it wobbles by a few
    percent with Θ, and the Θ returned is one where it crosses the budget, not
    necessarily the smallest.

    Returns
    -------
    float Θ, or None when even Θ = 1 exceeds the budget (float32 rounding alone does)
    """
    if isinstance(max_error, bool) or not isinstance(max_error, (int, float)) or not (
        math.isfinite(max_error) and max_error > 0
    ):
        raise MeshprepError(f"the error budget must be a positive number, got {max_error!r}")
    degree, method = _check_degree(degree), _check_method(method)
    check_theta(1.0, domain)

    def excess(theta: float) -> float:
        bound = _fit_cached(theta, degree, method, domain).max_rel_error_f32
        return math.log(bound / max_error) if bound > 0 else -math.inf

    limit = THETA_LIMIT[domain]
    lo, hi = limit + 1e-12 * (1.0 - limit), 1.0
    f_lo, f_hi = excess(lo), excess(hi)
    if f_hi > 0:
        return None
    if f_lo <= 0:
        return lo
    side = 0
    for _ in range(200):
        if hi - lo <= 1e-10:
            break
        x = hi - f_hi * (hi - lo) / (f_hi - f_lo) if math.isfinite(f_hi) else 0.5 * (lo + hi)
        if not lo < x < hi:
            x = 0.5 * (lo + hi)
        f_x = excess(x)
        if f_x <= 0:
            hi, f_hi = x, f_x
            if side == -1:
                f_lo /= 2
            side = -1
        else:
            lo, f_lo = x, f_x
            if side == 1:
                f_hi /= 2
            side = 1
    return hi
