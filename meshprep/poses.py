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
    STEP, LINEAR with slerp for rotations, CUBICSPLINE). Between keyframes nothing is
    sampled. The mesh's own (mesh-space) normals always count too, so a file without
    nodes measures as before.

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

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshprep import skin
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene
from meshprep.normals import unit_length

#: Accepted values of ``mode``.
POSE_MODES = ("rest", "keyframes")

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


def scene_poses(scene: Scene, mode: str = "keyframes") -> list[list[Pose]]:
    """The poses of every mesh of ``scene`` (one list per mesh; empty outside glTF).

    Primitives of one glTF mesh get the same list.
    """
    if mode not in POSE_MODES:
        raise ValueError(f"poses {mode!r} is not one of {', '.join(POSE_MODES)}")
    if scene.format not in ("gltf", "glb") or not scene.document:
        return [[] for _ in scene.meshes]
    by_mesh = document_poses(scene.document["gltf"], scene.document["buffers"], mode,
                             Path(scene.source), scene.document.get("json"))
    return [by_mesh.get(index, []) for index, _ in scene.document["sources"]]


def document_poses(document, buffers: list[bytes], mode: str, path: Path = Path(""),
                   source_json: dict | None = None) -> dict[int, list[Pose]]:
    """glTF mesh index -> its poses that can change cos φ (see the module docstring).

    Parameters
    ----------
    document : a pygltflib ``GLTF2``; buffers : its decoded buffers; path : for messages
    source_json : the file's own JSON, for what pygltflib drops on reading: ``node.weights``
        (a node's own rest morph weights, which take precedence over its mesh's)
    """
    from meshprep.io.gltf import read_accessor  # pygltflib only where a glTF is posed

    json_nodes = (source_json or {}).get("nodes", [])
    node_weights = {i: node["weights"] for i, node in enumerate(json_nodes) if "weights" in node}
    read = lambda index: read_accessor(path, document, buffers, index)  # noqa: E731
    samples: list[tuple[str | None, float | None, dict]] = [(None, None, {})]
    if mode == "keyframes":
        for number, animation in enumerate(document.animations):
            name = animation.name or f"animation {number}"
            channels = _channels(document, animation, read)
            times = np.unique(np.concatenate([c[2] for c in channels] or [np.zeros(0)]))
            samples += [(name, float(t), _sample(channels, t)) for t in times]
    morphs_normals = {index: any("NORMAL" in target for p in gltf_mesh.primitives
                                 for target in p.targets or [])
                      for index, gltf_mesh in enumerate(document.meshes)}
    instances = {index: _instance_linears(node, read)
                 for index, node in enumerate(document.nodes) if node.mesh is not None}
    inverse_binds = [_inverse_binds(document_skin, read) for document_skin in document.skins]
    found: dict[int, list[Pose]] = {}
    seen: set[tuple] = set()
    for animation, time, overrides in samples:
        world = _world_matrices(document, overrides)
        for index, node in enumerate(document.nodes):
            if node.mesh is None:
                continue
            weights = overrides.get((index, "weights"),
                                    _rest_weights(document, node, node_weights.get(index)))
            weights = np.asarray(weights, dtype=float) if morphs_normals[node.mesh] \
                else np.zeros(0)
            label = {"animation": animation, "time": time,
                     "node": node.name or f"node {index}", "instance": None}
            if node.skin is not None:
                joints = document.skins[node.skin].joints
                linear = np.einsum("jab,jbc->jac", world[joints][:, :3, :3],
                                   inverse_binds[node.skin][:, :3, :3])
                draws = [(None, linear)]
            else:
                draws = [(i, world[index][:3, :3] @ m) for i, m in enumerate(instances[index])] \
                    or [(None, world[index][:3, :3])]
            for instance, linear in draws:
                key = _pose_key(node.mesh, linear, node.skin is not None, weights)
                if key is None or key in seen:
                    continue
                seen.add(key)
                found.setdefault(node.mesh, []).append(Pose(
                    {**label, "instance": instance}, linear, node.skin is not None, weights))
    return found


def posed_normals(mesh: Mesh, poses: Sequence[Pose]) -> np.ndarray:
    """``mesh``'s unit normals in each pose.

    A flat-shaded mesh (``info["normals_source"] == "flat"``: a glTF primitive without
    normals) keeps its normals in every pose: the client computes each face's normal from
    the posed positions, so cos φ stays 1 however the pose moves the corners.

    Parameters
    ----------
    mesh : uses ``normals``, ``target{t}:NORMAL`` attributes and the skin sets

    Returns
    -------
    normals : (P, V, 3) float64, unit length (a normal that the pose cancels stays 0)
    """
    if mesh.info.get("normals_source") == "flat":
        return np.broadcast_to(mesh.normals, (len(poses), *mesh.normals.shape)).copy()
    out = np.empty((len(poses), mesh.vertex_count, 3))
    joints, weights = skin.influences(mesh.attributes)
    for p, pose in enumerate(poses):
        normals = mesh.normals.copy()
        for t, w in enumerate(pose.morph_weights):
            delta = mesh.attributes.get(f"target{t}:NORMAL")
            if delta is not None and w:
                normals += w * delta
        if pose.skinned:
            # Σ w_k · J_k^-T: the weight-blended normal matrices of the joints
            if joints.size and int(joints.max()) >= len(pose.linear):
                raise MeshprepError(f"mesh {mesh.name!r}: a vertex names joint "
                                    f"{int(joints.max())}, its skin has {len(pose.linear)}")
            joint_normal = _inverse(pose.linear).transpose(0, 2, 1)
            blended = np.einsum("vk,vkab->vab", weights, joint_normal[joints])
            normals = np.einsum("vab,vb->va", blended, normals)
        else:
            normals = normals @ _inverse(pose.linear)  # (M^-T n^T)^T = n M^-1
        out[p] = unit_length(normals)
    return out


def worst_pose(mesh: Mesh, poses: Sequence[Pose]) -> dict:
    """The pose with the lowest cos φ, mesh space included.

    Returns
    -------
    ``{"cos_phi": float | None, "animation", "time", "node", "instance"}``; ``node`` is
    None for mesh space (which wins ties), ``cos_phi`` None without faces
    """
    best = {"cos_phi": _min_cos_phi(mesh.normals, mesh.faces), "animation": None,
            "time": None, "node": None, "instance": None}
    for pose in poses:  # one at a time: all of them at once can be large
        low = _min_cos_phi(posed_normals(mesh, [pose])[0], mesh.faces)
        if low is not None and low < best["cos_phi"]:
            best = {"cos_phi": low, **pose.label}
    return best


def covered(scene: Scene, mode: str) -> str:
    """The poses ``mode`` covers in ``scene``: ``keyframes`` only where it has animations."""
    document = (scene.document or {}).get("gltf") if scene.format in ("gltf", "glb") else None
    return "keyframes" if mode == "keyframes" and document and document.animations else "rest"


def describe(poses: Sequence[Pose], mode: str) -> dict:
    """What a tag's Θ covers, for tags and reports.

    Parameters
    ----------
    poses : the poses Θ was measured in; mode : :func:`covered`

    Returns
    -------
    ``{"mode": "rest" | "keyframes", "count": distinct normal sets measured (mesh space
    included), "animations": names of the animations with a pose that changes cos φ}``
    """
    animations = sorted({p.label["animation"] for p in poses} - {None})
    return {"mode": mode, "count": 1 + len(poses), "animations": animations}


#: A drawn pose is worth a warning when its cos φ is this much below mesh space's (less is
#: float rounding of the transformed normals).
WARN_MARGIN = 1e-6


def scene_summary(scene: Scene, mode: str = "keyframes") -> tuple[list[dict], dict, list[str]]:
    """The worst pose of each mesh of ``scene``, of the scene, and the warnings they call for.

    Returns
    -------
    per_mesh : one :func:`worst_pose` result per mesh
    summary : :func:`describe` of every pose measured, plus ``worst`` (the lowest of
        ``per_mesh``, with its ``mesh`` name; None without faces)
    warnings : one line per mesh whose drawn cos φ is below its mesh-space one
    """
    mesh_poses = scene_poses(scene, mode)
    per_mesh = [worst_pose(mesh, found) for mesh, found in zip(scene.meshes, mesh_poses)]
    named = [w | {"mesh": m.name} for w, m in zip(per_mesh, scene.meshes)]
    measured = [w for w in named if w["cos_phi"] is not None]
    distinct = {id(found): found for found in mesh_poses}.values()
    summary = {**describe([p for found in distinct for p in found], covered(scene, mode)),
               "worst": min(measured, key=lambda w: w["cos_phi"]) if measured else None}
    rest = [_min_cos_phi(m.normals, m.faces) for m in scene.meshes]
    warnings = [
        f"mesh {w['mesh']!r} reaches only cos φ = {w['cos_phi']:.6f} as drawn "
        f"({format_pose(w)}); the statistics below are in mesh space"
        for w, low in zip(named, rest)
        if w["node"] is not None and low is not None and w["cos_phi"] < low - WARN_MARGIN]
    return per_mesh, summary, warnings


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
    scale of 0: its normals are undefined, so no Θ can be promised there)."""
    try:
        return np.linalg.inv(linear)
    except np.linalg.LinAlgError:
        raise MeshprepError("a node, instance or joint transform is singular (a scale of 0?): "
                            "its normals are undefined") from None


def _min_cos_phi(normals: np.ndarray, faces: np.ndarray) -> float | None:
    return float(face_cos_phi(normals, faces)[0].min()) if len(faces) else None


def _pose_key(mesh: int, linear: np.ndarray, skinned: bool, weights: np.ndarray) -> tuple | None:
    """Key under which equal poses meet; None for poses that act as mesh space does."""
    if skinned:
        shape = linear
    else:
        # Normalized dot products of N n depend on N^T N up to scale only (N = M^-T).
        normal_map = _inverse(linear).T
        gram = normal_map.T @ normal_map
        shape = gram * (3.0 / np.trace(gram))
        if not weights.any() and np.allclose(shape, np.eye(3), rtol=0, atol=1e-12):
            return None
    return (mesh, skinned, np.round(shape, _KEY_DECIMALS).tobytes(),
            np.round(weights, _KEY_DECIMALS).tobytes())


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


def _instance_linears(node, read) -> list[np.ndarray]:
    """(3, 3) ``R · S`` of each EXT_mesh_gpu_instancing instance of ``node`` (none: [])."""
    extension = (node.extensions or {}).get("EXT_mesh_gpu_instancing")
    if not extension:
        return []
    attributes = extension.get("attributes", {})
    counts = [read(i) for i in attributes.values()]
    count = len(counts[0]) if counts else 0
    rotations = read(attributes["ROTATION"]) if "ROTATION" in attributes \
        else np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))
    scales = read(attributes["SCALE"]) if "SCALE" in attributes else np.ones((count, 3))
    return [_rotation(r) * s for r, s in zip(rotations, scales)]


def _rotation(quaternion: Sequence[float]) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (x, y, z, w)."""
    x, y, z, w = np.asarray(quaternion, dtype=float) / np.linalg.norm(quaternion)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _local_matrix(node, overrides: dict, index: int) -> np.ndarray:
    """(4, 4) local transform of node ``index``, animated TRS values taking precedence."""
    if node.matrix is not None:
        return np.asarray(node.matrix, dtype=float).reshape(4, 4).T
    translation = overrides.get((index, "translation"), node.translation or (0.0, 0.0, 0.0))
    rotation = overrides.get((index, "rotation"), node.rotation or (0.0, 0.0, 0.0, 1.0))
    scale = overrides.get((index, "scale"), node.scale or (1.0, 1.0, 1.0))
    matrix = np.eye(4)
    matrix[:3, :3] = _rotation(rotation) * np.asarray(scale, dtype=float)
    matrix[:3, 3] = translation
    return matrix


def _world_matrices(document, overrides: dict) -> np.ndarray:
    """(N, 4, 4) world matrix of every node."""
    local = [_local_matrix(node, overrides, i) for i, node in enumerate(document.nodes)]
    parents = {child: index for index, node in enumerate(document.nodes)
               for child in node.children or []}
    world: dict[int, np.ndarray] = {}

    def of(index: int) -> np.ndarray:
        if index not in world:
            parent = parents.get(index)
            world[index] = local[index] if parent is None else of(parent) @ local[index]
        return world[index]

    return np.array([of(i) for i in range(len(document.nodes))]).reshape(-1, 4, 4)


def _channels(document, animation, read) -> list[tuple[int, str, np.ndarray, np.ndarray, str]]:
    """``(node, path, times (K,), values (K or 3K, width), interpolation)`` per channel."""
    out = []
    for channel in animation.channels:
        node, path = channel.target.node, channel.target.path
        if node is None or path not in ("translation", "rotation", "scale", "weights"):
            continue  # KHR_animation_pointer and the like: not node TRS or morph weights
        sampler = animation.samplers[channel.sampler]
        times = read(sampler.input).reshape(-1)
        values = read(sampler.output)
        interpolation = sampler.interpolation or "LINEAR"
        if path == "weights":
            values = values.reshape(len(times) * (3 if interpolation == "CUBICSPLINE" else 1), -1)
        out.append((node, path, times, values, interpolation))
    return out


def _sample(channels: list, time: float) -> dict:
    """``(node, path) -> value`` of every channel at ``time``."""
    return {(node, path): _interpolate(times, values, interpolation, time, path == "rotation")
            for node, path, times, values, interpolation in channels}


def _interpolate(times: np.ndarray, values: np.ndarray, interpolation: str, time: float,
                 rotation: bool) -> np.ndarray:
    """A glTF sampler's value at ``time`` (clamped to its first and last keyframes)."""
    cubic = interpolation == "CUBICSPLINE"
    point = values[1::3] if cubic else values  # cubic outputs are (in-tangent, value, out-tangent)
    if time <= times[0] or len(times) == 1:
        return point[0]
    if time >= times[-1]:
        return point[-1]
    k = int(np.searchsorted(times, time, side="right")) - 1
    span = times[k + 1] - times[k]
    s = (time - times[k]) / span
    if interpolation == "STEP":
        return point[k]
    if cubic:
        s2, s3 = s * s, s * s * s
        value = ((2 * s3 - 3 * s2 + 1) * point[k] + (s3 - 2 * s2 + s) * span * values[3 * k + 2]
                 + (-2 * s3 + 3 * s2) * point[k + 1] + (s3 - s2) * span * values[3 * (k + 1)])
        return value / np.linalg.norm(value) if rotation else value
    if not rotation:
        return (1 - s) * point[k] + s * point[k + 1]
    return _slerp(point[k], point[k + 1], s)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions, the short way round."""
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 1 - 1e-9:
        q = (1 - s) * q0 + s * q1
        return q / np.linalg.norm(q)
    angle = np.arccos(dot)
    return (np.sin((1 - s) * angle) * q0 + np.sin(s * angle) * q1) / np.sin(angle)
