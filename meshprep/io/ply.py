"""PLY, ASCII and binary: positions, normals, UVs, colours and any other vertex property
(properties ``name_0 … name_k`` join into one attribute); tags in ``comment meshprep``
header lines. trimesh's PLY reader parses the elements; writing is binary little-endian,
float32 where every value is one (bits kept), float64 otherwise."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
from trimesh.exchange import ply as trimesh_ply

from meshprep import export
from meshprep.errors import MeshprepError
from meshprep.io.common import fan_triangulate, read_tags, single_mesh
from meshprep.mesh import Mesh, Scene

_PLY_POSITION = ("x", "y", "z")
_PLY_NORMAL = ("nx", "ny", "nz")
_PLY_UV = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
_PLY_COLOR = ("red", "green", "blue", "alpha")


def read(path: Path, data: bytes) -> Scene:
    if not data.startswith(b"ply"):
        raise MeshprepError(f"{path}: not a PLY file (no 'ply' magic line)")
    raw = trimesh_ply.load_ply(io.BytesIO(data))["metadata"]["_ply_raw"]
    vertex = raw.get("vertex")
    if vertex is None:
        raise MeshprepError(f"{path}: PLY file has no vertex element")
    props = vertex["properties"]
    columns = {name: np.asarray(vertex["data"][name], dtype=np.float64).reshape(-1)
               for name in props if "$LIST" not in str(props[name])}
    for name in _PLY_POSITION:
        if name not in columns:
            raise MeshprepError(f"{path}: PLY vertices have no {name!r} property")
    used = set(_PLY_POSITION)
    normals = np.empty((0, 3))
    if all(n in columns for n in _PLY_NORMAL):
        normals = np.stack([columns[n] for n in _PLY_NORMAL], axis=1)
        used.update(_PLY_NORMAL)
    attributes: dict[str, np.ndarray] = {}
    for pair in _PLY_UV:
        if all(n in columns for n in pair):
            attributes["uv"] = np.stack([columns[n] for n in pair], axis=1)
            used.update(pair)
            break
    color = [n for n in _PLY_COLOR if n in columns]
    if len(color) >= 3:
        scale = 255.0 if np.dtype(props[color[0]].lstrip("<>|")).kind in "ui" else 1.0
        attributes["color"] = np.stack([columns[n] for n in color], axis=1) / scale
        used.update(color)
    attributes.update(_grouped_columns({k: v for k, v in columns.items() if k not in used}))
    face = raw.get("face")
    if face is None or not face.get("length"):
        raise MeshprepError(f"{path}: contains no faces")
    key = next((k for k in ("vertex_indices", "vertex_index") if k in face["properties"]), None)
    if key is None:
        raise MeshprepError(f"{path}: PLY faces have no vertex_indices property")
    faces, triangulated = fan_triangulate(_ply_polygons(face["data"][key]))
    header = data[: data.find(b"end_header")].decode("ascii", errors="replace")
    mesh = Mesh(
        positions=np.stack([columns[n] for n in _PLY_POSITION], axis=1),
        faces=faces,
        normals=normals,
        attributes=attributes,
        name=path.stem,
        tags=read_tags(path, re.findall(r"^comment (meshprep .*?)\r?$", header, flags=re.M)),
        info={"polygons_triangulated": triangulated},
    )
    return Scene([mesh], source=str(path), format="ply")


def _grouped_columns(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Join properties ``name_0 … name_k`` (as :func:`write` splits them) into one array."""
    grouped: dict[str, list[np.ndarray]] = {}
    for name, values in columns.items():
        stem, _, number = name.rpartition("_")
        if stem and number == str(len(grouped.get(stem, []))):
            grouped.setdefault(stem, []).append(values)
        else:
            grouped[name] = [values]
    return {name: np.stack(parts, axis=1) for name, parts in grouped.items()}


def _ply_polygons(lists: np.ndarray) -> list | np.ndarray:
    """The face lists of trimesh's raw PLY data as a sequence of index sequences."""
    if lists.dtype.names:  # binary: a (count, indices) record per face
        lists = lists[lists.dtype.names[-1]]
    if lists.dtype == object:
        return list(lists)
    return np.asarray(lists).reshape(len(lists), -1)


def write(scene: Scene, path: Path) -> bytes:
    mesh = single_mesh(scene)
    columns = [(name, mesh.positions[:, i]) for i, name in enumerate(_PLY_POSITION)]
    columns += [(name, mesh.normals[:, i]) for i, name in enumerate(_PLY_NORMAL)]
    for key, values in mesh.attributes.items():
        if key == "uv":
            columns += [("s", values[:, 0]), ("t", values[:, 1])]
        elif key == "color":
            columns += [(n, values[:, i]) for i, n in enumerate(_PLY_COLOR[: values.shape[1]])]
        else:
            names = [key] if values.shape[1] == 1 else [f"{key}_{i}" for i in range(values.shape[1])]
            columns += [(n, values[:, i]) for i, n in enumerate(names)]
    dtype = [(name, _float_type(values)) for name, values in columns]
    vertices = np.empty(mesh.vertex_count, dtype=dtype)
    for name, values in columns:
        vertices[name] = values
    index_type = "<i4"
    faces = np.empty(mesh.face_count, dtype=[("n", "u1"), ("v", index_type, (3,))])
    faces["n"] = 3
    faces["v"] = mesh.faces
    header = ["ply", "format binary_little_endian 1.0", "comment written by meshprep"]
    if mesh.tags:
        header += [f"comment {line}" for line in export.tag_lines(mesh.tags)]
    header.append(f"element vertex {mesh.vertex_count}")
    ply_names = {"<f4": "float", "<f8": "double"}
    header += [f"property {ply_names[t]} {name}" for name, t in dtype]
    header += [f"element face {mesh.face_count}", "property list uchar int vertex_indices",
               "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vertices.tobytes() + faces.tobytes()


def _float_type(values: np.ndarray) -> str:
    """``"<f4"`` when every value is exactly a float32, else ``"<f8"`` (keeps bits)."""
    return "<f4" if np.array_equal(values.astype(np.float32), values) else "<f8"
