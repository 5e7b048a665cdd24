"""Θ-aware simplification: take triangles away where the mesh is finer than Θ and a distance
budget need, never letting a triangle fall below ``cos φ ≥ Θ``.

The method is a batched half-edge collapse ordered by Garland–Heckbert quadrics: a vertex
``u`` is removed by moving it onto a neighbour ``v`` (``u``'s faces then use ``v``; the two
faces on the edge vanish). No vertex is created or moved, so every kept vertex keeps its
position, UVs, colours, skin weights and morph targets exactly, and its normals in every
pose are the input's: Θ is checked on the new faces in every normal set the caller names
(mesh space, float32 as stored, each pose) with the refiner's check
(:meth:`meshprep.refine.Criterion.cos_phi`). The one exception: in mesh space only (no poses, no
tangents), where ``v``'s own normal fails Θ on the new faces, ``v`` may take the blend of
the ends' normals or of the normals around it, if that keeps Θ on all of ``v``'s faces (the
normal is part of the decision, as the quadric simplifiers blend theirs).

Which vertices may go (:func:`removable`): a vertex alone at its position (not on a seam
or hard edge, whose split copies share the position), inside a closed manifold fan (not on
a border, not on a non-manifold edge or vertex) of faces of one group. Seams, UV islands,
hard edges, borders and material boundaries therefore stay exactly as they are. A collapse
is rejected when it breaks the link condition (topology; a watertight mesh stays watertight),
when a new face is degenerate or turns by more than :data:`MAX_TURN_COS` from the face it
replaces, when a new face fails Θ, or when it could leave the distance budget.

Distance: each face carries a bound ``e`` on its two-sided distance to the input. For a
collapse, the old and new faces are projected along the old fan's average normal; where
both are graphs over the ring polygon, the vertical gap between a new face and an old face
under it, over their overlap (largest at ``u`` or where an old edge crosses one of the new
face's edges, :func:`_fan_distance`), bounds their distance both ways. A new face ``k``
gets the largest, over the old faces ``j`` under it, of ``e_j`` plus the gap over their
overlap, which the triangle inequality makes a true bound; a collapse is kept only if
every new face's is ``≤ E``. (Bounding each new face by the old faces under it, not by the
whole fan, left 14–26 % fewer faces on the bunny where the distance binds; adding to each
only the gap over its own overlap, not the new face's largest, 2–7 % fewer again.)

What ``e`` means: every point of the face is within ``e`` of the input, and every point ``x``
of the input is assigned to a face ``f`` with ``d(x, f) ≤ e_f``. A collapse keeps both: a
point of a new face ``k`` is within ``gap_kg`` (their gap over their overlap) of a point of
an old face ``g`` under it, so within ``e_g + gap_kg`` of the input; an input point
assigned to an old face ``g`` is within ``e_g`` of a point of ``g``, which is within
``gap_kg`` of a new face ``k`` over it (the new faces over ``g`` cover it), and is assigned
to ``k``. Bounds grow along chains of collapses, so with ``recertify`` the passes, where
they stop, re-base every ``e`` against the input (:func:`recertified`):
``max(min(e_f, c_f), r_f)``, ``c_f`` a certified bound on the distance from ``f`` to the input
(a true forward bound, as ``e_f`` is: the smaller of two still is) and ``r_f`` the largest
certified bound of the input pieces bounded against ``f`` (:mod:`meshprep.hausdorff`: the
pieces cover the input, so every input point gets a new assignment). Both halves of the
meaning hold again, so the passes go on under the same rule. A re-base whose largest bound
would exceed ``E`` is not taken (the result keeps its proof ``≤ E``).

Batches: each pass takes vertices no two of which are neighbours on the surface (by
position, so across seams too; each the cheapest among its neighbours, in
:data:`MIS_ROUNDS` rounds), checks each one's cheapest collapse (all its others only where
that fails), and applies together the valid ones of which no ``u`` is at or next to
another's ``v`` (:func:`_apart`): then no collapse changes another's fan, link, target or
normals, so all are checked and applied at once, vectorized. A pass reads only the faces
near its candidates (:func:`_near`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from types import ModuleType

import numpy as np

from meshprep import export, io, poses, shaders, skin
from meshprep.errors import MeshprepError, about
from meshprep.mesh import TANGENT_KEYS, Mesh, Scene, position_ids
from meshprep.normals import unit_length
from meshprep.pipeline import (
    BYTES_PER_FACE,
    RefineSettings,
    _as_stored,
    check_target,
    output_files,
    scene_refiner,
    shader_path,
    tag_scene,
)
from meshprep.refine import Criterion
from meshprep.refine.criterion import ArraySets, NormalSets

#: A new face may turn at most this far from the face it replaces (cos of 75°): no flips,
#: and no folds that shading would show.
MAX_TURN_COS = 0.25
#: A new face's smallest angle may be no smaller than 1°, or than that of the face it
#: replaces where that one is already thinner (no slivers made: they shade badly and cost
#: next to no faces to avoid, +0.3 % at most on the bunny).
MIN_ANGLE_SINE = math.sin(math.radians(1.0))
#: A new face whose doubled area is below this share of its longest side squared is
#: degenerate and rejected.
MIN_AREA_RATIO = 1e-6
#: The distance bound's allowance for float64 rounding, relative to the fan's size.
ROUNDING = 2.0**-40
#: Rounds of choosing independent vertices per pass (each adds local minima among the
#: candidates not next to one chosen).
MIS_ROUNDS = 3
#: Items per part where a batch's temporaries would be large (quadric gathers, fan bounds).
CHUNK = 1 << 13
#: The certified bound's tolerance when re-baselining (:func:`recertified`), a share of E.
CERTIFY_TOLERANCE = 0.05
#: Reasons a candidate collapse is rejected, as counted in the report.
REASONS = ("theta", "distance", "topology", "shape")


def removable(mesh: Mesh) -> np.ndarray:
    """(V,) bool: the vertices a collapse may remove (module docstring).

    A vertex qualifies when it is the only vertex at its position, every edge around it
    has exactly two faces, its faces form a single fan (as many faces as distinct
    neighbours, one cycle) and all have one face group.
    """
    faces, count = mesh.faces, mesh.vertex_count
    pids = position_ids(mesh.positions)
    ok = np.bincount(pids, minlength=count)[pids] == 1
    if not len(faces):
        return np.zeros(count, dtype=bool)
    # each edge around u twice, in opposite directions: (u -> w) once and (w -> u) once
    tails, heads = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    directed = tails * count + heads
    order = np.argsort(directed)
    directed = directed[order]  # sorted
    single = np.ones(len(directed) + 1, dtype=bool)  # per sorted key: it occurs once
    single[1:-1] = directed[1:] != directed[:-1]
    single = single[:-1] & single[1:]
    once = np.empty_like(single)
    once[order] = single
    back = heads * count + tails
    reverse = np.minimum(np.searchsorted(directed, back), len(directed) - 1)
    matched = directed[reverse] == back
    del back, directed
    paired = once & matched & single[reverse]
    bad = np.zeros(count, dtype=bool)
    bad[tails[~paired]] = True
    bad[heads[~paired]] = True
    ok &= ~bad
    ok &= _single_fan(faces, count, np.flatnonzero(matched), order[reverse[matched]])
    # as many distinct neighbouring positions as faces: the fan meets no position twice
    distinct = np.unique(tails * (count + 1) + pids[heads])
    ok &= np.bincount(distinct // (count + 1), minlength=count) == np.bincount(tails, minlength=count)
    groups = mesh.face_groups
    low = np.full(count, np.iinfo(np.int64).max)
    high = np.full(count, np.iinfo(np.int64).min)
    np.minimum.at(low, faces.ravel(), np.repeat(groups, 3))
    np.maximum.at(high, faces.ravel(), np.repeat(groups, 3))
    ok &= low == high  # one group; also False for vertices without faces
    return ok


def _single_fan(faces: np.ndarray, count: int, mine: np.ndarray, other: np.ndarray) -> np.ndarray:
    """(V,) bool: the faces around each vertex form one connected fan (joined through the
    edges at the vertex), found as connected components of the corners. ``mine``,
    ``other``: (H,) int64, half-edges (corner ids, u -> next) and the opposite half-edge
    (w -> u) of each, in the face across."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    # corner (f, k) of vertex u and u's corner in the face across edge (u, next): the
    # opposite half-edge's head corner, the next corner of `other`
    theirs = other - other % 3 + (other + 1) % 3
    graph = coo_matrix((np.ones(len(mine), dtype=np.int8), (mine, theirs)),
                       shape=(3 * len(faces),) * 2)
    _, labels = connected_components(graph, directed=False)
    span = int(labels.max(initial=0)) + 1
    fans = np.unique(faces.ravel().astype(np.int64) * span + labels) // span
    return np.bincount(fans, minlength=count) == 1


#: The most bytes a mesh's normals in every pose take as arrays in :func:`posed_sets`.
POSED_ARRAY_BYTES = 1 << 26


def simplify(mesh: Mesh, theta: float, max_distance: float, target_faces: int | None = None,
             posed: Sequence[np.ndarray | NormalSets] = (), blend_normals: bool = True,
             face_bounds: bool = False, recertify: int = 0
             ) -> tuple[Mesh, dict]:
    """Remove vertices of ``mesh`` while every face keeps ``cos φ ≥ theta`` and the surface
    stays within ``max_distance`` of the input (module docstring).

    Parameters
    ----------
    mesh : every face should already meet Θ (faces that do not are kept as they are)
    theta : Θ in [-1, 1]
    max_distance : E, the two-sided distance budget, absolute, finite, ≥ 0
    target_faces : stop once at most this many faces are left (None: as few as possible)
    posed : (V, 3) float64 normal sets Θ must hold in too, or sets of them
        (:class:`~meshprep.refine.criterion.NormalSets`, :func:`posed_sets`): the mesh's
        normals in each pose (posed from the data and as stored), checked
        as a tag reads posed normals (their float32 and unit forms near Θ, less the float32
        normalizations' spread: :func:`meshprep.refine.criterion._as_read`). The mesh's own
        normals are checked as stored and at unit length
    blend_normals : where a collapse fails Θ with ``v``'s normal, try ``v`` with the
        normalized sum of both ends' normals, then of the normals around it (the first
        that keeps Θ on every face at ``v``). Only without ``posed`` (mesh space
        only: a posed normal would change too), without tangents, and for a ``v`` alone
        at its position
    face_bounds : also report each output face's bound ``e`` (module docstring)
    recertify : where the passes stop, up to this many times: re-baseline every face's ``e``
        against ``mesh`` with the certified bound (:func:`recertified`) and go on (costly:
        about a minute on spot's 3 k faces on a loaded 2-core machine, docs/simplify.md)

    Returns
    -------
    simplified : a new :class:`Mesh` with the kept vertices in their order (every attribute
        unchanged; normals too, except those blended), faces (F', 3) int64 and their face
        groups
    report : ``faces_in``, ``faces_out``, ``vertices_in``, ``vertices_out``, ``removable``
        (vertices a collapse may remove, :func:`removable`), ``passes``,
        ``distance_bound`` (the proven bound on the two-sided distance to the input),
        ``rejected`` (candidate collapses rejected, per reason of :data:`REASONS`),
        ``blocked`` (removable vertices left, by the reason keeping each: ``theta``, no
        collapse keeping the shape keeps Θ; ``distance``, the cheapest that keeps Θ
        leaves E; or neither), ``binds`` (``"faces"``: the
        target; ``"theta"`` or ``"distance"``: what kept more vertices; ``"topology"``:
        neither), ``seconds``; with ``face_bounds``, ``face_bounds`` (F',) float64: per
        output face its bound ``e`` (``distance_bound`` is the largest)
    """
    if not np.isfinite(max_distance) or max_distance < 0:
        raise MeshprepError(f"the distance budget must be a finite number ≥ 0, not {max_distance!r}")
    start = time.perf_counter()
    normals = mesh.normals.copy()
    sets = [normals, unit_length(normals)]
    arrays = [normals for normals in posed if isinstance(normals, np.ndarray)]
    posed_sets = [*([ArraySets(arrays, as_read=True)] if arrays else []),
                  *(sets for sets in posed if not isinstance(sets, np.ndarray))]
    positions, count = mesh.positions, mesh.vertex_count
    faces, groups = mesh.faces.copy(), mesh.face_groups.copy()
    error = np.zeros(len(faces))
    pid = position_ids(positions)
    quadric = _quadrics(positions, faces, pid)
    alive = removable(mesh)
    movable = int(alive.sum())
    # a normal may be blended where nothing else depends on it: mesh space only, no
    # tangents, one vertex at the position (not a seam, whose copies share their normal)
    free = None
    if blend_normals and not len(posed) and not any(k in TANGENT_KEYS for k in mesh.attributes):
        free = np.bincount(pid)[pid] == 1
    blends = 0
    stuck = np.zeros(count, dtype=bool)
    removed = np.zeros(count, dtype=bool)
    blocked = np.zeros((count, 2), dtype=bool)  # (theta only, distance only) per stuck vertex
    rejected = dict.fromkeys(REASONS, 0)
    cap = 0 if target_faces is None else target_faces
    passes = rounds = 0
    while True:
        before = len(faces)
        faces, groups, error, passes, blends = _passes(
            positions, faces, groups, error, pid, quadric, alive, stuck, removed, blocked,
            rejected, sets, posed_sets, normals, theta, max_distance, cap, free, passes, blends)
        if rounds >= recertify or len(faces) <= cap or (rounds and len(faces) == before):
            break
        rebased = recertified(positions, faces, mesh.faces, error, CERTIFY_TOLERANCE * max_distance)
        if rebased.max(initial=0.0) > max_distance:  # looser than E somewhere: keep the proof
            break
        rounds += 1
        error = rebased
        stuck &= ~blocked[:, 1]  # the vertices the distance kept may go now
    keep = np.flatnonzero(~removed)
    remap = np.full(count, -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    simplified = Mesh(positions=positions[keep], faces=remap[faces], normals=normals[keep],
                      attributes={k: a[keep] for k, a in mesh.attributes.items()},
                      face_groups=groups, group_names=list(mesh.group_names), name=mesh.name,
                      info=dict(mesh.info))
    left = alive & stuck
    blocked_by = {"theta": int((blocked[left, 0]).sum()), "distance": int((blocked[left, 1]).sum())}
    if target_faces is not None and len(faces) <= target_faces:
        binds = "faces"
    elif blocked_by["theta"] or blocked_by["distance"]:
        binds = "theta" if blocked_by["theta"] > blocked_by["distance"] else "distance"
    else:
        binds = "topology"
    extra = {"face_bounds": error} if face_bounds else {}
    return simplified, {
        **extra, "faces_in": mesh.face_count, "faces_out": len(faces),
        "vertices_in": count, "vertices_out": len(keep), "removable": movable,
        "normals_blended": blends, "passes": passes, "recertified": rounds,
        "distance_bound": float(error.max(initial=0.0)),
        "rejected": rejected, "blocked": blocked_by, "binds": binds,
        "seconds": time.perf_counter() - start,
    }


def _passes(positions, faces, groups, error, pid, quadric, alive, stuck, removed, blocked,
            rejected, sets, posed_sets, normals, theta, max_distance, cap, free, passes,
            blends):
    """Passes (:func:`_pass`, each applied) until no vertex is a candidate or ``cap`` faces
    are left; ``alive``, ``stuck``, ``removed``, ``blocked``, ``rejected``, ``normals`` and
    ``sets[1]`` are updated in place. Returns the faces, groups, bounds, passes and blends."""
    count = len(positions)
    while len(faces) > cap:
        candidates = alive & ~stuck
        near = _near(faces, pid, candidates)
        chosen = _pass(positions, faces[near], error[near], pid, quadric, candidates,
                       Criterion(sets, theta, True, posed_sets), max_distance,
                       len(faces) - cap, rejected, free)
        if chosen is None:
            break
        passes += 1
        u, v, bounds, normal, failed, why = chosen
        changed = ~np.isnan(normal[:, 0])
        if changed.any():  # v takes the blended normal: in the mesh and in its unit form
            normals[v[changed]] = normal[changed]
            sets[1][v[changed]] = unit_length(normal[changed])
            blends += int(changed.sum())
        stuck[failed] = True
        blocked[failed] = why
        if not len(u):
            continue
        faces, groups, error = _collapse(faces, groups, error, u, v, bounds, count)
        quadric[pid[v]] += quadric[pid[u]]
        alive[u] = False
        removed[u] = True
        touched = np.zeros(count, dtype=bool)
        touched[v] = True
        dirty = np.zeros(count, dtype=bool)
        dirty[faces[touched[faces].any(axis=1)].ravel()] = True  # their fans changed
        stuck &= ~dirty
    return faces, groups, error, passes, blends


def recertified(positions: np.ndarray, faces: np.ndarray, input_faces: np.ndarray,
                bounds: np.ndarray, tolerance: float) -> np.ndarray:
    """(F,) float64: each face's bound ``e`` re-based against the input (module docstring):
    ``max(min(bounds, h(f → input)), the bounds of the input pieces assigned to f)``, both
    certified (:func:`meshprep.hausdorff.directed`, to ``tolerance``).

    Parameters
    ----------
    positions : (V, 3) float64, shared by both meshes
    faces, input_faces : (F, 3), (FI, 3) int64, the current faces and the input's
    bounds : (F,) float64, the current faces' bounds
    """
    from meshprep import hausdorff as certified

    there = certified.directed(positions, faces, positions, input_faces, tolerance)
    back = certified.directed(positions, input_faces, positions, faces, tolerance)
    out = np.minimum(bounds, there.face_bound)
    np.maximum.at(out, back.piece_target, back.piece_bound)
    return out


def _near(faces: np.ndarray, pid: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """(F,) bool: the faces at a position in the closed 1-ring of a candidate's. A pass
    needs no other: the fans, links and rings it reads are those of candidates and of
    their neighbours (faces (F, 3) int64, pid (V,) position ids, candidates (V,) bool)."""
    mark = np.zeros(int(pid.max(initial=-1)) + 1, dtype=bool)
    mark[pid[candidates]] = True
    at = mark[pid[faces]].any(axis=1)
    ring = np.zeros_like(mark)
    ring[pid[faces[at]]] = True
    return ring[pid[faces]].any(axis=1)


def _quadrics(positions: np.ndarray, faces: np.ndarray, pid: np.ndarray) -> np.ndarray:
    """(P, 4, 4) float64: per position, the area-weighted sum of its faces' plane quadrics."""
    cross = np.cross(positions[faces[:, 1]] - positions[faces[:, 0]],
                     positions[faces[:, 2]] - positions[faces[:, 0]])
    area = np.linalg.norm(cross, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(area[:, None] > 0, cross / area[:, None], 0.0)
    plane = np.concatenate([unit, -np.einsum("ij,ij->i", unit, positions[faces[:, 0]])[:, None]],
                           axis=1)
    out = np.zeros((int(pid.max(initial=-1)) + 1, 4, 4))
    for part in _chunks(len(faces)):  # (F, 4, 4) at once would be large
        outer = (0.5 * area[part])[:, None, None] * plane[part, :, None] * plane[part, None, :]
        for k in range(3):
            np.add.at(out, pid[faces[part, k]], outer)
    return out


def _fans(faces: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corners grouped by vertex: ``order`` (3F,) corner ids sorted by vertex, and per
    vertex ``starts`` and ``counts`` (V,) into it (corner ``c`` is face ``c // 3``, slot
    ``c % 3``)."""
    corner_vertex = faces.ravel()
    order = np.argsort(corner_vertex, kind="stable")
    counts = np.bincount(corner_vertex, minlength=count)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return order, starts, counts


class _Rings:
    """The 1-rings of a mesh's vertices, for repeated ring minima (:meth:`min`).

    ``order``, ``starts``, ``counts`` as :func:`_fans` returns them; ``columns`` the faces'
    three corner columns, contiguous (a gather per column is much faster than a row min).
    """

    def __init__(self, faces: np.ndarray, count: int):
        self.order, self.starts, self.counts = _fans(faces, count)
        self.columns = [np.ascontiguousarray(faces[:, k]) for k in range(3)]
        self.used = self.counts > 0
        self.face_of = self.order // 3
        self.used_starts = self.starts[self.used]

    def min(self, values: np.ndarray) -> np.ndarray:
        """(V,) the smallest of ``values`` (V,) over each vertex's closed 1-ring."""
        a, b, c = self.columns
        per_face = np.minimum(np.minimum(values[a], values[b]), values[c])
        out = values.copy()
        out[self.used] = np.minimum(out[self.used],
                                    np.minimum.reduceat(per_face[self.face_of], self.used_starts))
        return out


def _ranges(starts: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated ``arange(s, s + n)`` for each (s, n), and the owner of each entry."""
    owner = np.repeat(np.arange(len(lengths)), lengths)
    first = np.cumsum(lengths) - lengths
    return starts[owner] + np.arange(len(owner)) - first[owner], owner


def _pass(positions, faces, error, pid, quadric, candidates, criterion, max_distance,
          budget_faces, rejected, free):
    """One batch (module docstring): choose independent vertices to remove, check their
    collapses, pick each one's cheapest valid collapse and the picks that can be applied
    together. None when no vertex is a candidate.

    Returns ``(u, v, bounds, normal, failed, why)``: the collapses (u onto v), the new
    faces' bounds (``(u, a, e)``: the face that was ``(u, a, b)`` gets ``e``), v's new
    normal or NaN where it keeps its own, the candidates with no valid
    collapse and, per failed one, (Θ: no collapse keeping the shape kept Θ; distance:
    the cheapest keeping Θ was too far).
    """
    count = len(positions)
    rings = _Rings(faces, count)
    order, starts, counts = rings.order, rings.starts, rings.counts
    corner_u = faces.ravel()
    corner_v = faces[:, [1, 2, 0]].ravel()
    cost = np.full(len(corner_u), np.inf)
    open_ = np.flatnonzero(candidates[corner_u])
    for part in _chunks(len(open_)):  # in parts: (n, 4, 4) gathers are large
        some = open_[part]
        head = np.concatenate([positions[corner_v[some]], np.ones((len(some), 1))], axis=1)
        cost[some] = np.einsum("ci,cij,cj->c", head,
                               quadric[pid[corner_u[some]]] + quadric[pid[corner_v[some]]], head)
    used = counts > 0
    best = np.full(count, np.inf)
    best[used] = np.minimum.reduceat(cost[order], starts[used])
    live = np.isfinite(best)
    if not live.any():
        return None
    # independent vertices on the surface (positions, so also across seams): local minima
    # of the cost among their 1-rings, then local minima of the rest not next to one chosen
    places = int(pid.max(initial=-1)) + 1
    identity = places == count and bool((pid == np.arange(count)).all())
    around = rings if identity else _Rings(pid[faces], places)  # no shared positions: the same
    live_ids = np.flatnonzero(live)  # each alone at its position (removable)
    rank = np.full(places, float(places))
    rank[pid[live_ids[np.lexsort((live_ids, best[live_ids]))]]] = np.arange(len(live_ids))
    open_places = np.zeros(places, dtype=bool)
    open_places[pid[live_ids]] = True
    picked = np.zeros(places, dtype=bool)
    for _ in range(MIS_ROUNDS):
        picked |= open_places & (around.min(rank) == rank)
        open_places &= around.min(np.where(picked, 0.0, 1.0)) != 0
        rank = np.where(open_places, rank, float(places))
        if not open_places.any():
            break
    picked = live & picked[pid]
    chosen = np.flatnonzero(picked)
    chosen = chosen[np.argsort(best[chosen], kind="stable")]
    # candidates: each half-edge u -> v of a chosen u; pairs: each candidate with each face of u
    cand_corner, cand_owner = _ranges(starts[chosen], counts[chosen])
    cand_corner = order[cand_corner]
    u, v = corner_u[cand_corner], corner_v[cand_corner]
    # the link check probes the edges at the candidates' targets only
    target = np.zeros(count, dtype=bool)
    target[pid[v]] = True
    at_target = target[pid[corner_u]] | target[pid[corner_v]]
    ends_u, ends_v = pid[corner_u[at_target]], pid[corner_v[at_target]]
    edges = np.sort(np.minimum(ends_u, ends_v) * (count + 1) + np.maximum(ends_u, ends_v))
    check = partial(_check, positions, faces, pid, rings, edges, criterion, criterion.theta)
    # each u's cheapest candidate first; all the others only where it fails
    topology_ok = np.ones(len(u), dtype=bool)
    shape_ok = np.zeros(len(u), dtype=bool)  # False too where not checked
    theta_ok = np.zeros(len(u), dtype=bool)
    first = _cheapest(cost[cand_corner], cand_owner)
    topology_ok[first], shape_ok[first], theta_ok[first] = check(u[first], v[first])
    done = np.zeros(len(chosen), dtype=bool)
    done[cand_owner[first[shape_ok[first] & theta_ok[first]]]] = True
    rest = np.flatnonzero(~done[cand_owner])
    rest = rest[~np.isin(rest, first)]
    topology_ok[rest], shape_ok[rest], theta_ok[rest] = check(u[rest], v[rest])
    checked = np.concatenate([first, rest])
    rejected["topology"] += int((~topology_ok[checked]).sum())
    rejected["shape"] += int((topology_ok & ~shape_ok)[checked].sum())
    rejected["theta"] += int((shape_ok & ~theta_ok).sum())
    owner_starts = np.cumsum(counts[chosen]) - counts[chosen]  # candidates grouped by owner
    # each chosen u's cheapest candidate meeting all but the distance, then its distance
    pick = _cheapest(np.where(shape_ok & theta_ok, cost[cand_corner], np.inf), cand_owner)
    blended = np.full((len(pick), 3), np.nan)  # v keeps its normal
    if free is not None:  # the owners left: v's normal may be blended instead
        left = np.ones(len(chosen), dtype=bool)
        left[cand_owner[pick]] = False
        again = _cheapest(np.where(shape_ok & left[cand_owner] & free[v], cost[cand_corner], np.inf),
                          cand_owner)
        normal, passing = _blend(criterion.normal_sets, criterion.theta, faces, order, starts,
                                 counts, u[again], v[again])
        pick = np.concatenate([pick, again[passing]])
        blended = np.concatenate([blended, normal[passing]])
        rejected["theta"] -= int(passing.sum())
    by_cost = np.argsort(cand_owner[pick], kind="stable")  # owners come cheapest first
    pick, blended = pick[by_cost], blended[by_cost]
    if free is not None:  # two new normals must not meet in a face: each was checked alone
        rank_v = np.full(places, np.inf)
        mixed = np.flatnonzero(~np.isnan(blended[:, 0]))
        np.minimum.at(rank_v, pid[v[pick[mixed]]], mixed)  # (two u may share a v)
        clash = around.min(rank_v)[pid[v[pick[mixed]]]] < mixed
        alone = np.ones(len(pick), dtype=bool)
        alone[mixed[clash]] = False
        pick, blended = pick[alone], blended[alone]
    at, owner = _ranges(starts[u[pick]], counts[u[pick]])  # the fan of each picked u
    fan_corner = order[at]
    fan_face = faces[fan_corner // 3]
    stay = (fan_face != v[pick][owner][:, None]).all(axis=1)
    slots = np.arange(counts[u[pick]].max(initial=1))
    rows = (np.cumsum(counts[u[pick]]) - counts[u[pick]])[:, None] + slots
    inside = slots < counts[u[pick]][:, None]
    rows = np.where(inside, rows, 0)
    rotated = np.take_along_axis(fan_face[rows], ((fan_corner % 3)[rows][..., None] + np.arange(3)) % 3,
                                 axis=2)
    fan_error = np.where(inside, error[fan_corner // 3][rows], -np.inf)  # (P, K) old faces' e
    new = inside & stay[rows]
    face_bound = np.full(inside.shape, -np.inf)  # (P, K): each new face's e
    valence = counts[u[pick]]
    with np.errstate(divide="ignore", invalid="ignore"):  # degenerate projections: inf
        for size in np.unique(valence):  # fans of one valence together: (n, K, K) unpadded
            members = np.flatnonzero(valence == size)
            for part in _chunks(len(members)):
                at = members[part]
                gap, overlap = _fan_distance(positions, rotated[at, :size], inside[at, :size],
                                             new[at, :size], v[pick[at]])
                face_bound[at, :size] = np.where(new[at, :size], np.where(
                    overlap, fan_error[at, None, :size] + gap, -np.inf).max(axis=2), -np.inf)
    bound = face_bound.max(axis=1)
    near_enough = bound <= max_distance
    rejected["distance"] += int((~near_enough).sum())
    failed = np.ones(len(chosen), dtype=bool)
    failed[cand_owner[pick[near_enough]]] = False
    why = np.zeros((len(chosen), 2), dtype=bool)
    why[cand_owner[pick[~near_enough]], 1] = True  # its cheapest collapse keeping Θ
    why[:, 0] = np.logical_or.reduceat(shape_ok & ~theta_ok, owner_starts) & ~why[:, 1]
    kept = np.flatnonzero(near_enough)
    kept = kept[_apart(around, pid[u[pick[kept]]], pid[v[pick[kept]]])]
    kept = kept[:max(0, budget_faces) // 2 + (budget_faces % 2)]  # 2 faces per collapse
    # each new face (v, a, b) by its old one's (u, a): u's next corner a names it in u's fan
    new = new[kept]
    bounds = (np.repeat(u[pick[kept]], new.sum(axis=1)), rotated[kept][new][:, 1],
              face_bound[kept][new])
    return (u[pick[kept]], v[pick[kept]], bounds, blended[kept], chosen[failed],
            why[failed])


def _check(positions: np.ndarray, faces: np.ndarray, pid: np.ndarray, rings: _Rings,
           edges: np.ndarray, criterion: Criterion, theta: float, u: np.ndarray, v: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check the collapses ``u -> v`` ((C,) int64): (C,) bool each, the link condition
    (topology: ``u`` and ``v`` share exactly the two neighbours across the edge, and the
    edge has two faces), that and the shape of every new face (not degenerate, turned by
    at most :data:`MAX_TURN_COS`), and Θ on every new face (``criterion``). ``edges``:
    the sorted position-pair keys of the edges at every ``v``."""
    count = len(positions)
    fan = rings.counts[u]
    pair_at, pair_cand = _ranges(rings.starts[u], fan)
    pair_corner = rings.order[pair_at]
    old = faces[pair_corner // 3]
    slot = pair_corner % 3
    pv = v[pair_cand]
    on_edge = (old == pv[:, None]).any(axis=1)
    neighbour = old[np.arange(len(old)), (slot + 1) % 3]
    probe = (np.minimum(pid[pv], pid[neighbour]) * (count + 1)
             + np.maximum(pid[pv], pid[neighbour]))
    found = np.searchsorted(edges, probe)
    shared = (edges[np.minimum(found, len(edges) - 1)] == probe) & (neighbour != pv)
    group_starts = np.cumsum(fan) - fan
    topology_ok = ((np.add.reduceat(shared.astype(np.int64), group_starts) == 2)
                   & (np.add.reduceat(on_edge.astype(np.int64), group_starts) == 2) & (fan >= 4))
    # shape and Θ on the faces that stay, (u, a, b) becoming (v, a, b)
    stay = np.flatnonzero(~on_edge)
    pa = positions[old[stay, (slot[stay] + 1) % 3]]
    pb = positions[old[stay, (slot[stay] + 2) % 3]]
    pu, pvv = positions[old[stay, slot[stay]]], positions[pv[stay]]
    old_normal = np.cross(pa - pu, pb - pu)
    to_a, to_b = pa - pvv, pb - pvv
    new_normal = np.cross(to_a, to_b)
    new_size = np.sqrt(np.einsum("ij,ij->i", new_normal, new_normal))
    opposite = pb - pa
    longest_squared = np.maximum(np.maximum(np.einsum("ij,ij->i", to_a, to_a),
                                            np.einsum("ij,ij->i", to_b, to_b)),
                                 np.einsum("ij,ij->i", opposite, opposite))
    turn = np.einsum("ij,ij->i", old_normal, new_normal)
    shape_ok = np.ones(len(old), dtype=bool)
    old_size = np.sqrt(np.einsum("ij,ij->i", old_normal, old_normal))
    thin = _sine_squared(new_size, to_a, to_b, opposite) < np.minimum(
        MIN_ANGLE_SINE**2, _sine_squared(old_size, pa - pu, pb - pu, opposite))
    shape_ok[stay] = ((new_size > MIN_AREA_RATIO * longest_squared) & ~thin
                      & (turn >= MAX_TURN_COS * new_size * old_size))
    new = old[stay]
    new[np.arange(len(new)), slot[stay]] = pv[stay]
    theta_ok = np.ones(len(old), dtype=bool)
    theta_ok[stay] = criterion.cos_phi(new, decisions=True) >= theta
    shape_ok = np.logical_and.reduceat(shape_ok, group_starts) & topology_ok
    theta_ok = np.logical_and.reduceat(theta_ok, group_starts)
    return topology_ok, shape_ok, theta_ok


def _sine_squared(size: np.ndarray, p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(N,) sin² of each triangle's smallest angle, from twice its area ``size`` (N,) and its
    sides ``p``, ``q``, ``r`` (N, 3): the angle opposite the shortest side, between the other
    two (``size`` = their lengths' product times its sine)."""
    squared = np.sort(np.stack([np.einsum("ij,ij->i", side, side) for side in (p, q, r)], axis=1),
                      axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nan_to_num(size**2 / (squared[:, 1] * squared[:, 2]))


def _apart(around: _Rings, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(C,) bool: which of the checked collapses ``u -> v`` (positions, (C,) int64, cheapest
    first, the ``u`` 1-ring independent) to apply together: a set in which no ``u`` is at
    or next to another's ``v``, so that no collapse changes another's fan, link, target
    or normals and each stays as checked. Chosen in :data:`MIS_ROUNDS` rounds of the
    collapses cheaper than every other left that they conflict with."""
    rank = np.arange(len(u), dtype=float)
    kept = np.zeros(len(u), dtype=bool)
    left = np.ones(len(u), dtype=bool)
    for _ in range(MIS_ROUNDS):
        at_u = np.full(len(around.counts), np.inf)
        at_u[u[left]] = rank[left]
        at_v = np.full(len(around.counts), np.inf)
        np.minimum.at(at_v, v[left], rank[left])
        new = left & (around.min(at_u)[v] == rank) & (around.min(at_v)[u] == rank)
        kept |= new
        at_u[:] = np.inf
        at_u[u[kept]] = 0.0
        at_v[:] = np.inf
        at_v[v[kept]] = 0.0
        left &= ~kept & np.isinf(around.min(at_u)[v]) & np.isinf(around.min(at_v)[u])
        if not left.any():
            break
    return kept


def _chunks(count: int) -> list[slice]:
    """Slices of at most :data:`CHUNK` covering ``range(count)``: the per-item temporaries
    of a large batch then stay bounded."""
    return [slice(start, start + CHUNK) for start in range(0, count, CHUNK)]


def _cheapest(key: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """Per owner (candidates grouped by owner), the candidate of least finite ``key``."""
    pick = np.lexsort((key, owner))
    pick = pick[np.flatnonzero(np.diff(np.concatenate([[-1], owner[pick]])))]
    return pick[np.isfinite(key[pick])]


def _blend(sets: list[np.ndarray], theta: float, faces: np.ndarray, order: np.ndarray,
           starts: np.ndarray, counts: np.ndarray, u: np.ndarray, v: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """For collapses ``u -> v`` (C,) whose new faces fail Θ with ``v``'s normal: the first of
    the normalized sum of both ends' normals and the normalized sum of the normals around
    ``v`` after the collapse with which every face at ``v`` meets Θ.

    Returns (C, 3) float64 normals and (C,) bool, whether one does.
    """
    normals = sets[0]
    count = len(normals)
    # every face at v after the collapse: u's and v's faces, without the two on the edge
    at, owner = _ranges(np.concatenate([starts[u], starts[v]]),
                        np.concatenate([counts[u], counts[v]]))
    owner %= len(u)
    ring = faces[order[at] // 3]
    ring = np.where(ring == u[owner][:, None], v[owner][:, None], ring)
    stays = (ring == v[owner][:, None]).sum(axis=1) == 1  # the edge's faces fold away
    ring, owner = ring[stays], owner[stays]
    around = np.zeros((len(u), 3))
    np.add.at(around, owner, normals[ring].sum(axis=1))
    local = np.where(ring == v[owner][:, None], count + owner[:, None], ring)
    found = np.zeros(len(u), dtype=bool)
    chosen = np.zeros((len(u), 3))
    for option in (unit_length(normals[u] + normals[v]), unit_length(around)):
        extended = np.concatenate([normals, option])
        lowest = np.ones(len(u))
        np.minimum.at(lowest, owner,
                      Criterion([extended, unit_length(extended)], theta, True).cos_phi(local))
        new = ~found & (lowest >= theta)
        chosen[new], found = option[new], found | new
    return chosen, found


def _fan_distance(positions: np.ndarray, corners: np.ndarray, inside: np.ndarray,
                  stay: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per new face of collapses u -> v and old face under it, a bound on their vertical gap
    where they overlap, and which old faces lie under each new one; ``inf`` where none is
    proven.

    Both fans are projected along the old fan's area-weighted normal. When every triangle
    of both projects with positive area and the old fan winds once around ``u``, both are
    graphs over the same polygon (the ring), so each point of one lies straight above or
    below a point of the other: the vertical gap bounds the distance both ways. The gap
    is linear on each cell of the two triangulations' overlay (a new face ``k`` and an old
    face ``j`` overlap in one convex cell), so over the cell it is largest at one of the
    cell's vertices: a ring vertex or ``v`` (gap 0), ``u`` if it projects into ``k`` (it is
    every old face's corner), or where one of ``j``'s two spokes (u, a) crosses one of
    ``k``'s edges from ``v``. So a point of new face ``k`` is within ``gap[k, j]`` of a
    point of an old face ``j`` under it, and a point of old face ``j`` within ``gap[k, j]``
    of a point of a new face ``k`` over it. (Per pair, not the largest over the new face: a
    collapse adds to each old face's bound only the gap over that face, so bounds grow
    less along chains of collapses.)

    Parameters
    ----------
    positions : (V, 3) float64
    corners : (M, K, 3) int64, each fan's old triangles (padded), corner 0 being ``u``
    inside : (M, K) bool, which triangles exist
    stay : (M, K) bool, those not on the edge (they become (v, a, b), new face k)
    target : (M,) int64, ``v``

    Returns
    -------
    gap : (M, K, K) float64, ``[m, k, j]`` per new face ``k`` and old face ``j`` (meaningless
        where they do not overlap), rounding included
    overlap : (M, K, K) bool, ``[m, k, j]``: the projections of new face ``k`` and old face
        ``j`` share more than a boundary (up to rounding, which ``gap`` allows for: a
        missed overlap is within rounding of one found)
    """
    old = positions[corners]
    u = old[:, 0, 0]
    sides = np.cross(old[:, :, 1] - old[:, :, 0], old[:, :, 2] - old[:, :, 0])
    up = unit_length(np.where(inside[..., None], sides, 0.0).sum(axis=1))
    first = unit_length(np.cross(up, np.where(np.abs(up[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])))
    frame = np.stack([first, np.cross(up, first), up], axis=1)  # (M, 3, 3) rows: x, y, height
    count, slots = inside.shape
    local = np.matmul((old - u[:, None, None]).reshape(count, -1, 3),
                      frame.transpose(0, 2, 1)).reshape(old.shape)  # u at the origin
    flat_v = np.einsum("mij,mj->mi", frame, positions[target] - u)
    a, b = local[:, :, 1], local[:, :, 2]
    old_area = _cross2(a, b)
    new_area = _cross2(a - flat_v[:, None], b - flat_v[:, None])
    winding = np.where(inside, np.arctan2(old_area, np.einsum("mki,mki->mk", a[..., :2], b[..., :2])),
                       0.0).sum(axis=1)
    graphs = (np.all(~inside | (old_area > 0), axis=1) & np.all(~stay | (new_area > 0), axis=1)
              & (np.abs(winding - 2 * np.pi) < 1e-6))
    # u (the origin) in the new triangle (v, a, b) it projects into
    weight_v = old_area / new_area
    weight_a = _cross2(-flat_v[:, None], b - flat_v[:, None]) / new_area
    weight_b = 1 - weight_v - weight_a
    within = stay & (np.minimum(np.minimum(weight_v, weight_a), weight_b) >= -1e-9)
    height = weight_v * flat_v[:, None, 2] + weight_a * a[..., 2] + weight_b * b[..., 2]
    # u is a corner of every old face: its gap (its own height is 0) counts for all of them
    gap = np.repeat(np.where(within, np.abs(height), 0.0)[:, :, None], slots, axis=2)
    graphs &= within.any(axis=1)
    # old edges s·a_j (from u: every spoke is some old face's a) against new face k's edges
    # v + t·(a_k - v) and v + t·(b_k - v)
    ax, ay, az = (np.ascontiguousarray(a[..., i]) for i in range(3))  # (M, J) each
    vx, vy, vz = (flat_v[:, i, None] for i in range(3))
    crosses = np.zeros((count, slots, slots), dtype=bool)  # (M, J, K)
    on_spoke = np.zeros((count, slots, slots))  # (M, J, K): the largest gap where spoke j crosses k
    spoke = corners[:, :, 1]  # (M, J): the spokes' ends
    for corner, end in ((a, spoke), (b, corners[:, :, 2])):
        lx, ly, lz = (corner[..., i] - flat_v[:, i, None] for i in range(3))  # (M, K) edge from v
        det = ax[:, :, None] * ly[:, None, :] - ay[:, :, None] * lx[:, None, :]
        s_old = (vx * ly - vy * lx)[:, None, :] / det
        t_new = (vx * ay - vy * ax)[:, :, None] / det
        crossing = ((s_old >= 0) & (s_old <= 1) & (t_new >= 0) & (t_new <= 1)
                    & inside[:, :, None] & stay[:, None, :])
        height = np.abs(s_old * az[:, :, None] - vz[:, :, None] - t_new * lz[:, None, :])
        on_spoke = np.maximum(on_spoke, np.where(crossing, height, 0.0))
        # (a spoke meeting the edge only at an end they share, v or a ring vertex, stays
        # outside the face)
        crosses |= crossing & (spoke[:, :, None] != end[:, None, :]) & (spoke != target[:, None])[..., None]
    # Old face j is the ring polygon's part in the sector between its spokes to a_j and
    # b_j (the spoke of the face after it), so a new face overlaps it when it is the face
    # on the same ring side, holds u, or is crossed by one of those spokes (a spoke enters
    # it through an edge from v); the crossings on those spokes are their cell's vertices
    after = np.argmax((corners[:, :, None, 2] == corners[:, None, :, 1]) & inside[:, None, :], axis=2)
    crossed = crosses | np.take_along_axis(crosses, after[..., None], axis=1)  # spokes to a_j, b_j
    on_sides = np.maximum(on_spoke, np.take_along_axis(on_spoke, after[..., None], axis=1))
    gap = np.maximum(gap, on_sides.transpose(0, 2, 1))
    margin = ROUNDING * np.where(inside[..., None, None], np.abs(local), 0.0).max(axis=(1, 2, 3))
    gap = np.where(graphs[:, None, None], gap + margin[:, None, None], np.inf)
    overlap = (crossed.transpose(0, 2, 1) | within[:, :, None]
               | np.eye(slots, dtype=bool)) & stay[:, :, None] & inside[:, None, :]
    return gap, overlap


def _cross2(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The z component of the cross product of the first two components of ``p`` and ``q``."""
    return p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]


def _collapse(faces: np.ndarray, groups: np.ndarray, error: np.ndarray, u: np.ndarray,
              v: np.ndarray, bounds: tuple[np.ndarray, np.ndarray, np.ndarray], count: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Apply independent collapses ``u -> v``: ``u``'s faces use ``v``, each taking its
    bound from ``bounds`` ((N,) each: ``u``, the corner ``a`` after ``u`` in the face, its
    new ``e``), and the two on the edge are dropped."""
    target = np.full(count, -1, dtype=np.int64)
    target[u] = v
    moved = target[faces]  # (F, 3): where a corner's vertex goes, -1 if it stays
    rows = np.flatnonzero((moved >= 0).any(axis=1))  # one u per face: the u are apart
    slot = np.argmax(moved[rows] >= 0, axis=1)
    key = faces[rows, slot] * count + faces[rows, (slot + 1) % 3]
    known = bounds[0] * count + bounds[1]
    order = np.argsort(known)
    at = np.minimum(np.searchsorted(known[order], key), max(len(known) - 1, 0))
    error = error.copy()
    # the two faces on the edge have no bound: they are dropped below
    error[rows] = np.where(known[order][at] == key, bounds[2][order][at], np.inf) if len(known) else np.inf
    faces = np.where(moved >= 0, moved, faces)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    return faces[keep], groups[keep], error[keep]


#: pymeshlab measures distances in float32: a measured distance is within this share of
#: the meshes' size (their largest absolute coordinate) of the exact one.
MEASURE_ROUNDING = 2.0**-21
#: Sample points per face (at least :data:`MIN_SAMPLES` in all) of each side of the
#: measured Hausdorff distance (pymeshlab's ``get_hausdorff_distance``).
SAMPLES_PER_FACE = 4
MIN_SAMPLES = 100_000


def measuring() -> ModuleType:
    """pymeshlab, which measures the distance of every simplified mesh to its input (the
    ``[meshlab]`` extra); a one-line :class:`MeshprepError` naming it where it is missing."""
    try:
        import pymeshlab
    except ImportError:
        raise MeshprepError("simplify measures the distance to the input with pymeshlab: "
                            "pip install 'meshprep[meshlab]'") from None
    return pymeshlab


def hausdorff(a: Mesh, b: Mesh, samples: int | None = None) -> float:
    """The two-sided Hausdorff distance between the surfaces of ``a`` and ``b``, measured:
    the largest distance from the vertices, edge samples and face samples of each to the
    other surface (pymeshlab's ``get_hausdorff_distance``, exact point-to-surface
    distances of ``samples`` points per side; default :data:`SAMPLES_PER_FACE` per face).
    A lower estimate of the true distance; :func:`simplify`'s ``distance_bound`` is an
    upper one.

    pymeshlab measures in float32 and crashes the process on a surface whose area is 0
    there: both meshes are handed to it moved to their joint centre and scaled by a power of
    two to unit size (the same distances, scaled back exactly), and a surface without area
    (every face a point or a segment) is measured here instead (:func:`_sampled_distance`).
    """
    if not len(a.faces) or not len(b.faces):
        return 0.0 if len(a.faces) == len(b.faces) else math.inf
    both = np.concatenate([a.positions[a.faces].reshape(-1, 3), b.positions[b.faces].reshape(-1, 3)])
    centre = (both.min(axis=0) + both.max(axis=0)) / 2
    size = float(np.abs(both - centre).max())
    scale = 2.0 ** math.ceil(math.log2(size)) if size > 0 else 1.0
    frames = [((mesh.positions - centre) / scale, mesh.faces) for mesh in (a, b)]
    if min(_area32(*frame) for frame in frames) <= AREA_FLOOR:
        return scale * max(_sampled_distance(*frames[i], *frames[1 - i]) for i in (0, 1))
    pymeshlab = measuring()
    meshes = pymeshlab.MeshSet()
    for positions, faces in frames:
        meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=positions, face_matrix=faces))
    count = samples or max(MIN_SAMPLES, SAMPLES_PER_FACE * max(len(a.faces), len(b.faces)))
    far = pymeshlab.PercentageValue(100)  # the whole diagonal: no distance is left out
    return scale * max(float(meshes.get_hausdorff_distance(
        sampledmesh=i, targetmesh=1 - i, samplevert=True, sampleedge=True, sampleface=True,
        samplenum=count, maxdist=far)["max"]) for i in (0, 1))


#: A surface of unit size whose float32 area is at most this has none for pymeshlab's
#: sampling (its area-weighted choice of faces divides by it).
AREA_FLOOR = 1e-20


def _area32(positions: np.ndarray, faces: np.ndarray) -> float:
    """The total area of the faces (F, 3) over ``positions`` (V, 3) in float32, as pymeshlab
    computes it."""
    corners = positions.astype(np.float32)[faces]
    return float(np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                                axis=1).sum(dtype=np.float64) / 2)


def _sampled_distance(positions: np.ndarray, faces: np.ndarray, other_positions: np.ndarray,
                      other_faces: np.ndarray) -> float:
    """The largest distance from the vertices, edge midpoints and centroids of one mesh's
    faces to the other's surface, exact (a lower estimate of ``h(A → B)``): each point
    against every triangle whose centroid could be nearer than the triangle of its nearest
    centroid (within that distance plus the largest centroid-to-corner radius)."""
    from scipy.spatial import cKDTree

    from meshprep.hausdorff import point_triangle_distance

    corners = positions[faces]
    points = np.concatenate([corners.reshape(-1, 3), (corners + corners[:, [1, 2, 0]]).reshape(-1, 3) / 2,
                             corners.mean(axis=1)])
    triangles = other_positions[other_faces]
    centroids = triangles.mean(axis=1)
    radius = float(np.linalg.norm(triangles - centroids[:, None], axis=2).max())
    tree = cKDTree(centroids)
    _, nearest = tree.query(points)
    first = point_triangle_distance(points, triangles[nearest])
    reach = (first + radius) * (1 + 2.0**-20)  # (the tree's rounding is not the distance's)
    worst = 0.0
    for start in range(0, len(points), CHUNK):
        part = slice(start, start + CHUNK)
        found = tree.query_ball_point(points[part], reach[part])
        owner = np.repeat(np.arange(len(found)), [len(f) for f in found])
        near = np.concatenate([np.asarray(f, dtype=np.int64) for f in found] + [np.zeros(0, np.int64)])
        distance = first[part].copy()
        np.minimum.at(distance, owner, point_triangle_distance(points[part][owner], triangles[near]))
        worst = max(worst, float(distance.max(initial=0.0)))
    return worst


def distance_budget(value: float | str, meshes: Sequence[Mesh]) -> float:
    """E as a length: ``value`` itself, or ``"0.1%"`` of the bounding-box diagonal of all
    ``meshes`` together. A one-line :class:`MeshprepError` for a negative, NaN or infinite
    budget, or a malformed one."""
    relative = isinstance(value, str) and value.strip().endswith("%")
    try:
        number = float(value.strip()[:-1]) / 100 if relative else float(value)
    except ValueError as error:
        raise MeshprepError(f"the distance budget {value!r} is not a number or a percentage "
                            "like 0.1%") from error
    if not math.isfinite(number) or number <= 0:
        raise MeshprepError(f"the distance budget must be a positive finite number, not {value!r} "
                            "(with 0 nothing could move: use refine)")
    if not relative:
        return number
    points = np.concatenate([m.positions for m in meshes] or [np.zeros((1, 3))])
    return number * float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def uv_stretch(mesh: Mesh, key: str = "uv") -> float | None:
    """The UV stretch of ``mesh``: the 99th percentile over faces of ``max(r, 1/r)``, ``r``
    a face's UV area per unit of surface area relative to the whole mesh's (1: every face
    keeps the mesh's texel density). None without ``key`` or faces."""
    uv = mesh.attributes.get(key)
    if uv is None or not len(mesh.faces):
        return None
    corners = uv[mesh.faces]
    uv_area = np.abs(_cross2(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]))
    area = np.linalg.norm(np.cross(mesh.positions[mesh.faces[:, 1]] - mesh.positions[mesh.faces[:, 0]],
                                   mesh.positions[mesh.faces[:, 2]] - mesh.positions[mesh.faces[:, 0]]),
                          axis=1)
    used = (area > 0) & (uv_area > 0)
    if not used.any():
        return None
    ratio = (uv_area[used] / area[used]) / (uv_area[used].sum() / area[used].sum())
    return float(np.percentile(np.maximum(ratio, 1 / ratio), 99))


def simplify_file(source: str | Path, target: str | Path, settings: RefineSettings,
                  max_distance: float | str, target_faces: int | None = None,
                  ratio: float | None = None, force: bool = False,
                  unwritten: bool = False, keep_staged: bool = False) -> dict:
    """Simplify ``source`` to the fewest faces meeting ``settings.theta`` in every pose within
    ``max_distance`` (:func:`distance_budget`), tag it and write ``target`` atomically.

    Faces failing Θ are refined first (:func:`meshprep.pipeline.scene_refiner`, flat), then
    each mesh is simplified (:func:`simplify`, capped at its share of ``target_faces`` or
    ``ratio`` × the input's faces), its two-sided Hausdorff distance to the input measured
    (:func:`hausdorff`), and the scene tagged (:func:`meshprep.pipeline.tag_scene`, which
    checks Θ again as stored in every pose). Nothing is written when any step fails.

    Returns
    -------
    report : ``file``, ``output``, ``theta``, ``max_distance`` (E as a length),
        ``faces_in``, ``faces_out``, ``vertices_in``, ``vertices_out``, ``refined``
        (faces after refining, before simplifying), ``hausdorff`` (measured, largest over
        the meshes), ``distance_bound``, ``theta_achieved``, ``poses``, ``seconds``,
        ``outputs`` and ``meshes``: per mesh its :func:`simplify` report with ``name``,
        ``refined``, ``hausdorff``, ``uv_stretch_in`` and ``uv_stretch_out``. With
        ``unwritten`` nothing is written: ``report["files"]`` holds the files (path ->
        bytes) for the caller to write (:mod:`meshprep.lod` writes a chain at once); with
        ``keep_staged`` they are left as temporary files for the caller to
        :func:`~meshprep.io.commit` (``report["staged"]``), as a batch does once it has
        recorded them (:func:`meshprep.pipeline.refine_file`)
    """
    return simplify_levels(source, [(target, max_distance, None)], settings, target_faces,
                           ratio, force, unwritten, keep_staged)[0]


def simplify_levels(source: str | Path,
                    levels: Sequence[tuple[str | Path, float | str, float | None]],
                    settings: RefineSettings, target_faces: int | None = None,
                    ratio: float | None = None, force: bool = False,
                    unwritten: bool = False, keep_staged: bool = False) -> list[dict]:
    """:func:`simplify_file` of ``source`` for each of ``levels`` ``(target, max_distance,
    theta)`` (``theta`` None: ``settings.theta``), the input loaded once and refined once
    per Θ (and target format): each level's files and report are what :func:`simplify_file`
    alone gives it. Without ``unwritten`` all levels are written together, after all are
    made (with ``keep_staged``, staged: the last report's ``staged``, for the caller to
    :func:`~meshprep.io.commit`). A level's ``seconds`` is its own part: the first includes
    the load, a level with a new Θ its refinement, the last the writing.
    """
    source = Path(source)
    levels = [(Path(target), budget, settings.theta if theta is None else theta)
              for target, budget, theta in levels]
    try:
        return _simplify_levels(source, levels, settings, target_faces, ratio, force, unwritten,
                                keep_staged)
    except MeshprepError as error:
        raise about(source, error, *[target for target, _, _ in levels]) from error


#: Why simplify and plan's coarsening side refuse ``--poses animation``.
ANIMATION_REFUSED = ("simplify checks its collapses at the keyframes, not between them: use "
                     "--poses keyframes, or 'refine --poses animation' without simplifying")


def _simplify_levels(source: Path, levels: list[tuple[Path, float | str, float | str]],
                     settings: RefineSettings, target_faces: int | None, ratio: float | None,
                     force: bool, unwritten: bool, keep_staged: bool) -> list[dict]:
    started = time.perf_counter()
    check_settings(settings, [theta for _, _, theta in levels], ratio)
    formats = [check_target(target) for target, _, _ in levels]
    for target, _, _ in levels:
        io.check_targets(output_files(target, settings), force=force)  # before any work
    scene = io.load(source, normals=settings.normals)
    _check_codecs(scene, settings)
    budgets = [distance_budget(max_distance, scene.meshes) for _, max_distance, _ in levels]
    mesh_poses = poses.scene_poses(scene, settings.poses)
    cap = _face_cap(scene, target_faces, ratio)
    refinements: dict[tuple, list[Mesh]] = {}
    reports, written, laps = [], {}, []
    for (target, _, theta), target_format, budget in zip(levels, formats, budgets):
        level_settings = replace(settings, theta=theta)
        key = (theta, BYTES_PER_FACE[target_format])
        if key not in refinements:
            refinements[key], _ = scene_refiner(scene, level_settings, mesh_poses,
                                                BYTES_PER_FACE[target_format])(theta)
        snippet_path = shader_path(target, settings.shader) if settings.shader else None
        tagged, report = _simplified(scene, refinements[key], level_settings, budget, cap,
                                     mesh_poses, target_format)
        snippet = ({snippet_path: shaders.snippet(export.recommended(_loosest(tagged)),
                                                  settings.shader).encode()}
                   if snippet_path else {})
        files = io.encode(tagged, target, snippet)
        io.check_targets(files, force=force)
        report = {"file": str(source), "output": str(target), **report,
                  "outputs": dict.fromkeys(map(str, files))}  # (the SHA-256 of each, below)
        report["meshes"] = report.pop("meshes")  # (last, as the JSON always had it)
        if unwritten:
            report["files"] = files
            report["outputs"] = {str(path): digest for path, digest in io.digests(files).items()}
        written.update(files)
        reports.append(report)
        laps.append(time.perf_counter())
    if not unwritten:
        digests: dict[Path, str] = {}
        staged = io.stage(written, digests)  # the last step (its targets checked above)
        if keep_staged:
            reports[-1]["staged"] = staged
        else:
            io.commit(staged)
        laps[-1] = time.perf_counter()
        for report in reports:
            report["outputs"] = {path: digests[Path(path)] for path in report["outputs"]}
    for report, lap, before in zip(reports, laps, [started] + laps):
        report["seconds"] = lap - before
    return reports


def simplify_scene(scene: Scene, settings: RefineSettings, max_distance: float | str,
                   target_faces: int | None = None, ratio: float | None = None,
                   target_format: str = "glb") -> tuple[Scene, dict]:
    """What :func:`simplify_file` writes, in memory: ``scene`` refined to ``settings.theta``
    where it fails it, simplified within ``max_distance`` (:func:`distance_budget`; capped
    at ``target_faces`` or ``ratio`` × its faces) and tagged for ``target_format``.

    Returns the tagged scene and the report :func:`simplify_file` gives, without its file
    keys (``file``, ``output``, ``outputs``) and ``seconds``.
    """
    check_settings(settings, [settings.theta], ratio)
    _check_codecs(scene, settings)
    budget = distance_budget(max_distance, scene.meshes)
    mesh_poses = poses.scene_poses(scene, settings.poses)
    refined, _ = scene_refiner(scene, settings, mesh_poses,
                               BYTES_PER_FACE[target_format])(settings.theta)
    return _simplified(scene, refined, settings, budget, _face_cap(scene, target_faces, ratio),
                       mesh_poses, target_format)


def check_settings(settings: RefineSettings, thetas: Sequence[float | str],
                   ratio: float | None) -> None:
    """One line for what simplify cannot do, before any work: measure without pymeshlab
    (:func:`measuring`), or honour these settings (with ``thetas``, the Θ of each level,
    and ``ratio``)."""
    measuring()
    if any(theta == "auto" for theta in thetas) or settings.position != "flat":
        raise MeshprepError("simplify needs a number for Θ and flat positions")
    if settings.poses == "animation":
        raise MeshprepError(ANIMATION_REFUSED)
    if settings.compress not in (None, "none") or settings.normal_bits not in (None, 32):
        # its collapse checks measure float normals: an encoding would need them as stored
        raise MeshprepError("simplify writes float32 normals, uncompressed: --compress and "
                            "--normal-bits are not supported by simplify yet")
    if ratio is not None and not 0 < ratio <= 1:
        raise MeshprepError(f"the ratio must lie in (0, 1], not {ratio!r}")


def _check_codecs(scene: Scene, settings: RefineSettings) -> None:
    codecs = (scene.document or {}).get("codecs") if scene.format in ("gltf", "glb") else None
    if codecs and (settings.compress == "none" or settings.normal_bits == 32):
        raise MeshprepError(f"{scene.source}: simplify writes the input's own compression: "
                            "--compress none and --normal-bits 32 are not supported by simplify "
                            "yet for a compressed input")


def _face_cap(scene: Scene, target_faces: int | None, ratio: float | None) -> int | None:
    """The most faces the output may keep: ``target_faces``, ``ratio`` × the input's, or
    the smaller of both (None: no cap)."""
    cap = target_faces if ratio is None else max(
        1, math.ceil(ratio * sum(m.face_count for m in scene.meshes)))
    return cap if target_faces is None or ratio is None else min(target_faces, cap)


def _simplified(scene: Scene, refined: list[Mesh], settings: RefineSettings, budget: float,
                cap: int | None, mesh_poses: Sequence[Sequence], target_format: str
                ) -> tuple[Scene, dict]:
    """``scene``'s meshes ``refined`` (to ``settings.theta``) simplified within ``budget``
    (a length) and tagged for ``target_format``; the report (without file keys)."""
    theta = settings.theta
    meshes, mesh_reports = simplify_refined(scene, refined, float(theta), budget, cap, mesh_poses)
    try:
        tagged = tag_scene(scene.with_meshes(meshes), settings, target_format, mesh_poses)
    except export.BelowTheta as error:  # its input met Θ: the collapses' checks failed
        raise MeshprepError(f"simplify left a triangle at Θ = {error.theta!r}, below the "
                            f"requested {error.requested!r}: a bug in meshprep, please "
                            "report it with this input") from error
    worst = _loosest(tagged)
    return tagged, {
        "theta": theta, "max_distance": budget,
        "faces_in": sum(m.face_count for m in scene.meshes),
        "faces_out": sum(m.face_count for m in meshes),
        "vertices_in": sum(m.vertex_count for m in scene.meshes),
        "vertices_out": sum(m.vertex_count for m in meshes),
        "refined": sum(m.face_count for m in refined),
        "hausdorff": max((r["hausdorff"] for r in mesh_reports), default=0.0),
        "hausdorff_rounding": max((r["hausdorff_rounding"] for r in mesh_reports), default=0.0),
        "distance_bound": max((r["distance_bound"] for r in mesh_reports), default=0.0),
        "theta_achieved": worst["theta"],
        "poses": worst.get("poses"),
        "meshes": mesh_reports,
    }


def _loosest(scene: Scene) -> dict:
    """The tags of ``scene``'s mesh with the lowest Θ (its snippet serves every mesh)."""
    return min((m.tags for m in scene.meshes), key=lambda tags: tags["theta"])


def simplify_refined(scene: Scene, refined: Sequence[Mesh], theta: float, budget: float,
                     cap: int | None, mesh_poses: Sequence[Sequence] | None
                     ) -> tuple[list[Mesh], list[dict]]:
    """:func:`simplify` each of ``refined`` (``scene``'s meshes refined to ``theta``), in
    the poses ``mesh_poses`` (:func:`meshprep.poses.scene_poses`) within ``budget`` (a
    length), ``cap`` faces in all shared by face count; each result's Hausdorff distance
    to its input mesh measured (:func:`hausdorff`). In memory: nothing is tagged or written.

    Returns the simplified meshes and per mesh its :func:`simplify` report with ``name``,
    ``faces_in``, ``refined``, ``hausdorff`` (with ``hausdorff_rounding``: how far the
    measurement's float32 rounding reaches), ``uv_stretch_in`` and ``uv_stretch_out``.
    """
    total = max(1, sum(m.face_count for m in refined))
    levels = _weight_levels(scene)
    meshes, reports = [], []
    for index, (mesh, before) in enumerate(zip(refined, scene.meshes)):
        found = list(mesh_poses[index]) if mesh_poses else []
        posed = [posed_sets(posing, found) for posing in (mesh, _as_stored(mesh, levels[index]))
                 ] if found else []
        share = None if cap is None else max(1, round(cap * mesh.face_count / total))
        result, report = simplify(mesh, theta, budget, share,
                                  posed)
        measured = hausdorff(before, result)
        slack = MEASURE_ROUNDING * float(np.abs(before.positions).max(initial=0.0))
        if measured > budget + slack:  # the bound is proven: this would be a bug, never shipped
            raise MeshprepError(f"mesh {mesh.name!r}: measured distance {measured:.6g} exceeds the "
                                f"budget {budget:.6g}")
        meshes.append(result)
        reports.append({"name": mesh.name, **report, "faces_in": before.face_count,
                        "refined": mesh.face_count, "hausdorff": measured,
                        "hausdorff_rounding": slack,
                        "uv_stretch_in": uv_stretch(before), "uv_stretch_out": uv_stretch(result)})
    return meshes, reports


def posed_sets(mesh: Mesh, found: Sequence[poses.Pose]) -> ArraySets | poses.PoseNormals:
    """``mesh``'s normals in each pose of ``found``, with which of its vertices the poses
    turn alike (rows of those are bounded from rest,
    :func:`meshprep.refine.criterion._rigid_bounds`): held as arrays
    (:func:`meshprep.poses.posed_normals`) up to :data:`POSED_ARRAY_BYTES`, beyond that
    posed for the vertices each check asks for (:class:`meshprep.poses.PoseNormals`: the
    same numbers)."""
    flat = mesh.info.get("normals_source") == "flat"  # (posed_normals: no pose moves them)
    on_demand = poses.PoseNormals(mesh, found, np.ones(mesh.vertex_count, bool) if flat else None)
    if 24 * len(found) * mesh.vertex_count > POSED_ARRAY_BYTES:
        return on_demand
    return ArraySets(poses.posed_normals(mesh, found), as_read=True,
                     turns=on_demand.rigid(np.arange(mesh.vertex_count)))


def _weight_levels(scene: Scene) -> list[int | None]:
    """Per mesh, the grid of its stored skin weights (:func:`meshprep.skin.weight_levels`)."""
    if scene.format in ("gltf", "glb") and scene.document:
        return skin.weight_levels(scene.document["gltf"], scene.document["sources"])
    return [None] * len(scene.meshes)
