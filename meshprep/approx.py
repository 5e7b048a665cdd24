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
``max_rel_error`` is the maximum of ``|e|`` for the reported float64 coefficients. The
coefficients are converted back, in mpmath at a precision adapted to ε, into the scaled
residual above, which float64 evaluates to full relative accuracy; its extrema are the
endpoints and the local extrema of ``|e|``, bracketed on a 2049-point Chebyshev grid in
t (far finer than the spacing of the at most ~n+2 extrema) and refined by repeated
local sampling; the maximum is accurate to about 1e-12 relative, and the float32 bound
below is padded by 1e-9 relative to stay an upper bound.

``max_rel_error_f32`` bounds what a shader computes in IEEE binary32 (round to nearest,
any contraction to fused multiply-add), assuming the rasterizer delivers ``N`` with
``|N|² ∈ [d_min, 1]``:

- ``d̂ = fl(dot(N, N)) = |N|² (1 + θ)``, ``|θ| <= γ3``, so the polynomial is evaluated on
  the widened domain ``[d_min (1 - γ3), 1 + γ3]`` (``γk = k u / (1 - k u)``,
  ``u = 2^-24``);
- the exact error there of the polynomial with float32-rounded coefficients ``c̃``,
  computed as above;
- Horner's rule in float32, fused or not, errs by at most ``γ_2n Σ |c̃k| d̂^k``
  (Higham, *Accuracy and Stability of Numerical Algorithms*, eq. 5.3), times ``sqrt(d̂)``;
- ``sqrt(|N|²) = sqrt(d̂)(1 + η)`` with ``|η| <= γ3/2`` (to first order, padded), and the
  final product ``N * p`` changes the length by a factor within ``1 ± u``.

At high degree the power coefficients alternate and grow, so the Horner term
``γ_2n Σ|c̃k|`` can exceed the approximation error by orders of magnitude; the figure
reports that honestly (see :attr:`Approximation.f32_rounding_bound`).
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
        by Horner's rule in float32 (see the module docstring)
    f32_rounding_bound : the part of ``max_rel_error_f32`` due to float32 arithmetic
        (Horner, ``dot(N, N)``, the final product), not to the approximation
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
    coefficients) on the interval: ``(d, e)`` arrays, endpoints included."""
    b = [mpmath.mpf(float(x)) for x in coefficients]
    n = len(b) - 1
    eps_f = interval.eps
    if eps_f == 0.0:
        with mpmath.workdps(40):
            c = interval.c_mp
            value = 1 - mpmath.sqrt(c) * mpmath.polyval(b[::-1], c)
        return np.array([float(c)]), np.array([float(value)])
    digits = 30 + int((n + 1) * max(0.0, -math.log10(eps_f)))
    with mpmath.workdps(digits):
        c, eps = interval.c_mp, interval.eps_mp
        # Q(s) = sqrt(c) P(c(1+s)) = Σ_k q_k s^k
        q = [
            mpmath.sqrt(c) * mpmath.fsum(b[j] * math.comb(j, k) * c**j for j in range(k, n + 1))
            for k in range(n + 1)
        ]
        tau = _taylor_mp(n)
        r = np.array([float((q[k] - tau[k]) / eps ** (n + 1 - k)) for k in range(n + 1)])
    t, v = _local_extrema(_residual(_scaled_target(n, eps_f), eps_f, r))
    return interval.d_of_t(t), v * eps_f ** (n + 1)


def _interval(lo: float | mpmath.mpf, hi: float | mpmath.mpf = 1.0) -> _Interval:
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
    """``max |1 - sqrt(d) P(d)|`` over [d_lo, d_hi], exact arithmetic on the coefficients."""
    return float(np.max(np.abs(error_extrema(coefficients, d_lo, d_hi)[1])))


def _f32_bound(coefficients_f32: Sequence[float], lo: mpmath.mpf, hi: mpmath.mpf) -> tuple[float, float]:
    """(bound, rounding part) of the float32 evaluation; see the module docstring."""
    n = len(coefficients_f32) - 1
    g3 = _gamma(3)
    with mpmath.workdps(80):
        wide = _Interval(lo * (1 - mpmath.mpf(g3)), hi * (1 + mpmath.mpf(g3)))
    exact = float(np.max(np.abs(_error_extrema(coefficients_f32, wide)[1])))
    d_hi = float(wide.hi)
    horner = (
        math.sqrt(d_hi) * _gamma(2 * n) * sum(abs(x) * d_hi**k for k, x in enumerate(coefficients_f32))
        if n
        else 0.0
    )
    eta = 1.01 * (g3 / 2 + _U)
    rounding = horner + eta * (1.0 + exact + horner)
    return (exact + rounding) * (1 + 1e-9), rounding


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
        max_rel_error=float(np.max(np.abs(_error_extrema(coefficients, _interval(lo))[1]))),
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
            exact = float(np.max(np.abs(_error_extrema(coefficients, _interval(lo))[1])))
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
    itself meets the budget.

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
