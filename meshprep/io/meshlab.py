"""Formats meshprep does not parse itself, read through MeshLab (the ``[meshlab]`` extra):
COLLADA, 3DS, X3D, VRML, OpenCTM, PTX, GTS, TRI, VMI.

MeshLab (:mod:`pymeshlab`) reads each file into one mesh with per-vertex positions,
normals and colours and per-vertex or per-corner (wedge) texture coordinates. A corner
UV that differs between the faces at a vertex (a seam) splits that vertex, as meshprep
keeps vertices split as authored (:mod:`meshprep.mesh`). Where the file stores no normals
MeshLab makes its own, angle-weighted and not normalized; those are recognized and
dropped, so that such a mesh gets meshprep's computed normals like every other format
(``normals_source`` ``"computed"``). These formats are read only: refined outputs are
written as PLY, OBJ or glTF.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.io.common import read_only_error
from meshprep.mesh import Mesh, Scene
from meshprep.normals import unit_length

#: How close (cosine distance) loaded normals must be to MeshLab's own to count as made by it.
OWN_NORMALS_TOLERANCE = 1e-9


def _pymeshlab(path: Path):
    try:
        import pymeshlab
    except ImportError:
        raise MeshprepError(f"{path}: reading {path.suffix} files needs MeshLab: "
                            "pip install 'meshprep[meshlab]'") from None
    return pymeshlab


def read(path: Path, data: bytes) -> Scene:
    pymeshlab = _pymeshlab(path)
    meshes = pymeshlab.MeshSet()
    try:
        meshes.load_new_mesh(str(path))
    except pymeshlab.PyMeshLabException as error:
        raise MeshprepError(f"{path}: MeshLab cannot read it ({' '.join(str(error).split())})") from None
    loaded = meshes.current_mesh()
    loaded.compact()  # a loader may leave deleted vertices behind
    positions = loaded.vertex_matrix().astype(np.float64)
    faces = loaded.face_matrix().astype(np.int64).reshape(-1, 3)
    normals = loaded.vertex_normal_matrix().astype(np.float64)
    attributes = {}
    if loaded.has_vertex_color():
        attributes["color"] = loaded.vertex_color_matrix().astype(np.float64)
    if loaded.has_vertex_tex_coord():
        attributes["uv"] = loaded.vertex_tex_coord_matrix().astype(np.float64)
    computed = len(faces) > 0 and _meshlab_normals(positions, faces, normals)
    if computed:
        normals = np.empty((0, 3))
    if loaded.has_wedge_tex_coord() and len(faces):
        positions, faces, normals, attributes = _split_corners(
            positions, faces, normals, attributes, loaded.wedge_tex_coord_matrix())
    mesh = Mesh(positions=positions, faces=faces, normals=normals, attributes=attributes,
                name=path.stem, info={"reader": "meshlab"})
    return Scene([mesh], source=str(path), format=path.suffix.lower()[1:])


def write(scene: Scene, path: Path) -> bytes:
    raise read_only_error(path)


def _meshlab_normals(positions: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> bool:
    """Whether ``normals`` (V, 3) are the ones MeshLab makes for a file without any: the sum,
    over a vertex's corners, of the unit face normal times the corner's angle."""
    corners = positions[faces]  # (F, 3, 3)
    face_normals = unit_length(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]))
    edges_out = unit_length(np.roll(corners, -1, axis=1) - corners)
    edges_in = unit_length(np.roll(corners, 1, axis=1) - corners)
    angles = np.arccos(np.clip((edges_out * edges_in).sum(axis=2), -1.0, 1.0))  # (F, 3)
    own = np.zeros_like(positions)
    np.add.at(own, faces.reshape(-1), (face_normals[:, None, :] * angles[..., None]).reshape(-1, 3))
    used = np.zeros(len(positions), dtype=bool)
    used[faces.reshape(-1)] = True
    dots = (unit_length(own[used]) * unit_length(normals[used])).sum(axis=1)
    return bool(np.all(1.0 - dots <= OWN_NORMALS_TOLERANCE))


def _split_corners(positions: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                   attributes: dict[str, np.ndarray], wedge_uv: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """One vertex per distinct (vertex, corner UV) pair, in order of first use.

    ``wedge_uv`` is (3F, 2), the UV of each face corner in face order. Returns the new
    positions (V', 3), faces (F, 3), normals (V', 3) (or still empty), and attributes with
    ``"uv"`` the corners' UVs.
    """
    corner_vertex = faces.reshape(-1)
    keys = np.column_stack([corner_vertex.astype(np.float64), wedge_uv.astype(np.float64)])
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # file order, not sorted order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    source = corner_vertex[first[order]]
    split = {key: values[source] for key, values in attributes.items() if key != "uv"}
    split["uv"] = wedge_uv[first[order]].astype(np.float64)
    return (positions[source], rank[inverse.reshape(-1)].reshape(-1, 3),
            normals[source] if len(normals) else normals, split)
