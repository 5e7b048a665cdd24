"""The round loop of :func:`refine`, and the passes after the last round.

Each round measures the faces new since the last round, splits the edges that fail Θ
(and, well-shaped, the longest edges their closure needs), checks the face limit against
the round's predicted size before it allocates, cuts the edges and replaces each split
face by its pattern's children. After the last round (flat mode) re-triangulation and
flips reshape the descendants of each refined input face, and the descendants take
their places in the output (:mod:`meshprep.refine`, "Order").
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from meshprep.analysis import check_theta
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.normals import as_float32
from meshprep.refine.criterion import Criterion, pose_sets
from meshprep.refine.descendants import _blocks, _drop_unused_new, _place_descendants
from meshprep.refine.edges import _cut_edges, _spread_to_shared_edges
from meshprep.refine.flips import _flip_new_edges
from meshprep.refine.limits import (
    BYTES_PER_ATTRIBUTE_COLUMN,
    _check_max_faces,
    _check_reachable,
    _least_faces,
    _least_faces_by_area,
    _limit_error,
    available_memory,
    check_pose_work,
)
from meshprep.refine.options import (
    DEFAULT_KNOBS,
    PN_SHAPE_FACTOR,
    STALL_GAIN,
    STALL_ROUNDS,
    Knobs,
    _check_mesh,
    _check_options,
)
from meshprep.refine.patterns import (
    _COUNTS,
    _any_edge,
    _children,
    _closure_of_edges,
    _edge_ids,
    _edge_slots,
    _gather,
    _number_new_edges,
    _rows,
)
from meshprep.refine.retriangulate import _retriangulate_blocks
from meshprep.refine.shape import _longest_edges
from meshprep.refine.vertices import Vertices
from meshprep.refine.wide import _check_cancelling, _edge_keys, _split_wide


@dataclass
class Front:
    """The faces still being refined, A of them, and what travels with each.

    Attributes
    ----------
    faces : (A, 3) int64
    roots : (A,) int64, the input face each descends from
    fresh : (A,) bool, new since the last round (only these can fail Θ: well-shaped
        keeps every face in the front, since a neighbour's closure may split it)
    longest : (A,) int64, each face's longest edge (well-shaped), or None
    wide : (A,) bool, the cos φ measured when the face was fresh is negative
        (:mod:`meshprep.refine.wide`)
    edges : (A, 3) int64, each face edge's geometric edge id (well-shaped, kept from
        round to round for the closure: :func:`~meshprep.refine.patterns._edge_ids`),
        or None
    """

    faces: np.ndarray
    roots: np.ndarray
    fresh: np.ndarray
    longest: np.ndarray | None
    wide: np.ndarray
    edges: np.ndarray | None = None

    def take(self, rows: np.ndarray) -> Front:
        """The faces ``rows`` ((A,) bool) selects, with their data."""
        index = np.flatnonzero(rows)  # (a take by index is faster than by mask)

        def taken(values: np.ndarray | None) -> np.ndarray | None:
            return None if values is None else np.take(values, index, axis=0)

        return Front(*(taken(values) for values in (self.faces, self.roots, self.fresh,
                                                    self.longest, self.wide, self.edges)))

    @staticmethod
    def join(parts: list[Front]) -> Front:
        """The faces of ``parts`` in order (all with ``longest`` and ``edges`` or none)."""
        def joined(name: str) -> np.ndarray | None:
            values = [getattr(part, name) for part in parts]
            return None if values[0] is None else np.concatenate(values)

        return Front(*(joined(name) for name in ("faces", "roots", "fresh", "longest", "wide",
                                                 "edges")))


def refine(
    mesh: Mesh,
    theta: float,
    position: str = "flat",
    shape_factor: float = 0.75,
    max_faces: int | None = None,
    pose_normals: Callable[[Mesh], object] | None = None,
    triangles: str = "fewest",
    knobs: Knobs = DEFAULT_KNOBS,
) -> tuple[Mesh, dict]:
    """Split the edges that fail Θ until every triangle meets ``cos φ ≥ Θ``.

    Parameters
    ----------
    mesh : the input; it is not modified
    theta : Θ, a finite number in [-1, 1]
    position : ``"flat"``, ``"phong"`` or ``"pn"``, where new vertices go
        (:mod:`meshprep.refine`)
    shape_factor : Phong tessellation's α in [0, 1]; used by ``"phong"`` only
    max_faces : most faces the result may have; default
        :func:`~meshprep.refine.limits.default_max_faces`
    pose_normals : the other normals the mesh is drawn with (node transforms, skins,
        morphs: :func:`meshprep.poses.posed_normals`): called each round with the current
        mesh (its faces left empty), it returns (P, V, 3) unit normals, or a list of
        :class:`~meshprep.refine.criterion.NormalSets` that evaluate them on demand for the
        vertices a check asks for (:class:`meshprep.poses.PoseNormals`). An edge is split
        when its end normals fail Θ in the mesh's own normals or in any of these, and
        cos φ in the report is the lowest over all of them. New vertices get their data
        as without it; their posed normals are the hook's
        (:mod:`meshprep.refine.criterion`, "Seams").
    triangles : ``"fewest"`` splits only what fails Θ and (flat) re-triangulates
        refined input faces with the fewest faces; ``"well-shaped"`` splits every refined
        triangle through its longest edge too (midpoints only, ``knobs.odd_cuts``
        ignored): smallest angles stay near the input's, at more faces
        (:mod:`meshprep.refine`, "Triangles: fewest or well-shaped")
    knobs : rounds, the memory the default face limit plans for, and the flat-mode
        passes (:class:`~meshprep.refine.options.Knobs`)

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
        bad Θ or options, bad mesh data, an edge with opposite end normals, a limit
        reached (with the count of triangles still failing and the worst cos φ), or an
        allocation refused (a memory limit the face limit did not foresee).
    """
    try:
        return _refine(mesh, theta, position, shape_factor, max_faces, pose_normals,
                       triangles, knobs)
    except MemoryError:
        raise MeshprepError(
            f"refining to Θ = {theta!r} ran out of memory ({available_memory() / 2**30:.2f} "
            "GiB available now): lower Θ or --max-faces, or free memory") from None


def _refine(mesh: Mesh, theta: float, position: str, shape_factor: float,
            max_faces: int | None, pose_normals: Callable[[Mesh], np.ndarray] | None,
            triangles: str, knobs: Knobs) -> tuple[Mesh, dict]:
    """:func:`refine`, its arguments as given."""
    start = time.perf_counter()
    theta = check_theta(theta)
    alpha = _check_options(position, shape_factor, triangles)
    well_shaped = triangles == "well-shaped"
    odd_cuts = knobs.odd_cuts and not well_shaped
    curve = {"flat": None, "phong": alpha, "pn": PN_SHAPE_FACTOR}[position]
    dyadic = curve is not None or not odd_cuts  # every cut at a midpoint
    retriangulates = knobs.retriangulate and curve is None and not well_shaped
    _check_mesh(mesh)
    faces_in = mesh.face_count
    columns = sum(values.shape[1] for values in mesh.attributes.values())
    limit, limit_hint = _check_max_faces(
        max_faces, faces_in, knobs.bytes_per_face + BYTES_PER_ATTRIBUTE_COLUMN * columns,
        knobs.memory_share)

    check_pose_work(knobs.pose_sets, faces_in, f"{faces_in:,} faces", knobs.max_pose_work)
    vertices = Vertices.of(mesh)
    # Triangles must meet Θ in the normals as float32 formats store them too; new normals
    # are float32 values, so only input normals can differ.
    check_stored = not np.array_equal(as_float32(mesh.normals), mesh.normals)
    front = Front(mesh.faces, np.arange(faces_in, dtype=np.int64),
                  np.ones(faces_in, dtype=bool),
                  _longest_edges(mesh.positions, mesh.faces) if well_shaped else None,
                  np.zeros(faces_in, dtype=bool))
    edge_count = 0  # geometric edge ids so far (well-shaped)
    if well_shaped:
        front.edges, edge_count = _edge_ids(mesh.faces, vertices.pid, vertices.pid_count)
    done: list[Front] = []  # faces no round touches any more (fewest)
    untouched = np.ones(faces_in, dtype=bool)  # input faces no round has split
    done_count = rounds = 0
    widened = False  # faces left finished were split after all (wide neighbours)
    worst_in: float | None = None
    worst: list[float] = []  # the smallest cos φ of each batch of finished faces
    best, stalled = -np.inf, 0  # the highest round minimum so far, rounds since it rose

    while front.fresh.any():
        criterion = Criterion([vertices.normals], theta, check_stored,
                              pose_sets(vertices, pose_normals))
        checked = _rows(front.faces, front.fresh)
        cos_phi = criterion.cos_phi(checked)
        front.wide[front.fresh] = cos_phi < 0
        lowest = float(cos_phi.min())
        if worst_in is None:
            worst_in = lowest
        if lowest >= theta:
            worst.append(lowest)
            break
        if rounds == 0:
            _check_reachable(theta, vertices.normals, _rows(checked, cos_phi < theta), cos_phi)
        # (re-triangulation can drop inner points; later rounds bound the front once it is
        # within a round's growth, 4×, of the limit: the rounds before cost less than it)
        if rounds == 0 or (not retriangulates and 4 * len(front.faces) > limit):
            # faces meeting Θ stay one face each; only the failing (all fresh) can grow
            failing = cos_phi < theta
            least = done_count + len(front.faces) - int(np.count_nonzero(failing)) \
                + _least_faces(vertices.normals, _rows(checked, failing), theta, dyadic)
            why = "the angles between the normals along the edges need that many pieces"
            if rounds == 0:  # (the solid angle spanned is the same every round)
                spanned, reason = _least_faces_by_area(vertices.normals, checked, theta)
                if spanned > least:
                    least, why = spanned, reason
            if least > limit:
                raise _limit_error(
                    f"refining to Θ = {theta!r} needs more than the limit of {limit:,} faces "
                    f"(at least {least:,}: {why}; {limit_hint})", cos_phi, theta)
            check_pose_work(knobs.pose_sets, least, f"at least {least:,} faces ({why})",
                            knobs.max_pose_work)
        if rounds == knobs.max_rounds:
            raise _limit_error(f"Θ = {theta!r} not reached after {knobs.max_rounds} rounds",
                               cos_phi, theta)
        best, stalled = _progress(best, stalled, lowest, theta)
        if stalled == STALL_ROUNDS:
            raise _limit_error(f"Θ = {theta!r} not reached: the worst cos φ has not risen in "
                               f"{STALL_ROUNDS} rounds (normals no split brings closer)",
                               cos_phi, theta)
        # Only a failing face, or one with a vertex that shares its position (a seam or
        # hard edge partner of a failing face), can have an edge to split.
        candidates = np.flatnonzero(front.fresh)[(cos_phi < theta)
                                                 | _any_edge(vertices.shares[checked])]
        split = np.zeros(front.faces.shape, dtype=bool)
        candidate_faces = _gather(front.faces, candidates)
        split[candidates] = _spread_to_shared_edges(
            criterion.edges_failing(candidate_faces), candidate_faces, vertices)
        if well_shaped:
            split = _closure_of_edges(front.edges, edge_count, split, front.longest)
        touched = _any_edge(split)
        measured = front.fresh  # the rows of cos_phi (_widen appends the faces it brings back)
        if front.wide.any() and (front.wide & touched & ~split.all(axis=1)).any():
            front, split, pulled = _widen(front, split, done, untouched, mesh.faces,
                                          vertices, criterion, rounds, edge_count)
            done_count -= pulled
            widened |= pulled > 0
            touched = _any_edge(split)
        untouched[front.roots[touched]] = False
        split = _rows(split, touched)
        kept = front.take(~touched)
        if not well_shaped:  # the untouched are finished; well-shaped: they stay
            done_count += len(kept.faces)
            worst.append(float(np.min(cos_phi, where=~touched[:len(measured)][measured],
                                      initial=np.inf)))
            if rounds:  # untouched input faces stay where they are in ``mesh.faces``
                done.append(kept)
        front = front.take(touched)

        pattern = split[:, 0] + 2 * split[:, 1] + 4 * split[:, 2]
        expected = done_count + int(_COUNTS[pattern].sum()) + (len(kept.faces) if well_shaped else 0)
        if expected > limit:
            raise _limit_error(
                f"refining to Θ = {theta!r} needs more than the limit of {limit:,} faces "
                f"({expected:,} after round {rounds + 1}; {limit_hint})",
                cos_phi, theta)
        check_pose_work(knobs.pose_sets, expected, f"{expected:,} faces after round {rounds + 1}",
                        knobs.max_pose_work)

        new_from = vertices.pid_count  # the position ids of this round's new vertices
        midpoints = _cut_edges(front.faces, split, vertices, curve,
                               theta if odd_cuts else None, front.wide)
        _check_cancelling(vertices.normals, front.faces[front.wide])  # after edges' own check
        slots = None
        if well_shaped:
            slots, added = _edge_slots(front.faces, midpoints, front.edges, vertices.pid,
                                       new_from, vertices.pid_count, edge_count)
            edge_count += added
        faces, roots, child_edges = _children(front.faces, front.roots, midpoints, pattern,
                                              vertices.normals, front.longest, slots)
        children = Front(faces, roots, np.ones(len(faces), dtype=bool),
                         _longest_edges(vertices.positions, faces) if well_shaped else None,
                         np.zeros(len(faces), dtype=bool), child_edges)
        if well_shaped and not added:  # (faces that could share a new edge otherwise)
            children.edges, added = _number_new_edges(faces, child_edges, vertices.pid,
                                                      vertices.pid_count, edge_count)
            edge_count += added
        if well_shaped:
            kept.fresh = np.zeros(len(kept.faces), dtype=bool)
            front = Front.join([kept, children])
        else:
            front = children
        rounds += 1

    if rounds == 0:
        refined = mesh.copy()
    else:
        refined, worst = _finish(mesh, vertices, [*done, front], worst, theta, check_stored,
                                 pose_normals, curve is None and knobs.flips, well_shaped,
                                 retriangulates, widened)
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


def _finish(mesh: Mesh, vertices: Vertices, parts: list[Front], worst: list[float],
            theta: float, check_stored: bool,
            pose_normals: Callable[[Mesh], np.ndarray] | None, flip: bool, well_shaped: bool,
            retriangulate: bool, widened: bool) -> tuple[Mesh, list[float]]:
    """The refined mesh from the descendants of the refined input faces (``parts``),
    after re-triangulation and flips (flat mode), and the worst cos φ of its batches of
    faces (``worst`` updated where those passes changed faces; measured anew over every
    face where ``widened``: faces counted as finished were split after all)."""
    descendants = np.concatenate([part.faces for part in parts])
    roots = np.concatenate([part.roots for part in parts])
    positions, normals, attributes = vertices.positions, vertices.normals, vertices.attributes
    posed = pose_sets(vertices, pose_normals)
    order = np.argsort(roots, kind="stable")
    descendants, roots = _gather(descendants, order), roots[order]
    optimal = np.empty(0, dtype=np.int64)  # input faces already at the best shape
    if retriangulate:
        descendants, roots, optimal = _retriangulate_blocks(
            descendants, roots, vertices.on_edge, mesh.faces, positions,
            Criterion([normals], theta, check_stored, posed))
        descendants, (positions, normals, kept), attributes = _drop_unused_new(
            descendants, mesh.vertex_count, [positions, normals, np.arange(len(normals))],
            attributes)
        if len(kept) < len(vertices.normals):
            posed = [sets.take(kept) for sets in posed]
    criterion = Criterion([normals], theta, check_stored, posed)
    if flip:
        # a face split in two has one new edge, from a corner to a point on the
        # opposite side: its flip would be degenerate; a re-triangulated face has the
        # largest smallest angle its points allow
        several = np.flatnonzero((np.bincount(roots)[roots] > 2) & ~np.isin(roots, optimal))
        flipped, flipped_roots = _gather(descendants, several), roots[several]
        for first, stop in _blocks(flipped_roots):
            flipped[first:stop] = _flip_new_edges(
                flipped[first:stop], flipped_roots[first:stop], positions, criterion)
        descendants[several] = flipped
    if flip or well_shaped or retriangulate:
        # every descendant as flipped or re-triangulated; well-shaped: every face (the
        # last round checked only the fresh ones); the input faces left as they are:
        # worst[0]
        lowest = float(criterion.cos_phi(descendants).min())
        worst = [lowest] if well_shaped else [worst[0], lowest]
    faces, groups = _place_descendants(mesh.faces, mesh.face_groups, descendants, roots)
    if widened:
        worst = [float(criterion.cos_phi(faces).min())]
    refined = replace(mesh, positions=positions, faces=faces, normals=normals,
                      attributes=attributes, face_groups=groups,
                      group_names=list(mesh.group_names),
                      tags=None if mesh.tags is None else dict(mesh.tags),
                      info=dict(mesh.info))
    return refined, worst


def _progress(best: float, stalled: int, lowest: float, theta: float) -> tuple[float, int]:
    """The highest round minimum of cos φ so far and the rounds since it last rose, after
    a round whose minimum is ``lowest``: risen only when the gap to Θ shrinks by
    :data:`~meshprep.refine.options.STALL_GAIN` (rounding jitter of broken data does not
    count)."""
    rose = theta - lowest < (1 - STALL_GAIN) * (theta - best)
    return max(best, lowest), 0 if rose else stalled + 1


def _widen(front: Front, split: np.ndarray, done: list[Front], untouched: np.ndarray,
           input_faces: np.ndarray, vertices: Vertices, criterion: Criterion,
           rounds: int, edge_count: int = 0) -> tuple[Front, np.ndarray, int]:
    """The round's marks with every wide face that is split at all split on all three
    edges (:func:`meshprep.refine.wide._split_wide`; well-shaped: closed under the
    longest-edge rule too), and the faces outside the front that share an edge so
    marked brought back into it (from ``done``, which it edits, and the ``untouched``
    input faces, (F,) bool, which it clears); ``edge_count``: the geometric edge ids
    of ``front.edges`` (well-shaped).

    Returns
    -------
    front : the front with the faces brought back appended (their ``wide`` measured)
    split : (A', 3) bool
    pulled : how many faces were brought back
    """
    pulled = 0
    while True:
        split, keys = _split_wide(split, front.faces, front.wide, vertices)
        if front.longest is not None:  # well-shaped: every face is in the front
            closed = _closure_of_edges(front.edges, edge_count, split, front.longest)
            if (closed == split).all():
                return front, split, pulled
            split = closed
            continue
        back, marks = [], []
        for index, part in enumerate(done):
            has = np.isin(_edge_keys(part.faces, vertices), keys)
            rows = has.any(axis=1)
            if rows.any():
                back.append(part.take(rows))
                marks.append(has[rows])
                done[index] = part.take(~rows)
        if rounds:  # (in the first round every input face is in the front)
            rest = np.flatnonzero(untouched)
            has = np.isin(_edge_keys(input_faces[rest], vertices), keys)
            rows = has.any(axis=1)
            if rows.any():
                rest = rest[rows]
                untouched[rest] = False
                back.append(Front(input_faces[rest], rest, np.zeros(len(rest), dtype=bool),
                                  None, np.zeros(len(rest), dtype=bool)))
                marks.append(has[rows])
        if not back:
            return front, split, pulled
        for part in back:
            part.wide = criterion.cos_phi(part.faces) < 0
            pulled += len(part.faces)
        front = Front.join([front, *back])
        split = np.concatenate([split, *marks])
