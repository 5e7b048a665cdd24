"""STL: no vertex data, so facets are welded by position and normals computed. It cannot
carry a tag (:data:`~meshprep.io.common.NO_NORMAL_FORMATS`). trimesh reads and writes it."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import trimesh
from trimesh.exchange import stl as trimesh_stl

from meshprep.io.common import no_normals_error, single_mesh
from meshprep.mesh import Mesh, Scene, position_ids


def read(path: Path, data: bytes) -> Scene:
    raw = trimesh_stl.load_stl(io.BytesIO(data))
    # STL stores every facet's corners separately and carries no vertex data: weld them.
    ids = position_ids(raw["vertices"])
    positions = np.zeros((ids.max() + 1, 3))
    positions[ids] = raw["vertices"]
    mesh = Mesh(positions=positions, faces=ids[raw["faces"]], normals=np.empty((0, 3)),
                name=path.stem, info={"polygons_triangulated": 0})
    return Scene([mesh], source=str(path), format="stl")


def write(scene: Scene, path: Path) -> bytes:
    mesh = single_mesh(scene)
    if mesh.tags:
        raise no_normals_error(path)
    return trimesh_stl.export_stl(trimesh.Trimesh(mesh.positions, mesh.faces, process=False))
