"""The normals that reach the rasterizer: node transforms, GPU instances, skins, morphs.

cos φ is a property of the normals a shader interpolates, and those are the mesh's
normals after the vertex stage: morphed by the mesh's target weights, carried through
the skin, and multiplied by the normal matrix of the node (and of each
``EXT_mesh_gpu_instancing`` instance) that draws the mesh. A :class:`Pose` is one such
way of drawing a glTF mesh; :func:`posed_normals` gives a mesh's unit normals in each.

Which poses (``mode``)
    ``rest``: the scene as stored, every node and instance that draws the mesh, no
    animation. ``keyframes``: those, and again at every keyframe time of every glTF
    animation (each animation alone, its channels sampled as the spec interpolates them:
    STEP, LINEAR with slerp for rotations, CUBICSPLINE). ``animation``: the keyframes'
    poses, and every time between them as a proven bound (:mod:`meshprep.motion`). The
    mesh's own (mesh-space) normals always count too, so a file without nodes measures
    as before.

The vertex stage, per the glTF 2.0 specification
    Morph targets first: ``n' = n + Σ w_i ΔN_i`` (targets without ``NORMAL`` leave
    normals alone). An unskinned mesh then goes through the node's world matrix ``M``
    times the instance's ``T · R · S``, normals through the inverse transpose of its
    3 × 3 part. A skinned mesh goes through its joint matrices
    ``J = world(joint) · inverseBindMatrix`` (the skinned node's own transform is
    ignored, which is what the spec's ``world(mesh node)⁻¹ · world(joint) ·
    inverseBindMatrix`` followed by the mesh node's transform comes to), normals through
    ``Σ_k w_k J_k⁻ᵀ``, the weight-blended normal matrices of the joints, as the Khronos
    glTF Sample Viewer does (for rigid joints this is ``Σ_k w_k J_k``, three.js's
    choice). The inverse transpose of the blended matrix instead flips the normal where
    the blend passes through a singular matrix (two joints turned far apart: the
    "candy wrapper"), which no refinement can follow. The result is normalized. A
    mirroring matrix (negative determinant) keeps dot products: its inverse transpose
    is a reflection times a scale, so winding and cos φ are unchanged.

Poses that give the mesh-space normals up to a rotation and a uniform scale (the common
rigid nodes and instances) are dropped: they cannot change any dot product.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshprep import skin
from meshprep.analysis import CHUNK_FACES, face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene
from meshprep.normals import as_float32, unit_length

#: Accepted values of ``mode``.
POSE_MODES = ("rest", "keyframes", "animation")

#: Matrices and weights are compared rounded to this many decimals when poses are deduplicated.
_KEY_DECIMALS = 9


@dataclass(frozen=True)
class Pose:
    """One way a glTF mesh is drawn.

    Attributes
    ----------
    label : ``{"animation": name | None, "time": seconds | None, "node": name,
        "instance": index | None}``
    linear : (3, 3) float64 world linear map of an unskinned draw, or (J, 3, 3) the
        linear parts of the skin's joint matrices
    skinned : whether ``linear`` holds joint matrices
    morph_weights : (T,) float64 target weights
    """

    label: dict
    linear: np.ndarray
    skinned: bool = False
    morph_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))


def scene_poses(scene: Scene, mode: str = "keyframes", between: int = 0,
                at: dict[int, np.ndarray] | None = None) -> list[list[Pose]]:
    """The poses of every mesh of ``scene`` (one list per mesh; empty outside glTF).

    Primitives of one glTF mesh get the same list. ``between``: also sample this many
    evenly spaced times inside each interval between keyframes (the motion a player
    draws between them; see ``benchmarks/bench_between.py``). ``at``: instead, the
    poses at these times (animation index -> (T,) seconds) only. A scene made in
    memory may bring its own (``document["poses"]``: a trimesh scene's nodes,
    :mod:`meshprep.interop`).
    """
    if mode not in POSE_MODES:
        raise ValueError(f"poses {mode!r} is not one of {', '.join(POSE_MODES)}")
    if scene.format == "trimesh":
        return scene.document["poses"]
    if scene.format not in ("gltf", "glb") or not scene.document:
        return [[] for _ in scene.meshes]
    by_mesh = document_poses(scene.document["gltf"], scene.document["buffers"], mode,
                             Path(scene.source), scene.document.get("json"), between, at)
    return [by_mesh.get(index, []) for index, _ in scene.document["sources"]]


def document_poses(document, buffers: list[bytes], mode: str, path: Path = Path(""),
                   source_json: dict | None = None, between: int = 0,
                   at: dict[int, np.ndarray] | None = None) -> dict[int, list[Pose]]:
    """glTF mesh index -> its poses that can change cos φ (see the module docstring).

    Every keyframe time of an animation is evaluated at once (in blocks of
    :data:`BLOCK_BYTES`): the channels sampled for all times, the nodes' world matrices
    level by level of the node tree, every drawing node's and instance's linear map
    (or skin's joint matrices) as one product, and equal poses merged by their keys.

    Parameters
    ----------
    document : a pygltflib ``GLTF2``; buffers : its decoded buffers; path : for messages
    source_json : the file's own JSON, for what pygltflib drops on reading: ``node.weights``
        (a node's own rest morph weights, which take precedence over its mesh's)
    between : times sampled inside each interval between keyframes, besides them
    at : instead of the rest pose and keyframes, the poses at these times (animation
        index -> (T,) seconds)
    """
    drawing = _Drawing(document, buffers, path, source_json)
    samples: list[tuple[str | None, np.ndarray | None, list]] = [(None, None, [])]
    if at is not None:
        samples = [(animation.name or f"animation {number}", np.unique(at[number]),
                    drawing.channels(animation))
                   for number, animation in enumerate(document.animations) if number in at]
    elif mode != "rest":
        for number, animation in enumerate(document.animations):
            channels = drawing.channels(animation)
            times = np.unique(np.concatenate([c[2] for c in channels] or [np.zeros(0)]))
            inside = np.arange(1, between + 1) / (between + 1)
            times = np.unique(np.concatenate(
                [times, (times[:-1, None] + np.diff(times)[:, None] * inside).reshape(-1)]))
            samples.append((animation.name or f"animation {number}", times, channels))
    found: dict[int, list[Pose]] = {}
    seen: set[bytes] = set()
    for animation, times, channels in samples:
        count = 1 if times is None else len(times)
        step = max(1, BLOCK_BYTES // max(drawing.per_time, 1))
        for first in range(0, count, step):
            at = None if times is None else times[first:first + step]
            block = (animation, at, seen, found)
            for mesh, linear, skinned, weights, names, labels in drawing.draws(channels, at):
                _add_poses(block, mesh, linear, skinned, weights, names, labels)
    return found


class _Drawing:
    """What draws each glTF mesh of ``document``, and its linear maps at given times: each
    skinned node's joint matrices, a mesh's other nodes and their instances as one table
    of draws (node, instance matrix, instance label)."""

    def __init__(self, document, buffers: list[bytes], path: Path = Path(""),
                 source_json: dict | None = None) -> None:
        from meshprep.io.gltf import read_accessor  # pygltflib only where a glTF is posed

        self.document, self.path = document, path
        json_nodes = (source_json or {}).get("nodes", [])
        self.node_weights = {i: node["weights"] for i, node in enumerate(json_nodes)
                             if "weights" in node}
        self.read = lambda index: read_accessor(path, document, buffers, index)  # noqa: E731
        self.levels = _node_levels(document, path)
        self.rest_local = _rest_locals(document.nodes)
        morphs_normals = {index: any("NORMAL" in target for p in gltf_mesh.primitives
                                     for target in p.targets or [])
                          for index, gltf_mesh in enumerate(document.meshes)}
        drawing = [index for index, node in enumerate(document.nodes) if node.mesh is not None]
        self.rest_weights = {index: _rest_weights(document, document.nodes[index],
                                                  self.node_weights.get(index))
                             for index in drawing if morphs_normals[document.nodes[index].mesh]}
        rigid: dict[int, list[int]] = {}
        for index in drawing:
            if document.nodes[index].skin is None:
                rigid.setdefault(document.nodes[index].mesh, []).append(index)
        self.tables = {mesh: _draw_table(document, nodes, self.read) for mesh, nodes in rigid.items()}
        self.widths: dict[int, int] = {}  # morph weights per draw of each mesh (0: no morph normals)
        for index in drawing:
            mesh = document.nodes[index].mesh
            self.widths[mesh] = max(self.widths.get(mesh, 0), len(self.rest_weights[index])) \
                if morphs_normals[mesh] else 0
        # in node order: each skinned node's poses, a mesh's rigid draws at its first node
        self.order = [(index, document.nodes[index]) for index in drawing
                      if document.nodes[index].skin is not None
                      or self.tables[document.nodes[index].mesh][0][0] == index]
        self.names = {mesh: [document.nodes[i].name or f"node {i}" for i in table[0]]
                      for mesh, table in self.tables.items()}
        # (an accessor may hold more matrices than the skin has joints: glTF 2.0, 5.28)
        self.inverse_binds = [_inverse_binds(document_skin, self.read)[:len(document_skin.joints), :3, :3]
                              for document_skin in document.skins]
        # skins of the same joints and inverse binds pose alike: each stands for the first
        first: dict[tuple, int] = {}
        self.same_skin = [first.setdefault((tuple(document_skin.joints), binds.tobytes()), k)
                          for k, (document_skin, binds) in enumerate(zip(document.skins,
                                                                         self.inverse_binds))]
        self._read_by: dict[frozenset[int], tuple] = {}  # (:meth:`_reading`)
        #: bytes one time of :meth:`draws` takes
        self.per_time = 3 * 16 * 8 * len(document.nodes) + sum(
            8 * 8 * 9 * len(table[0]) for table in self.tables.values())

    def channels(self, animation) -> list:
        """:func:`_channels` of ``animation``."""
        return _channels(self.document, animation, self.read, self.path,
                         frozenset(self.node_weights))

    def draws(self, channels: list, at: np.ndarray | None,
              meshes: frozenset[int] | None = None,
              joints: dict[int, np.ndarray] | None = None) -> Iterator[tuple]:
        """Per drawing node in node order, at the times ``at`` (T,) of ``channels`` (None:
        the rest pose): ``(mesh, linear (T, D, 3, 3) or joint matrices (T, 1, J, 3, 3),
        skinned, morph weights (T, D, W), node names, instance labels (D,))``; of the
        glTF meshes ``meshes`` only, where given, and of each skin (by its
        :attr:`same_skin` index) in ``joints`` only the joints at those (K,) positions
        (the others zero). Only the nodes those draws read are evaluated: the same
        numbers."""
        document = self.document
        needed, levels = (None, self.levels) if meshes is None else self._reading(meshes, joints)
        local, overrides = _animated_locals(document, self.rest_local, channels, at, needed)
        count = len(local)
        world = _world_matrices(local, levels, in_place=at is not None)  # (a copy of the rest's)
        skins: dict[int, np.ndarray] = {}  # (T, 1, J, 3, 3) per skin: nodes often share one
        for index, node in self.order:
            if meshes is not None and node.mesh not in meshes:
                continue
            width = self.widths[node.mesh]
            if node.skin is not None:
                skin_index = self.same_skin[node.skin]
                if skin_index not in skins:
                    nodes = np.asarray(document.skins[skin_index].joints)
                    chosen = (joints or {}).get(skin_index, slice(None))
                    skins[skin_index] = np.zeros((count, 1, len(nodes), 3, 3))
                    skins[skin_index][:, 0, chosen] = (world[:, nodes[chosen], :3, :3]
                                                       @ self.inverse_binds[skin_index][chosen])
                yield (node.mesh, skins[skin_index], True,
                       _draw_weights([index], width, overrides, self.rest_weights, count),
                       [node.name or f"node {index}"], np.array([-1]))
                continue
            nodes, matrices, labels = self.tables[node.mesh]
            yield (node.mesh, world[:, nodes, :3, :3] @ matrices, False,
                   _draw_weights(nodes, width, overrides, self.rest_weights, count),
                   self.names[node.mesh], labels)

    def _reading(self, meshes: frozenset[int], joints: dict[int, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, list]:
        """The nodes the draws of the glTF ``meshes`` read, (N,) bool (their drawing
        nodes, the joints ``joints`` names of their skins (all where it names none) and
        every ancestor), and the node tree's levels cut to them."""
        if joints is None and meshes in self._read_by:  # (joints differ call to call)
            return self._read_by[meshes]
        needed = np.zeros(len(self.document.nodes), dtype=bool)
        for index, node in self.order:
            if node.mesh in meshes:  # (a skinned node for its morph weights)
                if node.skin is None:
                    needed[self.tables[node.mesh][0]] = True
                else:
                    skin_index = self.same_skin[node.skin]
                    nodes = np.asarray(self.document.skins[skin_index].joints)
                    needed[nodes[(joints or {}).get(skin_index, slice(None))]] = True
                needed[index] = True
        for nodes, parents in reversed(self.levels):  # deepest first: up to the roots
            needed[parents[needed[nodes]]] = True
        found = needed, [(nodes[needed[nodes]], parents[needed[nodes]])
                         for nodes, parents in self.levels]
        if joints is None:
            self._read_by[meshes] = found
        return found


def _draw_weights(nodes: Sequence[int], width: int, overrides: dict, rest_weights: dict,
                  count: int) -> np.ndarray:
    """(T, D, W) morph weights of the drawing ``nodes`` at ``count`` times: animated
    (``overrides``) or as stored; W = ``width`` (0: the mesh has no morph normals)."""
    out = np.zeros((count, len(nodes), width))
    for d, index in enumerate(nodes if width else ()):
        value = np.asarray(overrides.get((index, "weights"), rest_weights[index]), dtype=float)
        value = value[..., :width]
        out[:, d, :value.shape[-1]] = value
    return out


def _add_poses(block: tuple, mesh: int, draws: np.ndarray, skinned: bool, weights: np.ndarray,
               names: Sequence[str], labels: np.ndarray) -> None:
    """Append to ``found`` the poses of ``draws`` (T, D, …) not ``seen`` before.

    ``block``: ``(animation, times (T,) or None, seen, found)``; ``names``, ``labels``: per
    draw (or one for all), the node's name and the instance index (-1: none).
    """
    animation, at, seen, found = block
    for (t, d), key in _pose_keys(mesh, draws, skinned, weights):
        if key not in seen:
            seen.add(key)
            found.setdefault(mesh, []).append(Pose(
                {"animation": animation, "time": None if at is None else float(at[t]),
                 "node": names[d if len(names) > 1 else 0],
                 "instance": None if labels[d if len(labels) > 1 else 0] < 0
                 else int(labels[d])},
                draws[t, d], skinned, weights[t, d].copy()))


def _draw_table(document, nodes: Sequence[int], read) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The draws of unskinned ``nodes`` (drawing one mesh) in node order, each node's
    EXT_mesh_gpu_instancing instances in turn: ``(node (D,), instance R · S (D, 3, 3),
    instance index (D,), -1 for a node without instances)``."""
    instanced = {d: _instance_linears(document.nodes[index], read) for d, index in enumerate(nodes)
                 if (document.nodes[index].extensions or {}).get("EXT_mesh_gpu_instancing")}
    counts = np.ones(len(nodes), dtype=np.int64)
    for d, linears in instanced.items():
        counts[d] = max(len(linears), 1)
    starts = np.cumsum(counts) - counts
    matrices = np.tile(np.eye(3), (int(counts.sum()), 1, 1))
    labels = np.full(len(matrices), -1, dtype=np.int64)
    for d, linears in instanced.items():
        matrices[starts[d]:starts[d] + len(linears)] = linears
        labels[starts[d]:starts[d] + len(linears)] = np.arange(len(linears))
    return np.repeat(np.asarray(nodes, dtype=np.int64), counts), matrices, labels


#: Bytes a block of poses (or keyframe times) may take while it is evaluated.
BLOCK_BYTES = 1 << 26


def posed_normals(mesh: Mesh, poses: Sequence[Pose], out: np.ndarray | None = None) -> np.ndarray:
    """``mesh``'s unit normals in each pose.

    A flat-shaded mesh (``info["normals_source"] == "flat"``: a glTF primitive without
    normals) keeps its normals in every pose: the client computes each face's normal from
    the posed positions, so cos φ stays 1 however the pose moves the corners.

    Poses are evaluated together in blocks of :data:`BLOCK_BYTES` (:func:`_posed_components`);
    each pose's normals are the same numbers however many poses are evaluated with it.

    Parameters
    ----------
    mesh : uses ``normals``, ``target{t}:NORMAL`` attributes and the skin sets
    out : (P, V, 3) float64 to write the normals into (a view of a larger buffer)

    Returns
    -------
    normals : (P, V, 3) float64, unit length (a normal that the pose cancels stays 0)
    """
    if out is None:
        out = np.empty((len(poses), mesh.vertex_count, 3))
    if mesh.info.get("normals_source") == "flat" or not len(poses):
        out[:] = mesh.normals
        return out
    step = max(1, BLOCK_BYTES // (200 * max(mesh.vertex_count, 1)))
    for first in range(0, len(poses), step):
        out[first:first + step] = _posed_components(mesh, poses[first:first + step]).transpose(2, 1, 0)
    return out


class PoseNormals:
    """A mesh's unit normals in each of its poses, evaluated for the vertices a check asks
    for, a block of poses at a time: nothing of P × V is held
    (:class:`meshprep.refine.criterion.NormalSets`, the refiner's pose sets).

    A vertex's posed normal depends on its own data and the pose only, so the numbers are
    those of :func:`posed_normals` however the vertices and poses are grouped.

    Parameters
    ----------
    mesh : its ``normals`` and the attributes posing reads (morph target normals, skin sets)
    poses : the poses
    fixed : (V,) bool, vertices whose normals no pose changes (flat-shaded parts); None: none
    """

    as_read = True  # a tag reads posed normals in the stored and unit forms (pose_minima)

    def __init__(self, mesh: Mesh, poses: Sequence[Pose], fixed: np.ndarray | None = None,
                 inverses: list[tuple[np.ndarray, np.ndarray]] | None = None,
                 turns: dict[str, np.ndarray] | None = None) -> None:
        self.mesh, self.poses, self.fixed = mesh, list(poses), fixed
        self.inverses = _inverses(self.poses) if inverses is None else inverses
        self.turns = {} if turns is None else turns  # (:func:`rigid_turns`: its poses' turns)

    def rigid(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """How far the poses can turn the (K,) int64 ``vertices``' normals apart
        (:func:`rigid_turns`): (K,) int64 groups (-1: none), (K,) float64 each group's
        angle, and (K, 3) float64 the unit normals they are posed from; None where
        morph targets change the normals."""
        found = rigid_groups(self.mesh, self.inverses, self.turns, vertices)
        if found is not None and self.fixed is not None:  # (posed as stored: not bounded here)
            found[0][self.fixed[vertices]] = -1
        return found

    def blocks(self, vertices: np.ndarray, rows: int) -> Iterator[np.ndarray]:
        """(B, K, 3) float64 normals of the (K,) int64 ``vertices`` in consecutive blocks
        of B poses, in pose order; blocks sized to :data:`BLOCK_BYTES` with ``rows``
        normals gathered per pose from each."""
        chosen = _posing_part(self.mesh, vertices)
        fixed = None if self.fixed is None else np.flatnonzero(self.fixed[vertices])
        skinned = self.inverses[1][1]  # (S, J, 3, 3): the skin's weights built once
        weights = _weight_matrix(chosen, skinned.shape[1]) if len(skinned) else None
        step = max(1, BLOCK_BYTES // (200 * len(vertices) + 48 * rows + 1))
        for first in range(0, len(self.poses), step):
            stop = min(first + step, len(self.poses))
            inverses = [(which[(which >= first) & (which < stop)] - first,
                         inverse[(which >= first) & (which < stop)])
                        for which, inverse in self.inverses]
            block = np.ascontiguousarray(_posed_components(
                chosen, self.poses[first:stop], inverses, weights).transpose(2, 1, 0))
            if fixed is not None and len(fixed):
                block[:, fixed] = chosen.normals[fixed]
            yield block

    def take(self, kept: np.ndarray) -> PoseNormals:
        """The posed normals of the vertices ``kept`` (int64 indices), in that order."""
        return PoseNormals(_posing_part(self.mesh, kept), self.poses,
                           None if self.fixed is None else self.fixed[kept], self.inverses,
                           self.turns)


def rigid_turns(mesh: Mesh, inverses: list[tuple[np.ndarray, np.ndarray]],
                known: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Groups of ``mesh``'s vertices that every pose maps by one matrix up to a positive
    scale, and how far the poses can turn two unit normals of a group apart.

    A node's poses map all vertices by one matrix; a skin's, the vertices bound to one
    joint alone (by weights of one sign) by that joint's ``J⁻ᵀ`` times their weight. For
    such a matrix ``A = Q · c(I + F)`` (polar form: ``Q`` orthogonal, dots kept; ``F``
    symmetric, ``‖F‖ ≤ δ = (σ₁ − σ₃)/(σ₁ + σ₃)`` from the singular values), ``A n`` lies
    within ``arcsin δ`` of ``Q n`` for a unit ``n``, so the angle between two posed unit
    normals is at most their angle at rest plus ``2 arcsin δ``: the *turn* (the largest
    over the poses). Blends of several joints, and morph targets (which change the
    normals themselves), are not covered: their vertices are in no group.

    Parameters
    ----------
    inverses : :func:`_inverses` of the poses
    known : the turns of the poses' maps found so far (filled in)

    Returns
    -------
    group : (V,) int64, equal for vertices of one group, -1 for none
    turn : (V,) float64 radians, each vertex's group's turn (π for none)
    """
    (_, plain), (_, skinned) = inverses
    if "plain" not in known:
        known["plain"] = np.array(_turn(plain) if len(plain) else 0.0)
    count = mesh.vertex_count
    if not len(skinned):
        return np.zeros(count, dtype=np.int64), np.full(count, float(known["plain"]))
    group, joint = joint_groups(mesh, skinned.shape[1])
    alone = joint >= 0
    turn = np.full(count, np.pi)
    if alone.any():
        if "joints" not in known:
            known["joints"] = np.array([_turn(skinned[:, j]) for j in range(skinned.shape[1])])
        turn[alone] = np.maximum(known["joints"][joint[alone]], known["plain"])
    return group, turn


def rigid_groups(mesh: Mesh, inverses: list[tuple[np.ndarray, np.ndarray]],
                 known: dict[str, np.ndarray], vertices: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """:func:`rigid_turns` of ``mesh`` (of its ``vertices`` only, where given) with the
    unit normals the bounds start from: (V,) int64 groups (-1 also where a normal is
    zero), (V,) float64 turns, (V, 3) float64 unit normals; None where morph targets
    change the normals."""
    if _morphs_normals(mesh):
        return None
    if vertices is not None:
        mesh = _posing_part(mesh, vertices)
    group, turn = rigid_turns(mesh, inverses, known)
    unit = unit_length(mesh.normals)
    group[~unit.any(axis=1)] = -1
    return group, turn, unit


def _morphs_normals(mesh: Mesh) -> bool:
    """Whether morph targets of ``mesh`` change its normals (no rigid bound then)."""
    return any(name.endswith(":NORMAL") for name in mesh.attributes)


def joint_groups(mesh: Mesh, joint_count: int) -> tuple[np.ndarray, np.ndarray]:
    """The vertices of ``mesh`` a skin of ``joint_count`` joints maps by one joint alone,
    by weights of one sign (so by that joint's normal matrix times their sum).

    Returns
    -------
    group : (V,) int64, ``2 · joint + (the weights' sum < 0)``, -1 for a blend of joints,
        no weight, or a joint past the skin
    joint : (V,) int64, that joint (-1 for none)
    """
    count = mesh.vertex_count
    joints, weights = skin.influences(mesh.attributes)
    nonzero = weights != 0
    first = joints[np.arange(count), np.argmax(nonzero, axis=1)] if joints.shape[1] else \
        np.zeros(count, dtype=np.int64)
    total = np.where(nonzero, weights, 0.0).sum(axis=1)
    alone = ((joints == first[:, None]) | ~nonzero).all(axis=1) & nonzero.any(axis=1) \
        & np.isfinite(total) & (total != 0) & (first >= 0) & (first < joint_count)
    return np.where(alone, 2 * first + (total < 0), -1), np.where(alone, first, -1)


def turned_dots(rest: np.ndarray, turn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The range ``[cos(α + turn), cos(max(α − turn, 0))]`` of a posed dot of unit normals
    whose dot at rest is ``rest`` (``α`` its angle), ``turn`` as :func:`rigid_turns` gives
    it (arrays that broadcast)."""
    angle = np.arccos(np.clip(rest, -1.0, 1.0))
    return np.cos(np.minimum(angle + turn, np.pi)), np.cos(np.maximum(angle - turn, 0.0))


def edges_of(faces: np.ndarray, count: int) -> np.ndarray:
    """(E, 2) int64 the distinct edges of the (F, 3) ``faces`` over ``count`` vertices,
    lower index first, in order."""
    ends = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    span = max(count, 1)
    key = np.unique(ends.min(axis=1) * span + ends.max(axis=1))
    return np.stack([key // span, key % span], axis=1)


def _turn(maps: np.ndarray) -> float:
    """``2 arcsin δ`` over the (P, 3, 3) ``maps`` (:func:`rigid_turns`); π where one is
    singular or not finite."""
    low, high = _singular_extremes(maps)
    if not (low > 0).all():
        return float(np.pi)
    return turn_of_spread(float(((high - low) / (high + low)).max()))


def condition_numbers(maps: np.ndarray) -> np.ndarray:
    """(P,) ``σ₁ / σ₃`` of the (P, 3, 3) ``maps``; inf where one is singular or not finite."""
    low, high = _singular_extremes(maps)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(low > 0, high / low, np.inf)


def turn_of_spread(spread: float) -> float:
    """``2 arcsin δ`` for ``δ = (σ₁ − σ₃)/(σ₁ + σ₃)`` (:func:`rigid_turns`), π from δ = 1; δ
    gets 1e-12 for the eigenvalues' own rounding."""
    spread += 1e-12
    return float(np.pi) if not spread < 1 else 2.0 * float(np.arcsin(spread))


def _singular_extremes(maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P,) the smallest and largest singular values of (P, 3, 3) ``maps``, each map
    scaled to entries ≤ 1 first (no overflow; ratios do not depend on scale); NaN
    where a map is not finite."""
    with np.errstate(all="ignore"):
        largest = np.abs(maps).max(axis=(1, 2))[:, None, None]
        scaled = maps / np.where(largest > 0, largest, 1.0)
        finite = np.isfinite(scaled).all(axis=(1, 2))
        squares = np.linalg.eigvalsh(np.where(finite[:, None, None], scaled, 0.0).swapaxes(-1, -2)
                                     @ np.where(finite[:, None, None], scaled, 0.0))  # σ², ascending
        squares[~finite] = np.nan
        return np.sqrt(squares[:, 0]), np.sqrt(squares[:, 2])


def _posing_part(mesh: Mesh, vertices: np.ndarray) -> Mesh:
    """The vertices ``vertices`` of ``mesh`` with what posing reads (normals, attributes),
    no faces."""
    return Mesh(positions=mesh.positions[vertices], faces=np.empty((0, 3), dtype=np.int64),
                normals=mesh.normals[vertices], name=mesh.name,
                attributes={key: values[vertices] for key, values in mesh.attributes.items()})


def _posed_components(mesh: Mesh, poses: Sequence[Pose] | None,
                      inverses: Sequence[np.ndarray] | None = None, skin_weights=None,
                      unit: bool = True, morph_weights: np.ndarray | None = None) -> np.ndarray:
    """(3, V, P) float64: the x, y and z of ``mesh``'s unit normals in each pose (``unit``
    False: before they are scaled to unit length).

    ``inverses``: :func:`_inverses` of ``poses``, where the caller poses several meshes
    alike; ``skin_weights``: :func:`_weight_matrix` of ``mesh``, where the caller poses it in
    several blocks; ``morph_weights`` (P, W): the poses' target weights, with ``inverses``,
    instead of ``poses`` (None).

    Morph targets as one sum over targets for all poses; skins as one sparse product of
    the (V, J) vertex weights with the joint normal matrices ``J_k⁻ᵀ`` of every pose;
    node and instance maps as one product. Components apart, so that every later step
    runs over contiguous (V, P) arrays.
    """
    if morph_weights is None:
        count = max((len(pose.morph_weights) for pose in poses), default=0)
        weights = np.zeros((len(poses), count))
        for p, pose in enumerate(poses):
            weights[p, :len(pose.morph_weights)] = pose.morph_weights
    else:
        weights, count = morph_weights, morph_weights.shape[1]
    normals = mesh.normals.T[:, :, None]  # (3, V, 1), broadcast over poses
    for t in range(count):
        delta = mesh.attributes.get(f"target{t}:NORMAL")
        if delta is not None and weights[:, t].any():
            normals = normals + delta.T[:, :, None] * weights[:, t]
    out = np.empty((3, mesh.vertex_count, len(weights)))
    for kind, (which, inverse) in zip((False, True), inverses or _inverses(poses)):
        if not len(which):
            continue
        part = normals if normals.shape[2] == 1 else normals[:, :, which]
        if kind:
            # Σ w_k · J_k^-T: the weight-blended normal matrices of the joints,
            # (V, J) sparse weights times (J, 3·3·P) inverse-transposed joint matrices
            joint_count = inverse.shape[1]
            blended = ((_weight_matrix(mesh, joint_count) if skin_weights is None else skin_weights)
                       @ inverse.transpose(1, 3, 2, 0).reshape(joint_count, -1))
            blended = blended.reshape(mesh.vertex_count, 3, 3, len(which))
            for a in range(3):
                out[a][:, which] = (blended[:, a, 0] * part[0] + blended[:, a, 1] * part[1]
                                    + blended[:, a, 2] * part[2])
        else:  # n M^-1 = (M^-T n^T)^T
            for a in range(3):
                out[a][:, which] = (part[0] * inverse[:, 0, a] + part[1] * inverse[:, 1, a]
                                    + part[2] * inverse[:, 2, a])
    return _unit_components(out) if unit else out


def _inverses(poses: Sequence[Pose]) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(which, inverses)`` of the unskinned poses, then of the skinned ones: their
    indices in ``poses`` and (P, 3, 3) or (P, J, 3, 3) inverses of their linear maps."""
    skinned = np.array([pose.skinned for pose in poses])
    out = []
    for kind in (False, True):
        which = np.flatnonzero(skinned == kind)
        linear = np.array([poses[i].linear for i in which]) if len(which) else np.zeros((0, 3, 3))
        out.append((which, _inverse(linear)))
    return out


def _weight_matrix(mesh: Mesh, joint_count: int):
    """(V, J) scipy.sparse CSR matrix of ``mesh``'s skin weights (equal joints of a vertex
    summed)."""
    from scipy.sparse import csr_matrix

    joints, weights = skin.influences(mesh.attributes)
    if joints.size and int(joints.max()) >= joint_count:
        raise MeshprepError(f"mesh {mesh.name!r}: a vertex names joint {int(joints.max())}, "
                            f"its skin has {joint_count}")
    rows = np.repeat(np.arange(mesh.vertex_count), joints.shape[1])
    return csr_matrix((weights.reshape(-1), (rows, joints.reshape(-1))),
                      shape=(mesh.vertex_count, joint_count))


def pose_minima(meshes: Sequence[Mesh], poses: Sequence[Pose], as_read: bool = False
                ) -> np.ndarray:
    """(M, P) float64: the lowest cos φ of each mesh's faces in each pose (1 without faces).

    ``as_read``: over the posed normals and their float32 rounding, each as computed and
    scaled to unit length again, as :func:`meshprep.export.achieved_theta` reads a mesh.
    Those forms move a dot by less than :data:`_AS_READ_WINDOW`, so they are computed only
    for the edges whose posed dot is within it of its pose's lowest (the same minima).

    Meshes drawn alike (a glTF mesh's primitives) share each block's pose matrices.
    Evaluated in blocks of poses whose posed normals and gathered corners stay within
    :data:`BLOCK_BYTES`, edges (each once, :func:`_edges_that_can_be_lowest`) in blocks of
    :data:`meshprep.analysis.CHUNK_FACES`.
    """
    out = np.ones((len(meshes), len(poses)))
    posed = [m for m, mesh in enumerate(meshes)
             if len(mesh.faces) and mesh.info.get("normals_source") != "flat"]
    for m, mesh in enumerate(meshes):
        if m not in posed and len(mesh.faces):
            out[m] = _min_cos_phi(mesh.normals, mesh.faces)  # flat: as in mesh space
    if not posed or not len(poses):
        return out
    # each mesh's edges that can matter, over the vertices they use (posed alone: a
    # vertex's posed normal is the same numbers whatever is posed with it)
    parts, inverses, turns = {}, _inverses(poses), {}
    for m in posed:
        used, local = np.unique(_edges_that_can_be_lowest(meshes[m], inverses, turns),
                                return_inverse=True)
        parts[m] = _posing_part(meshes[m], used), local.reshape(-1, 2)
    per_pose = max(200 * part.vertex_count + 64 * min(len(edges), CHUNK_FACES)
                   for part, edges in parts.values())
    step = max(1, BLOCK_BYTES // per_pose)
    for first in range(0, len(poses), step):
        block = poses[first:first + step]
        inverses = _inverses(block)
        for m in posed:
            part, edges = parts[m]
            x, y, z = components = _posed_components(part, block, inverses)
            low = out[m, first:first + step]
            near = []  # (first corners, second corners, poses) of edges near their pose's lowest
            for start in range(0, len(edges), CHUNK_FACES):
                a, b = edges[start:start + CHUNK_FACES].T
                dot = x[a] * x[b]
                dot += y[a] * y[b]
                dot += z[a] * z[b]
                np.minimum(low, dot.min(axis=0), out=low)
                if as_read:  # (the lowest only falls: this keeps every edge that can matter)
                    rows, at = np.nonzero(dot < low + _AS_READ_WINDOW)
                    near.append((a[rows], b[rows], at))
            if near:
                a, b, at = (np.concatenate(part) for part in zip(*near))
                np.minimum.at(low, at, _read_dots(components[:, a, at], components[:, b, at]))
    return out


def _edges_that_can_be_lowest(mesh: Mesh, inverses: list[tuple[np.ndarray, np.ndarray]],
                              turns: dict[str, np.ndarray]) -> np.ndarray:
    """(E, 2) int64: ``mesh``'s edges, each once, less those no pose can make the lowest.

    Rigidly posed edges (:func:`rigid_turns`) have a posed dot within
    ``[cos(α + turn), cos(max(α − turn, 0))]`` in every pose (``inverses``, ``turns``:
    the poses' :func:`_inverses` and their turns so far). Each pose's lowest dot is
    then at most the smallest upper end ``U``, so an edge whose lower end clears ``U`` by
    the forms' window (:data:`_AS_READ_WINDOW`) and 1e-7 for rounding is neither a pose's
    lowest nor near it (:func:`pose_minima` gives the same minima without it). The dot of
    ``(a, b)`` is the dot of ``(b, a)``, bit for bit: each edge once.
    """
    pairs = edges_of(mesh.faces, mesh.vertex_count)
    found = rigid_groups(mesh, inverses, turns) if len(pairs) else None
    if found is None:
        return pairs
    group, turn, unit = found
    a, b = pairs.T
    rigid = (group[a] == group[b]) & (group[a] >= 0)
    if not rigid.any():
        return pairs
    a, b = a[rigid], b[rigid]
    lower, upper = turned_dots(np.einsum("ij,ij->i", unit[a], unit[b]), turn[a])
    cleared = np.zeros(len(pairs), dtype=bool)
    cleared[np.flatnonzero(rigid)] = lower >= upper.min() + _AS_READ_WINDOW + 1e-7
    return pairs[~cleared]


def faces_that_can_be_low(mesh: Mesh, poses: Sequence[Pose], theta: float | None,
                          window: float) -> np.ndarray:
    """(F',) int64: the faces of ``mesh`` that can be, in some pose of ``poses``, the
    lowest of that pose or below ``theta`` (None: no level) by a reader whose cos φ is
    within ``window`` of the float64 one; in order.

    A face of one rigid group (:func:`rigid_turns`) has its cos φ, the least of its
    edges' dots, within ``[L, U]`` in every pose (the least of its edges' turned ranges,
    :func:`turned_dots`), so every pose's lowest is at most the smallest ``U`` of such
    faces. One whose ``L`` clears that and ``theta`` by ``window`` and 1e-7 (rounding) is
    neither, in any reader's rounding; the others are kept.
    """
    faces = mesh.faces
    every = np.arange(len(faces))
    if not len(faces) or not len(poses) or _morphs_normals(mesh):  # (before inverting the poses)
        return every
    group, turn, unit = rigid_groups(mesh, _inverses(poses), {})
    corners = group[faces]
    rigid = np.flatnonzero((corners[:, 0] == corners[:, 1]) & (corners[:, 1] == corners[:, 2])
                           & (corners[:, 0] >= 0))
    if not len(rigid):
        return every
    a, b, c = (unit[faces[rigid, k]] for k in range(3))
    rest = np.stack([np.einsum("ij,ij->i", a, b), np.einsum("ij,ij->i", b, c),
                     np.einsum("ij,ij->i", c, a)], axis=1)
    lower, upper = turned_dots(rest, turn[faces[rigid, :1]])
    floor = float(upper.min()) if theta is None else max(float(upper.min()), theta)
    kept = np.ones(len(faces), dtype=bool)
    kept[rigid[lower.min(axis=1) >= floor + window + 1e-7]] = False
    return np.flatnonzero(kept)


#: The float32 rounding of unit vectors moves their dot by at most 2⁻²³ and scaling the
#: rounded ones to unit length by less than 2⁻²² more: a form read of posed normals
#: (:func:`pose_minima`'s ``as_read``) is within this of their float64 dot.
_AS_READ_WINDOW = 2.0 ** -21


def _read_dots(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """(K,) the lowest dot of the (3, K) posed normal pairs in the forms a reader holds them
    (float32 rounding, and each form scaled to unit length), computed as
    :func:`pose_minima` computes the float64 ones."""
    low = None
    for form in (as_float32, _unit_components, lambda c: _unit_components(as_float32(c))):
        (x, y, z), (u, v, w) = form(first), form(second)
        dot = x * u
        dot += y * v
        dot += z * w
        low = dot if low is None else np.minimum(low, dot)
    return low


def _unit_components(components: np.ndarray) -> np.ndarray:
    """(3, V, P) normals, as :func:`_posed_components` gives them, scaled to unit length
    (zero ones stay zero)."""
    x, y, z = components
    length = np.sqrt(x * x + y * y + z * z)
    return np.divide(components, length, out=np.zeros_like(components), where=length > 0)


def worst_pose(mesh: Mesh, poses: Sequence[Pose]) -> dict:
    """The pose with the lowest cos φ, mesh space included.

    Returns
    -------
    ``{"cos_phi": float | None, "animation", "time", "node", "instance"}``; ``node`` is
    None for mesh space (which wins ties), ``cos_phi`` None without faces
    """
    return _worst(mesh, poses, pose_minima([mesh], poses)[0])


def _worst(mesh: Mesh, poses: Sequence[Pose], minima: np.ndarray) -> dict:
    """:func:`worst_pose` from ``minima``, the (P,) :func:`pose_minima` of ``mesh``."""
    best = {"cos_phi": _min_cos_phi(mesh.normals, mesh.faces), "animation": None,
            "time": None, "node": None, "instance": None}
    if best["cos_phi"] is None or not len(poses):
        return best
    lowest = int(np.argmin(minima))  # the first of equal poses
    if minima[lowest] < best["cos_phi"]:
        best = {"cos_phi": float(minima[lowest]), **poses[lowest].label}
    return best


def covered(scene: Scene, mode: str) -> str:
    """The poses ``mode`` covers in ``scene``: ``keyframes`` or ``animation`` only where it
    has animations."""
    document = (scene.document or {}).get("gltf") if scene.format in ("gltf", "glb") else None
    return mode if mode != "rest" and document and document.animations else "rest"


def describe(poses: Sequence[Pose], mode: str) -> dict:
    """What a tag's Θ covers, for tags and reports.

    Parameters
    ----------
    poses : the poses Θ was measured in; mode : :func:`covered`

    Returns
    -------
    ``{"mode": "rest" | "keyframes" | "animation", "count": distinct normal sets measured (mesh space
    included), "animations": names of the animations with a pose that changes cos φ}``
    """
    animations = sorted({p.label["animation"] for p in poses} - {None})
    return {"mode": mode, "count": 1 + len(poses), "animations": animations}


#: A drawn pose is worth a warning when its cos φ is this much below mesh space's (less is
#: float rounding of the transformed normals).
WARN_MARGIN = 1e-6


def scene_summary(scene: Scene, mode: str = "keyframes", between: int = 0
                  ) -> tuple[list[dict], dict, list[str]]:
    """The worst pose of each mesh of ``scene``, of the scene, and the warnings they call for.

    ``between``: also sample this many times inside each interval between keyframes
    (:func:`scene_poses`): a measurement of the interpolated motion, not a bound.

    Returns
    -------
    per_mesh : one :func:`worst_pose` result per mesh
    summary : :func:`describe` of every pose measured, plus ``worst`` (the lowest of
        ``per_mesh``, with its ``mesh`` name; None without faces) and ``between``
    warnings : one line per mesh whose drawn cos φ is below its mesh-space one, and per
        tagged mesh whose sampled motion between keyframes goes below its tag's Θ
    """
    mesh_poses = scene_poses(scene, mode, between)
    alike: dict[int, list[int]] = {}  # meshes posed alike (one pose list): evaluated together
    for index, found in enumerate(mesh_poses):
        alike.setdefault(id(found), []).append(index)
    per_mesh: list[dict] = [{}] * len(scene.meshes)
    from meshprep.refine.limits import check_pose_work  # (refine imports this module)

    for members in alike.values():
        found = mesh_poses[members[0]]
        faces = sum(scene.meshes[i].face_count for i in members)
        check_pose_work(len(found), faces, f"{faces:,} faces of mesh "
                        f"{', '.join(scene.meshes[i].name for i in members)!r}")
        minima = pose_minima([scene.meshes[i] for i in members], found)
        for i, low in zip(members, minima):
            per_mesh[i] = _worst(scene.meshes[i], found, low)
    named = [w | {"mesh": m.name} for w, m in zip(per_mesh, scene.meshes)]
    measured = [w for w in named if w["cos_phi"] is not None]
    distinct = {id(found): found for found in mesh_poses}.values()
    summary = {**describe([p for found in distinct for p in found], covered(scene, mode)),
               "worst": min(measured, key=lambda w: w["cos_phi"]) if measured else None,
               "between": between}
    rest = [_min_cos_phi(m.normals, m.faces) for m in scene.meshes]
    warnings = [
        f"mesh {w['mesh']!r} reaches only cos φ = {w['cos_phi']:.6f} as drawn "
        f"({format_pose(w)}); the statistics below are in mesh space"
        for w, low in zip(named, rest)
        if w["node"] is not None and low is not None and w["cos_phi"] < low - WARN_MARGIN]
    if between:
        warnings += between_warnings(
            scene.meshes, [w["cos_phi"] for w in named],
            [f"({between} times sampled per interval) cos φ reaches {w['cos_phi']:.6f} "
             f"({format_pose(w)})" if w["cos_phi"] is not None else "" for w in named])
    return per_mesh, summary, warnings


def between_warnings(meshes: Sequence[Mesh], lowest: Sequence[float | None],
                     found: Sequence[str]) -> list[str]:
    """One line per tagged mesh whose ``lowest`` cos φ between keyframes (None: not
    measured) is below its tag's Θ, which holds at the keyframes; ``found`` says how it
    was measured and where, per mesh."""
    return [f"mesh {mesh.name!r}: its tag's Θ = {mesh.tags['theta']:.6g} holds at the "
            f"keyframes; between them {text}"
            for mesh, low, text in zip(meshes, lowest, found)
            if mesh.tags and isinstance(mesh.tags.get("theta"), float) and low is not None
            and low < mesh.tags["theta"] - WARN_MARGIN]


def format_pose(worst: dict) -> str:
    """One line naming where a :func:`worst_pose` result comes from."""
    if worst["node"] is None:
        return "mesh space"
    where = f"node {worst['node']!r}"
    if worst["instance"] is not None:
        where += f" instance {worst['instance']}"
    if worst["animation"] is not None:
        where += f", animation {worst['animation']!r} at t = {worst['time']:.4g} s"
    return where


def _inverse(linear: np.ndarray) -> np.ndarray:
    """The inverse of (..., 3, 3) transforms; one line where a transform is singular (a
    scale of 0: its normals are undefined, so no Θ can be promised there) or singular as
    float32 holds it, or beyond float32's range: readers compose and invert transforms in
    float32, and within that range neither the inverse nor the normals it maps (squared,
    to normalize them) overflow or underflow float64."""
    with np.errstate(over="ignore"):
        stored = linear.astype(np.float32)
    if not np.isfinite(stored).all():
        reach = float(np.abs(linear).max())
        raise MeshprepError(f"a node, instance or joint transform reaches {reach:.3g}, beyond "
                            "float32's range (3.4e+38), in which readers compose transforms")
    try:
        if (np.linalg.det(stored.astype(np.float64)) == 0).any():
            raise np.linalg.LinAlgError
        return np.linalg.inv(linear)
    except np.linalg.LinAlgError:
        raise MeshprepError("a node, instance or joint transform is singular (a scale of 0?) "
                            "as float32 holds it: its normals are undefined") from None


def _min_cos_phi(normals: np.ndarray, faces: np.ndarray) -> float | None:
    return float(face_cos_phi(normals, faces)[0].min()) if len(faces) else None


def _pose_keys(mesh: int, draws: np.ndarray, skinned: bool, weights: np.ndarray
               ) -> list[tuple[tuple[int, int], bytes]]:
    """``((time, draw), key)`` of each pose of a block that can change cos φ, keys under
    which equal poses meet (first of a block's equal ones only).

    Parameters
    ----------
    draws : (T, D, 3, 3) linear maps (D draws: nodes, instances), or (T, 1, J, 3, 3)
        joint matrices
    weights : (T, D, W) morph weights
    """
    count, width = draws.shape[:2]
    if skinned:
        shape = draws.reshape(count, width, -1)
        keep = np.ones((count, width), dtype=bool)
    else:
        # Normalized dot products of N n depend on N^T N up to scale only (N = M^-T).
        normal_map = _inverse(draws).swapaxes(-1, -2)
        gram = normal_map.swapaxes(-1, -2) @ normal_map
        shape = gram * (3.0 / np.trace(gram, axis1=-2, axis2=-1))[..., None, None]
        rigid = np.all(np.abs(shape - np.eye(3)) <= 1e-12, axis=(-2, -1))
        keep = ~(rigid & ~weights.any(axis=2))
        shape = shape.reshape(count, width, 9)
    rows = np.concatenate([np.round(shape, _KEY_DECIMALS), np.round(weights, _KEY_DECIMALS)],
                          axis=2)
    flagged = np.concatenate([rows, np.full((count, width, 1), float(skinned)),
                              np.full((count, width, 1), float(mesh))], axis=2)
    times, instances = np.nonzero(keep)
    chosen = np.ascontiguousarray(flagged[times, instances])
    raw = chosen.view(np.dtype((np.void, chosen.shape[1] * 8))).reshape(-1)
    _, first = np.unique(raw, return_index=True)
    first.sort()
    return [((int(times[i]), int(instances[i])), raw[i].tobytes()) for i in first]


def _rest_weights(document, node, own: list[float] | None) -> list[float]:
    """A node's morph weights as stored: its own (``own``, read from the file's JSON:
    pygltflib's ``Node`` has no ``weights`` field), else its mesh's, else zeros."""
    gltf_mesh = document.meshes[node.mesh]
    if own:
        return list(own)
    if gltf_mesh.weights:
        return list(gltf_mesh.weights)
    return [0.0] * max((len(p.targets or []) for p in gltf_mesh.primitives), default=0)


def _inverse_binds(document_skin, read) -> np.ndarray:
    """(J, 4, 4) inverse bind matrices of a skin (identity where none are given)."""
    count = len(document_skin.joints)
    if document_skin.inverseBindMatrices is None:
        return np.broadcast_to(np.eye(4), (count, 4, 4))
    return read(document_skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)


def _instance_linears(node, read) -> np.ndarray:
    """(I, 3, 3) ``R · S`` of each EXT_mesh_gpu_instancing instance of ``node`` (none: I = 0)."""
    extension = (node.extensions or {}).get("EXT_mesh_gpu_instancing")
    if not extension:
        return np.zeros((0, 3, 3))
    attributes = extension.get("attributes", {})
    counts = [read(i) for i in attributes.values()]
    count = len(counts[0]) if counts else 0
    rotations = read(attributes["ROTATION"]) if "ROTATION" in attributes \
        else np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))
    scales = read(attributes["SCALE"]) if "SCALE" in attributes else np.ones((count, 3))
    return _rotation(rotations) * np.asarray(scales, dtype=float)[:, None, :]


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotations of (…, 4) unit quaternions (x, y, z, w)."""
    q = np.asarray(quaternion, dtype=float)
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def _trs(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(…, 4, 4) ``T · R · S`` from (…, 3), (…, 4), (…, 3)."""
    shape = np.broadcast_shapes(translation.shape[:-1], rotation.shape[:-1], scale.shape[:-1])
    matrix = np.zeros((*shape, 4, 4))
    matrix[..., :3, :3] = _rotation(rotation) * scale[..., None, :]
    matrix[..., :3, 3] = translation
    matrix[..., 3, 3] = 1.0
    return matrix


def _trs_of(node) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A node's stored translation, rotation and scale (glTF defaults where absent)."""
    return (np.asarray(node.translation or (0.0, 0.0, 0.0), dtype=float),
            np.asarray(node.rotation or (0.0, 0.0, 0.0, 1.0), dtype=float),
            np.asarray(node.scale or (1.0, 1.0, 1.0), dtype=float))


def _rest_locals(nodes) -> np.ndarray:
    """(N, 4, 4) local transform of every node as stored, all nodes at once."""
    if not nodes:
        return np.zeros((0, 4, 4))
    local = _trs(np.array([node.translation or (0.0, 0.0, 0.0) for node in nodes], dtype=float),
                 np.array([node.rotation or (0.0, 0.0, 0.0, 1.0) for node in nodes], dtype=float),
                 np.array([node.scale or (1.0, 1.0, 1.0) for node in nodes], dtype=float))
    given = [index for index, node in enumerate(nodes) if node.matrix is not None]
    if given:
        local[given] = np.array([nodes[i].matrix for i in given], dtype=float
                                ).reshape(-1, 4, 4).transpose(0, 2, 1)
    return local


def _animated_locals(document, rest_local: np.ndarray, channels: list, at: np.ndarray | None,
                     needed: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Every node's local matrix at each time of ``at`` (None: the rest pose alone); the
    channels of the nodes ``needed`` (N,) bool only, where given (the others as stored).

    Returns
    -------
    local : (T, N, 4, 4) float64; overrides : ``(node, path) -> (T, width)`` sampled values
    """
    if at is None:
        return rest_local[None], {}
    overrides = {(node, path): _interpolate(times, values, interpolation, at, path == "rotation")
                 for node, path, times, values, interpolation in channels
                 if needed is None or needed[node]}
    local = np.repeat(rest_local[None], len(at), axis=0)
    for node in {node for node, path in overrides if path != "weights"}:
        if document.nodes[node].matrix is not None:
            continue  # a node with a matrix cannot be animated (glTF 2.0, 3.7.2.1)
        stored = _trs_of(document.nodes[node])
        translation, rotation, scale = (
            overrides.get((node, path), np.broadcast_to(value, (len(at), len(value))))
            for path, value in zip(("translation", "rotation", "scale"), stored))
        local[:, node] = _trs(translation, rotation, scale)
    return local, overrides


def _node_levels(document, path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """The node tree as levels: ``(nodes, their parents)`` for depth 1, 2, …; depth-0
    nodes (roots) are the rest.

    Raises
    ------
    MeshprepError
        when a node is its own ancestor (the tree never reaches it from a root)
    """
    count = len(document.nodes)
    parents = np.full(count, -1, dtype=np.int64)
    for index, node in enumerate(document.nodes):
        for child in node.children or []:
            parents[child] = index
    # children grouped by parent (CSR), so each level costs its own size only
    order = np.argsort(parents, kind="stable")
    sorted_parents = parents[order]
    levels = []
    reached = parents < 0
    frontier = np.flatnonzero(reached)
    while len(frontier):
        starts = np.searchsorted(sorted_parents, frontier, side="left")
        lengths = np.searchsorted(sorted_parents, frontier, side="right") - starts
        offsets = np.repeat(starts - np.cumsum(lengths) + lengths, lengths)
        children = order[offsets + np.arange(int(lengths.sum()))]
        reached[children] = True
        if len(children):
            levels.append((children, parents[children]))
        frontier = children
    if not reached.all():
        raise MeshprepError(f"{path}: node {int(np.flatnonzero(~reached)[0])} is its own "
                            f"ancestor (the node hierarchy has a cycle)")
    return levels


def _world_matrices(local: np.ndarray, levels: list[tuple[np.ndarray, np.ndarray]],
                    in_place: bool = False) -> np.ndarray:
    """(T, N, 4, 4) world matrix of every node at each time, level by level (``in_place``:
    into ``local``, which the caller no longer needs)."""
    world = local if in_place else local.copy()
    for nodes, parents in levels:
        world[:, nodes] = world[:, parents] @ local[:, nodes]
    return world


#: Node properties a channel or an animation pointer may move that change normals.
_NODE_PATHS = ("translation", "rotation", "scale", "weights")

#: KHR_animation_pointer targets that cannot change any vertex normal (materials, cameras,
#: lights, node visibility): not sampled.
_INERT_POINTERS = re.compile(r"/(materials|cameras|textures|images|samplers|extensions/"
                             r"KHR_lights_punctual)/|/nodes/\d+/extensions/KHR_node_visibility/")


def _channels(document, animation, read, path: Path = Path(""), own_weights: frozenset = frozenset()
              ) -> list[tuple[int, str, np.ndarray, np.ndarray, str]]:
    """``(node, path, times (K,), values (K or 3K, width), interpolation)`` per channel.

    ``KHR_animation_pointer`` channels are read as the channels they stand for:
    ``/nodes/N/<TRS or weights>``, and ``/meshes/M/weights`` for every node drawing
    mesh M without weights of its own (``own_weights``; first, so that a node's own
    weights channel takes precedence). Pointers at materials, cameras, lights and node
    visibility are left out (they move no normal).

    Raises
    ------
    MeshprepError
        for a pointer at anything else: meshprep cannot pose it, so keyframes would not
        cover what the file draws
    """
    mesh_level, node_level = [], []
    for number, channel in enumerate(animation.channels):
        targets = [(channel.target.node, channel.target.path)]
        pointer = ((channel.target.extensions or {}).get("KHR_animation_pointer") or {}).get("pointer")
        if channel.target.path == "pointer" or pointer is not None:
            targets = _pointer_targets(document, str(pointer), own_weights)
            if targets is None:
                raise MeshprepError(
                    f"{path}: animation {animation.name or number!r} animates "
                    f"{pointer!r} (KHR_animation_pointer), which meshprep cannot pose: "
                    f"its keyframes would not cover what is drawn; use --poses rest")
        for node, kind in targets:
            if node is None or kind not in _NODE_PATHS:
                continue  # not node TRS or morph weights (an inert pointer: none)
            sampler = animation.samplers[channel.sampler]
            times = read(sampler.input).reshape(-1)
            values = read(sampler.output)
            interpolation = sampler.interpolation or "LINEAR"
            if kind == "weights":
                values = values.reshape(len(times) * (3 if interpolation == "CUBICSPLINE" else 1), -1)
            (node_level if channel.target.path != "pointer" or pointer.startswith("/nodes/")
             else mesh_level).append((node, kind, times, values, interpolation))
    return mesh_level + node_level


def _pointer_targets(document, pointer: str, own_weights: frozenset
                     ) -> list[tuple[int, str]] | None:
    """The ``(node, path)`` channels a KHR_animation_pointer stands for ([] for an inert
    pointer), None for a pointer meshprep cannot pose."""
    if _INERT_POINTERS.match(pointer):
        return []
    node = re.fullmatch(r"/nodes/(\d+)/(translation|rotation|scale|weights)", pointer)
    if node and int(node.group(1)) < len(document.nodes):
        return [(int(node.group(1)), node.group(2))]
    mesh = re.fullmatch(r"/meshes/(\d+)/weights", pointer)
    if mesh:
        return [(index, "weights") for index, drawing in enumerate(document.nodes)
                if drawing.mesh == int(mesh.group(1)) and index not in own_weights]
    return None


def _interpolate(times: np.ndarray, values: np.ndarray, interpolation: str, at: np.ndarray,
                 rotation: bool) -> np.ndarray:
    """(T, width) a glTF sampler's values at the times ``at`` (T,) (clamped to its first
    and last keyframes)."""
    cubic = interpolation == "CUBICSPLINE"
    point = values[1::3] if cubic else values  # cubic outputs are (in-tangent, value, out-tangent)
    if len(times) == 1:
        return np.repeat(point[:1], len(at), axis=0).astype(float)
    k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    span = (times[k + 1] - times[k])[:, None]
    s = (at[:, None] - times[k, None]) / span
    if interpolation == "STEP":
        value = point[k]
    elif cubic:
        s2, s3 = s * s, s * s * s
        value = ((2 * s3 - 3 * s2 + 1) * point[k] + (s3 - 2 * s2 + s) * span * values[3 * k + 2]
                 + (-2 * s3 + 3 * s2) * point[k + 1] + (s3 - s2) * span * values[3 * (k + 1)])
        if rotation:
            value = value / np.linalg.norm(value, axis=1, keepdims=True)
    elif not rotation:
        value = (1 - s) * point[k] + s * point[k + 1]
    else:
        value = _slerp(point[k], point[k + 1], s)
    value = np.where((at <= times[0])[:, None], point[0], value)
    return np.where((at >= times[-1])[:, None], point[-1], value).astype(float)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(T, 4) spherical interpolation of unit quaternions (T, 4) at ``s`` (T, 1), the
    short way round."""
    q0 = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=1, keepdims=True)
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1, dot = np.where(dot < 0, -q1, q1), np.abs(dot)
    near = dot > 1 - 1e-9
    angle = np.arccos(np.minimum(dot, 1.0))
    sine = np.where(near, 1.0, np.sin(angle))
    spherical = (np.sin((1 - s) * angle) * q0 + np.sin(s * angle) * q1) / sine
    linear = (1 - s) * q0 + s * q1
    linear = linear / np.linalg.norm(linear, axis=1, keepdims=True)
    return np.where(near, linear, spherical)
