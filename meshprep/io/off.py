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
        _check_counts(path, vertex_count, face_count, len(body))
        vertex_rows, face_rows = body[:vertex_count], body[vertex_count:vertex_count + face_count]
        positions = np.array([row[:3] for row in vertex_rows], dtype=np.float64)
        polygons = [_corners(path, row) for row in face_rows]
        polygons = [np.array(p, dtype=np.int64) for p in polygons]
    except (ValueError, IndexError) as error:
        raise MeshprepError(f"{path}: malformed OFF data ({error})") from error
    faces, triangulated = fan_triangulate(polygons)
    mesh = Mesh(positions=positions, faces=faces, normals=np.empty((0, 3)), name=path.stem,
                tags=read_tags(path, re.findall(r"^#\s?(meshprep .*)$", text, flags=re.M)),
                info={"polygons_triangulated": triangulated})
    return Scene([mesh], source=str(path), format="off")


def _check_counts(path: Path, vertices: int, faces: int, rows: int) -> None:
    """The header's counts must be those of the data lines, no fewer and no more."""
    if vertices < 0 or faces < 0:
        raise MeshprepError(f"{path}: negative counts in the header ({vertices} vertices, "
                            f"{faces} faces)")
    if rows != vertices + faces:
        state = "truncated" if rows < vertices + faces else "more data lines than announced"
        raise MeshprepError(f"{path}: {state}: header promises {vertices} vertices and {faces} "
                            f"faces, the file has {rows} data lines")


def _corners(path: Path, row: list[str]) -> list[str]:
    """A face line's corner indices (colour values may follow them)."""
    count = int(row[0])
    if count < 3 or len(row) < 1 + count:
        raise MeshprepError(f"{path}: a face of {count} corners lists {len(row) - 1} numbers")
    return row[1:1 + count]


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
