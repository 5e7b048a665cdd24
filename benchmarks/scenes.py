"""Synthetic glTF scenes of a chosen shape for the pose and scene-scale benchmarks.

Written as plain JSON and one binary chunk (GLB) from numpy arrays, so that scenes of
10⁶ nodes are written in seconds.

- :func:`character`: a skinned character shaped like a production one (``primitives``
  tubes of one mesh on a chain of ``joints`` joints, one animation of ``keyframes``
  LINEAR rotation keyframes, ~1,045 faces per primitive);
- :func:`scene`: one small mesh drawn by many nodes, instances, meshes or keyframes;
- :func:`animated_nodes`: many animated nodes, each drawing its own mesh (no skin).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

_COMPONENT = {np.dtype(np.float32): 5126, np.dtype(np.uint32): 5125, np.dtype(np.uint8): 5121,
              np.dtype(np.uint16): 5123}
_TYPE = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class Glb:
    """A GLB assembled from numpy arrays (one buffer view per accessor)."""

    def __init__(self) -> None:
        self.json: dict = {"asset": {"version": "2.0"}, "accessors": [], "bufferViews": []}
        self.chunks: list[bytes] = []
        self.size = 0

    def accessor(self, values: np.ndarray, kind: str | None = None) -> int:
        """Index of a new accessor holding ``values`` ((N,) or (N, width))."""
        values = np.ascontiguousarray(values)
        width = 1 if values.ndim == 1 else values.shape[1]
        self.json["bufferViews"].append({"buffer": 0, "byteOffset": self.size,
                                         "byteLength": values.nbytes})
        data = values.tobytes() + b"\0" * (-values.nbytes % 4)
        self.chunks.append(data)
        self.size += len(data)
        accessor = {"bufferView": len(self.json["bufferViews"]) - 1,
                    "componentType": _COMPONENT[values.dtype], "count": len(values),
                    "type": kind or _TYPE[width]}
        if (width == 3 and kind is None) or kind == "SCALAR":  # positions, animation inputs
            accessor["min"] = np.atleast_1d(values.min(0)).tolist()
            accessor["max"] = np.atleast_1d(values.max(0)).tolist()
        self.json["accessors"].append(accessor)
        return len(self.json["accessors"]) - 1

    def save(self, path: Path) -> Path:
        self.json["buffers"] = [{"byteLength": self.size}]
        text = json.dumps(self.json, separators=(",", ":")).encode()
        text += b" " * (-len(text) % 4)
        blob = b"".join(self.chunks)
        out = struct.pack("<III", 0x46546C67, 2, 28 + len(text) + len(blob))
        out += struct.pack("<II", len(text), 0x4E4F534A) + text
        out += struct.pack("<II", len(blob), 0x004E4942) + blob
        path.write_bytes(out)
        return path


def tube(segments: int, rings: int, radius: float, length: float
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed-around, open-ended tube along +y: positions (V, 3) float32, outward unit
    normals (V, 3) float32, faces (F, 3) uint32 (``F = 2 · segments · (rings - 1)``)."""
    angle = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    y = np.linspace(0.0, length, rings)
    around = np.stack([np.cos(angle), np.zeros(segments), np.sin(angle)], axis=1)
    normals = np.tile(around, (rings, 1))
    positions = normals * radius + np.repeat(y, segments)[:, None] * [0.0, 1.0, 0.0]
    ring, seg = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    a = ring * segments + seg
    b = ring * segments + (seg + 1) % segments
    c, d = a + segments, b + segments
    faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                            np.stack([b, c, d], -1).reshape(-1, 3)])
    return positions.astype(np.float32), normals.astype(np.float32), faces.astype(np.uint32)


def _quaternions_z_x(z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(…, 4) unit quaternions (x, y, z, w) of a turn ``z`` about z then ``x`` about x."""
    cz, sz, cx, sx = np.cos(z / 2), np.sin(z / 2), np.cos(x / 2), np.sin(x / 2)
    return np.stack([sx * cz, sx * sz, cx * sz, cx * cz], axis=-1)  # q_z · q_x


def character(path: Path, primitives: int = 59, joints: int = 18, keyframes: int = 1309,
              segments: int = 24, rings: int = 23, amplitude: float = 0.35) -> Path:
    """A skinned character: ``primitives`` tubes of one mesh around a chain of ``joints``
    joints one unit apart along +y, each vertex weighted to the two joints nearest its
    height; one animation ``walk`` turns every joint about z and x by up to
    ``amplitude`` radians, sampled at ``keyframes`` times 1/30 s apart (LINEAR)."""
    glb = Glb()
    rng = np.random.default_rng(7)
    positions, normals, faces = tube(segments, rings, 0.12, joints - 1.0)
    height = positions[:, 1]
    lower = np.minimum(np.floor(height), joints - 2).astype(np.int64)
    upper_weight = (height - lower).astype(np.float32)
    joint_sets = np.zeros((len(height), 4), np.uint8)
    joint_sets[:, 0], joint_sets[:, 1] = lower, lower + 1
    weight_sets = np.zeros((len(height), 4), np.float32)
    weight_sets[:, 0], weight_sets[:, 1] = 1.0 - upper_weight, upper_weight
    shared = {"JOINTS_0": glb.accessor(joint_sets), "WEIGHTS_0": glb.accessor(weight_sets)}
    made = []
    for offset in rng.uniform(-1.0, 1.0, (primitives, 2)):
        moved = positions + np.array([offset[0], 0.0, offset[1]], np.float32)
        made.append({"attributes": {"POSITION": glb.accessor(moved), "NORMAL": glb.accessor(normals),
                                    **shared}, "indices": glb.accessor(faces.reshape(-1))})
    glb.json["meshes"] = [{"name": "body", "primitives": made}]
    binds = np.tile(np.eye(4, dtype=np.float32), (joints, 1, 1))
    binds[:, 3, 1] = -np.arange(joints)  # column-major: the translation is row 3
    chain = [{"name": f"joint {j}", "translation": [0.0, 1.0 if j else 0.0, 0.0],
              **({"children": [j + 2]} if j + 1 < joints else {})} for j in range(joints)]
    glb.json["nodes"] = [{"name": "character", "mesh": 0, "skin": 0}, *chain]
    glb.json["skins"] = [{"joints": list(range(1, joints + 1)),
                          "inverseBindMatrices": glb.accessor(binds.reshape(joints, 16), "MAT4")}]
    times = np.arange(keyframes, dtype=np.float32) / 30.0
    phase = rng.uniform(0.0, 2 * np.pi, (joints, 2))
    swing = amplitude * np.sin(2 * np.pi * 0.7 * times[None, :, None] + phase[:, None, :])
    time_accessor = glb.accessor(times, "SCALAR")
    samplers, channels = [], []
    for j in range(joints):
        rotation = _quaternions_z_x(swing[j, :, 0], swing[j, :, 1]).astype(np.float32)
        samplers.append({"input": time_accessor, "output": glb.accessor(rotation),
                         "interpolation": "LINEAR"})
        channels.append({"sampler": j, "target": {"node": j + 1, "path": "rotation"}})
    glb.json["animations"] = [{"name": "walk", "samplers": samplers, "channels": channels}]
    glb.json["scenes"], glb.json["scene"] = [{"nodes": [0, 1]}], 0
    return glb.save(path)


def _triangle(glb: Glb) -> dict:
    """A primitive of one triangle whose corner normals lean apart (cos φ ≈ 0.96)."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    normals = np.array([[-0.2, -0.2, 1], [0.2, 0, 1], [0, 0.2, 1]], np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return {"attributes": {"POSITION": glb.accessor(positions), "NORMAL": glb.accessor(normals)},
            "indices": glb.accessor(np.arange(3, dtype=np.uint32))}


def scene(path: Path, nodes: int = 1, instances: int = 0, meshes: int = 1,
          keyframes: int = 0) -> Path:
    """One triangle drawn many ways: by ``nodes`` nodes (each its own non-uniform scale,
    so each a pose of its own), by one node with ``instances`` EXT_mesh_gpu_instancing
    instances (each its own scale), as ``meshes`` meshes sharing its accessors (one node
    each), and with an animation of ``keyframes`` LINEAR scale keyframes on the first node."""
    glb = Glb()
    primitive = _triangle(glb)
    glb.json["meshes"] = [{"name": f"mesh {m}", "primitives": [primitive]} for m in range(meshes)]
    stretch = 1.0 + np.arange(max(nodes, instances, keyframes, 1)) / max(nodes, instances,
                                                                        keyframes, 1)
    node_list = [{"mesh": 0, "scale": [float(s), 1.0, 1.0], "translation": [float(i), 0.0, 0.0]}
                 for i, s in enumerate(stretch[:nodes])]
    node_list += [{"mesh": m, "translation": [0.0, float(m), 0.0]} for m in range(1, meshes)]
    if instances:
        scales = np.ones((instances, 3), np.float32)
        scales[:, 1] = stretch[:instances]
        translations = np.zeros((instances, 3), np.float32)
        translations[:, 2] = np.arange(instances)
        glb.json["extensionsUsed"] = ["EXT_mesh_gpu_instancing"]
        node_list.append({"mesh": 0, "extensions": {"EXT_mesh_gpu_instancing": {"attributes": {
            "TRANSLATION": glb.accessor(translations), "SCALE": glb.accessor(scales)}}}})
    glb.json["nodes"] = node_list
    if keyframes:
        times = np.arange(keyframes, dtype=np.float32) / 30.0
        scales = np.ones((keyframes, 3), np.float32)
        scales[:, 2] = stretch[:keyframes]
        glb.json["animations"] = [{"name": "stretch", "samplers": [{
            "input": glb.accessor(times, "SCALAR"), "output": glb.accessor(scales)}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "scale"}}]}]
    glb.json["scenes"], glb.json["scene"] = [{"nodes": list(range(len(node_list)))}], 0
    return glb.save(path)


def animated_nodes(path: Path, nodes: int = 100, keyframes: int = 300, segments: int = 7,
                   rings: int = 7) -> Path:
    """Many animated nodes rather than a skin (the shape of issue 22's 8,383-face file):
    ``nodes`` nodes, each drawing a mesh of its own (a tube of ``2 · segments · (rings - 1)``
    faces: 8,400 in all by default), children of a root squashed to half its height, each
    turning about z and x and stretching along its own x with ``keyframes`` LINEAR keyframes
    1/30 s apart (one animation): every keyframe is a pose of every mesh."""
    glb = Glb()
    rng = np.random.default_rng(11)
    positions, normals, faces = tube(segments, rings, 0.2, 1.0)
    times = np.arange(keyframes, dtype=np.float32) / 30.0
    time_accessor = glb.accessor(times, "SCALAR")
    meshes, node_list, samplers, channels = [], [{"name": "root", "scale": [1.0, 0.5, 1.0],
                                                  "children": list(range(1, nodes + 1))}], [], []
    for n, (phase, offset) in enumerate(zip(rng.uniform(0.0, 2 * np.pi, (nodes, 2)),
                                            rng.uniform(-5.0, 5.0, (nodes, 2)))):
        meshes.append({"name": f"part {n}", "primitives": [{
            "attributes": {"POSITION": glb.accessor(positions), "NORMAL": glb.accessor(normals)},
            "indices": glb.accessor(faces.reshape(-1))}]})
        node_list.append({"name": f"part {n}", "mesh": n,
                          "translation": [float(offset[0]), 0.0, float(offset[1])]})
        swing = 0.6 * np.sin(2 * np.pi * 0.5 * times[:, None] + phase)
        stretch = np.ones((keyframes, 3), np.float32)
        stretch[:, 0] = 1.0 + 0.3 * np.sin(2 * np.pi * 0.3 * times + phase[0])
        for kind, values in (("rotation", _quaternions_z_x(swing[:, 0], swing[:, 1])),
                             ("scale", stretch)):
            samplers.append({"input": time_accessor, "output": glb.accessor(
                values.astype(np.float32)), "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1,
                             "target": {"node": n + 1, "path": kind}})
    glb.json["meshes"], glb.json["nodes"] = meshes, node_list
    glb.json["animations"] = [{"name": "sway", "samplers": samplers, "channels": channels}]
    glb.json["scenes"], glb.json["scene"] = [{"nodes": [0]}], 0
    return glb.save(path)
