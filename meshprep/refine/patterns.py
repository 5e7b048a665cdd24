"""The split patterns: how a face with 1, 2 or 3 split edges becomes 2, 3 or 4 children,
and (well-shaped) which more edges a split face must split (longest-edge closure).
"""

from __future__ import annotations

import numpy as np

from meshprep.analysis import EDGE_CORNERS


def _pattern_table() -> tuple[np.ndarray, np.ndarray]:
    """Children of a face, as local slots, for every split pattern.

    Slots 0-2 are the face's corners, slot 3 + k the midpoint of edge k. The pattern
    index is the bit mask of split edges (bit k: edge k), plus 8 for two split edges
    when the quadrilateral left beside the corner triangle takes its second diagonal.

    Returns
    -------
    table : (16, 4, 3) int64, child triangles in slots (rows past ``counts`` unused)
    counts : (16,) int64, children per pattern
    """
    # Canonical patterns (rotation 0); all keep the parent's counter-clockwise winding.
    one = [(0, 3, 2), (3, 1, 2)]  # edge 0 split
    two = ([(3, 1, 4), (0, 3, 4), (0, 4, 2)],  # edges 0 and 1, diagonal corner 0 - mid 1
           [(3, 1, 4), (0, 3, 2), (3, 4, 2)])  # diagonal mid 0 - corner 2
    three = [(0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)]
    table = np.zeros((16, 4, 3), dtype=np.int64)
    counts = np.ones(16, dtype=np.int64)
    table[:, 0] = (0, 1, 2)

    def place(pattern: int, triangles: list[tuple[int, int, int]], rotation: int) -> None:
        rotated = [[(s + rotation) % 3 if s < 3 else 3 + (s - 3 + rotation) % 3 for s in t]
                   for t in triangles]
        table[pattern, : len(rotated)] = rotated
        counts[pattern] = len(rotated)

    for rotation in range(3):
        place(1 << rotation, one, rotation)
        for flip, triangles in enumerate(two):
            mask = (1 << rotation) | (1 << ((rotation + 1) % 3))
            place(mask + 8 * flip, triangles, rotation)
    place(7, three, 0)
    return table, counts


def _child_edge_slots(table: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(16, 4, 3) int64: what edge e of each child of :data:`_TABLE` (slot e to e + 1) is,
    as a slot of :func:`_edge_slots`.

    ``k`` (0-2): the parent's edge k (both ends corners); ``3 + 2k + end``: the half of
    the parent's edge k from its corner k + end (``end`` 0 or 1) to the cut; ``9 + i``:
    the pattern's i-th new edge inside the parent (i = 0, 1, 2, in order of appearance).
    """
    slots = np.zeros(table.shape, dtype=np.int64)
    for pattern in range(len(table)):
        inside: list[frozenset[int]] = []
        for child in range(counts[pattern]):
            for edge in range(3):
                start, end = table[pattern, child, edge], table[pattern, child, (edge + 1) % 3]
                corner, mid = min(start, end), max(start, end)
                if mid < 3:  # corners k, k + 1: edge k
                    slots[pattern, child, edge] = start if (end - start) % 3 == 1 else end
                elif corner < 3 and corner in (mid - 3, (mid - 2) % 3):
                    k = mid - 3
                    slots[pattern, child, edge] = 3 + 2 * k + (corner != k)
                else:
                    pair = frozenset((start, end))
                    if pair not in inside:
                        inside.append(pair)
                    slots[pattern, child, edge] = 9 + inside.index(pair)
    return slots


_TABLE, _COUNTS = _pattern_table()
_EDGE_SLOTS = _child_edge_slots(_TABLE, _COUNTS)


def _gather(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``values[index]`` for an int array ``index`` over the first axis: numpy gathers the
    rows of a 2-d array several times faster by ``take`` than by indexing."""
    return np.take(values, index, axis=0)


def _pick(values: np.ndarray, rows: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """``values[rows, columns]`` of a 2-d array, by one flat index (faster in numpy than
    indexing by two arrays)."""
    return values.reshape(-1)[rows * values.shape[1] + columns]


def _rows(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``values[mask]`` for a (N,) bool ``mask`` over the first axis (by :func:`_gather`:
    a boolean row selection of a 2-d array is slower still)."""
    return _gather(values, np.flatnonzero(mask))


def _any_edge(marks: np.ndarray) -> np.ndarray:
    """(F,) bool: any of the three columns of the (F, 3) bool ``marks`` (an or of the
    columns: ``any(axis=1)`` is slow on a length-3 axis)."""
    return marks[:, 0] | marks[:, 1] | marks[:, 2]


def _children(faces: np.ndarray, roots: np.ndarray, midpoints: np.ndarray,
              pattern: np.ndarray, normals: np.ndarray, longest: np.ndarray | None = None,
              edges: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Re-triangulate split faces by :data:`_TABLE`, children in their parent's place.

    Parameters
    ----------
    faces : (S, 3) int64, the faces to split
    roots : (S,) int64, the input face each descends from
    midpoints : (S, 3) int64, new vertex on edge k, -1 where edge k is not split
    pattern : (S,) int64, bit mask of split edges
    normals : (V, 3) float64, all vertex normals, new vertices included
    longest : (S,) int64, each face's longest edge (split whenever the face is), or None:
        then a two-split quadrilateral takes the diagonal from the longest edge's
        midpoint (longest-edge bisection), else the one with the larger normal dot
    edges : (S, 12) int64, the geometric edge ids of each face's edges and of its
        children's new edges (:func:`_edge_slots`), or None

    Returns
    -------
    children : (C, 3) int64, parent by parent
    child_roots : (C,) int64
    child_edges : (C, 3) int64, the ids of the children's edges (from ``edges`` by
        :data:`_EDGE_SLOTS`); None without ``edges``
    """
    slots = np.concatenate([faces, midpoints], axis=1)  # (S, 6)
    two = (pattern == 3) | (pattern == 5) | (pattern == 6)
    if two.any():
        rows = np.flatnonzero(two)
        rotation = np.select([pattern[rows] == 3, pattern[rows] == 6], [0, 1], 2)
        if longest is None:
            # Of the quadrilateral's two diagonals take the one with the larger normal
            # dot, so that the worse child edge is as good as it can be.
            corner_first = slots[rows, rotation]
            mid_second = slots[rows, 3 + (rotation + 1) % 3]
            mid_first = slots[rows, 3 + rotation]
            corner_last = slots[rows, (rotation + 2) % 3]
            dot_first = np.einsum("ij,ij->i", _gather(normals, corner_first),
                                  _gather(normals, mid_second))
            dot_second = np.einsum("ij,ij->i", _gather(normals, mid_first),
                                   _gather(normals, corner_last))
            second = dot_second > dot_first
        else:  # the diagonal from the midpoint of the longest edge (edge ``rotation``)
            second = longest[rows] == rotation
        pattern = pattern.copy()
        pattern[rows] += 8 * second
    counts = _COUNTS[pattern]
    parent = np.repeat(np.arange(len(faces)), counts)
    # each child's row of the (16 · 4, 3) tables: its pattern's, then its rank there
    row = np.arange(len(parent)) + np.repeat(4 * pattern - np.cumsum(counts) + counts, counts)
    children = slots.reshape(-1)[parent[:, None] * 6 + _gather(_TABLE.reshape(-1, 3), row)]
    child_edges = None
    if edges is not None:
        child_edges = edges.reshape(-1)[parent[:, None] * 12
                                        + _gather(_EDGE_SLOTS.reshape(-1, 3), row)]
    return children, roots[parent], child_edges


def _longest_edge_closure(faces: np.ndarray, split: np.ndarray, longest: np.ndarray,
                          vertex_pid: np.ndarray, pid_count: int) -> np.ndarray:
    """Split marks closed under "a face that is split, is split through its longest edge".

    Rivara's longest-edge propagation: a face with a marked edge gets its longest edge
    marked, on every face that has that geometric edge (seams and hard edges included),
    until every marked face has its longest edge marked. Splitting the longest edge
    first keeps the smallest angles bounded below by half the input's (Rosenberg and
    Stenger 1975 for longest-edge bisection); chains end where two faces share their
    longest edge, or at a boundary.

    Parameters
    ----------
    faces : (F, 3) int64
    split : (F, 3) bool, edge k of face f is split (closed under shared positions)
    longest : (F,) int64, each face's longest edge (:func:`~meshprep.refine.shape._longest_edges`)
    vertex_pid : (V,) int64, position id of each vertex; ``pid_count`` ids

    Returns
    -------
    split : (F, 3) bool
    """
    edges, count = _edge_ids(faces, vertex_pid, pid_count)
    return _closure_of_edges(edges, count, split, longest)


def _edge_ids(faces: np.ndarray, vertex_pid: np.ndarray, pid_count: int,
              first: int = 0) -> tuple[np.ndarray, int]:
    """Ids ``first``, ``first + 1``, ... of the geometric edges (position-id pairs) of the
    (F, 3) int64 ``faces``: (F, 3) int64, edge k of each, and how many ids."""
    ends = vertex_pid[faces[:, EDGE_CORNERS]]  # (F, 3, 2)
    keys = np.minimum(ends[..., 0], ends[..., 1]) * pid_count + np.maximum(ends[..., 0],
                                                                             ends[..., 1])
    unique, inverse = np.unique(keys.reshape(-1), return_inverse=True)
    return first + inverse.reshape(faces.shape), len(unique)


def _edge_slots(parents: np.ndarray, midpoints: np.ndarray, edges: np.ndarray,
                vertex_pid: np.ndarray, new_from: int, pid_count: int,
                first: int) -> tuple[np.ndarray, int]:
    """The geometric edge ids of the split ``parents``' ((S, 3) int64) edges and of their
    children's new edges, as :data:`_EDGE_SLOTS` numbers them, new ones from ``first``.

    ``midpoints`` (S, 3) int64 (-1 where an edge is not split), ``edges`` (S, 3) int64
    the parents' ids. A new edge ends at a vertex new this round (position ids
    ``new_from .. pid_count - 1``, one per split geometric edge), so no older face has
    it: the halves of split edge ``g`` take ``first + 2g`` and ``+ 1`` (by which end has
    the lower position id) and the new edges inside parent ``s`` take
    ``first + 2G + 3s + i``, unless some faces could share a new edge otherwise
    (:func:`_structural`: duplicate or folded faces): then the new slots hold -1 and
    :func:`_number_new_edges` numbers the children's new edges.

    Returns
    -------
    slots : (S, 12) int64: the parent's edges 0-2, halves ``3 + 2k + end`` (of edge k,
        from corner k + end), inner edges ``9 + i``
    count : how many ids from ``first`` on (0 with -1 slots)
    """
    slots = np.full((len(parents), 12), -1, dtype=np.int64)
    slots[:, :3] = edges
    new_count = pid_count - new_from
    if not _structural(parents, midpoints, vertex_pid, new_from, new_count):
        return slots, 0
    corner = vertex_pid[parents]
    following = corner[:, [1, 2, 0]]
    halves = first + 2 * (vertex_pid[np.maximum(midpoints, 0)] - new_from)  # unsplit: unused
    slots[:, 3:9:2] = halves + (corner > following)
    slots[:, 4:9:2] = halves + (following > corner)
    slots[:, 9:] = (first + 2 * new_count + 3 * np.arange(len(parents)))[:, None] + np.arange(3)
    return slots, 2 * new_count + 3 * len(parents)


def _number_new_edges(children: np.ndarray, child_edges: np.ndarray, vertex_pid: np.ndarray,
                      pid_count: int, first: int) -> tuple[np.ndarray, int]:
    """``child_edges`` ((C, 3) int64 ids of the ``children``'s edges, -1 where new) with
    the new ones numbered from ``first`` by their position-id pairs; and how many."""
    new = child_edges < 0
    if not new.any():
        return child_edges, 0
    ends = vertex_pid[children[:, EDGE_CORNERS][new]]  # (N, 2)
    keys = np.minimum(ends[:, 0], ends[:, 1]) * pid_count + np.maximum(ends[:, 0], ends[:, 1])
    unique, inverse = np.unique(keys, return_inverse=True)
    child_edges = child_edges.copy()
    child_edges[new] = first + inverse
    return child_edges, len(unique)


def _structural(parents: np.ndarray, midpoints: np.ndarray, vertex_pid: np.ndarray,
                new_from: int, new_count: int) -> bool:
    """Whether no two new edges of different faces of :func:`_edge_slots` can share
    their position ids: each parent's corners at three positions, and each split
    geometric edge on at most two faces whose opposite corners lie at two positions."""
    corners = vertex_pid[parents]
    if not ((corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2])
            & (corners[:, 2] != corners[:, 0])).all():
        return False
    if new_from + new_count > 1 << 26:  # (the sums below stay exact in float64)
        return False
    rows, k = np.nonzero(midpoints >= 0)
    cut = vertex_pid[midpoints[rows, k]] - new_from
    opposite = corners[rows, (k + 2) % 3].astype(np.float64)
    count = np.bincount(cut, minlength=new_count)
    if count.max(initial=0) > 2:
        return False
    # two values a, b are equal exactly when 2(a² + b²) = (a + b)²
    total = np.bincount(cut, weights=opposite, minlength=new_count)
    squares = np.bincount(cut, weights=opposite * opposite, minlength=new_count)
    two = count == 2
    return not (2 * squares[two] == total[two] ** 2).any()


def _closure_of_edges(edges: np.ndarray, count: int, split: np.ndarray,
                      longest: np.ndarray) -> np.ndarray:
    """:func:`_longest_edge_closure` over geometric edge ids: ``edges`` (F, 3) int64 in
    ``0 .. count - 1`` (:func:`_edge_ids`; equal ids, equal position pairs), ``split``
    (F, 3) bool, ``longest`` (F,) int64. Returns (F, 3) bool."""
    marked = np.zeros(count, dtype=bool)  # by geometric edge: finished faces' too
    marked[edges[split]] = True
    longest_edge = np.take_along_axis(edges, longest[:, None], axis=1)[:, 0]
    while True:
        need = _any_edge(marked[edges]) & ~marked[longest_edge]
        if not need.any():
            return marked[edges]
        marked[longest_edge[need]] = True
