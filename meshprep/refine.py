"""Conforming adaptive refinement until every triangle meets ``cos φ ≥ Θ``.

Each round splits, once (see "Where an edge is cut"), every edge whose end normals have
a dot product below Θ, and re-triangulates each touched triangle by a fixed pattern (one split edge:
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
    The normal is the normalized blend ``(1 - t)·n_a + t·n_b`` of the end normals (for
    ``t = 1/2`` the arc midpoint: it halves the angle), rounded to float32, the
    precision glTF stores it in. Tangents (:data:`~meshprep.mesh.TANGENT_KEYS`) get the
    normalized blend of the end tangents and the handedness ``w`` of the end with the
    lower vertex index (the xyz of that end where the two tangents cancel). Skins
    (``JOINTS_n`` / ``WEIGHTS_n``): the union of both ends' joints with their blended
    weights ``(1 - t)·w_a + t·w_b`` (a joint missing at one end counts 0 there), the
    largest that fit the mesh's sets (4 per set), scaled to sum to 1
    (:mod:`meshprep.skin`; the caller puts weights stored as normalized integers on
    their grid with :func:`meshprep.skin.quantize_weights`). Every other attribute, UVs,
    colours and morph-target deltas included, the blend ``(1 - t)·a + t·b`` (the mean
    for a midpoint). Original vertices are never changed; a child face keeps its
    parent's group.

Where an edge is cut
    Curved modes and hard edges: at the midpoint (the normal's arc midpoint). Flat mode:
    an edge of angle ψ that needs an odd number ``k = ⌈ψ / arccos Θ⌉ ≥ 3`` of pieces is
    cut at ``⌊k/2⌋ / k`` of its arc, so that it ends in ``k`` equal arcs instead of the
    next power of two (3 pieces, not 4); the position and the attributes take the same
    linear parameter ``t`` as the (unnormalized) normal blend, ``(1 - t)·a + t·b``.
    The arc is measured from the end that leaves fewer edges from the cut to the
    opposite corners of the edge's faces failing Θ (:func:`_better_end`; on a tie from
    the lower vertex index of the geometric edge's first vertex edge).

Positions
    ``flat``: the straight point at ``t``. ``phong``: Phong tessellation (Boubekeur &
    Alexa 2008) at the edge midpoint, ``p* - α/4 · (w_ab n_a + w_ba n_b)`` with
    ``p* = (p_a + p_b)/2`` and ``w_ab = (p_b - p_a)·n_a``. ``pn``: the midpoint of the
    cubic edge curve of PN triangles (Vlachos et al. 2001), which works out to the same
    expression with α = 1/2. A geometric edge whose vertex edges disagree on the end
    normals (a hard edge) gets the straight midpoint in every mode.

Triangles: fewest or well-shaped
    Fewer faces and better-shaped ones pull apart: a face whose edge needs 3 pieces
    either becomes a fan of thin triangles or gets more vertices. ``triangles`` picks
    the end.

    - ``"fewest"`` (the default) splits only the edges that fail Θ. Flat mode, after the
      last round, each refined input face whose rounds added vertices inside it is
      triangulated anew from the points on its edges alone (:func:`_retriangulate`):
      the triangulation with the largest smallest angle among those whose edges all
      meet Θ, with the fewest faces possible; the inside vertices it no longer uses are
      dropped. The points on an input edge are then what Θ needs, ⌈ψ / arccos Θ⌉
      pieces, so the face count nears its lower bound (the bunny scan at Θ = 31/32:
      1.27× its faces; the bound is 1.26×). Smallest angles fall to about 0.4× the
      input's.
    - ``"well-shaped"`` also splits every refined triangle through its longest edge
      (Rivara's longest-edge closure, :func:`_longest_edge_closure`, at midpoints):
      smallest angles stay at least half the input's, in practice near the input's
      (0.98× on the bunny), at more faces (1.64× the bunny's at 31/32).

    Then (flat mode, both) one pass of Lawson flips (:func:`_flip_new_edges`) turns new
    edges between two descendants of one input face (coplanar, so the surface stays
    exactly the same) towards the Delaunay triangulation, where the new diagonal's end
    normals meet Θ; vertices are unchanged. ``flips=False`` leaves the patterns as
    they are.

Rules for degenerate input
    - An edge to split whose end normals (nearly) cancel (``|n_a + n_b| < 1e-3``, an
      angle above 179.94°) has no arc midpoint: :class:`MeshprepError` naming the
      vertices.
    - Zero-area triangles, duplicate faces, repeated corners and non-manifold edges are
      refined like any other: an edge shared by three or more faces is split on all of
      them, two corners at one position share that position with every new vertex
      between them. Termination comes from the normals alone (a split leaves at most
      2/3 of an angle), never from the geometry.
    - Non-finite positions or normals, normals that are not unit length and face indices
      out of range are refused.

Normals as stored
    Every triangle meets Θ both in the normals as given and in their float32 rounding
    (what glTF and float32 PLY store): an edge is split when either dot is below Θ
    (:func:`edges_failing`), so the tags, which check both, never refuse the result.

Termination
    Every failing edge is split. A child's edges are parts of split edges (at most 2/3
    of the angle: an odd cut leaves ⌊k/2⌋ and ⌈k/2⌉ of k pieces, k ≥ 3), unsplit edges
    of the parent (which pass) or new edges inside the parent.
    While the normals of a triangle are close enough to behave like points in a plane,
    an edge from a midpoint to the opposite corner passes when the parent's two other
    edges pass, and of a two-split quadrilateral's diagonals the one taken (the larger
    normal dot) is at most √3/2 of the parent's longest failing edge, so the worst
    failing angle shrinks geometrically round by round. What cannot end is refused
    before any work: Θ = 1 on a curved mesh, Θ above :data:`MAX_REACHABLE_THETA` (beyond
    what float32 normals resolve) and input normals shorter than Θ at failing triangles.
    ``max_rounds`` and ``max_faces`` bound every other case with a
    :class:`MeshprepError`; the face limit is checked before a round allocates (its face
    count follows from the split patterns), and its default follows from the memory
    available (:func:`default_max_faces`).

Order
    New vertices are appended after the originals, round by round, in the order of
    their vertex-index pairs (less those a re-triangulation drops). An untouched input
    face keeps its index; a refined one
    gives its index to its first descendant, and its other descendants follow the
    input's faces, input face by input face (a flip keeps both faces' places). The
    output is a deterministic function of the input.
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from meshprep import skin
from meshprep.analysis import EDGE_CORNERS, check_theta, face_cos_phi, face_edge_dots
from meshprep.errors import MeshprepError
from meshprep.mesh import TANGENT_KEYS, Mesh, position_ids
from meshprep.normals import as_float32, unit_length

#: Accepted values of ``position``.
POSITION_MODES = ("flat", "phong", "pn")

#: Accepted values of ``triangles``: fewest faces, or longest-edge closure for shape.
TRIANGLE_MODES = ("fewest", "well-shaped")

#: Rounds before :func:`refine` gives up. The worst failing angle roughly halves per
#: round, so real inputs need a handful; 64 only stops inputs that can never meet Θ.
DEFAULT_MAX_ROUNDS = 64

#: The default face limit is this many times the input's faces (but at least
#: :data:`MIN_DEFAULT_MAX_FACES`), and no more than memory holds (:func:`default_max_faces`).
DEFAULT_FACE_FACTOR = 16
MIN_DEFAULT_MAX_FACES = 100_000

#: Peak memory of :func:`refine` per output face, bytes, plus
#: :data:`BYTES_PER_ATTRIBUTE_COLUMN` for each float column of vertex attributes. Measured
#: as the rise of the peak resident set (benchmarks/bench_refine.py ``--memory``): about
#: 220 on the bunny scan at Θ = 0.999; with margin.
BYTES_PER_OUTPUT_FACE = 320
BYTES_PER_ATTRIBUTE_COLUMN = 16

#: Share of the memory available at the start that a default face limit may plan for.
MEMORY_SHARE = 0.5

#: ``|n_a + n_b|`` below this: the end normals (nearly) cancel and have no arc midpoint.
OPPOSITE_TOLERANCE = 1e-3

#: Largest accepted deviation of an input normal's length from 1.
UNIT_TOLERANCE = 1e-3

#: Most a dot product of two float32-rounded unit vectors moves by their rounding (2⁻²³).
FLOAT32_DOT_ERROR = 2.0 ** -23

#: The largest Θ that refinement can reach with float32 normals: dots of new edges
#: converge to 1 only to within :data:`FLOAT32_DOT_ERROR`.
MAX_REACHABLE_THETA = 1.0 - 2.0 ** -22

#: Descendants per block of re-triangulation (its temporaries are mostly per chosen face,
#: and fewer blocks mean fewer calls).
RETRIANGULATE_BLOCK_FACES = 1 << 17

#: Largest boundary polygon (corners and the points on the edges) of a refined input face
#: that :func:`_retriangulate` triangulates anew (its work grows as n³ per face).
MAX_POLYGON = 16

#: Triples (faces × n³) per block of :func:`_best_triangulations` (bounds its memory).
POLYGON_BLOCK = 1 << 21

#: Most passes of edge flips after refinement (flat mode; see :func:`_flip_new_edges`).
MAX_FLIP_PASSES = 1

#: Descendants per block of edge flips and re-triangulation (whole input faces per block).
BLOCK_FACES = 1 << 15

#: A new edge is flipped when the cotangents of its two opposite angles add up below
#: minus this (strictly non-Delaunay, so cocircular quadrilaterals never flip back).
FLIP_TOLERANCE = 1e-9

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
    bytes_per_face: int = BYTES_PER_OUTPUT_FACE,
    memory_share: float = MEMORY_SHARE,
    flips: bool = True,
    odd_cuts: bool = True,
    triangles: str = "fewest",
    retriangulate: bool = True,
) -> tuple[Mesh, dict]:
    """Split the edges that fail Θ until every triangle meets ``cos φ ≥ Θ``.

    Parameters
    ----------
    mesh : the input; it is not modified
    theta : Θ, a finite number in [-1, 1]
    position : ``"flat"``, ``"phong"`` or ``"pn"``, where new vertices go (module
        docstring)
    shape_factor : Phong tessellation's α in [0, 1]; used by ``"phong"`` only
    max_faces : most faces the result may have; default :func:`default_max_faces`
    max_rounds : most rounds of splitting
    pose_normals : the other normals the mesh is drawn with (node transforms, skins,
        morphs: :func:`meshprep.poses.posed_normals`): called each round with the current
        mesh (its faces left empty), it returns (P, V, 3) unit normals. An edge is split
        when its end normals fail Θ in the mesh's own normals or in any of these, and
        cos φ in the report is the lowest over all of them. New vertices get their data
        as without it; their posed normals are the hook's.
    bytes_per_face : peak bytes per output face that the default face limit plans for
        (a caller that also writes the result passes what writing costs too)
    memory_share : the part of the memory available that the default face limit plans
        for (a batch divides it among the workers that refine side by side)
    flips : in flat mode, flip new edges inside input faces towards better-shaped
        triangles where Θ allows (:func:`_flip_new_edges`)
    odd_cuts : in flat mode, cut an edge that needs an odd number ``k`` of pieces at
        ``⌊k/2⌋ / k`` of its arc, so that it ends in ``k`` pieces (:func:`_edge_points`);
        ``False`` halves every edge
    triangles : ``"fewest"`` splits only what fails Θ and (flat) re-triangulates
        refined input faces with the fewest faces; ``"well-shaped"`` splits every refined
        triangle through its longest edge too (midpoints only, ``odd_cuts`` ignored):
        smallest angles stay near the input's, at more faces (module docstring,
        "Triangles: fewest or well-shaped")
    retriangulate : with ``triangles="fewest"``, flat: triangulate refined input faces
        anew from their edge points (:func:`_retriangulate`); ``False`` keeps the rounds'
        patterns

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
    alpha = _check_options(position, shape_factor, max_rounds, triangles)
    well_shaped = triangles == "well-shaped"
    odd_cuts = odd_cuts and not well_shaped
    curve = {"flat": None, "phong": alpha, "pn": PN_SHAPE_FACTOR}[position]
    _check_mesh(mesh)
    faces_in = mesh.face_count
    columns = sum(values.shape[1] for values in mesh.attributes.values())
    limit, limit_hint = _check_max_faces(
        max_faces, faces_in, bytes_per_face + BYTES_PER_ATTRIBUTE_COLUMN * columns,
        memory_share)

    positions, normals = mesh.positions, mesh.normals
    attributes = dict(mesh.attributes)
    vertex_pid = position_ids(positions)
    pid_count = int(vertex_pid.max()) + 1 if len(vertex_pid) else 0
    # a vertex "shares" its position with others: its edges may be seam or hard edges
    shares = np.bincount(vertex_pid, minlength=pid_count)[vertex_pid] > 1
    # the input edge (a vertex edge of the input) each vertex lies on: -1 inside a face;
    # an input vertex is its own (both ends)
    on_edge = np.tile(np.arange(len(positions), dtype=np.int64)[:, None], (1, 2))
    # Triangles must meet Θ in the normals as float32 formats store them too; new normals
    # are float32 values, so only input normals can differ.
    check_stored = not np.array_equal(as_float32(normals), normals)
    active, active_root = mesh.faces, np.arange(faces_in, dtype=np.int64)
    # well-shaped: every face stays active (a neighbour's closure may split it); only
    # the fresh ones, new since the last round, can fail Θ
    fresh = np.ones(faces_in, dtype=bool)
    longest = _longest_edges(positions, active) if well_shaped else None
    done_faces: list[np.ndarray] = []
    done_roots: list[np.ndarray] = []
    done_count = rounds = 0
    worst_in: float | None = None
    worst: list[float] = []  # the smallest cos φ of each batch of finished faces

    while fresh.any():
        normal_sets = _normal_sets(positions, normals, attributes, pose_normals)
        checked = active[fresh]
        cos_phi = _cos_phi(normal_sets, checked, theta, check_stored)
        lowest = float(cos_phi.min())
        if worst_in is None:
            worst_in = lowest
        if lowest >= theta:
            worst.append(lowest)
            break
        if rounds == 0:
            _check_reachable(theta, normals, checked[cos_phi < theta], cos_phi)
        if rounds == max_rounds:
            raise _limit_error(f"Θ = {theta!r} not reached after {max_rounds} rounds",
                               cos_phi, theta)
        # Only a failing face, or one with a vertex that shares its position (a seam or
        # hard edge partner of a failing face), can have an edge to split.
        candidates = np.flatnonzero(fresh)[(cos_phi < theta) | shares[checked].any(axis=1)]
        dots = face_edge_dots(normals, active[candidates])
        if check_stored:
            dots = _lowered_to_stored(dots, normals, active[candidates], theta)
        posed_dots = [face_edge_dots(posed, active[candidates]) for posed in normal_sets[1:]]
        split = np.zeros(active.shape, dtype=bool)
        split[candidates] = _spread_to_shared_edges(
            edges_failing([dots, *posed_dots], theta), active[candidates], vertex_pid,
            pid_count, shares)
        if well_shaped:
            split = _longest_edge_closure(active, split, longest, vertex_pid, pid_count)
        touched = split.any(axis=1)
        split = split[touched]
        if well_shaped:  # the untouched stay active, not fresh
            kept, kept_root, kept_longest = active[~touched], active_root[~touched], longest[~touched]
            longest = longest[touched]
        else:
            done_count += len(touched) - int(np.count_nonzero(touched))
            worst.append(float(np.min(cos_phi, where=~touched[fresh], initial=np.inf)))
            if rounds:  # untouched input faces stay where they are in ``mesh.faces``
                done_faces.append(active[~touched])
                done_roots.append(active_root[~touched])
        active, active_root = active[touched], active_root[touched]

        pattern = split[:, 0] + 2 * split[:, 1] + 4 * split[:, 2]
        expected = done_count + int(_COUNTS[pattern].sum()) + (len(kept) if well_shaped else 0)
        if expected > limit:
            raise _limit_error(
                f"refining to Θ = {theta!r} needs more than the limit of {limit:,} faces "
                f"({expected:,} after round {rounds + 1}; {limit_hint})",
                cos_phi, theta)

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
        rows, sides = np.nonzero(split)  # the order of ``ends``
        opposite = (pair_mark[slot_vertex.reshape(-1)], active[rows, (sides + 2) % 3])
        new_positions, t = _edge_points(positions, normals, vertex_pid, a, b, pair_mark,
                                        edge_count, curve, theta if odd_cuts else None,
                                        opposite)

        first_new = len(positions)
        positions = np.concatenate([positions, new_positions])
        new_normals = as_float32(unit_length((1.0 - t) * normals[a] + t * normals[b]))
        normals = np.concatenate([normals, new_normals])
        attributes = _extend_attributes(attributes, a, b, t)
        vertex_pid = np.concatenate([vertex_pid, pid_count + pair_mark])
        pid_count += edge_count
        shares = np.concatenate([shares, np.bincount(pair_mark)[pair_mark] > 1])
        on_edge = np.concatenate([on_edge, _edge_of_new(on_edge, a, b, mesh.vertex_count)])

        midpoints = np.full(split.shape, -1, dtype=np.int64)
        midpoints[split] = first_new + slot_vertex.reshape(-1)
        active, active_root = _children(active, active_root, midpoints, pattern, normals,
                                        longest)
        fresh = np.ones(len(active), dtype=bool)
        if well_shaped:
            longest = np.concatenate([kept_longest, _longest_edges(positions, active)])
            active = np.concatenate([kept, active])
            active_root = np.concatenate([kept_root, active_root])
            fresh = np.concatenate([np.zeros(len(kept), dtype=bool), fresh])
        rounds += 1

    if rounds == 0:
        refined = mesh.copy()
    else:
        descendants = np.concatenate([*done_faces, active])
        roots = np.concatenate([*done_roots, active_root])
        posed = _normal_sets(positions, normals, attributes, pose_normals)[1:]
        flip = curve is None and flips
        retriangulate = retriangulate and curve is None and not well_shaped
        order = np.argsort(roots, kind="stable")
        descendants, roots = descendants[order], roots[order]
        optimal = np.empty(0, dtype=np.int64)  # input faces already at the best shape
        if retriangulate:
            descendants, roots, optimal = _retriangulate_blocks(
                descendants, roots, on_edge, mesh.faces, positions, [normals, *posed], theta,
                check_stored)
            descendants, (positions, normals, *posed), attributes = _drop_unused_new(
                descendants, mesh.vertex_count, [positions, normals, *posed], attributes)
        if flip:
            # a face split in two has one new edge, from a corner to a point on the
            # opposite side: its flip would be degenerate; a re-triangulated face has the
            # largest smallest angle its points allow
            several = np.flatnonzero((np.bincount(roots)[roots] > 2) & ~np.isin(roots, optimal))
            flipped, flipped_roots = descendants[several], roots[several]
            for first, stop in _blocks(flipped_roots):
                flipped[first:stop] = _flip_new_edges(
                    flipped[first:stop], flipped_roots[first:stop], positions, normals, theta,
                    check_stored, posed)
            descendants[several] = flipped
        if flip or well_shaped or retriangulate:
            # every descendant as flipped or re-triangulated; well-shaped: every face (the
            # last round checked only the fresh ones); the input faces left as they are:
            # worst[0]
            lowest = float(_cos_phi([normals, *posed], descendants, theta, check_stored).min())
            worst = [lowest] if well_shaped else [worst[0], lowest]
        faces, groups = _place_descendants(mesh.faces, mesh.face_groups, descendants, roots)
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


def _cos_phi(normal_sets: Sequence[np.ndarray], faces: np.ndarray, theta: float,
             check_stored: bool) -> np.ndarray:
    """(F,) cos φ of ``faces``: the smallest over every normal set, the first (the mesh's
    own) as stored too (:func:`_lowered_to_stored`)."""
    cos_phi = face_cos_phi(normal_sets[0], faces)[0]
    if check_stored:
        cos_phi = _lowered_to_stored(cos_phi, normal_sets[0], faces, theta)
    for normal_set in normal_sets[1:]:
        cos_phi = np.minimum(cos_phi, face_cos_phi(normal_set, faces)[0])
    return cos_phi


def _normal_sets(positions: np.ndarray, normals: np.ndarray, attributes: dict[str, np.ndarray],
                 pose_normals: Callable[[Mesh], np.ndarray] | None) -> list[np.ndarray]:
    """The (V, 3) normal sets Θ must hold in: the mesh's own, then each pose's."""
    if pose_normals is None:
        return [normals]
    current = Mesh(positions=positions, faces=np.empty((0, 3), dtype=np.int64),
                   normals=normals, attributes=attributes)
    return [normals, *pose_normals(current)]


def edges_failing(dots: Sequence[np.ndarray], theta: float) -> np.ndarray:
    """The split decision: an edge fails when its end normals' dot is below Θ in any set.

    Parameters
    ----------
    dots : one (F, 3) float64 array per normal set (so far one: the normals, lowered to
        their float32 rounding's dots where those are smaller), column k for edge k
    theta : Θ

    Returns
    -------
    fails : (F, 3) bool
    """
    fails = dots[0] < theta
    for more in dots[1:]:
        fails |= more < theta
    return fails


def smallest_angles(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each triangle's smallest interior angle, degrees.

    Parameters
    ----------
    positions : (V, 3) float64
    faces : (F, 3) int

    Returns
    -------
    angles : (F,) float64 in [0, 60]; 0 for a triangle with a zero-length side
    """
    sides = _sides(positions, faces)
    lengths = np.linalg.norm(sides, axis=2)
    # the angle at corner k lies between side k and the reversed side k - 1
    dots = -np.einsum("fkj,fkj->fk", sides, np.roll(sides, 1, axis=1))
    scale = lengths * np.roll(lengths, 1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cosines = np.where(scale > 0, dots / scale, 1.0)
    return np.degrees(np.arccos(np.clip(cosines, -1.0, 1.0))).min(axis=1)


def _sides(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3, 3) float64: side k of each face runs from corner k to corner k + 1."""
    return positions[faces[:, [1, 2, 0]]] - positions[faces]


def angle_report(meshes: Sequence[Mesh], suffix: str = "") -> dict:
    """``min_angle`` and ``p01_min_angle`` (1st percentile) of the triangles' smallest angles.

    Degrees, over the faces of all ``meshes`` together; None without faces. ``suffix`` is
    appended to both keys (``"_in"``, ``"_out"``).
    """
    angles = np.concatenate([smallest_angles(m.positions, m.faces) for m in meshes]
                            or [np.empty(0)])
    empty = not len(angles)
    return {f"min_angle{suffix}": None if empty else float(angles.min()),
            f"p01_min_angle{suffix}": None if empty else float(np.percentile(angles, 1))}


def _place_descendants(faces: np.ndarray, groups: np.ndarray, descendants: np.ndarray,
                       roots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The output faces: each refined input face's first descendant takes its index.

    Parameters
    ----------
    faces : (F, 3) int64, the input faces
    groups : (F,) int64, their groups
    descendants : (D, 3) int64, the descendants of refined input faces
    roots : (D,) int64, the input face of each descendant

    Returns
    -------
    faces : (F', 3) int64: the untouched input faces at their indices, the first
        descendant of a refined face at its index, then the other descendants, input
        face by input face
    groups : (F',) int64, each output face's group (its input face's)
    """
    order = np.argsort(roots, kind="stable")
    descendants, roots = descendants[order], roots[order]
    first = np.ones(len(roots), dtype=bool)
    np.not_equal(roots[1:], roots[:-1], out=first[1:])
    out = np.concatenate([faces, descendants[~first]])
    out[roots[first]] = descendants[first]
    return out, np.concatenate([groups, groups[roots[~first]]])


def _flip_new_edges(faces: np.ndarray, roots: np.ndarray, positions: np.ndarray,
                    normals: np.ndarray, theta: float, check_stored: bool,
                    posed: Sequence[np.ndarray] = (),
                    passes: int = MAX_FLIP_PASSES) -> np.ndarray:
    """Lawson flips of new edges inside input faces, towards Delaunay, keeping Θ.

    Only an edge between two descendants of one input face is flipped (flat mode: the
    two lie in that face's plane, so the surface stays exactly the same), when the two
    angles opposite it add up to more than π (their quadrilateral is then convex and the
    flip raises the smaller angles) and the new diagonal's end normals meet Θ (as
    stored too). Each pass flips a set of edges with no face in common, the most
    non-Delaunay first; vertices, seams, hard edges and face roots are untouched.

    Parameters
    ----------
    faces : (D, 3) int64, the descendants of refined input faces
    roots : (D,) int64, the input face of each, sorted
    positions, normals : (V, 3) float64
    posed : more (V, 3) normal sets the new diagonal must meet Θ in (poses)

    Returns
    -------
    faces : (D, 3) int64, same winding
    """
    faces = faces.copy()
    for _ in range(passes):
        one, two, k_one, k_two = _inner_edge_pairs(faces, roots)
        u = faces[one, k_one]
        v = faces[one, (k_one + 1) % 3]
        c = faces[one, (k_one + 2) % 3]
        d = faces[two, (k_two + 2) % 3]
        dot = np.einsum("ij,ij->i", normals[c], normals[d])
        if check_stored:
            dot = _lowered_pairs(dot, theta, normals, c, d)
        for normal_set in posed:
            dot = np.minimum(dot, np.einsum("ij,ij->i", normal_set[c], normal_set[d]))
        keep = np.flatnonzero((dot >= theta) & (c != d))
        one, two, u, v, c, d, dot = (x[keep] for x in (one, two, u, v, c, d, dot))
        with np.errstate(divide="ignore", invalid="ignore"):
            score = _cot(positions, c, u, v) + _cot(positions, d, v, u)
        take = np.flatnonzero(score < -FLIP_TOLERANCE)
        if not len(take):
            break
        # one flip per face and pass: a face goes to its most negative score
        rank = np.empty(len(take), dtype=np.int64)
        rank[np.lexsort((take, score[take]))] = np.arange(len(take))
        claim = np.full(len(faces), len(take), dtype=np.int64)
        touching = np.concatenate([one[take], two[take]])
        ranks = np.concatenate([rank, rank])
        order = np.lexsort((ranks, touching))
        touching, ranks = touching[order], ranks[order]
        lowest = np.ones(len(order), dtype=bool)  # the first (lowest rank) of each face
        np.not_equal(touching[1:], touching[:-1], out=lowest[1:])
        claim[touching[lowest]] = ranks[lowest]
        take = take[(claim[one[take]] == rank) & (claim[two[take]] == rank)]
        # quadrilateral u, d, v, c counter-clockwise: (u, d, c) and (d, v, c)
        faces[one[take]] = np.stack([u[take], d[take], c[take]], axis=1)
        faces[two[take]] = np.stack([d[take], v[take], c[take]], axis=1)
    return faces


def _drop_unused_new(faces: np.ndarray, input_vertices: int, arrays: list[np.ndarray],
                     attributes: dict[str, np.ndarray]
                     ) -> tuple[np.ndarray, list[np.ndarray], dict[str, np.ndarray]]:
    """Drop the new vertices no face uses (inside re-triangulated faces), keeping order.

    ``faces`` (D, 3) int64 hold every face that uses a new vertex; ``arrays`` and
    ``attributes`` are per-vertex. Returns them renumbered and filtered.
    """
    keep = np.zeros(len(arrays[0]), dtype=bool)
    keep[:input_vertices] = True
    keep[faces.reshape(-1)] = True
    if keep.all():
        return faces, arrays, attributes
    return ((np.cumsum(keep) - 1)[faces], [values[keep] for values in arrays],
            {key: values[keep] for key, values in attributes.items()})


def _blocks(roots: np.ndarray, size: int = BLOCK_FACES) -> list[tuple[int, int]]:
    """(first, stop) slices of about ``size`` faces, of whole input faces (``roots``
    sorted): they keep the temporaries of the passes after the rounds small."""
    starts = np.unique(np.searchsorted(roots, roots[::size]))
    return list(zip(starts.tolist(), [*starts[1:].tolist(), len(roots)]))


def _retriangulate_blocks(faces: np.ndarray, roots: np.ndarray, on_edge: np.ndarray,
                          input_faces: np.ndarray, positions: np.ndarray,
                          normal_sets: Sequence[np.ndarray], theta: float,
                          check_stored: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_retriangulate` on the input faces with vertices inside (``on_edge``: (V, 2)
    int64, -1 inside, :func:`_edge_of_new`), block by block (:func:`_blocks`); ``faces``
    sorted by ``roots``, and so returned, with the input faces re-triangulated ((K,)
    int64)."""
    inside = on_edge[:, 0] < 0
    pieces, replaced = [], []
    for first, stop in _blocks(roots, RETRIANGULATE_BLOCK_FACES):
        block, block_roots = faces[first:stop], roots[first:stop]
        chosen = np.isin(block_roots, block_roots[inside[block].any(axis=1)])
        if chosen.any():
            redone, redone_roots, done = _retriangulate(block[chosen], block_roots[chosen],
                                                        input_faces, on_edge, positions,
                                                        normal_sets, theta, check_stored)
            replaced.append(done)
            block = np.concatenate([block[~chosen], redone])
            block_roots = np.concatenate([block_roots[~chosen], redone_roots])
            order = np.argsort(block_roots, kind="stable")
            block, block_roots = block[order], block_roots[order]
        pieces.append((block, block_roots))
    return (np.concatenate([block for block, _ in pieces]),
            np.concatenate([block_roots for _, block_roots in pieces]),
            np.concatenate(replaced or [np.empty(0, dtype=np.int64)]))


def _retriangulate(faces: np.ndarray, roots: np.ndarray, input_faces: np.ndarray,
                   on_edge: np.ndarray, positions: np.ndarray,
                   normal_sets: Sequence[np.ndarray], theta: float,
                   check_stored: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    on_edge : (V, 2) int64, the input edge each vertex lies on (:func:`_edge_of_new`)
    positions : (V, 3) float64
    normal_sets : (V, 3) normal sets Θ must hold in, the mesh's own first

    Returns
    -------
    faces, roots : the same, sorted by roots (a re-triangulated face's new triangles in
        its place)
    replaced : (K,) int64, the input faces re-triangulated
    """
    replaced, new_faces, new_roots = [], [], []
    polygons = _boundary_polygons(faces, roots, input_faces, on_edge)
    for size, (members, polygon, masks) in polygons.items():
        block = max(1, POLYGON_BLOCK // size ** 3)
        for first in range(0, len(members), block):
            part = slice(first, first + block)
            triangles, found = _best_triangulations(polygon[part], masks[part], positions,
                                                    normal_sets, theta, check_stored)
            local = triangles[found].reshape(-1, 3 * (size - 2))
            chosen = np.take_along_axis(polygon[part][found], local, axis=1).reshape(-1, 3)
            # checked as the result will be, so that rounding never lets a face below Θ
            meets = (_cos_phi(normal_sets, chosen, theta, check_stored) >= theta).reshape(
                -1, size - 2).all(axis=1)
            replaced.append(members[part][found][meets])
            new_faces.append(chosen.reshape(-1, size - 2, 3)[meets].reshape(-1, 3))
            new_roots.append(np.repeat(members[part][found][meets], size - 2))
    replaced = np.concatenate(replaced or [np.empty(0, dtype=np.int64)])
    if not len(replaced):
        return faces, roots, replaced
    keep = ~np.isin(roots, replaced)
    faces = np.concatenate([faces[keep], *new_faces])
    roots = np.concatenate([roots[keep], *new_roots])
    order = np.argsort(roots, kind="stable")
    return faces[order], roots[order], replaced


def _boundary_polygons(faces: np.ndarray, roots: np.ndarray, input_faces: np.ndarray,
                       on_edge: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The boundary of each refined input face's descendants, as a polygon from corner 0.

    ``on_edge`` : (V, 2) int64, the input edge each vertex lies on (:func:`_edge_of_new`).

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
    start_low, start_high = on_edge[faces, 0], on_edge[faces, 1]  # (D, 3) each
    end_low, end_high = on_edge[ends, 0], on_edge[ends, 1]
    start_corner = start_low == faces  # an input vertex is its own edge's both ends
    end_corner = end_low == ends
    on_boundary = (start_corner & (end_corner | (end_low == faces) | (end_high == faces))) \
        | (end_corner & ((start_low == ends) | (start_high == ends))) \
        | ((start_low == end_low) & (start_high == end_high) & (start_low >= 0))
    rows, sides = np.nonzero(on_boundary)
    root = roots[rows]
    span = int(max(faces.max(), input_faces.max())) + 1
    key = root * span + faces[rows, sides]  # boundary half-edges by (root, start)
    order = np.argsort(key)
    key, end = key[order], faces[rows, (sides + 1) % 3][order]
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
        simple = np.ones(len(members), dtype=bool)
        for step in range(1, size + 1):  # follow the boundary; back at corner 0 after n
            wanted = members * span + walk[:, step - 1]
            at = np.minimum(np.searchsorted(key, wanted), len(key) - 1)
            simple &= key[at] == wanted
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
                         normal_sets: Sequence[np.ndarray], theta: float, check_stored: bool
                         ) -> tuple[np.ndarray, np.ndarray]:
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
    normal_sets : (V, 3) float64 normal sets; the first is checked as stored too

    Returns
    -------
    triangles : (R, n - 2, 3) int64, polygon-local corners, counter-clockwise
    found : (R,) bool, a triangulation within Θ exists
    """
    count, size = polygon.shape
    dots = _pairwise(normal_sets[0][polygon], np.multiply)
    if check_stored:
        dots = _lowered_pairs(dots, theta, normal_sets[0],
                              *np.broadcast_arrays(polygon[:, :, None], polygon[:, None, :]))
    passes = dots >= theta
    for normal_set in normal_sets[1:]:
        passes &= _pairwise(normal_set[polygon], np.multiply) >= theta
    i, k, j, triple = _triples(size)
    points = positions[polygon]
    squared = _pairwise(points, lambda u, v: (u - v) ** 2)
    a, b, c = squared[:, i, k], squared[:, k, j], squared[:, i, j]
    # sin² of the smallest angle (≤ 60°, so it orders like the angle): 4·area² over the
    # product of the two longer sides², with 16·area² by Heron from the squared sides
    area16 = 2 * (a * b + b * c + c * a) - (a * a + b * b + c * c)
    with np.errstate(divide="ignore", invalid="ignore"):
        sine = area16 * np.minimum(np.minimum(a, b), c) / (4 * a * b * c)
    # (a chord failing Θ is barred in the programme itself, below)
    valid = ((masks[:, i] & masks[:, k] & masks[:, j]) == 0) & (sine > 0)
    quality = np.where(valid, sine, -np.inf)  # (R, T), triple t = (i[t], k[t], j[t])
    best = np.full((count, size, size), -np.inf)
    apex = np.zeros((count, size, size), dtype=np.int64)
    side = np.arange(size - 1)
    best[:, side, side + 1] = np.inf  # a polygon side: nothing to triangulate
    for gap in range(2, size):
        low = np.arange(size - gap)[:, None]
        high = low + gap
        middle = low + np.arange(1, gap)[None, :]
        candidate = np.minimum(np.minimum(best[:, low, middle], best[:, middle, high]),
                               quality[:, triple[low, middle, high]])  # (R, n - gap, gap - 1)
        pick = np.argmax(candidate, axis=2)
        best[:, low[:, 0], high[:, 0]] = np.where(  # a chord failing Θ takes no triangle
            passes[:, low[:, 0], high[:, 0]],
            np.take_along_axis(candidate, pick[..., None], 2)[..., 0], -np.inf)
        apex[:, low[:, 0], high[:, 0]] = middle[np.arange(size - gap)[None, :], pick]
    found = best[:, 0, size - 1] > -np.inf
    # unfold the chosen apexes from the chord (0, n - 1), sub-polygon by sub-polygon
    row, low, high = np.arange(count), np.zeros(count, np.int64), np.full(count, size - 1)
    rows, triangles = [], []
    while len(row):
        top = apex[row, low, high]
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


def _inner_edge_pairs(faces: np.ndarray, roots: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Edges shared by exactly two faces of one root, in opposite directions.

    ``faces`` must come sorted by ``roots``.

    Returns
    -------
    one, two : (E,) int64, the two faces (edge ``k_one`` of ``one`` runs u → v, edge
        ``k_two`` of ``two`` runs v → u)
    k_one, k_two : (E,) int64
    """
    start = faces.reshape(-1)
    end = faces[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(start, end) * (int(faces.max()) + 1) + np.maximum(start, end)
    root = np.repeat(roots, 3)
    # faces come sorted by root, so a stable sort by edge keeps each edge's half-edges in
    # root order, the earlier half-edge of a pair first
    order = np.argsort(key, kind="stable")
    key, root = key[order], root[order]
    same = (key[1:] == key[:-1]) & (root[1:] == root[:-1])
    # exactly two half-edges: a match whose neighbours on both sides do not match
    alone = np.ones(len(same) + 2, dtype=bool)
    alone[1:-1] = ~same
    pair = np.flatnonzero(same & alone[:-2] & alone[2:])
    first, second = order[pair], order[pair + 1]
    opposite = start[first] == end[second]
    first, second = first[opposite], second[opposite]
    return first // 3, second // 3, first % 3, second % 3


def _cot(positions: np.ndarray, apex: np.ndarray, left: np.ndarray,
         right: np.ndarray) -> np.ndarray:
    """Cotangent of the angle at ``apex`` between the edges to ``left`` and ``right``."""
    e1 = positions[left] - positions[apex]
    e2 = positions[right] - positions[apex]
    dot = np.einsum("ij,ij->i", e1, e2)
    # |e1 × e2| from Lagrange's identity; NaN or inf (never a flip) where it vanishes
    cross = np.sqrt(np.einsum("ij,ij->i", e1, e1) * np.einsum("ij,ij->i", e2, e2) - dot * dot)
    return dot / cross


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
              pattern: np.ndarray, normals: np.ndarray, longest: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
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

    Returns
    -------
    children : (C, 3) int64, parent by parent
    child_roots : (C,) int64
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
            dot_first = np.einsum("ij,ij->i", normals[corner_first], normals[mid_second])
            dot_second = np.einsum("ij,ij->i", normals[mid_first], normals[corner_last])
            second = dot_second > dot_first
        else:  # the diagonal from the midpoint of the longest edge (edge ``rotation``)
            second = longest[rows] == rotation
        pattern = pattern.copy()
        pattern[rows] += 8 * second
    counts = _COUNTS[pattern]
    keep = np.arange(4) < counts[:, None]
    local = _TABLE[pattern][keep]  # (C, 3) slots
    parent = np.repeat(np.arange(len(faces)), counts)
    return slots.reshape(-1)[parent[:, None] * 6 + local], roots[parent]


def _edge_of_new(on_edge: np.ndarray, a: np.ndarray, b: np.ndarray,
                 input_vertices: int) -> np.ndarray:
    """The input edge each new vertex on vertex edge ``(a, b)`` (``a < b``) lies on.

    ``on_edge`` : (V, 2) int64, each vertex's input edge as its two input vertices, -1
    inside an input face (an input vertex ``v``: ``(v, v)``). A new vertex lies on an
    input edge when its two ends do: two input vertices (an edge between them is an
    input edge: new edges always end at a new vertex), an input vertex and a point of
    an edge it ends, or two points of one edge.

    Returns
    -------
    on_edge : (P, 2) int64
    """
    ends_a, ends_b = on_edge[a], on_edge[b]
    both_input = b < input_vertices  # then a is one too (a < b)
    a_input = a < input_vertices
    a_ends_b = (ends_b == a[:, None]).any(axis=1)
    same_edge = (ends_a == ends_b).all(axis=1) & (ends_a[:, 0] >= 0)
    edge = np.where(both_input[:, None], np.stack([a, b], axis=1), ends_b)
    inside = ~both_input & ~np.where(a_input, a_ends_b, same_edge)
    return np.where(inside[:, None], -1, edge)


def _longest_edges(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) int64: each face's longest edge (edge k runs corner k → k + 1; ties: the
    lowest k)."""
    sides = _sides(positions, faces)
    return np.argmax(np.einsum("fkj,fkj->fk", sides, sides), axis=1)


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
    longest : (F,) int64, each face's longest edge (:func:`_longest_edges`)
    vertex_pid : (V,) int64, position id of each vertex; ``pid_count`` ids

    Returns
    -------
    split : (F, 3) bool
    """
    ends = vertex_pid[faces[:, EDGE_CORNERS]]  # (F, 3, 2)
    keys = (ends.min(axis=2) * pid_count + ends.max(axis=2)).reshape(-1)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    longest = longest + 3 * np.arange(len(faces))  # as half-edge indices
    marked = split.reshape(-1).copy()
    new_keys = np.unique(keys[marked])  # first on every face: finished ones too
    while len(new_keys):
        low = np.searchsorted(sorted_keys, new_keys, side="left")
        count = np.searchsorted(sorted_keys, new_keys, side="right") - low
        half_edges = order[np.repeat(low + count - count.cumsum(), count)
                           + np.arange(int(count.sum()))]
        marked[half_edges] = True
        rows = np.unique(half_edges // 3)
        new_keys = np.unique(keys[longest[rows[~marked[longest[rows]]]]])
    return marked.reshape(split.shape)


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
    edge, corner_normal = local[slot_edge[keep]], normals[corner[keep]]
    fails = []
    for cut in (t[odd], 1.0 - t[odd]):
        cut_normal = unit_length((1.0 - cut) * na[odd] + cut * nb[odd])[edge]
        fails.append(np.bincount(edge, minlength=len(odd), weights=np.einsum(
            "ij,ij->i", cut_normal, corner_normal) < theta))
    mirror = odd[fails[1] < fails[0]]
    t = t.copy()
    t[mirror] = 1.0 - t[mirror]
    return t


def _edge_points(positions: np.ndarray, normals: np.ndarray, vertex_pid: np.ndarray,
                 a: np.ndarray, b: np.ndarray, pair_mark: np.ndarray, edge_count: int,
                 alpha: float | None, theta: float | None,
                 opposite: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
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

    Returns
    -------
    positions : (P, 3) float64
    t : (P, 1) float64, the new vertex's linear parameter from ``a`` to ``b``: its
        position (flat), normal (before normalizing) and attributes are
        ``(1 - t)·a + t·b``; 0.5 for a midpoint
    """
    # The first vertex edge of each geometric edge represents it (pairs come sorted).
    _, rep = np.unique(pair_mark, return_index=True)
    ra, rb = a[rep], b[rep]
    # Hard edge: some vertex edge has other normals at the same two positions.
    same_order = vertex_pid[a] == vertex_pid[ra[pair_mark]]
    at_a = np.where(same_order, ra[pair_mark], rb[pair_mark])
    at_b = np.where(same_order, rb[pair_mark], ra[pair_mark])
    differs = ((normals[a] != normals[at_a]) | (normals[b] != normals[at_b])).any(axis=1)
    hard = np.bincount(pair_mark, weights=differs, minlength=edge_count) > 0
    pa, pb, na, nb = positions[ra], positions[rb], normals[ra], normals[rb]
    if alpha is None:
        t_rep = np.full((len(ra), 1), 0.5) if theta is None else np.where(
            hard, 0.5, _odd_cut_fraction(na, nb, theta))[:, None]
        if opposite is not None:
            t_rep = _better_end(normals, na, nb, theta, t_rep, *opposite)
        t = np.where(same_order[:, None], t_rep[pair_mark], 1.0 - t_rep[pair_mark])
        return ((1.0 - t_rep) * pa + t_rep * pb)[pair_mark], t
    w_ab = np.einsum("ij,ij->i", pb - pa, na)[:, None]
    w_ba = np.einsum("ij,ij->i", pa - pb, nb)[:, None]
    midpoints = (pa + pb) * 0.5
    curved = midpoints - (0.25 * alpha) * (w_ab * na + w_ba * nb)
    return np.where(hard[:, None], midpoints, curved)[pair_mark], np.full((len(a), 1), 0.5)


def _extend_attributes(attributes: dict[str, np.ndarray], a: np.ndarray, b: np.ndarray,
                       t: np.ndarray | float = 0.5) -> dict[str, np.ndarray]:
    """Every attribute with the new vertices on vertex edges ``(a, b)`` (at ``t``) appended."""
    skinned = skin.midpoint_attributes(attributes, a, b, t)
    return {key: np.concatenate([values, skinned[key] if key in skinned
                                 else _interpolate(key, values, a, b, t)])
            for key, values in attributes.items()}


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


def _interpolate(key: str, values: np.ndarray, a: np.ndarray, b: np.ndarray,
                t: np.ndarray | float = 0.5) -> np.ndarray:
    """Attribute ``key`` (not a skin set) of the new vertices on vertex edges ``(a, b)``, ``a < b``.

    ``t`` is each new vertex's parameter from ``a`` to ``b`` ((P, 1) or a number; the
    midpoint by default): the value is ``(1 - t)·values[a] + t·values[b]``.

    Returns
    -------
    values : (P, k) float64; tangents (``(P, 4)``) normalized with ``a``'s handedness
    """
    if key not in TANGENT_KEYS or values.shape[1] != 4:
        return (1.0 - t) * values[a] + t * values[b]
    xyz = (1.0 - t) * values[a, :3] + t * values[b, :3]
    length = np.linalg.norm(xyz, axis=1, keepdims=True)
    xyz = np.where(length > OPPOSITE_TOLERANCE, xyz / np.maximum(length, 1e-300),
                   values[a, :3])
    return np.concatenate([xyz, values[a, 3:]], axis=1)


def _lowered_to_stored(values: np.ndarray, normals: np.ndarray, faces: np.ndarray,
                       theta: float) -> np.ndarray:
    """Dots (or cos φ) lowered to those of the normals as stored where that matters.

    As stored: rounded to float32, and those rounded normals scaled back to unit length
    (what a shader that normalizes its inputs sees; the tags check both,
    :func:`meshprep.export.achieved_theta`). Rounding moves a dot of unit vectors by at
    most 2⁻²³ (relative rounding 2⁻²⁴ per component, Cauchy–Schwarz) and rescaling by
    less than 2⁻²² more, so only values in ``[Θ, Θ + 2⁻²¹)`` can pass in float64 and fail
    as stored; only those are recomputed.

    Parameters
    ----------
    values : (F, 3) edge dots (:func:`face_edge_dots`) or (F,) cos φ of ``faces``
    normals : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    values : the same shape, each the smallest of its float64 and stored values
    """
    if values.ndim == 1:
        near = (values >= theta) & (values < theta + 4 * FLOAT32_DOT_ERROR)
        if not near.any():
            return values
        values = values.copy()
        rows = faces[near]
        used, local = np.unique(rows, return_inverse=True)
        for stored in _stored_forms(normals[used]):
            values[near] = np.minimum(values[near],
                                      face_cos_phi(stored, local.reshape(-1, 3))[0])
        return values
    return _lowered_pairs(values, theta, normals, faces[:, EDGE_CORNERS[:, 0]],
                          faces[:, EDGE_CORNERS[:, 1]])


def _lowered_pairs(dots: np.ndarray, theta: float, normals: np.ndarray, first: np.ndarray,
                   second: np.ndarray) -> np.ndarray:
    """Dots of the vertex pairs ``first``, ``second`` (int arrays shaped like ``dots``)
    lowered to those of their normals as stored, where that can matter: only dots in
    ``[Θ, Θ + 4·2⁻²³)`` (:func:`_lowered_to_stored`)."""
    near = np.nonzero((dots >= theta) & (dots < theta + 4 * FLOAT32_DOT_ERROR))
    if not len(near[0]):
        return dots
    dots = dots.copy()
    ends = np.stack([first[near], second[near]], axis=1)  # (K, 2) vertex pairs
    for stored in _stored_forms(normals[ends]):  # (K, 2, 3)
        dots[near] = np.minimum(dots[near], np.einsum("ij,ij->i", stored[:, 0], stored[:, 1]))
    return dots


def _stored_forms(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``normals`` (float64, any leading shape, last axis 3) rounded to float32, and those
    rounded normals scaled to unit length (in float64)."""
    rounded = as_float32(normals)
    return rounded, unit_length(rounded)


def _check_reachable(theta: float, normals: np.ndarray, failing: np.ndarray,
                     cos_phi: np.ndarray) -> None:
    """Refuse at once a Θ that no finite refinement of the ``failing`` faces meets.

    A split cuts an edge's angle to at most 2/3, so the dots of new edges approach the product of
    their end normals' lengths: 1 up to float32 rounding (2⁻²³ in a dot) for new
    vertices, the input's own length at an input vertex.

    Parameters
    ----------
    normals : (V, 3) float64; their float32 rounding must meet Θ too
    failing : (K, 3) int64, the faces failing Θ (K ≥ 1)
    cos_phi : the current faces' cos φ, for the message
    """
    worst = f"{int(np.count_nonzero(cos_phi < theta)):,} triangles fail, worst cos φ = " \
            f"{float(cos_phi.min()):.9f}"
    if theta == 1.0:
        raise MeshprepError(
            f"Θ = 1 cannot be reached: it needs identical normals at the corners of every "
            f"triangle, and {worst}; each split only halves an angle, so refinement would "
            f"never end (use Θ < 1, at most {MAX_REACHABLE_THETA!r})")
    if theta > MAX_REACHABLE_THETA:
        raise MeshprepError(
            f"Θ = {theta!r} cannot be reached: float32 normals resolve dot products only to "
            f"about 1.2e-7, so refinement might never end ({worst}; use Θ ≤ "
            f"{MAX_REACHABLE_THETA!r})")
    bound = theta + FLOAT32_DOT_ERROR
    if bound <= 0:
        return
    for candidate in (normals, as_float32(normals)):
        short = np.einsum("ij,ij->i", candidate, candidate) < bound * bound
        if short.any():  # rare: then only the corners of failing faces count
            at_failing = np.zeros(len(normals), dtype=bool)
            at_failing[failing.reshape(-1)] = True
            short &= at_failing
        if short.any():
            vertex = int(np.flatnonzero(short)[0])
            raise MeshprepError(
                f"Θ = {theta!r} cannot be reached: {int(short.sum())} vertices of failing "
                f"triangles have normals shorter than Θ (vertex {vertex}, length "
                f"{float(np.linalg.norm(candidate[vertex])):.9f}), and edges at them never "
                f"reach it; normalize the normals")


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


def _check_options(position: str, shape_factor: float, max_rounds: int,
                   triangles: str) -> float:
    """Validate the options; returns the shape factor as a float."""
    if position not in POSITION_MODES:
        raise MeshprepError(f"position {position!r} is not one of {', '.join(POSITION_MODES)}")
    if triangles not in TRIANGLE_MODES:
        raise MeshprepError(f"triangles {triangles!r} is not one of {', '.join(TRIANGLE_MODES)}")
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


def available_memory() -> int:
    """Bytes of memory available now: ``MemAvailable`` of /proc/meminfo, else free pages."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def default_max_faces(faces_in: int, bytes_per_face: int = BYTES_PER_OUTPUT_FACE,
                      memory_share: float = MEMORY_SHARE) -> int:
    """The default face limit for ``faces_in`` input faces.

    ``16 × faces_in`` (at least 100,000), but no more than ``memory_share`` of the
    memory available now holds at ``bytes_per_face`` bytes each (never below
    ``faces_in``: an input that needs no splitting always passes).
    """
    by_count = max(DEFAULT_FACE_FACTOR * faces_in, MIN_DEFAULT_MAX_FACES)
    by_memory = int(available_memory() * memory_share) // max(int(bytes_per_face), 1)
    return max(faces_in, min(by_count, by_memory))


def _check_max_faces(max_faces: int | None, faces_in: int, bytes_per_face: int,
                     memory_share: float) -> tuple[int, str]:
    """The face limit (``max_faces``, or the default) and what to do when it is reached."""
    if max_faces is None:
        limit = default_max_faces(faces_in, bytes_per_face, memory_share)
        if limit < max(DEFAULT_FACE_FACTOR * faces_in, MIN_DEFAULT_MAX_FACES):
            return limit, (f"the default limit is what {memory_share:.0%} of the "
                           f"{available_memory() / 2**30:.2f} GiB of memory available holds at "
                           f"about {bytes_per_face} bytes per face: free memory, or raise "
                           "--max-faces if you know it fits")
        return limit, (f"the default limit is {DEFAULT_FACE_FACTOR} × the input's faces: "
                       "raise --max-faces")
    if isinstance(max_faces, bool) or not isinstance(max_faces, (int, np.integer)) \
            or max_faces < 1:
        raise MeshprepError(f"max faces {max_faces!r} is not a whole number ≥ 1")
    if max_faces < faces_in:
        raise MeshprepError(f"max faces {max_faces:,} is below the input's {faces_in:,} faces")
    return int(max_faces), "raise --max-faces"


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
