"""Certified (proven upper) bounds on the Hausdorff distance between two triangle meshes.

The distance from a point to one fixed triangle ``T`` is a convex function of the point (the
distance to a convex set), so over any triangle ``s`` it is largest at a vertex of ``s``:
``max over x in s of d(x, T) = max over the corners s_k of d(s_k, T)``. And ``d(x, B) ≤ d(x, T)``
for every triangle ``T`` of a mesh ``B``. So for any cover of mesh ``A`` by triangles ``s``
(its faces, adaptively subdivided) and any choice of a triangle ``T_s`` of ``B`` per ``s``::

    h(A → B) = max over x in A of d(x, B)  ≤  max over s of  max over k of d(s_k, T_s)

whatever ``T_s`` is: the candidate search (a :class:`scipy.spatial.cKDTree` over points
spread on ``B``'s triangles) only decides how tight the bound is, never whether it holds.
Each piece ``s`` takes, among the triangles of the :data:`CANDIDATES` points nearest its
centroid, the one giving the smallest bound; a piece whose bound is looser than
``tolerance`` against its centroid's distance is split in four (edge midpoints), down to
:data:`MAX_DEPTH` levels.

Point–triangle distances (:func:`point_triangle_distance`) are each ``|p - q|`` for a point
``q`` of the triangle (on an edge, or the foot of the perpendicular where it falls inside a
triangle that is not a sliver), so an upper bound up to float64 rounding; every bound adds
:data:`ROUNDING` times the meshes' size for that rounding and for the midpoints' (a split
piece covers its parent up to rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The bound's allowance for float64 rounding, as a share of the meshes' size (their largest
#: absolute coordinate): the distances' and the split pieces' rounding are a few units of
#: 2⁻⁵² of it (2⁻⁴⁰ where the projection onto a plane of a thin triangle amplifies it).
ROUNDING = 2.0**-36
#: Sample points of ``B`` nearest a piece's centroid whose triangles are tried.
CANDIDATES = 16
#: Splits per face at most (each splits a piece in four).
MAX_DEPTH = 6
#: A triangle whose doubled area is below this share of its longest side squared is a
#: sliver: its distance is taken to its edges only (the plane's normal would be ill-conditioned).
SLIVER = 2.0**-10
#: Points spread on ``B``'s triangles are this percentile of its edge lengths apart (so
#: that a large triangle is not crowded out of a point's nearest by many small ones).
SPACING = 10
#: Sample points per edge at most on one triangle of ``B`` (the candidate search's index).
MAX_SAMPLES = 16
#: Pieces per part (their candidate gathers, (n, 4, k) distances, stay bounded).
CHUNK = 1 << 12


@dataclass(frozen=True)
class Directed:
    """A certified bound on ``h(A → B)`` and how it was made.

    Attributes
    ----------
    bound : float, ``≥ max over x in A of d(x, B)`` (the largest of ``face_bound``; 0 without faces)
    face_bound : (FA,) float64, per face ``f`` of ``A``: ``≥ max over x in f of d(x, B)``
    piece_face, piece_target : (S,) int64, the pieces covering ``A``: the face of ``A`` each
        lies in, and the face of ``B`` it was bounded against
    piece_bound : (S,) float64, ``≥ max over x in the piece of d(x, B[piece_target])``,
        rounding included
    """

    bound: float
    face_bound: np.ndarray
    piece_face: np.ndarray
    piece_target: np.ndarray
    piece_bound: np.ndarray


def point_triangle_distance(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(...) float64: the distance from each point (..., 3) to its triangle (..., 3, 3)
    (broadcast), exact up to rounding, and ``|p - q|`` for a point ``q`` of the triangle.

    The least of the distances to the three edges (each to a clipped point of the segment)
    and, where the perpendicular foot falls inside a triangle that is not a
    :data:`SLIVER`, the distance to the plane. Degenerate triangles are their segments
    or points.
    """
    a, b, c = triangles[..., 0, :], triangles[..., 1, :], triangles[..., 2, :]
    best = np.minimum(np.minimum(_segment_distance(points, a, b), _segment_distance(points, b, c)),
                      _segment_distance(points, c, a))
    ab, bc, ca = b - a, c - b, a - c
    normal = np.cross(ab, -ca)
    area2 = _dot(normal, normal)
    longest = np.maximum(np.maximum(_dot(ab, ab), _dot(bc, bc)), _dot(ca, ca))
    to_a = points - a
    inside = ((area2 > (SLIVER * longest) ** 2)
              & (_dot(normal, np.cross(ab, to_a)) >= 0)
              & (_dot(normal, np.cross(bc, points - b)) >= 0)
              & (_dot(normal, np.cross(ca, points - c)) >= 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        height = np.abs(_dot(normal, to_a)) / np.sqrt(area2)
    return np.where(inside, np.minimum(best, height), best)


def _dot(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", p, q)


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...) the distance from each point to the segment (a, b) (a point where a == b)."""
    along = b - a
    length2 = _dot(along, along)
    t = np.divide(_dot(points - a, along), length2, out=np.zeros(np.broadcast_shapes(
        length2.shape, points.shape[:-1])), where=length2 > 0)
    foot = a + np.clip(t, 0.0, 1.0)[..., None] * along
    gap = points - foot
    return np.sqrt(_dot(gap, gap))


def directed(a_positions: np.ndarray, a_faces: np.ndarray, b_positions: np.ndarray,
             b_faces: np.ndarray, tolerance: float, per_face: bool = True,
             candidates: int = CANDIDATES, max_depth: int = MAX_DEPTH) -> Directed:
    """A certified bound on the one-sided distance ``h(A → B)`` (module docstring).

    Parameters
    ----------
    a_positions, b_positions : (VA, 3), (VB, 3) float64
    a_faces, b_faces : (FA, 3), (FB, 3) int64
    tolerance : a piece is split while its bound exceeds its centroid's distance to ``B`` by
        more than this (a length ≥ 0), to ``max_depth`` splits
    per_face : make every face's bound tight (to ``tolerance``); False: only the largest,
        leaving unsplit the pieces whose bound is within the largest distance found so
        far (they cannot raise it; their faces' bounds stay true but loose): much faster
    candidates : sample points of ``B`` nearest a piece's centroid whose triangles are tried
    """
    from scipy.spatial import cKDTree

    a_faces, b_faces = np.asarray(a_faces, dtype=np.int64), np.asarray(b_faces, dtype=np.int64)
    empty = np.zeros(0, dtype=np.int64)
    if not len(a_faces):
        return Directed(0.0, np.zeros(0), empty, empty, np.zeros(0))
    if not len(b_faces):
        return Directed(np.inf, np.full(len(a_faces), np.inf), np.arange(len(a_faces)),
                        np.full(len(a_faces), -1), np.full(len(a_faces), np.inf))
    targets = b_positions[b_faces]
    points, sample_face = _samples(targets)
    tree = cKDTree(points)
    k = min(candidates, len(points))
    size = max(float(np.abs(a_positions[a_faces]).max()), float(np.abs(targets).max()))
    allowance = ROUNDING * size
    pieces, owner = a_positions[a_faces], np.arange(len(a_faces))
    found_face, found_target, found_bound = [], [], []
    floor = -np.inf  # the largest distance found at a point so far
    for depth in range(max_depth + 1):
        bound, target, near = _assign(pieces, targets, tree, sample_face, k)
        if not per_face:
            floor = max(floor, float(near.max()))
        final = (bound - near <= tolerance) | (bound <= floor) | (depth == max_depth)
        found_face.append(owner[final])
        found_target.append(target[final])
        found_bound.append(bound[final] + allowance)
        pieces, owner = _split(pieces[~final]), np.repeat(owner[~final], 4)
        if not len(owner):
            break
    piece_face, piece_target = np.concatenate(found_face), np.concatenate(found_target)
    piece_bound = np.concatenate(found_bound)
    face_bound = np.zeros(len(a_faces))
    np.maximum.at(face_bound, piece_face, piece_bound)
    return Directed(float(face_bound.max()), face_bound, piece_face, piece_target, piece_bound)


def _samples(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points on each triangle (F, 3, 3), about the :data:`SPACING` percentile of the edge
    lengths apart (up to :data:`MAX_SAMPLES` per edge), and the triangle of each: the candidate search's index
    (a long triangle is found from anywhere along it, not only near its centroid)."""
    edges = np.linalg.norm(triangles - triangles[:, [1, 2, 0]], axis=2)
    spacing = max(float(np.percentile(edges, SPACING)), np.finfo(float).tiny)
    steps = np.clip(np.ceil(edges.max(axis=1) / spacing), 1, MAX_SAMPLES).astype(np.int64)
    points, owners = [], []
    for n in np.unique(steps):
        i, j = np.triu_indices(n + 1)  # barycentric grid (n - j + i... ): i ≤ j
        weights = np.stack([(n - j) / n, (j - i) / n, i / n], axis=1)  # (m, 3), rows sum to 1
        which = np.flatnonzero(steps == n)
        points.append(np.einsum("mk,fkd->fmd", weights, triangles[which]).reshape(-1, 3))
        owners.append(np.repeat(which, len(weights)))
    return np.concatenate(points), np.concatenate(owners)


def _assign(pieces: np.ndarray, targets: np.ndarray, tree, sample_face: np.ndarray, k: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per piece (S, 3, 3), against the triangles of ``targets`` (FB, 3, 3) of the ``k``
    sample points nearest its centroid: its bound against the best candidate, that
    triangle's index, and the centroid's distance to the nearest candidate (about its
    distance to ``B``: how far the bound could fall)."""
    count = len(pieces)
    bound, near = np.empty(count), np.empty(count)
    target = np.empty(count, dtype=np.int64)
    for start in range(0, count, CHUNK):
        part = pieces[start:start + CHUNK]
        points = np.concatenate([part, part.mean(axis=1)[:, None]], axis=1)  # (n, 4, 3)
        _, index = tree.query(points[:, 3], k)
        index = sample_face[np.asarray(index).reshape(len(part), k)]  # (n, k) triangles
        distance = point_triangle_distance(points[:, :, None, :], targets[index][:, None])  # (n, 4, k)
        worst = distance[:, :3].max(axis=1)  # (n, k): the bound against each candidate
        best = np.argmin(worst, axis=1)
        rows = np.arange(len(part))
        out = slice(start, start + len(part))
        bound[out], target[out] = worst[rows, best], index[rows, best]
        near[out] = distance[:, 3].min(axis=1)
    return bound, target, near


def _split(pieces: np.ndarray) -> np.ndarray:
    """(4S, 3, 3): each triangle (S, 3, 3) split in four at its edge midpoints (the four
    cover it up to the midpoints' rounding)."""
    a, b, c = pieces[:, 0], pieces[:, 1], pieces[:, 2]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    return np.stack([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))],
                    axis=1).reshape(-1, 3, 3)


def two_sided(a_positions: np.ndarray, a_faces: np.ndarray, b_positions: np.ndarray,
              b_faces: np.ndarray, tolerance: float, per_face: bool = True
              ) -> tuple[Directed, Directed]:
    """Certified bounds on ``h(A → B)`` and ``h(B → A)`` (:func:`directed`); the two-sided
    Hausdorff distance is at most the larger ``bound``."""
    return (directed(a_positions, a_faces, b_positions, b_faces, tolerance, per_face),
            directed(b_positions, b_faces, a_positions, a_faces, tolerance, per_face))


def bound(a_positions: np.ndarray, a_faces: np.ndarray, b_positions: np.ndarray,
          b_faces: np.ndarray, tolerance: float) -> float:
    """A certified upper bound on the two-sided Hausdorff distance between meshes ``A`` and
    ``B`` (positions (V, 3) float64, faces (F, 3) int64), at most about ``tolerance`` above
    the largest distance found at a point (:func:`two_sided`, ``per_face=False``)."""
    there, back = two_sided(a_positions, a_faces, b_positions, b_faces, tolerance, per_face=False)
    return max(there.bound, back.bound)
