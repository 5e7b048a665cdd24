"""OFF: positions and polygons only (normals computed on reading). It cannot carry a tag
(:data:`~meshprep.io.common.NO_NORMAL_FORMATS`); tags in ``# meshprep`` comments of older
files are still read."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.io.common import fan_triangulate, no_normals_error, read_tags, single_mesh
from meshprep.mesh import Mesh, Scene


def read(path: Path, data: bytes) -> Scene:
    text = data.decode("utf-8", "replace")
    lines = [line.split("#", 1)[0].split() for line in text.splitlines()]
    lines = [line for line in lines if line]
    if not lines or not lines[0][0].upper().endswith("OFF"):
        raise MeshprepError(f"{path}: not an OFF file (no 'OFF' header)")
    body = lines[1:]
    counts = lines[0][1:] or (body.pop(0) if body else [])
    try:
        vertex_count, face_count = int(counts[0]), int(counts[1])
        vertex_rows, face_rows = body[:vertex_count], body[vertex_count:vertex_count + face_count]
        if len(vertex_rows) < vertex_count or len(face_rows) < face_count:
            raise MeshprepError(f"{path}: truncated: header promises {vertex_count} vertices "
                                f"and {face_count} faces")
        positions = np.array([row[:3] for row in vertex_rows], dtype=np.float64)
        polygons = [row[1:1 + int(row[0])] for row in face_rows]
        polygons = [np.array(p, dtype=np.int64) for p in polygons]
    except (ValueError, IndexError) as error:
        raise MeshprepError(f"{path}: malformed OFF data ({error})") from error
    faces, triangulated = fan_triangulate(polygons)
    mesh = Mesh(positions=positions, faces=faces, normals=np.empty((0, 3)), name=path.stem,
                tags=read_tags(path, re.findall(r"^#\s?(meshprep .*)$", text, flags=re.M)),
                info={"polygons_triangulated": triangulated})
    return Scene([mesh], source=str(path), format="off")


def write(scene: Scene, path: Path) -> bytes:
    mesh = single_mesh(scene)
    if mesh.tags:
        raise no_normals_error(path)
    out = io.StringIO()
    out.write("OFF\n")
    out.write(f"{mesh.vertex_count} {mesh.face_count} 0\n")
    _write_rows_plain(out, mesh.positions)
    out.write("\n".join("3 " + " ".join(map(str, f)) for f in mesh.faces.tolist()) + "\n")
    return out.getvalue().encode()


def _write_rows_plain(out: io.StringIO, rows: np.ndarray) -> None:
    out.write("\n".join(" ".join(map(repr, r)) for r in rows.tolist()) + "\n")


# ---------------------------------------------------------------------------------------
