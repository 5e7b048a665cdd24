"""The shared edge primitives: which edges a round splits, and where each is cut.

A geometric edge (a pair of position ids) is split on every face that has it, each of
its vertex edges gets its own new vertex, and all of them one position
(:mod:`meshprep.refine`, "Split vertices" and "Where an edge is cut").
"""

from __future__ import annotations

import math

import numpy as np

from meshprep.analysis import EDGE_CORNERS
from meshprep.errors import MeshprepError
from meshprep.normals import unit_length
from meshprep.refine.patterns import _gather, _pick
from meshprep.refine.vertices import OPPOSITE_TOLERANCE, Vertices


def _cut_edges(faces: np.ndarray, split: np.ndarray, vertices: Vertices,
               curve: float | None, theta: float | None,
               halve: np.ndarray | None = None) -> np.ndarray:
    """Cut the marked edges of ``faces``, appending their new vertices to ``vertices``.

    Parameters
    ----------
    faces : (S, 3) int64, the faces to split
    split : (S, 3) bool, edge k of each is split (closed under shared positions)
    curve : the curved mode's shape factor, or None for flat positions
    theta : Θ for odd cuts (flat mode), or None to halve every edge
    halve : (S,) bool, faces whose split edges are cut at their midpoints whatever
        ``theta`` (:mod:`meshprep.refine.wide`), or None

    Returns
    -------
    midpoints : (S, 3) int64, the new vertex on edge k of each face, -1 where not split
    """
    rows, sides = np.nonzero(split)  # the split face edges, face by face
    start, end = _pick(faces, rows, sides), _pick(faces, rows, (sides + 1) % 3)
    pairs, slot_vertex = np.unique(np.minimum(start, end) * len(vertices)
                                   + np.maximum(start, end), return_inverse=True)
    a, b = np.divmod(pairs, len(vertices))  # each distinct vertex edge once, a < b
    _check_opposite(vertices.normals, a, b, vertices.input_count)
    # pair_mark: the geometric edge (position-id pair) of each vertex edge
    pid_a, pid_b = vertices.pid[a], vertices.pid[b]
    _, pair_mark = np.unique(np.minimum(pid_a, pid_b) * vertices.pid_count
                             + np.maximum(pid_a, pid_b), return_inverse=True)
    edge_count = int(pair_mark.max()) + 1
    opposite = (pair_mark[slot_vertex.reshape(-1)], _pick(faces, rows, (sides + 2) % 3))
    midpoint = None
    if halve is not None and halve.any():
        midpoint = np.bincount(opposite[0], weights=halve[rows], minlength=edge_count) > 0
    new_positions, t = _edge_points(vertices, a, b, pair_mark, edge_count, curve, theta,
                                    opposite, midpoint)
    first_new = len(vertices)
    vertices.append(new_positions, a, b, t, pair_mark, edge_count)
    midpoints = np.full(split.shape, -1, dtype=np.int64)
    midpoints[split] = first_new + slot_vertex.reshape(-1)
    return midpoints


def _spread_to_shared_edges(fails: np.ndarray, faces: np.ndarray,
                            vertices: Vertices) -> np.ndarray:
    """Which face edges to split: the failing ones and all that share their positions.

    Parameters
    ----------
    fails : (F, 3) bool, edge k of a face fails Θ
    faces : (F, 3) int64
    vertices : their position ids and which share their positions

    Returns
    -------
    split : (F, 3) bool
    """
    # An edge between two vertices that own their positions is the only vertex edge of
    # its geometric edge, and every face that has it agrees on whether it fails.
    shares = vertices.shares[faces]
    seam = shares | shares[:, [1, 2, 0]]  # edge k: corner k or k + 1 shares
    if not seam.any():
        return fails
    ends = vertices.pid[faces[:, EDGE_CORNERS][seam]]
    keys = ends.min(axis=1) * vertices.pid_count + ends.max(axis=1)
    split = fails.copy()
    split[seam] |= np.isin(keys, keys[fails[seam]])
    return split


def _check_opposite(normals: np.ndarray, a: np.ndarray, b: np.ndarray,
                    input_vertices: int) -> None:
    """Refuse vertex edges whose end normals (nearly) cancel."""
    bad = np.flatnonzero(np.linalg.norm(_gather(normals, a) + _gather(normals, b), axis=1)
                         < OPPOSITE_TOLERANCE)
    if not len(bad):
        return
    pairs = ", ".join(f"{a[i]}-{b[i]}" for i in bad[:5])
    more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
    created = (f" (vertices from {input_vertices} on were created by refinement)"
               if b[bad].max() >= input_vertices else "")
    raise MeshprepError(
        f"{len(bad)} edge(s) to split have opposite end normals, so no arc midpoint: "
        f"vertices {pairs}{more}{created}; fix or split the normals there")


def _edge_points(vertices: Vertices, a: np.ndarray, b: np.ndarray, pair_mark: np.ndarray,
                 edge_count: int, alpha: float | None, theta: float | None,
                 opposite: tuple[np.ndarray, np.ndarray] | None = None,
                 midpoint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where each split edge gets its new vertex: one position per geometric edge.

    Curved modes and hard edges: the midpoint (curved position for the former, straight
    for the latter). Flat mode: an edge of angle ψ needing ``k = ⌈ψ / arccos Θ⌉``
    pieces, ``k`` odd, is cut at the arc fraction ``⌊k/2⌋ / k`` (from the end that
    :func:`_better_end` picks with ``opposite``, else from the lower vertex index of
    the geometric edge's first vertex edge), so that its two
    parts need ``⌊k/2⌋`` and ``⌈k/2⌉`` pieces and it ends in ``k`` pieces, not the
    next power of two; even ``k`` is halved.

    Parameters
    ----------
    a, b : (P,) int64, the vertex edges to split
    pair_mark : (P,) int64, the geometric edge (0 .. edge_count-1) of each
    alpha : the curved mode's shape factor (Phong's α; 1/2 gives PN triangles), or
        ``None`` for flat positions
    theta : Θ, or None to halve every edge
    opposite : (S,) int64 geometric edge and (S,) int64 opposite corner vertex of each
        split face edge, or None
    midpoint : (edge_count,) bool, geometric edges cut at their midpoints in any mode
        (edges of wide faces), or None

    Returns
    -------
    positions : (P, 3) float64
    t : (P, 1) float64, the new vertex's linear parameter from ``a`` to ``b``: its
        position (flat), normal (before normalizing) and attributes are
        ``(1 - t)·a + t·b``; 0.5 for a midpoint
    """
    positions, normals, vertex_pid = vertices.positions, vertices.normals, vertices.pid
    if len(a) == edge_count:  # one vertex edge per geometric edge: none is hard
        rep = np.empty(edge_count, dtype=np.int64)
        rep[pair_mark] = np.arange(edge_count)
        ra, rb = a[rep], b[rep]
        same_order = np.ones(len(a), dtype=bool)
        hard = np.zeros(edge_count, dtype=bool)
    else:
        # The first vertex edge of each geometric edge represents it (pairs come sorted).
        _, rep = np.unique(pair_mark, return_index=True)
        ra, rb = a[rep], b[rep]
        # Hard edge: some vertex edge has other normals at the same two positions.
        same_order = vertex_pid[a] == vertex_pid[ra[pair_mark]]
        at_a = np.where(same_order, ra[pair_mark], rb[pair_mark])
        at_b = np.where(same_order, rb[pair_mark], ra[pair_mark])
        differs = ((normals[a] != normals[at_a]) | (normals[b] != normals[at_b])).any(axis=1)
        hard = np.bincount(pair_mark, weights=differs, minlength=edge_count) > 0
    halved = hard if midpoint is None else hard | midpoint
    pa, pb = _gather(positions, ra), _gather(positions, rb)
    na, nb = _gather(normals, ra), _gather(normals, rb)
    if alpha is None:
        t_rep = np.full((len(ra), 1), 0.5) if theta is None else np.where(
            halved, 0.5, _odd_cut_fraction(na, nb, theta))[:, None]
        if opposite is not None:
            t_rep = _better_end(normals, na, nb, theta, t_rep, *opposite)
        t = np.where(same_order[:, None], t_rep[pair_mark], 1.0 - t_rep[pair_mark])
        return ((1.0 - t_rep) * pa + t_rep * pb)[pair_mark], t
    w_ab = np.einsum("ij,ij->i", pb - pa, na)[:, None]
    w_ba = np.einsum("ij,ij->i", pa - pb, nb)[:, None]
    midpoints = (pa + pb) * 0.5
    curved = midpoints - (0.25 * alpha) * (w_ab * na + w_ba * nb)
    return np.where(hard[:, None], midpoints, curved)[pair_mark], np.full((len(a), 1), 0.5)


def _better_end(normals: np.ndarray, na: np.ndarray, nb: np.ndarray, theta: float,
                t: np.ndarray, slot_edge: np.ndarray, corner: np.ndarray) -> np.ndarray:
    """Off-centre cuts mirrored to ``1 - t`` where that leaves fewer new edges failing Θ.

    For each cut edge (representative end normals ``na``, ``nb``, (E, 3) float64) whose
    ``t`` ((E, 1) float64, from ``na``'s end) is not 1/2, count the edges from the cut
    to the opposite corners of its faces (``corner``, (S,) int64, on edge
    ``slot_edge``, (S,) int64) whose end normals fail Θ, for ``t`` and ``1 - t``, and
    take the smaller count (``t`` on a tie). A heuristic for fewer faces: later rounds
    decide the final count.

    Returns
    -------
    t : (E, 1) float64
    """
    odd = np.flatnonzero(t[:, 0] != 0.5)
    if not len(odd):
        return t
    local = np.full(len(t), -1)
    local[odd] = np.arange(len(odd))
    keep = local[slot_edge] >= 0
    edge, corner_normal = local[slot_edge[keep]], _gather(normals, corner[keep])
    fails = []
    for cut in (t[odd], 1.0 - t[odd]):
        cut_normal = unit_length((1.0 - cut) * na[odd] + cut * nb[odd])[edge]
        fails.append(np.bincount(edge, minlength=len(odd), weights=np.einsum(
            "ij,ij->i", cut_normal, corner_normal) < theta))
    mirror = odd[fails[1] < fails[0]]
    t = t.copy()
    t[mirror] = 1.0 - t[mirror]
    return t


def _odd_cut_fraction(na: np.ndarray, nb: np.ndarray, theta: float) -> np.ndarray:
    """The linear parameter from ``na`` of the cut of each edge (see :func:`_edge_points`).

    Returns
    -------
    t : (E,) float64, exactly 0.5 where the edge needs an even number of pieces (or
        at most two)
    """
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", na, nb), -1.0, 1.0))
    pieces = np.ceil(angle / math.acos(theta)) if theta > -1.0 else np.ones(len(angle))
    odd = (pieces >= 3) & (pieces % 2 == 1)
    t = np.full(len(angle), 0.5)
    arc = (pieces[odd] // 2) / pieces[odd] * angle[odd]  # the first part's angle
    # the linear parameter whose normalized blend of na and nb lies at that arc
    t[odd] = np.sin(arc) / (np.sin(arc) + np.sin(angle[odd] - arc))
    return t
