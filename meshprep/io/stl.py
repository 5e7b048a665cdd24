"""STL: no vertex data, so facets are welded by position and normals computed. It cannot
carry a tag (:data:`~meshprep.io.common.NO_NORMAL_FORMATS`). trimesh reads and writes it."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import trimesh
from trimesh.exchange import stl as trimesh_stl

from meshprep.io.common import no_normals_error, single_mesh
from meshprep.mesh import Mesh, Scene, position_ids


def read(path: Path, data: bytes) -> Scene:
    # An ASCII file may hold several solids (``solid a … endsolid a solid b …``): their
    # facets are read as one solid's, each solid a face group named after it.
    solids = re.findall(rb"^[ \t]*solid[ \t]*([^\r\n]*)", data, re.MULTILINE) \
        if data.lstrip().startswith(b"solid") and data.count(b"endsolid") > 1 else []
    original = data
    if solids:
        data = re.sub(rb"endsolid[^\n]*\n\s*solid[^\n]*\n", b"", data)
    raw = trimesh_stl.load_stl(io.BytesIO(data))
    # STL stores every facet's corners separately and carries no vertex data: weld them.
    ids = position_ids(raw["vertices"])
    positions = np.zeros((ids.max() + 1, 3))
    positions[ids] = raw["vertices"]
    mesh = Mesh(positions=positions, faces=ids[raw["faces"]], normals=np.empty((0, 3)),
                name=path.stem, info={"polygons_triangulated": 0})
    if solids:
        facets = [part.count(b"endfacet") for part in re.split(rb"\bendsolid\b", original)[:-1]]
        if sum(facets) == mesh.face_count:
            mesh.face_groups = np.repeat(np.arange(len(facets)), facets)
            mesh.group_names = [name.decode("utf-8", "replace").strip() or f"solid{i}"
                                for i, name in enumerate(solids)]
    return Scene([mesh], source=str(path), format="stl")


def write(scene: Scene, path: Path) -> bytes:
    mesh = single_mesh(scene)
    if mesh.tags:
        raise no_normals_error(path)
    return trimesh_stl.export_stl(trimesh.Trimesh(mesh.positions, mesh.faces, process=False))
