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
:data:`MARGIN` (at most :data:`MAX_STEPS`); then, branch and bound, each (step, edge)
pair is halved while its bound is more than :data:`TOLERANCE` below the lowest cos φ
sampled anywhere (a value the motion reaches), or, proving a target, while it is below
the target; a pair that clears it is not evaluated in the step's halves. Where a
normal's length can reach zero within a step (a blend of joints turned apart) its
allowance is π and the bound says so.
Edges turning with one joint (both ends bound to it alone) or one node are not sampled
where a bound from rest clears the threshold: such a normal's map is one matrix up to a
positive scale, whose distortion the node tree's scales bound over the whole motion
(:func:`_node_conditions`), so the edge's angle is at most its angle at rest plus a turn
(:func:`_rigid_lows`). Rigid characters (the Khronos BrainStem: every vertex on one
joint) are then proven without a sample.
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
from meshprep.normals import unit_length

#: The direction change a first sample's allowance aims at, in radians (bounding the
#: lowest closely, and proving a target, where most pairs clear far above it).
MARGIN = 2.0 ** -5
PROOF_MARGIN = 2.0 ** -4
#: Most steps an interval between keyframes starts with.
MAX_STEPS = 256
#: How far a step's bound may stay below the lowest cos φ sampled before it is halved.
TOLERANCE = 2.0 ** -12
#: Most halvings of a step.
MAX_HALVINGS = 12
#: Taken off the bound for the float32 rounding of a reader's vertex stage and
#: normalization (as :data:`meshprep.export.READER_SPREAD`, twice).
READER_ROUNDING = 2 * READER_SPREAD


def between_bounds(scene: Scene, margin: float | None = None,
                   target: float | Sequence[float] | None = None) -> list[dict | None]:
    """Per mesh of ``scene``: a proven lower bound on its cos φ at every time between the
    keyframes of every animation (module docstring), or None where nothing is animated.

    ``margin``: the first samples' aim (None: :data:`MARGIN`, or :data:`PROOF_MARGIN`
    with a target). ``target`` (one, or one per mesh): prove ``cos φ ≥ target`` instead of bounding the
    lowest closely: a step is
    halved only while its bound is below ``target``, and one whose sample is below it (or
    that stays unproven after :data:`MAX_HALVINGS`) is a failure, not halved further.

    Returns
    -------
    per mesh: ``{"cos_phi": bound, "samples": count, "animation": name, "time": the sample
    nearest the lowest bound (None where the lowest is a rigid bound, which holds at every
    time of the animation), "failing": {animation index: (F,) sample times of the steps
    that failed ``target``}}`` (the bound without the keyframes themselves), or None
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
    if margin is None:
        margin = MARGIN if target is None else PROOF_MARGIN
    targets = None if target is None else np.broadcast_to(
        np.asarray(target, dtype=float), (len(scene.meshes),))
    edges = {m: posing.edges_of(scene.meshes[m].faces, scene.meshes[m].vertex_count)
             for m in measured}
    for number, animation in enumerate(document.animations):
        name = animation.name or f"animation {number}"
        channels = drawing.channels(animation)
        keys = np.unique(np.concatenate([c[2] for c in channels] or [np.zeros(0)]))
        if len(keys) < 2:
            continue
        parts, rigid = _rigid_split(scene, drawing, channels, keys, edges, sources, targets)
        for m, low in rigid.items():
            _merge(out, m, {"cos_phi": low - READER_ROUNDING, "samples": 0,
                            "time": None, "failing": np.zeros(0)}, name, number)
        # intervals in chunks, so that the (intervals × vertices) rates stay within a block
        vertices = sum(part.mesh.vertex_count for part in parts.values())
        chunk = max(1, posing.BLOCK_BYTES // (64 * max(vertices, 1)))
        for start in range(0, len(keys) - 1, chunk):
            part = keys[start:start + chunk + 1]
            rates = _Rates(drawing, channels, part, name)
            moving = {m: rate for m, each in parts.items() if (
                rate := _mesh_rate(each.mesh, drawing, rates, sources[m])) is not None}
            for m, found in (_sampled_bounds(parts, drawing, channels, part, moving, sources,
                                             margin, targets) if moving else {}).items():
                _merge(out, m, found, name, number)
    return out


def proof_words(samples: int) -> str:
    """How a bound of :func:`between_bounds` was proven, for a report: its sample count,
    or, with none, that every edge turns with one joint or node (its rigid bound)."""
    return f"proven, {samples:,} samples" if samples else \
        "proven from rest: every edge turns with one joint or node"


def where_words(bound: dict) -> str:
    """Where a bound of :func:`between_bounds` lies, for a report: its animation, and the
    time near its lowest sample (a rigid bound holds over the whole animation)."""
    if bound["time"] is None:
        return f"animation {bound['animation']!r}, over its whole motion"
    return f"animation {bound['animation']!r} near t = {bound['time']:.4g} s"


def _merge(out: list[dict | None], m: int, found: dict, name: str, number: int) -> None:
    """Fold one bound of mesh ``m`` over part of animation ``number`` into ``out[m]``:
    the lower bound, the samples of both, the failing times of every animation."""
    found["animation"] = name
    failing = found.pop("failing")
    if out[m] is not None:
        samples = out[m]["samples"] + found["samples"]
        failed = out[m]["failing"]
        found = min(out[m], found, key=lambda entry: entry["cos_phi"])
        found["samples"], found["failing"] = samples, failed
    found.setdefault("failing", {})
    if len(failing):
        found["failing"][number] = np.concatenate(
            [found["failing"].get(number, np.zeros(0)), failing])
    out[m] = found


#: Taken off a rigid bound for the float64 rounding of the dots it bounds and of its own.
RIGID_ROUNDING = 1e-9


def _rigid_split(scene: Scene, drawing: posing._Drawing, channels: list, keys: np.ndarray,
                 edges: dict[int, np.ndarray], sources: Sequence[int],
                 targets: np.ndarray | None) -> tuple[dict[int, _Part], dict[int, float]]:
    """Per mesh of ``edges``: the part whose edges the proof must sample, and the lowest
    rigid bound (:func:`_rigid_lows`) of the edges left out, those whose bound meets the
    threshold: a mesh's target and the readers' rounding, or (bounding the lowest)
    within :data:`TOLERANCE` of the lowest cos φ of the scene at the first keyframe, a
    value the motion reaches. A mesh all of whose edges are left out has no part."""
    conditions = _node_conditions(drawing, channels)
    lows = {m: low for m in edges if (low := _rigid_lows(scene.meshes[m], sources[m], drawing,
                                                          conditions, edges[m])) is not None}
    whole = {m: _Part(scene.meshes[m], each) for m, each in edges.items()}
    if targets is not None:
        threshold = {m: targets[m] + READER_ROUNDING for m in lows}
    elif lows:
        first = [(k, sources[m], whole[m], None, len(edges[m]), None) for k, m in enumerate(whole)]
        seed = np.inf
        for k, posed, _ in _posed_blocks(drawing, channels, keys[:1], first):
            ends = first[k][2].edges
            for components in posed:
                unit = posing._unit_components(components)
                seed = min(seed, float(np.sum(unit[:, ends[:, 0]] * unit[:, ends[:, 1]],
                                              axis=0).min(initial=np.inf)))
        threshold = dict.fromkeys(lows, seed - TOLERANCE)
    parts, rigid = {}, {}
    for m in edges:
        closed = lows[m] >= threshold[m] if m in lows else np.zeros(len(edges[m]), dtype=bool)
        if closed.any():
            rigid[m] = float(lows[m][closed].min())
        if not closed.all():
            parts[m] = whole[m] if not closed.any() else _Part(scene.meshes[m], edges[m][~closed])
    return parts, rigid


def _node_conditions(drawing: posing._Drawing, channels: list) -> np.ndarray:
    """(N,) a bound on the condition number ``σ₁/σ₃`` of every node's world linear map at
    every time of the animation of ``channels``: the product of its own and its
    ancestors' local ones (``κ(AB) ≤ κ(A) κ(B)``). A TRS node's ``R S`` has ``S``'s
    (rotations, slerped and normalized, keep lengths); a LINEAR scale's components are
    linear and of one sign between keyframes, so each ratio of two is monotone there and
    the largest is at a keyframe value; STEP holds keyframe values; CUBICSPLINE scales
    (and LINEAR ones through a change of sign) are not bounded (inf)."""
    document = drawing.document
    local = np.ones(len(document.nodes))
    for n, node in enumerate(document.nodes):
        if node.matrix is not None:
            linear = np.array(node.matrix, dtype=float).reshape(4, 4).T[:3, :3]
            local[n] = posing.condition_numbers(linear[None])[0]
        else:
            local[n] = _scale_condition(posing._trs_of(node)[2][None])
    for node, kind, _, values, interpolation in channels:
        if kind != "scale" or document.nodes[node].matrix is not None:
            continue  # (a node with a matrix is not animated: glTF 2.0, 3.7.2.1)
        crossing = interpolation == "LINEAR" and bool(np.any(np.sign(values[1:]) != np.sign(values[:-1])))
        local[node] = np.inf if interpolation == "CUBICSPLINE" or crossing else \
            max(local[node], _scale_condition(values))
    world = local.copy()
    for nodes, parents in drawing.levels:  # roots first, as world matrices are composed
        world[nodes] = world[parents] * local[nodes]
    return world


def _scale_condition(scales: np.ndarray) -> float:
    """The largest ``max |s| / min |s|`` of (K, 3) scales (inf for a 0 or not finite)."""
    size = np.abs(np.asarray(scales, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = size.max(axis=1) / size.min(axis=1)
    return float(ratio.max()) if np.isfinite(ratio).all() else np.inf


def _rigid_lows(mesh: Mesh, mesh_index: int, drawing: posing._Drawing, conditions: np.ndarray,
                edges: np.ndarray) -> np.ndarray | None:
    """(E,) a lower bound on each edge's dot of posed unit normals at every time of the
    animation whose node condition numbers are ``conditions`` (:func:`_node_conditions`),
    -inf where there is none; None for none at all (morph normals, or no draws).

    Each draw maps a vertex bound to one joint alone (or every vertex, for a node's
    draws) by one matrix ``A(t)`` up to a positive scale, whose condition number ``κ``
    the node tree bounds over the whole motion: two such normals of one group are at
    most ``2 arcsin δ``, ``δ = (κ − 1)/(κ + 1)``, further apart than at rest
    (:func:`meshprep.poses.rigid_turns`), in every draw; less :data:`RIGID_ROUNDING`."""
    if drawing.widths[mesh_index]:
        return None
    unit = unit_length(mesh.normals)
    a, b = edges[:, 0], edges[:, 1]
    rest = np.sum(unit[a] * unit[b], axis=1)
    low = None
    for _, node in drawing.order:
        if node.mesh != mesh_index:
            continue
        if node.skin is None:
            nodes, matrices, _ = drawing.tables[mesh_index]
            kappa = np.max(conditions[nodes] * posing.condition_numbers(matrices))
            group = np.zeros(mesh.vertex_count, dtype=np.int64)
            turn = np.full(mesh.vertex_count, _turn_of_condition(kappa))
        else:
            joints = drawing.document.skins[node.skin].joints
            kappa = conditions[joints] * posing.condition_numbers(drawing.inverse_binds[node.skin])
            group, joint = posing.joint_groups(mesh, len(joints))
            turn = np.append([_turn_of_condition(k) for k in kappa], np.pi)[joint]  # (-1: π)
        group[~unit.any(axis=1)] = -1
        same = (group[a] == group[b]) & (group[a] >= 0)
        one = np.where(same, posing.turned_dots(rest, turn[a])[0], -np.inf)
        low = one if low is None else np.minimum(low, one)
    return None if low is None else low - RIGID_ROUNDING


def _turn_of_condition(kappa: float) -> float:
    """:func:`meshprep.poses.turn_of_spread` of a map whose condition number is ``kappa``."""
    return posing.turn_of_spread((kappa - 1) / (kappa + 1) if np.isfinite(kappa) else 1.0)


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


def _sampled_bounds(parts: dict[int, _Part], drawing: posing._Drawing, channels: list,
                    keys: np.ndarray, rates: dict[int, np.ndarray], sources: Sequence[int],
                    margin: float, targets: np.ndarray | None) -> dict[int, dict]:
    """Bounds each mesh's cos φ over the intervals between ``keys`` by halving steps where
    an edge could hold the lowest.

    Every interval starts with steps whose allowances the rates put near ``margin`` at
    the lengths the normals have at the interval's ends. Each (step, edge) pair is then
    halved again while its bound is more than :data:`TOLERANCE` below the lowest cos φ
    sampled so far in any mesh (a value the motion reaches), up to :data:`MAX_HALVINGS`
    times; only those pairs are evaluated in the halves (a bound over a step holds over
    its halves). The lowest bound of the pairs closed is a mesh's bound: within the
    tolerance of its true lowest for the mesh that reaches the scene's, at least the
    scene's lowest less the tolerance for the others. With ``targets`` (per mesh of the
    scene, as :func:`between_bounds` takes them) a mesh's threshold is its target plus
    the readers' rounding instead, and a pair whose sample is below it fails at once."""
    meshes = list(rates)
    span = np.diff(keys)
    proof = _Proof(parts, drawing, channels, rates, sources,
                   None if targets is None else targets[meshes])
    at_keys: dict[int, list[np.ndarray]] = {k: [] for k in range(len(meshes))}  # (T, V) blocks
    whole = [(*part, None) for part in proof.whole]
    for k, posed, _ in _posed_blocks(drawing, channels, keys, whole):
        at_keys[k].append(np.min([np.sqrt(np.sum(c**2, axis=0)).T for c in posed], axis=0))
    turn = np.zeros(len(span))  # radians per second, as the ends' lengths suggest
    for k, m in enumerate(meshes):
        at = np.concatenate(at_keys[k])
        ends = np.minimum(at[:-1], at[1:])
        with np.errstate(divide="ignore", invalid="ignore"):
            turn = np.maximum(turn, np.where(ends > 0, rates[m] / ends, 0.0).max(axis=1))
    steps = np.clip(np.ceil(span * turn / (2 * margin)), 1, MAX_STEPS).astype(np.int64)
    interval = np.repeat(np.arange(len(span)), steps)
    width = span[interval] / steps[interval]
    left = keys[interval] + (np.arange(len(interval)) - np.repeat(np.cumsum(steps) - steps, steps)) * width
    group = max(1, OPEN_PAIRS // max(sum(len(e) for e in proof.edges), 1))
    for first in range(0, len(interval), group):  # (steps in groups: their pairs fit)
        part = slice(first, first + group)
        proof.run(left[part], width[part], interval[part])
    return {m: {"cos_phi": float(proof.bound[k]) - READER_ROUNDING, "samples": proof.samples,
                "time": float(proof.where[k]),
                "failing": np.concatenate(proof.failing[k]) if proof.failing[k] else np.zeros(0)}
            for k, m in enumerate(meshes)}


#: Open pairs are evaluated as whole rows of every edge at their steps where at least
#: one in this many is open (else gathered one by one).
DENSE_SHARE = 8
#: Most (step, edge) pairs a group of first steps holds, and that stay open for halving
#: (past it, the pairs still open keep the bounds they have: valid, if looser).
OPEN_PAIRS = 1 << 22


class _Part:
    """The part of a mesh that the proof of one animation samples: the vertices of the
    ``edges`` it must sample (all of them: the mesh itself), as a mesh, those edges in
    its indices, and its sparse skin weights, made once for all chunks of intervals."""

    def __init__(self, mesh: Mesh, edges: np.ndarray) -> None:
        used = np.unique(edges)
        whole = len(used) == mesh.vertex_count
        self.mesh = mesh if whole else posing._posing_part(mesh, used)
        self.edges = edges if whole else np.searchsorted(used, edges)
        self._weights: dict[int, object] = {}

    def skin_weights(self, joints: int, vertices: np.ndarray | None = None):
        """:func:`meshprep.poses._weight_matrix` of the part for a skin of ``joints``, of
        its ``vertices`` only where given (its rows: the same numbers)."""
        if joints not in self._weights:
            self._weights[joints] = posing._weight_matrix(self.mesh, joints)
        return self._weights[joints] if vertices is None else self._weights[joints][vertices]


class _Proof:
    """The (step, edge) pairs of :func:`_sampled_bounds` for the meshes ``rates`` names,
    halved while their bounds are below the threshold, and what they found: per mesh
    ``lowest`` (the lowest cos φ sampled), ``bound`` (the lowest bound of the pairs
    closed), ``where`` (its time) and ``failing`` (times of the pairs that failed a
    target)."""

    def __init__(self, parts: dict[int, _Part], drawing: posing._Drawing, channels: list,
                 rates: dict[int, np.ndarray], sources: Sequence[int], target: np.ndarray | None):
        self.drawing, self.channels, self.target = drawing, channels, target
        self.parts = [parts[m] for m in rates]
        self.rates = list(rates.values())
        self.sources = [sources[m] for m in rates]
        self.edges = [part.edges for part in self.parts]
        #: every mesh whole: ``(index, glTF mesh, mesh, vertices, pairs per time)`` as
        #: :func:`_posed_blocks` takes them
        self.whole = [(k, source, part, None, len(part.edges)) for k, (source, part)
                      in enumerate(zip(self.sources, self.parts))]
        count = len(self.parts)
        self.lowest, self.bound = np.full(count, np.inf), np.full(count, np.inf)
        self.where = np.zeros(count)
        self.failing: list[list[np.ndarray]] = [[] for _ in range(count)]
        self.samples = 0

    def run(self, left: np.ndarray, width: np.ndarray, interval: np.ndarray) -> None:
        """Prove the steps ``[left, left + width)`` of intervals ``interval`` (S,)."""
        opened: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(self.parts)  # None: all
        for halving in range(MAX_HALVINGS + 1):
            times = left + width / 2
            self.samples += len(times)
            found = list(self._evaluate(times, width, interval, opened))
            threshold = _threshold(self.lowest, self.target)
            split = np.zeros(len(times), dtype=bool)
            kept = []
            for k, step, edge, low, dot in found:  # (pairs open as they were evaluated)
                still = low < threshold[k]
                stop = np.zeros_like(still) if self.target is None else still & (dot < threshold[k])
                if halving == MAX_HALVINGS:
                    stop = still
                if self.target is not None and stop.any():
                    self.failing[k].append(np.unique(times[step[stop]]))
                self._close(k, low, times[step], ~still | stop)
                keep = still & ~stop
                split[step[keep]] = True
                kept.append((k, step[keep], edge[keep], low[keep]))
            if sum(len(step) for _, step, _, _ in kept) > OPEN_PAIRS:
                for k, step, _, low in kept:  # too many to halve: their bounds stand
                    self._close(k, low, times[step], np.ones(len(low), dtype=bool))
                    if self.target is not None and len(step):  # (unproven: failed)
                        self.failing[k].append(np.unique(times[step]))
                return
            if not split.any():
                return
            # each split step in two halves, its open pairs in both
            rank = np.cumsum(split) - 1
            none = np.zeros(0, dtype=np.int64)
            opened = [(none, none)] * len(self.parts)
            for k, step, edge, _ in kept:
                halves = np.concatenate([2 * rank[step], 2 * rank[step] + 1])
                order = np.argsort(halves, kind="stable")
                opened[k] = (halves[order], np.concatenate([edge, edge])[order])
            width = np.repeat(width[split] / 2, 2)
            left = np.repeat(left[split], 2) + np.tile([0.0, 1.0], int(split.sum())) * width
            interval = np.repeat(interval[split], 2)

    def _close(self, k: int, low: np.ndarray, at: np.ndarray, closed: np.ndarray) -> None:
        """Pairs of mesh ``k`` closed (where ``closed``) with their bounds ``low`` over the
        steps sampled at ``at`` (broadcast to ``low``): the lowest lowers the mesh's bound."""
        if closed.any():
            lowest = int(np.argmin(np.where(closed, low, np.inf)))
            if low.flat[lowest] < self.bound[k]:
                self.bound[k] = low.flat[lowest]
                self.where[k] = np.broadcast_to(at, low.shape).flat[lowest]

    def _evaluate(self, times: np.ndarray, width: np.ndarray, interval: np.ndarray,
                  opened: list[tuple[np.ndarray, np.ndarray] | None]):
        """Per mesh with open pairs: ``(k, step, edge, low, dot)`` of each pair still
        below the threshold, its bound over the step and its dot at the step's sample (all
        pairs where ``opened[k]`` is None). Every mesh is posed at the steps its pairs
        name only, all in one evaluation of the nodes per block of times; a mesh with
        few open pairs, at the vertices they need only."""
        parts, pairs = [], {}
        for k, found in enumerate(opened):
            if found is None:
                parts.append((*self.whole[k], None))
                pairs[k] = None
                continue
            step, edge = found
            if not len(step):
                continue
            steps = np.unique(step)
            if len(edge) * DENSE_SHARE >= len(self.edges[k]) * len(steps):  # whole rows are cheaper
                mask = np.zeros((len(self.edges[k]), len(steps)), dtype=bool)
                mask[edge, np.searchsorted(steps, step)] = True
                parts.append((*self.whole[k], steps))
                pairs[k] = mask
                continue
            vertices, ends = np.unique(self.edges[k][edge], return_inverse=True)
            parts.append((k, self.sources[k], self.parts[k],
                          vertices, len(self.edges[k]), steps))
            pairs[k] = (step, ends.reshape(-1, 2), edge)
        if not parts:
            return
        collected: dict[int, list] = {k: [] for k in pairs}
        for k, posed, columns in _posed_blocks(self.drawing, self.channels, times, parts):
            vertices, need = next((v, n) for j, _, _, v, _, n in parts if j == k)
            rate = self.rates[k][interval[columns]]  # (T, V)
            half = (width[columns] / 2)[:, None] * (rate if vertices is None else rate[:, vertices])
            every = not isinstance(pairs[k], tuple)  # every edge at every step of the block
            mask = t = None
            if every:
                ends = self.edges[k]
                if pairs[k] is not None:
                    mask = pairs[k][:, np.searchsorted(need, columns)]
            else:
                all_steps, all_ends, all_edges = pairs[k]
                chosen = slice(*np.searchsorted(all_steps, [columns[0], columns[-1] + 1]))
                t = np.searchsorted(columns, all_steps[chosen])
                ends, edge = all_ends[chosen], all_edges[chosen]
            low = dot = None
            for components in posed:  # the lowest over a mesh's draws
                length = np.sqrt(np.sum(components**2, axis=0)).T  # (T, V)
                with np.errstate(divide="ignore", invalid="ignore"):
                    allowance = np.where(length > half, half / (length - half), np.pi)
                    unit = components / length.T[None]
                one_low, one_dot = _edge_bounds(unit, np.minimum(allowance, np.pi), ends, t)
                low = one_low if low is None else np.minimum(low, one_low)
                dot = one_dot if dot is None else np.minimum(dot, one_dot)
            if low is None:
                continue
            self.lowest[k] = min(self.lowest[k], float(dot.min(initial=np.inf)))
            # pairs that meet the threshold now meet it at the pass's end (it only falls)
            still = low < _threshold(self.lowest, self.target)[k]
            closed = ~still
            if mask is not None:  # (the others were closed before)
                still &= mask
                closed &= mask
            self._close(k, low, times[columns][None] if every else times[columns[t]], closed)
            if every:  # the open ones of (E, T) as pairs
                edge, t = np.nonzero(still)
                collected[k].append((columns[t], edge, low[edge, t], dot[edge, t]))
            else:
                collected[k].append((columns[t][still], edge[still], low[still], dot[still]))
        for k, found in collected.items():
            if found:
                yield (k, *(np.concatenate(column) for column in zip(*found)))


def _threshold(lowest: np.ndarray, target: np.ndarray | None) -> np.ndarray:
    """(M,) the level a step's bound must reach per mesh: its ``target`` and the readers'
    rounding, or within :data:`TOLERANCE` of the lowest cos φ sampled in any mesh."""
    if target is None:
        return np.full(len(lowest), lowest.min() - TOLERANCE)
    return target + READER_ROUNDING


def _edge_bounds(unit: np.ndarray, allowance: np.ndarray, ends: np.ndarray,
                 t: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The cosine of each edge's angle plus both ends' ``allowance`` (T, V) in [0, π], and
    the dot itself; ``unit`` (3, V, T), ``ends`` (E, 2) vertex indices: (E, T) for every
    edge at every time, or (E,) with ``t`` (E,), each edge at its own time. Without
    trigonometry per edge: ``cos(θ + β)`` from ``cos θ``, ``sin θ`` and the ends' ``cos α``,
    ``sin α``, −1 once the sum reaches π."""
    a, b = ends[:, 0], ends[:, 1]
    if t is None:  # rows of (V, T) arrays, gathered whole
        cos_a, sin_a, allowed = np.cos(allowance).T, np.sin(allowance).T, allowance.T
        dot = np.sum(unit[:, a] * unit[:, b], axis=0)

        def pick(values, v):
            return values[v]
    else:
        cos_a, sin_a, allowed = np.cos(allowance), np.sin(allowance), allowance
        dot = np.sum(unit[:, a, t] * unit[:, b, t], axis=0)

        def pick(values, v):
            return values[t, v]
    dot = np.clip(dot, -1.0, 1.0)
    dot = np.where(np.isnan(dot), -1.0, dot)
    sin = np.sqrt(1.0 - dot * dot)
    ca, cb, sa, sb = pick(cos_a, a), pick(cos_a, b), pick(sin_a, a), pick(sin_a, b)
    cos_beta = ca * cb - sa * sb
    sin_beta = sa * cb + ca * sb
    low = dot * cos_beta - sin * sin_beta
    past = (sin * cos_beta + dot * sin_beta < 0) | (pick(allowed, a) + pick(allowed, b) >= np.pi)
    return np.where(past, -1.0, low), dot


def _posed_blocks(drawing: posing._Drawing, channels: list, at: np.ndarray, parts: list):
    """The posed normals before normalization of ``parts`` at times of ``at``, a block of
    times at a time (each block's node matrices evaluated once for all): per block and
    part, ``(index, [(3, V, T) per draw], the indices in at of those T times)``.

    ``parts``: ``(index, glTF mesh, part (:class:`_Part`), vertices, pairs per time,
    times)``: vertices None for the whole part, else those of it; the most pairs
    evaluated per time, for the block size; the sorted indices in ``at`` of the times it
    is posed at (None: all)."""
    chosen = [(part.mesh, None) if vertices is None else
              (posing._posing_part(part.mesh, vertices), vertices)
              for _, _, part, vertices, _, _ in parts]
    weights_of: dict[tuple[int, int], object] = {}  # (part, joints): its rows, sliced once

    def weight_rows(number: int, joints: int):
        if (number, joints) not in weights_of:
            weights_of[number, joints] = parts[number][2].skin_weights(joints, chosen[number][1])
        return weights_of[number, joints]

    def weighed(sources: set, joints: int) -> np.ndarray:
        """The joints of a skin of ``joints`` that the parts of ``sources`` weigh."""
        return np.unique(np.concatenate([weight_rows(number, joints).indices for number, (_, source, *_)
                                         in enumerate(parts) if source in sources]))

    def inverses_of(linear: np.ndarray, skinned: bool, sources: set) -> list[np.ndarray]:
        """Each draw's inverse maps; of a skin, only the joints the parts of ``sources``
        weigh (zero for the others, which their rows never read)."""
        if not skinned:
            return [posing._inverse(linear[:, d]) for d in range(linear.shape[1])]
        maps = linear[:, 0]
        used = weighed(sources, maps.shape[1])
        inverse = np.zeros_like(maps)
        if len(used):
            inverse[:, used] = posing._inverse(maps[:, used])
        return [inverse]

    # per time: every part's posed normals (3 × V, a few arrays), one part's pair terms
    per_time = sum(64 * mesh.vertex_count for mesh, _ in chosen) \
        + 160 * max(pairs for *_, pairs, _ in parts)
    block = max(1, posing.BLOCK_BYTES // max(per_time, 1))
    wanted = {source for _, source, *_ in parts}
    drawn: dict[int, set] = {}  # per skin (its same_skin index): the glTF meshes it draws
    for _, node in drawing.order:
        if node.skin is not None and node.mesh in wanted:
            drawn.setdefault(drawing.same_skin[node.skin], set()).add(node.mesh)
    joints = {skin: weighed(sources, len(drawing.document.skins[skin].joints))
              for skin, sources in drawn.items()}  # (only these joints' nodes evaluated)
    for first in range(0, len(at), block):
        times = at[first:first + block]
        found = [(index, linear, skinned, weights) for index, linear, skinned, weights, _, _
                 in drawing.draws(channels, times, frozenset(wanted), joints) if index in wanted]
        drawn_by: dict[int, set] = {}  # by the maps' id: nodes of one skin share them
        for index, linear, _, _ in found:
            drawn_by.setdefault(id(linear), set()).add(index)
        draws: dict[int, list] = {}  # per glTF mesh, per draw: (inverses, morph weights)
        inverted: dict[int, list] = {}
        for index, linear, skinned, weights in found:  # (the maps are held: ids stay theirs)
            if id(linear) not in inverted:
                inverted[id(linear)] = inverses_of(linear, skinned, drawn_by[id(linear)])
            draws.setdefault(index, []).extend(
                (inverse, skinned, weights[:, d]) for d, inverse in enumerate(inverted[id(linear)]))
        for number, ((k, source, _, _, _, need), (mesh, _)) in enumerate(zip(parts, chosen)):
            if need is None:
                columns = np.arange(first, first + len(times))
            else:
                columns = need[np.searchsorted(need, first):np.searchsorted(need, first + len(times))]
            if not len(columns):
                continue
            which, none = np.arange(len(columns)), np.zeros(0, dtype=np.int64)
            posed = []
            for inverse, skinned, weights in draws.get(source, []):
                inverse, weights = inverse[columns - first], weights[columns - first]
                empty = np.zeros((0, *inverse.shape[1:]))
                inverses = [(none, empty), (which, inverse)] if skinned else [(which, inverse), (none, empty)]
                cached = weight_rows(number, inverse.shape[1]) if skinned else None
                posed.append(posing._posed_components(mesh, None, inverses, cached, unit=False,
                                                      morph_weights=weights))
            yield k, posed, columns
