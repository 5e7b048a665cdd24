"""Between the keyframes: a proven lower bound on cos φ over the interpolated motion.

A player draws every time between keyframes; :mod:`meshprep.poses` measures the keyframes.
Here each interval between consecutive keyframe times of an animation is covered by
samples with a bound on how far a normal can turn between a sample and any time within
half a sample step of it.

Rates, per interval (glTF 2.0 interpolation: LINEAR rotations by slerp, the short way,
at constant angular speed; LINEAR scales and morph weights linear; STEP constant inside
the interval; CUBICSPLINE rotations, scales and weights are refused, translations never
matter). The normal matrix of a draw is a product ``Π F_i`` of each node's
``F = (R S)⁻ᵀ = R S⁻¹`` (a static matrix node's ``M⁻ᵀ``, an instance's, a joint's inverse
bind matrix's) , so with ``g_i ≥ ‖F_i‖`` and ``r_i ≥ ‖F_i'‖`` over the interval (spectral
norms; ``r = ω g + ‖(S⁻¹)'‖`` for angular speed ω) its derivative is at most
``G Λ`` with ``G = Π g_i`` and ``Λ = Σ r_i / g_i``. A vertex's posed normal before
normalization, ``n = Σ_k w_k N_k m`` (skin weights ``w``, joint normal matrices ``N``,
morphed normal ``m = n₀ + Σ_t u_t Δ_t`` with target weights ``u``), then changes at most
at ``B = Σ_k w_k G_k (Λ_k |m|max + |m'|max)`` per second, and its direction by at most
``(h/2) B / (|n(t_s)| − (h/2) B)`` radians within ``h/2`` of a sample ``t_s``. An edge's
angle there is at most its angle at the sample plus both ends' allowances, so the cosine
of that sum bounds its cos φ at every such time.

Samples sit at the middles of equal steps of each interval (inside it, where STEP
channels hold their left value), first as many as put each allowance near
:data:`MARGIN` (at most :data:`MAX_STEPS`); then, branch and bound, a step is halved
while its bound is more than :data:`TOLERANCE` below the lowest cos φ sampled anywhere
(a value the motion reaches), and an edge whose bound over a step clears that is not
evaluated in its halves. Where a normal's length can reach zero within a step (a blend
of joints turned apart) its allowance is π and the bound says so.
The keyframes themselves, and the clamped times before the first and after the last, are
the keyframe poses. The arithmetic is float64 as the vertex stage's model in
:mod:`meshprep.poses`; :data:`READER_ROUNDING` is taken off for a float32 reader.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from meshprep import poses as posing
from meshprep.errors import MeshprepError
from meshprep.export import READER_SPREAD
from meshprep.mesh import Mesh, Scene

#: The direction change a first sample's allowance aims at, in radians.
MARGIN = 2.0 ** -5
#: Most steps an interval between keyframes starts with.
MAX_STEPS = 256
#: How far a step's bound may stay below the lowest cos φ sampled before it is halved.
TOLERANCE = 2.0 ** -12
#: Most halvings of a step.
MAX_HALVINGS = 12
#: Taken off the bound for the float32 rounding of a reader's vertex stage and
#: normalization (as :data:`meshprep.export.READER_SPREAD`, twice).
READER_ROUNDING = 2 * READER_SPREAD


def between_bounds(scene: Scene, margin: float = MARGIN) -> list[dict | None]:
    """Per mesh of ``scene``: a proven lower bound on its cos φ at every time between the
    keyframes of every animation (module docstring), or None where nothing is animated.

    Returns
    -------
    per mesh: ``{"cos_phi": bound, "samples": count, "animation": name, "time": the sample
    nearest the lowest bound}`` (the bound without the keyframes themselves), or None
    """
    out: list[dict | None] = [None] * len(scene.meshes)
    if scene.format not in ("gltf", "glb") or not scene.document:
        return out
    document = scene.document["gltf"]
    drawing = posing._Drawing(document, scene.document["buffers"], Path(scene.source or ""),
                              scene.document.get("json"))
    measured = [m for m, mesh in enumerate(scene.meshes)
                if mesh.info.get("normals_source") != "flat" and len(mesh.faces)]
    sources = [scene.document["sources"][m][0] for m in range(len(scene.meshes))]
    for number, animation in enumerate(document.animations):
        name = animation.name or f"animation {number}"
        channels = drawing.channels(animation)
        keys = np.unique(np.concatenate([c[2] for c in channels] or [np.zeros(0)]))
        if len(keys) < 2:
            continue
        # intervals in chunks, so that the (intervals × vertices) rates stay within a block
        vertices = sum(scene.meshes[m].vertex_count for m in measured)
        chunk = max(1, posing.BLOCK_BYTES // (64 * max(vertices, 1)))
        for start in range(0, len(keys) - 1, chunk):
            part = keys[start:start + chunk + 1]
            rates = _Rates(drawing, channels, part, name)
            moving = {m: rate for m in measured if (
                rate := _mesh_rate(scene.meshes[m], drawing, rates, sources[m])) is not None}
            for m, found in (_sampled_bounds(scene, drawing, channels, part, moving, sources,
                                             margin) if moving else {}).items():
                found["animation"] = name
                if out[m] is not None:
                    samples = out[m]["samples"] + found["samples"]
                    found = min(out[m], found, key=lambda entry: entry["cos_phi"])
                    found["samples"] = samples
                out[m] = found
    return out


class _Rates:
    """Per interval between ``keys`` and per node: ``g`` (I, N) and ``r`` (I, N) bounds on
    the norm of the node's ``F`` and of its derivative, their products and sums along the
    node tree ``G`` and ``L`` (Λ), and per animated weights channel the largest weights
    and their rates."""

    def __init__(self, drawing: posing._Drawing, channels: list, keys: np.ndarray, name: str):
        document = drawing.document
        count, intervals = len(document.nodes), len(keys) - 1
        span = np.diff(keys)
        start, end = keys[:-1], keys[1:]
        g = np.ones((intervals, count))
        r = np.zeros((intervals, count))
        for n, node in enumerate(document.nodes):
            if node.matrix is not None:
                g[:, n] = _inverse_norm(np.array(node.matrix, dtype=float).reshape(4, 4).T[:3, :3])
            else:
                g[:, n] = 1.0 / np.min(np.abs(posing._trs_of(node)[2]))
        omega = np.zeros((intervals, count))
        self.weights: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for node, kind, times, values, interpolation in channels:
            if kind == "translation":
                continue
            if interpolation == "CUBICSPLINE":
                raise MeshprepError(f"{drawing.path}: animation {name!r} moves {kind} of node {node} by "
                                    "CUBICSPLINE, which the proof between keyframes does not "
                                    "bound yet; use --poses keyframes")
            rotation = kind == "rotation"
            a = posing._interpolate(times, values, interpolation, start, rotation)
            b = a if interpolation == "STEP" else posing._interpolate(times, values, interpolation,
                                                                      end, rotation)
            if rotation:
                a = a / np.linalg.norm(a, axis=1, keepdims=True)
                b = b / np.linalg.norm(b, axis=1, keepdims=True)
                cosine = np.minimum(1.0, np.abs(np.sum(a * b, axis=1)))
                omega[:, node] = 2 * np.arccos(cosine) / span
            elif kind == "scale":
                if np.any((a == 0) | (b == 0) | (np.sign(a) != np.sign(b))):
                    raise MeshprepError(f"{drawing.path}: animation {name!r} passes the scale "
                                        f"of node {node} "
                                        "through 0 between keyframes: its normals are undefined")
                low = np.minimum(np.abs(a), np.abs(b))
                g[:, node] = 1.0 / low.min(axis=1)
                r[:, node] = np.max(np.abs(b - a) / span[:, None] / low**2, axis=1)
            else:  # weights
                self.weights[node] = (np.maximum(np.abs(a), np.abs(b)), np.abs(b - a) / span[:, None])
        r += omega * g
        self.G, self.L = g.copy(), r / g
        for nodes, parents in drawing.levels:  # roots first, as world matrices are composed
            self.G[:, nodes] = self.G[:, parents] * g[:, nodes]
            self.L[:, nodes] = self.L[:, parents] + r[:, nodes] / g[:, nodes]
        self.span = span


def _inverse_norm(linear: np.ndarray) -> np.ndarray:
    """‖A⁻¹‖₂ of (..., 3, 3) matrices: the inverse of their smallest singular value."""
    smallest = np.linalg.svd(linear, compute_uv=False)[..., -1]
    with np.errstate(divide="ignore"):
        return 1.0 / smallest


def _mesh_rate(mesh: Mesh, drawing: posing._Drawing, rates: _Rates, mesh_index: int
               ) -> np.ndarray | None:
    """(I, V) a bound B on the rate of every vertex's posed normal (before normalization)
    in each interval, the largest over the mesh's draws; None where nothing draws it."""
    document = drawing.document
    normals = np.linalg.norm(mesh.normals, axis=1)
    deltas = [np.linalg.norm(mesh.attributes[f"target{t}:NORMAL"], axis=1)
              if f"target{t}:NORMAL" in mesh.attributes else np.zeros(mesh.vertex_count)
              for t in range(drawing.widths[mesh_index])]
    rate = None  # (I, V): the bound B on |n'| of every vertex, the largest over its draws
    for index, node in drawing.order:
        if node.mesh != mesh_index:
            continue
        if node.skin is None:  # each draw: G (Λ |m| + |m'|)
            nodes, matrices, _ = drawing.tables[mesh_index]
            found = [rates.G[:, n, None] * norm
                     * (rates.L[:, n, None] * size + speed)
                     for n, norm in zip(nodes, _inverse_norm(matrices))
                     for size, speed in [_morph_bounds(drawing, rates, n, normals, deltas)]]
        else:  # Σ_k w_k G_k (Λ_k |m| + |m'|) over the skin's joints k
            joints = document.skins[node.skin].joints
            weights = abs(posing._weight_matrix(mesh, len(joints)))  # (a negative weight adds too)
            G = rates.G[:, joints] * _inverse_norm(drawing.inverse_binds[node.skin])  # (I, J)
            size, speed = _morph_bounds(drawing, rates, index, normals, deltas)
            found = [(weights @ (G * rates.L[:, joints]).T).T * size + (weights @ G.T).T * speed]
        for each in found:
            rate = each if rate is None else np.maximum(rate, each)
    return rate


def _morph_bounds(drawing: posing._Drawing, rates: _Rates, node: int, normals: np.ndarray,
                  deltas: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(I, V) bounds on the morphed normal's length and rate for the draws of ``node``."""
    size = np.broadcast_to(normals, (len(rates.span), len(normals))).copy()
    speed = np.zeros_like(size)
    if not deltas:
        return size, speed
    largest, moving = rates.weights.get(node, (None, None))
    if largest is None:
        rest = np.abs(np.asarray(drawing.rest_weights.get(node, []), dtype=float))
        rest = np.pad(rest, (0, max(0, len(deltas) - len(rest))))
        largest = np.broadcast_to(rest, (len(size), len(rest)))
        moving = np.zeros_like(largest)
    for t, delta in enumerate(deltas):
        if t < largest.shape[1]:
            size += largest[:, t, None] * delta
            speed += moving[:, t, None] * delta
    return size, speed


def _sampled_bounds(scene: Scene, drawing: posing._Drawing, channels: list, keys: np.ndarray,
                    rates: dict[int, np.ndarray], sources: Sequence[int], margin: float
                    ) -> dict[int, dict]:
    """Bounds each mesh's cos φ over the intervals between ``keys`` by refining steps where
    they could hold the lowest (each block of times posed once for all meshes).

    Every interval starts with steps whose allowances the rates put near ``margin`` at
    the lengths the normals have at the interval's ends; a step is halved again while
    its bound for some mesh is more than :data:`TOLERANCE` below the lowest cos φ sampled
    so far in any mesh (a value the motion reaches), up to :data:`MAX_HALVINGS` times.
    Each step's bound holds for all of it, so the lowest over the steps kept is a mesh's
    bound: within the tolerance of its true lowest for the mesh that reaches the scene's,
    at least the scene's lowest less the tolerance for the others."""
    meshes = list(rates)
    span = np.diff(keys)
    at_keys: dict[int, list[np.ndarray]] = {m: [] for m in meshes}  # (T, V) blocks
    for m, posed, _ in _posed_blocks(scene, drawing, channels, keys, meshes, sources):
        at_keys[m].append(np.min([np.sqrt(np.sum(c**2, axis=0)).T for c in posed], axis=0))
    ends = {m: np.minimum(at[:-1], at[1:]) for m, at in
            ((m, np.concatenate(parts)) for m, parts in at_keys.items())}
    turn = np.zeros(len(span))  # radians per second, as the ends' lengths suggest
    for m in meshes:
        with np.errstate(divide="ignore", invalid="ignore"):
            turn = np.maximum(turn, np.where(ends[m] > 0, rates[m] / ends[m], 0.0).max(axis=1))
    steps = np.clip(np.ceil(span * turn / (2 * margin)), 1, MAX_STEPS).astype(np.int64)
    interval = np.repeat(np.arange(len(span)), steps)
    width = span[interval] / steps[interval]
    left = keys[interval] + (np.arange(len(interval)) - np.repeat(np.cumsum(steps) - steps, steps)) * width
    active = np.ones((len(interval), len(meshes)), dtype=bool)  # steps still refined, per mesh
    lowest = np.full(len(meshes), np.inf)  # the lowest cos φ sampled, per mesh
    bound = np.full(len(meshes), np.inf)  # the lowest bound of the steps finished, per mesh
    where = np.zeros(len(meshes))
    samples = 0
    edges = {m: np.unique(np.sort(scene.meshes[m].faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2),
                                  axis=1), axis=0) for m in meshes}  # a face's lowest is an edge's
    # An edge whose bound over a step is at least the threshold (the lowest sampled, less
    # the tolerance: it only falls) stays so over the step's halves: later passes skip it,
    # its lowest such bound kept as a floor under the mesh's bound.
    floor = np.full(len(meshes), np.inf)
    for halving in range(MAX_HALVINGS + 1):
        times = left + width / 2
        samples += len(times)
        step_bound = np.full((len(times), len(meshes)), np.inf)
        open_meshes = [m for k, m in enumerate(meshes) if active[:, k].any()]
        kept = {m: np.zeros(len(edges[m]), dtype=bool) for m in open_meshes}
        for m, posed, first in _posed_blocks(scene, drawing, channels, times, open_meshes,
                                             sources):
            k = meshes.index(m)
            chosen = slice(first, first + posed[0].shape[2])
            half = (width[chosen] / 2)[:, None] * rates[m][interval[chosen]]  # (T, V)
            for components in posed:
                length = np.sqrt(np.sum(components**2, axis=0)).T  # (T, V)
                with np.errstate(divide="ignore", invalid="ignore"):
                    allowance = np.where(length > half, half / (length - half), np.pi)
                    unit = components / length.T[None]
                low, value = _edge_bounds(edges[m], unit, np.minimum(allowance, np.pi))  # (E, T)
                step_bound[chosen, k] = np.minimum(step_bound[chosen, k], low.min(axis=0))
                lowest[k] = min(lowest[k], float(value.min()))
                skipped = low.min(axis=1) >= lowest.min() - TOLERANCE
                kept[m] |= ~skipped
                if skipped.any():
                    floor[k] = min(floor[k], float(low[skipped].min()))
        step_bound[~active] = np.inf  # (those steps' parents hold the bound for that mesh)
        again = active & (step_bound < lowest.min() - TOLERANCE)  # (the scene's lowest)
        finished = np.where(again, np.inf, step_bound)
        better = finished.min(axis=0) < bound
        where[better] = times[np.argmin(finished, axis=0)][better]
        bound = np.minimum(bound, finished.min(axis=0))
        refine = again.any(axis=1)
        if not refine.any():
            break
        if halving == MAX_HALVINGS:  # the steps still open keep their bounds
            worst = np.where(again, step_bound, np.inf)
            lower = worst.min(axis=0) < bound
            where[lower] = times[np.argmin(worst, axis=0)][lower]
            bound = np.minimum(bound, worst.min(axis=0))
            break
        edges = {m: edges[m][kept[m]] if m in kept else edges[m] for m in edges}
        # each open step in two halves, open for the meshes it was open for
        interval, width = np.repeat(interval[refine], 2), np.repeat(width[refine] / 2, 2)
        left = np.repeat(left[refine], 2) + np.tile([0.0, 1.0], int(refine.sum())) * width
        active = np.repeat(again[refine], 2, axis=0)
    return {m: {"cos_phi": float(min(bound[k], floor[k])) - READER_ROUNDING, "samples": samples,
                "time": float(where[k])} for k, m in enumerate(meshes)}


def _edge_bounds(edges: np.ndarray, unit: np.ndarray, allowance: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(E, T) the cosine of each of ``edges``' (E, 2) angle plus both ends' ``allowance``
    (T, V) in [0, π], and (T,) the lowest dot itself; ``unit`` (3, V, T).
    Without trigonometry per edge: ``cos(θ + β)`` from ``cos θ``, ``sin θ`` and the ends'
    ``cos α``, ``sin α``, −1 once the sum reaches π."""
    cos_a, sin_a = np.cos(allowance).T, np.sin(allowance).T  # (V, T)
    a, b = edges[:, 0], edges[:, 1]
    dot = np.clip(np.sum(unit[:, a] * unit[:, b], axis=0), -1.0, 1.0)  # (E, T)
    dot = np.where(np.isnan(dot), -1.0, dot)
    sin = np.sqrt(1.0 - dot * dot)
    cos_beta = cos_a[a] * cos_a[b] - sin_a[a] * sin_a[b]
    sin_beta = sin_a[a] * cos_a[b] + cos_a[a] * sin_a[b]
    low = dot * cos_beta - sin * sin_beta
    past = (sin * cos_beta + dot * sin_beta < 0) | (allowance.T[a] + allowance.T[b] >= np.pi)
    return np.where(past, -1.0, low), dot.min(axis=0)


def _posed_blocks(scene: Scene, drawing: posing._Drawing, channels: list, at: np.ndarray,
                  meshes: Sequence[int], sources: Sequence[int]):
    """The posed normals before normalization of ``meshes`` at the times ``at``, a block of
    times at a time (each block's node matrices evaluated once for all): per block and
    mesh, ``(mesh, [(3, V, T) per draw], first time)``."""
    # per time: each mesh's posed normals (3 × V, a few arrays) and its faces' edge terms
    per_time = 64 * sum(scene.meshes[m].vertex_count for m in meshes) \
        + 64 * max(len(scene.meshes[m].faces) for m in meshes)
    block = max(1, posing.BLOCK_BYTES // per_time)
    wanted = {sources[m] for m in meshes}
    for first in range(0, len(at), block):
        times = at[first:first + block]
        draws: dict[int, list] = {}  # per glTF mesh, per draw: (inverses, morph weights)
        for index, linear, skinned, weights, _, _ in drawing.draws(channels, times):
            if index not in wanted:
                continue
            which, none = np.arange(len(times)), np.zeros(0, dtype=np.int64)
            for d in range(linear.shape[1]):
                inverse = posing._inverse(linear[:, d])
                empty = np.zeros((0, *inverse.shape[1:]))
                draws.setdefault(index, []).append(
                    ([(none, empty), (which, inverse)] if skinned else [(which, inverse), (none, empty)],
                     weights[:, d]))
        for m in meshes:
            yield m, [posing._posed_components(scene.meshes[m], None, inverses, unit=False,
                                               morph_weights=weights)
                      for inverses, weights in draws.get(sources[m], [])], first
