"""Re-triangulation (``triangles="fewest"``, flat): each refined input face triangulated
anew from the points on its edges alone, with the largest smallest angle within Θ."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from meshprep.refine.criterion import Criterion
from meshprep.refine.descendants import _blocks
from meshprep.refine.patterns import _any_edge, _gather, _pick, _rows

#: Descendants per block of re-triangulation (its temporaries are mostly per chosen face,
#: and fewer blocks mean fewer calls).
RETRIANGULATE_BLOCK_FACES = 1 << 17

#: Largest boundary polygon (corners and the points on the edges) of a refined input face
#: that :func:`_retriangulate` triangulates anew (its work grows as n³ per face).
MAX_POLYGON = 16

#: Triples (faces × n³) per block of :func:`_best_triangulations` (bounds its memory).
POLYGON_BLOCK = 1 << 21


def _retriangulate_blocks(faces: np.ndarray, roots: np.ndarray, on_edge: np.ndarray,
                          input_faces: np.ndarray, positions: np.ndarray,
                          criterion: Criterion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_retriangulate` on the input faces with vertices inside (``on_edge``: (V, 2)
    int64, -1 inside, :class:`~meshprep.refine.vertices.Vertices`), block by block
    (:func:`~meshprep.refine.descendants._blocks`); ``faces``
    sorted by ``roots``, and so returned, with the input faces re-triangulated ((K,)
    int64)."""
    inside = on_edge[:, 0] < 0
    pieces, replaced = [], []
    for first, stop in _blocks(roots, RETRIANGULATE_BLOCK_FACES):
        block, block_roots = faces[first:stop], roots[first:stop]
        refined = np.zeros(len(input_faces), dtype=bool)  # roots with a vertex inside
        refined[block_roots[_any_edge(inside[block])]] = True
        chosen = refined[block_roots]
        if chosen.any():
            redone, redone_roots, done = _retriangulate(_rows(block, chosen),
                                                        block_roots[chosen], input_faces,
                                                        on_edge, positions, criterion)
            replaced.append(done)
            block = np.concatenate([_rows(block, ~chosen), redone])
            block_roots = np.concatenate([block_roots[~chosen], redone_roots])
            order = np.argsort(block_roots, kind="stable")
            block, block_roots = _gather(block, order), block_roots[order]
        pieces.append((block, block_roots))
    return (np.concatenate([block for block, _ in pieces]),
            np.concatenate([block_roots for _, block_roots in pieces]),
            np.concatenate(replaced or [np.empty(0, dtype=np.int64)]))


def _retriangulate(faces: np.ndarray, roots: np.ndarray, input_faces: np.ndarray,
                   on_edge: np.ndarray, positions: np.ndarray,
                   criterion: Criterion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each refined input face re-triangulated from the points on its edges alone, best shaped.

    The points the rounds put on an input face's edges (shared with its neighbours, so
    nothing changes across the edge) form a convex polygon. Of its triangulations whose
    edges all meet Θ (in every normal set, as stored too) and with no triangle on one
    edge alone, :func:`_best_triangulations` finds the one with the largest smallest
    angle. It has the fewest faces possible (corners plus points, less 2), so the
    interior vertices the rounds added there are no longer needed. A face with no such
    triangulation, a polygon above :data:`MAX_POLYGON` points, or a degenerate input
    face keeps its descendants.

    Parameters
    ----------
    faces : (D, 3) int64, the descendants of refined input faces, sorted by ``roots``
    roots : (D,) int64
    input_faces : (F, 3) int64, the input's faces
    on_edge : (V, 2) int64, the input edge each vertex lies on
        (:class:`~meshprep.refine.vertices.Vertices`)
    positions : (V, 3) float64
    criterion : what every new triangle must meet

    Returns
    -------
    faces, roots : the same, each root's faces together (a re-triangulated face's new
        triangles in place of its descendants), not sorted by root
    replaced : (K,) int64, the input faces re-triangulated
    """
    # per block of polygons: (K,) input faces and n - 2, (K · (n - 2), 3) faces
    found_members, found_faces = [], []
    polygons = _boundary_polygons(faces, roots, input_faces, on_edge)
    for size, (members, polygon, masks) in polygons.items():
        block = max(1, POLYGON_BLOCK // size ** 3)
        for first in range(0, len(members), block):
            part = slice(first, first + block)
            triangles, found = _best_triangulations(polygon[part], masks[part], positions,
                                                    criterion)
            local = triangles[found].reshape(-1, 3 * (size - 2))
            found_members.append((members[part][found], size - 2))
            found_faces.append(
                np.take_along_axis(polygon[part][found], local, axis=1).reshape(-1, 3))
    replaced, new_faces, new_roots = [], [], []
    if found_faces:
        # checked as the result will be, so that rounding never lets a face below Θ (one
        # call for all: each face's cos φ is its own)
        passing = criterion.cos_phi(np.concatenate(found_faces), decisions=True) >= criterion.theta
        stops = np.cumsum([len(chosen) for chosen in found_faces])
        for chosen, (member, size), meets in zip(found_faces, found_members,
                                                 np.split(passing, stops[:-1])):
            meets = meets.reshape(-1, size).all(axis=1)  # (n - 2 faces per polygon)
            replaced.append(member[meets])
            new_faces.append(chosen.reshape(-1, size, 3)[meets].reshape(-1, 3))
            new_roots.append(np.repeat(member[meets], size))
    replaced = np.concatenate(replaced or [np.empty(0, dtype=np.int64)])
    if not len(replaced):
        return faces, roots, replaced
    gone = np.zeros(len(input_faces), dtype=bool)
    gone[replaced] = True
    keep = ~gone[roots]
    # (the caller sorts by root, stably: each root's faces keep their order)
    return (np.concatenate([_rows(faces, keep), *new_faces]),
            np.concatenate([roots[keep], *new_roots]), replaced)


def _boundary_polygons(faces: np.ndarray, roots: np.ndarray, input_faces: np.ndarray,
                       on_edge: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The boundary of each refined input face's descendants, as a polygon from corner 0.

    ``on_edge`` : (V, 2) int64, the input edge each vertex lies on
    (:class:`~meshprep.refine.vertices.Vertices`).

    Returns
    -------
    polygons : by polygon size n (5 .. :data:`MAX_POLYGON`): (R,) int64 input faces,
        (R, n) int64 vertices counter-clockwise from the face's corner 0, and (R, n)
        int64 bit masks of the input face's edges each vertex lies on (edge k: bit k;
        corners lie on two). Faces whose boundary is not a simple cycle through three
        distinct corners are left out.
    """
    # a side lies on the input face's boundary when both its ends lie on one input edge
    # (two corners; a corner and a point of an edge it ends; two points of one edge)
    ends = faces[:, [1, 2, 0]]
    start_low = np.ascontiguousarray(on_edge[:, 0])[faces]  # (D, 3) each
    start_high = np.ascontiguousarray(on_edge[:, 1])[faces]
    end_low, end_high = start_low[:, [1, 2, 0]], start_high[:, [1, 2, 0]]
    start_corner = start_low == faces  # an input vertex is its own edge's both ends
    end_corner = end_low == ends
    on_boundary = (start_corner & (end_corner | (end_low == faces) | (end_high == faces))) \
        | (end_corner & ((start_low == ends) | (start_high == ends))) \
        | ((start_low == end_low) & (start_high == end_high) & (start_low >= 0))
    rows, sides = np.nonzero(on_boundary)
    if not len(rows):
        return {}
    root = roots[rows]
    span = int(max(faces.max(), input_faces.max())) + 1
    key = root * span + _pick(faces, rows, sides)  # boundary half-edges by (root, start)
    order = np.argsort(key)
    key, end = key[order], _pick(faces, rows, (sides + 1) % 3)[order]

    def find(wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The boundary half-edge of each (root, start) key, and whether there is one."""
        at = np.minimum(np.searchsorted(key, wanted), len(key) - 1)
        return at, key[at] == wanted

    # each half-edge's successor (the one from its end, in its root): found once
    following, follows = find(key - key % span + end)
    present = np.unique(root)  # the work stays in proportion to the faces given
    count = np.bincount(np.searchsorted(present, root))
    corners = input_faces[present]
    distinct = (corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2]) \
        & (corners[:, 2] != corners[:, 0])
    usable = (count >= 5) & (count <= MAX_POLYGON) & distinct
    candidates, count = present[usable], count[usable]
    polygons = {}
    for size in np.unique(count):
        members = candidates[count == size]
        corner = input_faces[members]
        walk = np.empty((len(members), size + 1), dtype=np.int64)
        walk[:, 0] = corner[:, 0]
        at, simple = find(members * span + walk[:, 0])
        walk[:, 1] = end[at]
        for step in range(2, size + 1):  # follow the boundary; back at corner 0 after n
            simple &= follows[at]
            at = following[at]
            walk[:, step] = end[at]
        simple &= walk[:, size] == walk[:, 0]
        walk = walk[:, :size]
        simple &= (np.diff(np.sort(walk, axis=1), axis=1) != 0).all(axis=1)
        at_one, at_two = walk == corner[:, 1:2], walk == corner[:, 2:3]
        simple &= at_one.any(axis=1) & at_two.any(axis=1)
        one_index, two_index = np.argmax(at_one, axis=1)[:, None], np.argmax(at_two, axis=1)[:, None]
        simple &= (one_index < two_index)[:, 0]
        local = np.arange(size)[None, :]
        edge = (local >= one_index).astype(np.int64) + (local >= two_index)
        is_corner = (local == 0) | (local == one_index) | (local == two_index)
        masks = (1 << edge) | np.where(is_corner, 1 << ((edge + 2) % 3), 0)
        if simple.any():
            polygons[int(size)] = (members[simple], walk[simple], masks[simple])
    return polygons


def _best_triangulations(polygon: np.ndarray, masks: np.ndarray, positions: np.ndarray,
                         criterion: Criterion) -> tuple[np.ndarray, np.ndarray]:
    """The triangulation of each convex polygon that maximizes the smallest angle, within Θ.

    Dynamic programming over the polygon's chords (Klincsek 1980): the best triangulation
    of the sub-polygon ``i .. j`` is, over the apex ``k``, the worst of the two
    sub-polygons' and of triangle ``(i, k, j)``. A triangle counts when its three edges
    meet Θ in every normal set (and as stored) and its corners do not all lie on one
    edge of the input face.

    Parameters
    ----------
    polygon : (R, n) int64 vertices, counter-clockwise
    masks : (R, n) int64, the input face's edges each vertex lies on, as bits
    positions : (V, 3) float64
    criterion : what every chord and side must meet

    Returns
    -------
    triangles : (R, n - 2, 3) int64, polygon-local corners, counter-clockwise
    found : (R,) bool, a triangulation within Θ exists
    """
    count, size = polygon.shape
    theta = criterion.theta
    # only pairs i < j are read (sides and chords): those alone are lowered to their
    # stored forms' dots
    first, second = np.triu_indices(size, 1)
    dots = _pairwise(_gather(criterion.normals, polygon), np.multiply)[:, first, second]
    passes = np.zeros((count, size, size), dtype=bool)
    passes[:, first, second] = criterion.lowered(dots, polygon[:, first],
                                                 polygon[:, second]) >= theta
    posed = criterion.lowest(polygon, lambda normals: _pairwise(normals, np.multiply),
                             ignored=~passes)
    if posed is not None:
        passes &= posed >= theta
    i, k, j, triple = _triples(size)
    points = _gather(positions, polygon)
    squared = _pairwise(points, lambda u, v: (u - v) ** 2).reshape(count, -1)
    a, b, c = squared[:, i * size + k], squared[:, k * size + j], squared[:, i * size + j]
    # sin² of the smallest angle (≤ 60°, so it orders like the angle): 4·area² over the
    # product of the two longer sides², with 16·area² by Heron from the squared sides
    area16 = 2 * (a * b + b * c + c * a) - (a * a + b * b + c * c)
    with np.errstate(divide="ignore", invalid="ignore"):
        sine = area16 * np.minimum(np.minimum(a, b), c) / (4 * a * b * c)
    # (a chord failing Θ is barred in the programme itself, below)
    valid = ((masks[:, i] & masks[:, k] & masks[:, j]) == 0) & (sine > 0)
    quality = np.where(valid, sine, -np.inf)  # (R, T), triple t = (i[t], k[t], j[t])
    # the tables (R, n, n) flat, chord (i, j) at i · n + j: one index per gather
    best = np.full((count, size * size), -np.inf)
    apex = np.zeros((count, size * size), dtype=np.int64)
    passes = passes.reshape(count, -1)
    side = np.arange(size - 1)
    best[:, side * (size + 1) + 1] = np.inf  # a polygon side: nothing to triangulate
    for gap in range(2, size):
        low = np.arange(size - gap)[:, None]
        high = low + gap
        middle = low + np.arange(1, gap)[None, :]
        candidate = np.minimum(np.minimum(best[:, low * size + middle],
                                          best[:, middle * size + high]),
                               quality[:, triple[low, middle, high]])  # (R, n - gap, gap - 1)
        pick = np.argmax(candidate, axis=2)
        chord = low[:, 0] * size + high[:, 0]
        best[:, chord] = np.where(passes[:, chord],  # a chord failing Θ takes no triangle
                                  candidate.max(axis=2), -np.inf)
        apex[:, chord] = middle[np.arange(size - gap)[None, :], pick]
    found = best[:, size - 1] > -np.inf
    # unfold the chosen apexes from the chord (0, n - 1), sub-polygon by sub-polygon
    row, low, high = np.arange(count), np.zeros(count, np.int64), np.full(count, size - 1)
    rows, triangles = [], []
    apex = apex.reshape(-1)
    while len(row):
        top = apex[row * size * size + low * size + high]
        rows.append(row)
        triangles.append(np.stack([low, top, high], axis=1))
        left, right = top - low >= 2, high - top >= 2
        row, low, high = (np.concatenate([row[left], row[right]]),
                          np.concatenate([low[left], top[right]]),
                          np.concatenate([top[left], high[right]]))
    order = np.argsort(np.concatenate(rows), kind="stable")
    return np.concatenate(triangles)[order].reshape(count, size - 2, 3), found


def _pairwise(vectors: np.ndarray, term: Callable[[np.ndarray, np.ndarray], np.ndarray]
              ) -> np.ndarray:
    """(R, n, n): the sum over the 3 coordinates of ``term(u_i, v_j)`` for the (R, n, 3)
    ``vectors`` (a coordinate at a time: numpy sums a length-3 axis slowly)."""
    total = term(vectors[:, :, None, 0], vectors[:, None, :, 0])
    for axis in (1, 2):
        total += term(vectors[:, :, None, axis], vectors[:, None, :, axis])
    return total


@functools.cache
def _triples(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every corner triple ``i < k < j`` of an n-gon as (T,) int64 arrays ``i, k, j``, and
    (n, n, n) int64 the index of each triple (-1 where not ordered)."""
    i, k, j = (axis.reshape(-1) for axis in np.meshgrid(
        np.arange(size), np.arange(size), np.arange(size), indexing="ij"))
    ordered = (i < k) & (k < j)
    i, k, j = i[ordered], k[ordered], j[ordered]
    triple = np.full((size, size, size), -1, dtype=np.int64)
    triple[i, k, j] = np.arange(len(i))
    return i, k, j, triple
