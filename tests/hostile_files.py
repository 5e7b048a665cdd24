"""Small hand-made files for the hostile-input tests and the fuzz suite's seeds."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

#: One triangle: positions (36 bytes), normals (36), indices (6 + 2 padding) = 80 bytes.
TRI_POSITIONS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
TRI_NORMALS = np.array([[0, 0, 1], [0, 0.6, 0.8], [0.6, 0, 0.8]], np.float32)
TRI_BLOB = (TRI_POSITIONS.tobytes() + TRI_NORMALS.tobytes()
            + np.array([0, 1, 2], np.uint16).tobytes() + b"\0\0")


def tri_document(uri: str | None = "tri.bin") -> dict:
    """The glTF JSON of one triangle with normals; its buffer at ``uri`` (None: a GLB's)."""
    buffer = {"byteLength": len(TRI_BLOB)}
    if uri is not None:
        buffer["uri"] = uri
    return {
        "asset": {"version": "2.0"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2}]}],
        "buffers": [buffer],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 72, "target": 34962},
                        {"buffer": 0, "byteOffset": 72, "byteLength": 6, "target": 34963}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 0, "byteOffset": 36, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
        ],
    }


def write_gltf(folder: Path, name: str = "tri.gltf", document: dict | None = None,
               buffer: str = "tri.bin", blob: bytes = TRI_BLOB) -> Path:
    """``folder/name`` (a .gltf of ``document``, default one triangle) and its buffer file."""
    document = document or tri_document(buffer)
    (folder / buffer).parent.mkdir(parents=True, exist_ok=True)
    (folder / buffer).write_bytes(blob)
    (folder / name).write_text(json.dumps(document))
    return folder / name


def glb_bytes(document: dict, blob: bytes = TRI_BLOB) -> bytes:
    """A GLB of ``document`` (its buffer 0 without a URI) and ``blob``."""
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def data_uri(blob: bytes = TRI_BLOB) -> str:
    return "data:application/octet-stream;base64," + base64.b64encode(blob).decode()


def meshopt_bomb(vertices: int) -> bytes:
    """A GLB whose ``EXT_meshopt_compression`` data decodes to ``vertices`` × 12 bytes of
    positions (all but three zero, which meshopt packs about 64 to 1) and one triangle."""
    import meshopt

    positions = np.zeros((vertices, 3), np.float32)
    positions[1:3] = [[1, 0, 0], [0, 1, 0]]
    streams = [(meshopt.encode_gltf_buffer(positions.view(np.uint8).reshape(vertices, 12),
                                           "ATTRIBUTES"), vertices, 12, "ATTRIBUTES"),
               (meshopt.encode_gltf_buffer(np.arange(3, dtype=np.uint32), "TRIANGLES"),
                3, 4, "TRIANGLES")]
    blob, views, fallback = b"", [], 0
    for data, count, stride, mode in streams:
        data = bytes(data)
        views.append({"buffer": 1, "byteOffset": fallback, "byteLength": count * stride,
                      **({"byteStride": stride} if mode == "ATTRIBUTES" else {}),
                      "extensions": {"EXT_meshopt_compression": {
                          "buffer": 0, "byteOffset": len(blob), "byteLength": len(data),
                          "byteStride": stride, "count": count, "mode": mode}}})
        fallback += count * stride
        blob += data + b"\0" * (-len(data) % 4)
    used = ["EXT_meshopt_compression"]
    return glb_bytes({
        "asset": {"version": "2.0"}, "extensionsUsed": used, "extensionsRequired": used,
        "buffers": [{"byteLength": len(blob)}, {"byteLength": fallback, "extensions": {
            "EXT_meshopt_compression": {"fallback": True}}}],
        "bufferViews": views,
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": vertices, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]},
                      {"bufferView": 1, "componentType": 5125, "count": 3, "type": "SCALAR"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}, blob)
