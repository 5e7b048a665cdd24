"""An independent glTF reader and vertex stage for the tests: what a client draws.

Plain JSON, numpy and scipy's rotations, never meshprep's loader or its pose code, so the
tests can check meshprep's tags against normals computed another way:

- :class:`Gltf`: a ``.gltf`` / ``.glb`` file's JSON, buffers and decoded accessors
  (strided views, sparse accessors, normalized integers); a GLB with edited JSON can be
  written back (for what pygltflib cannot write, such as ``node.weights``);
- :func:`drawn_normals`: a primitive's unit normals in every pose a tag can name, per the
  glTF 2.0 specification: morph targets ``n + Σ w_i ΔN_i``; a skin through the
  weight-blended normal matrices ``Σ_k w_k J_k⁻ᵀ`` of its joints ``J = world(joint) ·
  inverseBindMatrix``; otherwise the inverse transpose of the node's world matrix times
  each ``EXT_mesh_gpu_instancing`` instance's ``T · R · S``; animations sampled at their
  keyframe times (STEP, LINEAR with slerp, CUBICSPLINE);
- :func:`min_cos_phi`: the smallest pairwise dot of unit corner normals.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import unquote

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

_COMPONENT = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_SCALE = {"<i1": 127.0, "<u1": 255.0, "<i2": 32767.0, "<u2": 65535.0}



class Gltf:
    """A glTF or GLB file's JSON, buffers and decoded accessors."""

    def __init__(self, path: Path) -> None:
        data = path.read_bytes()
        self.path, chunk = path, None
        if data[:4] == b"glTF":
            length = struct.unpack_from("<I", data, 12)[0]
            self.json = json.loads(data[20:20 + length])
            rest = 20 + length
            if rest < len(data):
                size = struct.unpack_from("<I", data, rest)[0]
                chunk = data[rest + 8:rest + 8 + size]
        else:
            self.json = json.loads(data)
        self.buffers = []
        for buffer in self.json.get("buffers", []):
            uri = buffer.get("uri")
            if uri is None:
                self.buffers.append(chunk)
            elif uri.startswith("data:"):
                self.buffers.append(base64.b64decode(uri.split(",", 1)[1]))
            else:
                self.buffers.append((path.parent / unquote(uri)).read_bytes())

    def view_bytes(self, index: int) -> bytes:
        view = self.json["bufferViews"][index]
        start = view.get("byteOffset", 0)
        return self.buffers[view["buffer"]][start:start + view["byteLength"]]

    def accessor(self, index: int, decode: bool = True) -> np.ndarray:
        accessor = self.json["accessors"][index]
        dtype = np.dtype(_COMPONENT[accessor["componentType"]])
        width, count = _WIDTH[accessor["type"]], accessor["count"]
        values = np.zeros((count, width), dtype)
        if "bufferView" in accessor:
            view = self.json["bufferViews"][accessor["bufferView"]]
            item = dtype.itemsize * width
            stride = view.get("byteStride") or item
            raw = np.frombuffer(self.view_bytes(accessor["bufferView"]), np.uint8,
                                offset=accessor.get("byteOffset", 0))
            assert count == 0 or (count - 1) * stride + item <= len(raw), "accessor overruns"
            rows = np.lib.stride_tricks.as_strided(raw, (count, item), (stride, 1))
            values = rows.copy().view(dtype).reshape(count, width)
        if "sparse" in accessor:
            sparse = accessor["sparse"]
            idx = np.frombuffer(self.view_bytes(sparse["indices"]["bufferView"]),
                                _COMPONENT[sparse["indices"]["componentType"]],
                                sparse["count"], sparse["indices"].get("byteOffset", 0))
            vals = np.frombuffer(self.view_bytes(sparse["values"]["bufferView"]), dtype,
                                 sparse["count"] * width, sparse["values"].get("byteOffset", 0))
            values[idx] = vals.reshape(-1, width)
        if decode and accessor.get("normalized"):
            return np.maximum(values / _SCALE[_COMPONENT[accessor["componentType"]]], -1.0)
        return values.astype(np.float64) if decode else values

    def save_glb(self, path: Path) -> Path:
        """This file (its JSON as edited) as a GLB at ``path``; a GLB's own buffer only."""
        text = json.dumps(self.json).encode()
        text += b" " * (-len(text) % 4)
        chunks = struct.pack("<I4s", len(text), b"JSON") + text
        if self.buffers:
            blob = self.buffers[0] + b"\0" * (-len(self.buffers[0]) % 4)
            chunks += struct.pack("<I4s", len(blob), b"BIN\0") + blob
        path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks)
        return path

    def image_bytes(self, image: dict) -> bytes | None:
        if "bufferView" in image:
            return self.view_bytes(image["bufferView"])
        uri = image["uri"]
        if uri.startswith("data:"):
            return base64.b64decode(uri.split(",", 1)[1])
        file = self.path.parent / unquote(uri)
        return file.read_bytes() if file.is_file() else None

    def triangles(self, primitive: dict) -> np.ndarray | None:
        """(F, 3) vertex indices of a triangle primitive, None for points and lines."""
        mode = primitive.get("mode", 4)
        if mode not in (4, 5, 6):
            return None
        count = self.json["accessors"][primitive["attributes"]["POSITION"]]["count"]
        indices = (self.accessor(primitive["indices"], decode=False).reshape(-1).astype(np.int64)
                   if "indices" in primitive else np.arange(count))
        if mode == 4:
            return indices.reshape(-1, 3)
        k = np.arange(len(indices) - 2)
        if mode == 5:
            return np.stack([indices[k + k % 2], indices[k + 1 - k % 2], indices[k + 2]], axis=1)
        return np.stack([np.full_like(k, indices[0]), indices[k + 1], indices[k + 2]], axis=1)


def min_cos_phi(normals: np.ndarray, faces: np.ndarray, normalize: bool = True) -> float:
    """The smallest pairwise dot of the corner normals of ``faces`` ((F, 3) indices into
    ``normals`` (V, 3)); 1.0 without faces. ``normalize``: make the normals unit first."""
    if normalize:
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    corners = normals[faces]
    low = 1.0
    for i, j in ((0, 1), (1, 2), (2, 0)):
        low = min(low, float(np.einsum("ij,ij->i", corners[:, i], corners[:, j]).min(initial=1.0)))
    return low


# --- the vertex stage ------------------------------------------------------------------------


def _local(node: dict, overrides: dict, index: int) -> np.ndarray:
    """(4, 4) local matrix of a node, animated values taking precedence."""
    if "matrix" in node:
        return np.array(node["matrix"], dtype=float).reshape(4, 4).T
    matrix = np.eye(4)
    rotation = overrides.get((index, "rotation"), node.get("rotation", [0.0, 0.0, 0.0, 1.0]))
    scale = overrides.get((index, "scale"), node.get("scale", [1.0, 1.0, 1.0]))
    matrix[:3, :3] = Rotation.from_quat(rotation).as_matrix() @ np.diag(scale)
    matrix[:3, 3] = overrides.get((index, "translation"), node.get("translation", [0.0, 0.0, 0.0]))
    return matrix


def world_matrices(gltf: Gltf, overrides: dict) -> list[np.ndarray]:
    """(4, 4) world matrix of every node; ``overrides``: (node, path) -> animated value."""
    nodes = gltf.json.get("nodes", [])
    world: list[np.ndarray | None] = [None] * len(nodes)

    def visit(index: int, parent: np.ndarray) -> None:
        world[index] = parent @ _local(nodes[index], overrides, index)
        for child in nodes[index].get("children", []):
            visit(child, world[index])

    children = {c for node in nodes for c in node.get("children", [])}
    for root in range(len(nodes)):
        if root not in children:
            visit(root, np.eye(4))
    return world


def _sampled(times: np.ndarray, values: np.ndarray, interpolation: str, t: float,
             rotation: bool) -> np.ndarray:
    """A sampler's output at time ``t`` (clamped to its first and last keyframes)."""
    cubic = interpolation == "CUBICSPLINE"
    if cubic:
        values = values.reshape(len(times), 3, -1)  # in-tangent, value, out-tangent
    points = values[:, 1] if cubic else values
    k = int(np.searchsorted(times, t, side="right")) - 1
    if k < 0:
        return points[0]
    if k >= len(times) - 1:
        return points[-1]
    span = times[k + 1] - times[k]
    s = (t - times[k]) / span
    if interpolation == "STEP":
        return points[k]
    if cubic:
        value = ((2 * s**3 - 3 * s**2 + 1) * points[k] + span * (s**3 - 2 * s**2 + s) * values[k, 2]
                 + (-2 * s**3 + 3 * s**2) * points[k + 1] + span * (s**3 - s**2) * values[k + 1, 0])
        return value / np.linalg.norm(value) if rotation else value
    if rotation:
        return Slerp([0.0, 1.0], Rotation.from_quat(points[k:k + 2]))(s).as_quat()
    return (1 - s) * points[k] + s * points[k + 1]


def pose_samples(gltf: Gltf, mode: str) -> list[tuple[str, dict]]:
    """(label, overrides) of each pose of the scene: the scene as stored, and for
    ``keyframes`` each animation alone at every keyframe time of its channels."""
    samples = [("rest", {})]
    if mode != "keyframes":
        return samples
    for number, animation in enumerate(gltf.json.get("animations", [])):
        channels = []
        for channel in animation["channels"]:
            target = channel["target"]
            if "node" not in target or target["path"] not in (
                    "translation", "rotation", "scale", "weights"):
                continue
            sampler = animation["samplers"][channel["sampler"]]
            times = gltf.accessor(sampler["input"]).reshape(-1)
            values = gltf.accessor(sampler["output"])
            interpolation = sampler.get("interpolation", "LINEAR")
            if target["path"] == "weights":
                values = values.reshape(len(times) * (3 if interpolation == "CUBICSPLINE" else 1), -1)
            channels.append((target["node"], target["path"], times, values, interpolation))
        for t in sorted({float(t) for c in channels for t in c[2]}):
            samples.append((f"{animation.get('name', number)} t={t:g}", {
                (node, path): _sampled(times, values, interpolation, t, path == "rotation")
                for node, path, times, values, interpolation in channels}))
    return samples


def drawn_normals(gltf: Gltf, mesh_index: int, mode: str) -> Iterator[tuple[str, list]]:
    """Every pose in which glTF mesh ``mesh_index`` is drawn, with each of its primitives'
    unit normals there: ``(label, [(V, 3) float64 or None (no NORMAL: flat) per primitive])``.

    ``mode``: ``rest`` (every node and instance drawing the mesh, no animation) or
    ``keyframes`` (also every keyframe of every animation).
    """
    document = gltf.json
    nodes = document.get("nodes", [])
    primitives = document["meshes"][mesh_index]["primitives"]
    stored = [_stored_normals(gltf, p) for p in primitives]
    for label, overrides in pose_samples(gltf, mode):
        world = world_matrices(gltf, overrides)
        for index, node in enumerate(nodes):
            if node.get("mesh") != mesh_index:
                continue
            weights = overrides.get((index, "weights"), _rest_weights(document, node))
            where = f"{label} node {index}"
            if "skin" in node:
                skin = document["skins"][node["skin"]]
                binds = (gltf.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4)
                         .transpose(0, 2, 1) if "inverseBindMatrices" in skin
                         else np.tile(np.eye(4), (len(skin["joints"]), 1, 1)))
                joints = np.array([world[j] for j in skin["joints"]]) @ binds
                normal_matrices = np.linalg.inv(joints[:, :3, :3]).transpose(0, 2, 1)
                yield where, [None if n is None else _skinned(gltf, p, _morphed(gltf, p, n, weights),
                                                              normal_matrices)
                              for p, n in zip(primitives, stored)]
                continue
            for instance, linear in _instances(gltf, node, world[index][:3, :3]):
                normal_matrix = np.linalg.inv(linear).T
                yield f"{where} instance {instance}", [
                    None if n is None else _unit(_morphed(gltf, p, n, weights) @ normal_matrix.T)
                    for p, n in zip(primitives, stored)]


def _stored_normals(gltf: Gltf, primitive: dict) -> np.ndarray | None:
    normal = primitive["attributes"].get("NORMAL")
    return None if normal is None or primitive.get("mode", 4) not in (4, 5, 6) \
        else gltf.accessor(normal)


def _rest_weights(document: dict, node: dict) -> list[float]:
    """A node's morph weights when no animation drives them (glTF: node, else mesh, else 0)."""
    mesh = document["meshes"][node["mesh"]]
    targets = max(len(p.get("targets", [])) for p in mesh["primitives"])
    return node.get("weights", mesh.get("weights", [0.0] * targets))


def _morphed(gltf: Gltf, primitive: dict, normals: np.ndarray, weights) -> np.ndarray:
    out = normals.copy()
    for weight, target in zip(weights, primitive.get("targets", [])):
        if "NORMAL" in target and weight:
            out += weight * gltf.accessor(target["NORMAL"])
    return out


def _skinned(gltf: Gltf, primitive: dict, normals: np.ndarray,
             normal_matrices: np.ndarray) -> np.ndarray:
    attributes = primitive["attributes"]
    blended = np.zeros((len(normals), 3, 3))
    for n in range(sum(k.startswith("JOINTS_") for k in attributes)):
        joints = gltf.accessor(attributes[f"JOINTS_{n}"], decode=False).astype(np.int64)
        weights = gltf.accessor(attributes[f"WEIGHTS_{n}"])
        blended += np.einsum("vk,vkab->vab", weights, normal_matrices[joints])
    return _unit(np.einsum("vab,vb->va", blended, normals))


def _instances(gltf: Gltf, node: dict, linear: np.ndarray) -> list[tuple[int | None, np.ndarray]]:
    """(instance, linear map) of each draw of an unskinned node: the node alone, or its
    EXT_mesh_gpu_instancing instances (world · R · S each)."""
    attributes = node.get("extensions", {}).get("EXT_mesh_gpu_instancing", {}).get("attributes")
    if not attributes:
        return [(None, linear)]
    count = gltf.json["accessors"][next(iter(attributes.values()))]["count"]
    rotations = gltf.accessor(attributes["ROTATION"]) if "ROTATION" in attributes \
        else np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))
    scales = gltf.accessor(attributes["SCALE"]) if "SCALE" in attributes else np.ones((count, 3))
    turns = Rotation.from_quat(rotations).as_matrix()
    return [(k, linear @ turns[k] @ np.diag(scales[k])) for k in range(count)]


def _unit(normals: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
