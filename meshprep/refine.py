"""Conforming adaptive refinement until every triangle meets ``cos φ ≥ Θ``.

Each round splits, at its midpoint, every edge whose end normals have a dot product
below Θ, and re-triangulates each touched triangle by a fixed pattern (one split edge:
2 triangles, two: 3, three: 4). Untouched triangles are kept as they are.

Split vertices (seams, hard edges)
    A :class:`~meshprep.mesh.Mesh` keeps vertices split where normals or UVs differ, so
    one *geometric* edge (a pair of positions, :func:`~meshprep.mesh.position_ids`) may
    be shared by several *vertex* edges (pairs of vertex indices). A geometric edge is
    split when any of its vertex edges fails, and then on every face that has it. Each
    distinct vertex edge gets its own new vertex (split data stays split), and all new
    vertices of one geometric edge get one identical position, so the result has no
    T-junctions and a mesh that is watertight when merged by position stays watertight.

New vertex data
    The normal is the normalized sum of the end normals (the arc midpoint: it halves
    the angle). Tangents (:data:`~meshprep.mesh.TANGENT_KEYS`) get the normalized sum
    of the end tangents and the handedness ``w`` of the end with the lower vertex index
    (the xyz of that end where the two tangents cancel). Skins (``JOINTS_n`` /
    ``WEIGHTS_n``): the union of both ends' joints with their mean weights (a joint
    missing at one end counts 0 there), the largest that fit the mesh's sets (4 per
    set), scaled to sum to 1 (:mod:`meshprep.skin`; the caller puts weights stored as
    normalized integers on their grid with :func:`meshprep.skin.quantize_weights`).
    Every other attribute, UVs, colours and morph-target deltas included, the mean of
    the ends. Original vertices are never changed; a child face keeps its parent's group.

Positions
    ``flat``: the straight midpoint. ``phong``: Phong tessellation (Boubekeur & Alexa
    2008) at the edge midpoint, ``p* - α/4 · (w_ab n_a + w_ba n_b)`` with
    ``p* = (p_a + p_b)/2`` and ``w_ab = (p_b - p_a)·n_a``. ``pn``: the midpoint of the
    cubic edge curve of PN triangles (Vlachos et al. 2001), which works out to the same
    expression with α = 1/2. A geometric edge whose vertex edges disagree on the end
    normals (a hard edge) gets the straight midpoint in every mode.

Rules for degenerate input
    - An edge to split whose end normals (nearly) cancel (``|n_a + n_b| < 1e-3``, an
      angle above 179.94°) has no arc midpoint: :class:`MeshprepError` naming the
      vertices.
    - Zero-area triangles, duplicate faces, repeated corners and non-manifold edges are
      refined like any other: an edge shared by three or more faces is split on all of
      them, two corners at one position share that position with every new vertex
      between them. Termination comes from the normals alone (each split halves an
      angle), never from the geometry.
    - Non-finite positions or normals, normals that are not unit length and face indices
      out of range are refused.

Termination
    Every failing edge is split. A child's edges are halves of split edges (half the
    angle), unsplit edges of the parent (which pass) or new edges inside the parent.
    While the normals of a triangle are close enough to behave like points in a plane,
    an edge from a midpoint to the opposite corner passes when the parent's two other
    edges pass, and of a two-split quadrilateral's diagonals the one taken (the larger
    normal dot) is at most √3/2 of the parent's longest failing edge, so the worst
    failing angle shrinks geometrically round by round. ``max_rounds`` and
    ``max_faces`` bound every other case with a :class:`MeshprepError`.

Order
    New vertices are appended after the originals, round by round, in the order of
    their vertex-index pairs. An untouched input face keeps its index; a refined one
    gives its index to its first descendant, and its other descendants follow the
    input's faces, input face by input face. The output is a deterministic function of
    the input.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from meshprep import skin
from meshprep.analysis import EDGE_CORNERS, check_theta, face_cos_phi, face_edge_dots
from meshprep.errors import MeshprepError
from meshprep.mesh import TANGENT_KEYS, Mesh, position_ids

#: Accepted values of ``position``.
POSITION_MODES = ("flat", "phong", "pn")

#: Rounds before :func:`refine` gives up. The worst failing angle roughly halves per
#: round, so real inputs need a handful; 64 only stops inputs that can never meet Θ.
DEFAULT_MAX_ROUNDS = 64

#: The default face limit is this many times the input's faces (but at least
#: :data:`MIN_DEFAULT_MAX_FACES`).
DEFAULT_FACE_FACTOR = 16
MIN_DEFAULT_MAX_FACES = 100_000

#: ``|n_a + n_b|`` below this: the end normals (nearly) cancel and have no arc midpoint.
OPPOSITE_TOLERANCE = 1e-3

#: Largest accepted deviation of an input normal's length from 1.
UNIT_TOLERANCE = 1e-3

#: The PN-triangle edge midpoint is the Phong tessellation one with this shape factor.
PN_SHAPE_FACTOR = 0.5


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


_TABLE, _COUNTS = _pattern_table()


def refine(
    mesh: Mesh,
    theta: float,
    position: str = "flat",
    shape_factor: float = 0.75,
    max_faces: int | None = None,
    max_rounds: int = DEFAULT_MAX_ROUNDS,
    pose_normals: Callable[[Mesh], np.ndarray] | None = None,
) -> tuple[Mesh, dict]:
    """Split the edges that fail Θ until every triangle meets ``cos φ ≥ Θ``.

    Parameters
    ----------
    mesh : the input; it is not modified
    theta : Θ, a finite number in [-1, 1]
    position : ``"flat"``, ``"phong"`` or ``"pn"``, where new vertices go (module
        docstring)
    shape_factor : Phong tessellation's α in [0, 1]; used by ``"phong"`` only
    max_faces : most faces the result may have; default ``16 × faces``, at least 100,000
    max_rounds : most rounds of splitting
    pose_normals : the other normals the mesh is drawn with (node transforms, skins,
        morphs: :func:`meshprep.poses.posed_normals`): called each round with the current
        mesh (its faces left empty), it returns (P, V, 3) unit normals. An edge is split
        when its end normals fail Θ in the mesh's own normals or in any of these, and
        cos φ in the report is the lowest over all of them. New vertices get their data
        as without it; their posed normals are the hook's.

    Returns
    -------
    refined : a new :class:`Mesh`. Its first ``V`` vertices are the input's, unchanged
        (every attribute); new vertices follow. Faces: (F', 3) int64, face_groups:
        (F',) int64 inherited from the parent face. ``info`` is the input's plus
        ``refine``: ``{"theta", "position"}``. An input that already meets Θ comes back
        as an equal copy.
    report : ``faces_in``, ``faces_out``, ``vertices_in``, ``vertices_out``, ``rounds``,
        ``min_cos_phi_in``, ``min_cos_phi_out`` (``None`` without faces), ``seconds``

    Raises
    ------
    MeshprepError
        bad Θ or options, bad mesh data, an edge with opposite end normals, or a limit
        reached (with the count of triangles still failing and the worst cos φ).
    """
    start = time.perf_counter()
    theta = check_theta(theta)
    alpha = _check_options(position, shape_factor, max_rounds)
    curve = {"flat": None, "phong": alpha, "pn": PN_SHAPE_FACTOR}[position]
    _check_mesh(mesh)
    faces_in = mesh.face_count
    limit = _check_max_faces(max_faces, faces_in)

    positions, normals = mesh.positions, mesh.normals
    attributes = dict(mesh.attributes)
    vertex_pid = position_ids(positions)
    pid_count = int(vertex_pid.max()) + 1 if len(vertex_pid) else 0
    # a vertex "shares" its position with others: its edges may be seam or hard edges
    shares = np.bincount(vertex_pid, minlength=pid_count)[vertex_pid] > 1
    active, active_root = mesh.faces, np.arange(faces_in, dtype=np.int64)
    done_faces: list[np.ndarray] = []
    done_roots: list[np.ndarray] = []
    done_count = rounds = 0
    worst_in: float | None = None
    worst: list[float] = []  # the smallest cos φ of each batch of finished faces

    while len(active):
        normal_sets = _normal_sets(positions, normals, attributes, pose_normals)
        cos_phi = np.min([face_cos_phi(n, active)[0] for n in normal_sets], axis=0)
        lowest = float(cos_phi.min())
        if worst_in is None:
            worst_in = lowest
        if lowest >= theta:
            worst.append(lowest)
            break
        if rounds == max_rounds:
            raise _limit_error(f"Θ = {theta!r} not reached after {max_rounds} rounds",
                               cos_phi, theta)
        # Only a failing face, or one with a vertex that shares its position (a seam or
        # hard edge partner of a failing face), can have an edge to split.
        candidates = np.flatnonzero((cos_phi < theta) | shares[active].any(axis=1))
        edge_dots = np.min([face_edge_dots(n, active[candidates]) for n in normal_sets], axis=0)
        split = _spread_to_shared_edges(edge_dots < theta, active[candidates],
                                        vertex_pid, pid_count, shares)
        touched = np.zeros(len(active), dtype=bool)
        touched[candidates] = split.any(axis=1)
        split = split[touched[candidates]]
        done_count += len(touched) - int(np.count_nonzero(touched))
        worst.append(float(np.min(cos_phi, where=~touched, initial=np.inf)))
        if rounds:  # untouched input faces stay where they are in ``mesh.faces``
            done_faces.append(active[~touched])
            done_roots.append(active_root[~touched])
        active, active_root = active[touched], active_root[touched]

        pattern = split[:, 0] + 2 * split[:, 1] + 4 * split[:, 2]
        expected = done_count + int(_COUNTS[pattern].sum())
        if expected > limit:
            raise _limit_error(
                f"refining to Θ = {theta!r} needs more than the limit of {limit:,} faces "
                f"({expected:,} after round {rounds + 1}; raise --max-faces)",
                cos_phi[touched], theta)

        ends = active[:, EDGE_CORNERS][split]  # (S, 2) vertex pairs of split face edges
        low, high = ends.min(axis=1), ends.max(axis=1)
        _, first, slot_vertex = np.unique(low * len(positions) + high, return_index=True,
                                          return_inverse=True)
        a, b = low[first], high[first]  # each distinct vertex edge once, a < b
        _check_opposite(normals, a, b, len(mesh.positions))
        # pair_mark: the geometric edge (position-id pair) of each vertex edge
        pid_a, pid_b = vertex_pid[a], vertex_pid[b]
        _, pair_mark = np.unique(np.minimum(pid_a, pid_b) * pid_count
                                 + np.maximum(pid_a, pid_b), return_inverse=True)
        edge_count = int(pair_mark.max()) + 1
        new_positions = _edge_positions(positions, normals, vertex_pid, a, b, pair_mark,
                                        edge_count, curve)

        first_new = len(positions)
        positions = np.concatenate([positions, new_positions])
        normals = np.concatenate([normals, _normalized(normals[a] + normals[b])])
        attributes = _extend_attributes(attributes, a, b)
        vertex_pid = np.concatenate([vertex_pid, pid_count + pair_mark])
        pid_count += edge_count
        shares = np.concatenate([shares, np.bincount(pair_mark)[pair_mark] > 1])

        midpoints = np.full(split.shape, -1, dtype=np.int64)
        midpoints[split] = first_new + slot_vertex.reshape(-1)
        active, active_root = _children(active, active_root, midpoints, pattern, normals)
        rounds += 1

    if rounds == 0:
        refined = mesh.copy()
    else:
        faces, groups = _place_descendants(mesh.faces, mesh.face_groups,
                                           [*done_faces, active], [*done_roots, active_root])
        refined = replace(mesh, positions=positions, faces=faces, normals=normals,
                          attributes=attributes, face_groups=groups,
                          group_names=list(mesh.group_names),
                          tags=None if mesh.tags is None else dict(mesh.tags),
                          info=dict(mesh.info))
    refined.info["refine"] = {"theta": theta, "position": position}
    report = {
        "faces_in": faces_in,
        "faces_out": refined.face_count,
        "vertices_in": mesh.vertex_count,
        "vertices_out": refined.vertex_count,
        "rounds": rounds,
        "min_cos_phi_in": worst_in,
        "min_cos_phi_out": min(worst) if worst else None,
        "seconds": time.perf_counter() - start,
    }
    return refined, report


def _normal_sets(positions: np.ndarray, normals: np.ndarray, attributes: dict[str, np.ndarray],
                 pose_normals: Callable[[Mesh], np.ndarray] | None) -> list[np.ndarray]:
    """The (V, 3) normal sets Θ must hold in: the mesh's own, then each pose's."""
    if pose_normals is None:
        return [normals]
    current = Mesh(positions=positions, faces=np.empty((0, 3), dtype=np.int64),
                   normals=normals, attributes=attributes)
    return [normals, *pose_normals(current)]


def _place_descendants(faces: np.ndarray, groups: np.ndarray, batches: list[np.ndarray],
                       batch_roots: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The output faces: each refined input face's first descendant takes its index.

    Parameters
    ----------
    faces : (F, 3) int64, the input faces
    groups : (F,) int64, their groups
    batches : (B_i, 3) int64 arrays, the descendants of refined input faces
    batch_roots : (B_i,) int64 arrays, the input face of each descendant

    Returns
    -------
    faces : (F', 3) int64: the untouched input faces at their indices, the first
        descendant of a refined face at its index, then the other descendants, input
        face by input face
    groups : (F',) int64, each output face's group (its input face's)
    """
    descendants = np.concatenate(batches)
    roots = np.concatenate(batch_roots)
    order = np.argsort(roots, kind="stable")
    descendants, roots = descendants[order], roots[order]
    first = np.ones(len(roots), dtype=bool)
    np.not_equal(roots[1:], roots[:-1], out=first[1:])
    out = np.concatenate([faces, descendants[~first]])
    out[roots[first]] = descendants[first]
    return out, np.concatenate([groups, groups[roots[~first]]])


def _spread_to_shared_edges(fails: np.ndarray, faces: np.ndarray, vertex_pid: np.ndarray,
                            pid_count: int, shares: np.ndarray) -> np.ndarray:
    """Which face edges to split: the failing ones and all that share their positions.

    Parameters
    ----------
    fails : (F, 3) bool, edge k of a face fails Θ
    faces : (F, 3) int64
    vertex_pid : (V,) int64, position id of each vertex
    pid_count : number of position ids
    shares : (V,) bool, the vertex's position has other vertices too

    Returns
    -------
    split : (F, 3) bool
    """
    # An edge between two vertices that own their positions is the only vertex edge of
    # its geometric edge, and every face that has it agrees on whether it fails.
    seam = shares[faces][:, EDGE_CORNERS].any(axis=2)
    if not seam.any():
        return fails
    ends = vertex_pid[faces[:, EDGE_CORNERS][seam]]
    keys = ends.min(axis=1) * pid_count + ends.max(axis=1)
    split = fails.copy()
    split[seam] |= np.isin(keys, keys[fails[seam]])
    return split


def _children(faces: np.ndarray, roots: np.ndarray, midpoints: np.ndarray,
              pattern: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-triangulate split faces by :data:`_TABLE`, children in their parent's place.

    Parameters
    ----------
    faces : (S, 3) int64, the faces to split
    roots : (S,) int64, the input face each descends from
    midpoints : (S, 3) int64, new vertex on edge k, -1 where edge k is not split
    pattern : (S,) int64, bit mask of split edges
    normals : (V, 3) float64, all vertex normals, new vertices included

    Returns
    -------
    children : (C, 3) int64, parent by parent
    child_roots : (C,) int64
    """
    slots = np.concatenate([faces, midpoints], axis=1)  # (S, 6)
    two = (pattern == 3) | (pattern == 5) | (pattern == 6)
    if two.any():
        # Of the quadrilateral's two diagonals take the one with the larger normal dot,
        # so that the worse child edge is as good as it can be.
        rows = np.flatnonzero(two)
        rotation = np.select([pattern[rows] == 3, pattern[rows] == 6], [0, 1], 2)
        corner_first = slots[rows, rotation]
        mid_second = slots[rows, 3 + (rotation + 1) % 3]
        mid_first = slots[rows, 3 + rotation]
        corner_last = slots[rows, (rotation + 2) % 3]
        dot_first = np.einsum("ij,ij->i", normals[corner_first], normals[mid_second])
        dot_second = np.einsum("ij,ij->i", normals[mid_first], normals[corner_last])
        pattern = pattern.copy()
        pattern[rows] += 8 * (dot_second > dot_first)
    counts = _COUNTS[pattern]
    keep = np.arange(4) < counts[:, None]
    local = _TABLE[pattern][keep]  # (C, 3) slots
    parent = np.repeat(np.arange(len(faces)), counts)
    return slots.reshape(-1)[parent[:, None] * 6 + local], roots[parent]


def _edge_positions(positions: np.ndarray, normals: np.ndarray, vertex_pid: np.ndarray,
                    a: np.ndarray, b: np.ndarray, pair_mark: np.ndarray, edge_count: int,
                    alpha: float | None) -> np.ndarray:
    """One position per geometric edge, given to each of its vertex edges.

    Parameters
    ----------
    a, b : (P,) int64, the vertex edges to split
    pair_mark : (P,) int64, the geometric edge (0 .. edge_count-1) of each
    alpha : the curved mode's shape factor (Phong's α; 1/2 gives PN triangles), or
        ``None`` for straight midpoints

    Returns
    -------
    positions : (P, 3) float64
    """
    # The first vertex edge of each geometric edge represents it (pairs come sorted).
    _, rep = np.unique(pair_mark, return_index=True)
    ra, rb = a[rep], b[rep]
    edge_positions = (positions[ra] + positions[rb]) * 0.5
    if alpha is not None:
        # Hard edge: some vertex edge has other normals at the same two positions.
        same_order = vertex_pid[a] == vertex_pid[ra[pair_mark]]
        at_a = np.where(same_order, ra[pair_mark], rb[pair_mark])
        at_b = np.where(same_order, rb[pair_mark], ra[pair_mark])
        differs = ((normals[a] != normals[at_a]) | (normals[b] != normals[at_b])).any(axis=1)
        hard = np.bincount(pair_mark, weights=differs, minlength=edge_count) > 0
        pa, pb, na, nb = positions[ra], positions[rb], normals[ra], normals[rb]
        w_ab = np.einsum("ij,ij->i", pb - pa, na)[:, None]
        w_ba = np.einsum("ij,ij->i", pa - pb, nb)[:, None]
        curved = edge_positions - (0.25 * alpha) * (w_ab * na + w_ba * nb)
        edge_positions = np.where(hard[:, None], edge_positions, curved)
    return edge_positions[pair_mark]


def _extend_attributes(attributes: dict[str, np.ndarray], a: np.ndarray,
                       b: np.ndarray) -> dict[str, np.ndarray]:
    """Every attribute with the midpoints of vertex edges ``(a, b)`` appended."""
    skinned = skin.midpoint_attributes(attributes, a, b)
    return {key: np.concatenate([values, skinned[key] if key in skinned
                                 else _interpolate(key, values, a, b)])
            for key, values in attributes.items()}


def _interpolate(key: str, values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Attribute ``key`` (not a skin set) of the midpoints of vertex edges ``(a, b)``, ``a < b``.

    Returns
    -------
    values : (P, k) float64; tangents (``(P, 4)``) normalized with ``a``'s handedness
    """
    if key not in TANGENT_KEYS or values.shape[1] != 4:
        return (values[a] + values[b]) * 0.5
    xyz = values[a, :3] + values[b, :3]
    length = np.linalg.norm(xyz, axis=1, keepdims=True)
    xyz = np.where(length > OPPOSITE_TOLERANCE, xyz / np.maximum(length, 1e-300),
                   values[a, :3])
    return np.concatenate([xyz, values[a, 3:]], axis=1)


def _normalized(vectors: np.ndarray) -> np.ndarray:
    """(N, 3) float64 rows scaled to unit length (callers rule out zero rows)."""
    return vectors / np.linalg.norm(vectors, axis=1, keepdims=True)


def _check_opposite(normals: np.ndarray, a: np.ndarray, b: np.ndarray,
                    input_vertices: int) -> None:
    """Refuse vertex edges whose end normals (nearly) cancel."""
    bad = np.flatnonzero(np.linalg.norm(normals[a] + normals[b], axis=1) < OPPOSITE_TOLERANCE)
    if not len(bad):
        return
    pairs = ", ".join(f"{a[i]}-{b[i]}" for i in bad[:5])
    more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
    created = (f" (vertices from {input_vertices} on were created by refinement)"
               if b[bad].max() >= input_vertices else "")
    raise MeshprepError(
        f"{len(bad)} edge(s) to split have opposite end normals, so no arc midpoint: "
        f"vertices {pairs}{more}{created}; fix or split the normals there")


def _limit_error(reason: str, cos_phi: np.ndarray, theta: float) -> MeshprepError:
    """The error for a reached limit: how many triangles still fail, and the worst.

    ``cos_phi`` holds (at least) every failing face's cos φ.
    """
    failing = int(np.count_nonzero(cos_phi < theta))
    return MeshprepError(f"{reason}: {failing:,} triangles still fail, worst cos φ = "
                         f"{float(cos_phi.min()):.6f}")


def _check_options(position: str, shape_factor: float, max_rounds: int) -> float:
    """Validate the options; returns the shape factor as a float."""
    if position not in POSITION_MODES:
        raise MeshprepError(f"position {position!r} is not one of {', '.join(POSITION_MODES)}")
    try:
        alpha = float(shape_factor)
    except (TypeError, ValueError):
        raise MeshprepError(f"shape factor {shape_factor!r} is not a number") from None
    if not 0.0 <= alpha <= 1.0:
        raise MeshprepError(f"shape factor {shape_factor!r} is not in [0, 1]")
    if isinstance(max_rounds, bool) or not isinstance(max_rounds, (int, np.integer)) \
            or max_rounds < 0:
        raise MeshprepError(f"max rounds {max_rounds!r} is not a whole number ≥ 0")
    return alpha


def _check_max_faces(max_faces: int | None, faces_in: int) -> int:
    """The face limit: ``max_faces``, or the default for ``faces_in`` faces."""
    if max_faces is None:
        return max(DEFAULT_FACE_FACTOR * faces_in, MIN_DEFAULT_MAX_FACES)
    if isinstance(max_faces, bool) or not isinstance(max_faces, (int, np.integer)) \
            or max_faces < 1:
        raise MeshprepError(f"max faces {max_faces!r} is not a whole number ≥ 1")
    if max_faces < faces_in:
        raise MeshprepError(f"max faces {max_faces:,} is below the input's {faces_in:,} faces")
    return int(max_faces)


def _check_mesh(mesh: Mesh) -> None:
    """Refuse data the refiner cannot work on, naming the first offending item."""
    count = mesh.vertex_count
    if mesh.faces.size and (mesh.faces.min() < 0 or mesh.faces.max() >= count):
        face = int(np.flatnonzero(((mesh.faces < 0) | (mesh.faces >= count)).any(axis=1))[0])
        raise MeshprepError(f"face {face} refers to a vertex outside 0..{count - 1}")
    if mesh.normals.shape != mesh.positions.shape:
        raise MeshprepError(f"{len(mesh.normals)} normals for {count} vertices")
    for label, values in (("position", mesh.positions), ("normal", mesh.normals)):
        bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
        if len(bad):
            raise MeshprepError(f"{len(bad)} vertices have a non-finite {label}, "
                                f"first vertex {bad[0]}")
    lengths = np.linalg.norm(mesh.normals, axis=1)
    bad = np.flatnonzero(np.abs(lengths - 1.0) > UNIT_TOLERANCE)
    if len(bad):
        raise MeshprepError(f"{len(bad)} normals are not unit length, first vertex {bad[0]} "
                            f"(length {lengths[bad[0]]:.6g})")
    if len(mesh.face_groups) != mesh.face_count:
        raise MeshprepError(f"{len(mesh.face_groups)} face groups for {mesh.face_count} faces")
