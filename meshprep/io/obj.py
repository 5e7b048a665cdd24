"""OBJ: one vertex per distinct ``v/vt/vn`` corner triple; groups (``usemtl``) and
``mtllib`` survive a round trip; tags in ``# meshprep`` comments and a sidecar.

trimesh's OBJ loader is not used: it drops normals and UVs when the material library is
missing and keeps quads untriangulated with ``maintain_order``.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from meshprep import export
from meshprep.errors import MeshprepError
from meshprep.io.common import fan_triangulate, file_tags, read_tags, relocated
from meshprep.mesh import Mesh, Scene, unique_rows_in_order

_OBJ_NUMBER = re.compile(rb"\s+")


def read(path: Path, data: bytes) -> Scene:
    text = data.decode("utf-8", errors="replace")
    positions: list[str] = []
    texcoords: list[str] = []
    normals: list[str] = []
    corners: list[list[str]] = []
    face_group: list[int] = []
    groups: dict[str, int] = {}
    group = 0
    for number, line in enumerate(text.splitlines(), start=1):
        head, _, rest = line.strip().partition(" ")
        if head == "v":
            positions.append(rest)
        elif head == "vt":
            texcoords.append(rest)
        elif head == "vn":
            normals.append(rest)
        elif head == "f":
            tokens = rest.split()
            if len(tokens) < 3:
                raise MeshprepError(f"{path}: line {number}: face with fewer than 3 corners")
            corners.append(tokens)
            face_group.append(group)
        elif head == "usemtl":
            group = groups.setdefault(rest.strip(), len(groups))
    if not corners:
        raise MeshprepError(f"{path}: contains no faces")
    v = _parse_rows(path, "v", positions, (3, 4, 6, 7))
    vt = _parse_rows(path, "vt", texcoords, (1, 2, 3))
    vn = _parse_rows(path, "vn", normals, (3,))
    # One vertex per distinct (v, vt, vn) triple, in order of first use.
    triples, polygons = _obj_corner_triples(path, corners, (len(v), len(vt), len(vn)))
    corner_vertex, first = unique_rows_in_order(triples)
    keys = triples[first]
    starts = np.concatenate([[0], np.cumsum([len(p) for p in polygons])[:-1]])
    faces, triangulated = fan_triangulate(
        [corner_vertex[s:s + len(p)] for s, p in zip(starts, polygons)]
    )
    tri_per_poly = np.array([len(p) - 2 for p in polygons])
    attributes = {}
    if v.shape[1] >= 6:
        attributes["color"] = v[keys[:, 0], -3:]
    if len(vt) and (keys[:, 1] >= 0).all():
        attributes["uv"] = vt[keys[:, 1], :2] if vt.shape[1] > 1 else np.c_[vt[keys[:, 1]], 0]
    has_normals = len(vn) and (keys[:, 2] >= 0).all()
    mesh = Mesh(
        positions=v[keys[:, 0], :3],
        faces=faces,
        normals=vn[keys[:, 2]] if has_normals else np.empty((0, 3)),
        attributes=attributes,
        face_groups=np.repeat(np.array(face_group), tri_per_poly),
        group_names=list(groups) or [],
        name=path.stem,
        info={"polygons_triangulated": triangulated},
    )
    mesh.tags = read_tags(path, re.findall(r"^#\s?(meshprep .*)$", text, flags=re.M))
    mtllib = re.findall(r"^\s*mtllib\s+(.+?)\s*$", text, flags=re.M)
    return Scene([mesh], source=str(path), format="obj", document={"mtllib": mtllib})


def _parse_rows(path: Path, kind: str, rows: list[str], widths: tuple[int, ...]) -> np.ndarray:
    if not rows:
        return np.empty((0, widths[0]))
    values = np.array(" ".join(rows).split(), dtype=np.float64)
    width = len(rows[0].split())
    if width not in widths or len(values) != width * len(rows):
        raise MeshprepError(f"{path}: malformed '{kind}' lines (expected {widths} numbers each)")
    return values.reshape(len(rows), width)


def _obj_corner_triples(
    path: Path, corners: list[list[str]], counts: tuple[int, int, int]
) -> tuple[np.ndarray, list[list[str]]]:
    """(C, 3) int64 zero-based (v, vt, vn) index per corner (-1 where absent)."""
    flat = [token for face in corners for token in face]
    parts = [token.split("/") for token in flat]
    triples = np.full((len(parts), 3), -1, dtype=np.int64)
    for column in range(3):
        values = [p[column] if len(p) > column and p[column] else "0" for p in parts]
        try:
            triples[:, column] = np.array(values, dtype=np.int64)
        except ValueError as error:
            raise MeshprepError(f"{path}: malformed face index ({error})") from error
    for column, count in enumerate(counts):
        ref = triples[:, column]
        ref[ref < 0] += count + 1  # negative indices count back from the end
        bad = (ref > count) | ((ref <= 0) & (triples[:, column] != 0))
        if bad.any():
            token = flat[int(np.argmax(bad))]
            raise MeshprepError(f"{path}: face index {token!r} out of range")
        triples[:, column] = ref - 1
    if (triples[:, 0] < 0).any():
        raise MeshprepError(f"{path}: a face corner has no vertex index")
    return triples, corners


def write(scene: Scene, path: Path) -> bytes:
    out = io.StringIO()
    out.write("# written by meshprep\n")
    tags = file_tags(scene)
    if tags:
        out.writelines(f"# {line}\n" for line in export.tag_lines(tags))
    for name in (scene.document or {}).get("mtllib", []) if scene.format == "obj" else []:
        out.write(f"mtllib {relocated(name, Path(scene.source).parent, path.parent)}\n")
    offset = np.zeros(3, dtype=np.int64)
    for index, mesh in enumerate(scene.meshes):
        out.write(f"o {mesh.name or f'mesh{index}'}\n")
        color = mesh.attributes.get("color")
        vrows = mesh.positions if color is None else np.c_[mesh.positions, color[:, :3]]
        v_ids, v_rows = _unique_values(vrows)
        n_ids, n_rows = _unique_values(mesh.normals)
        uv = mesh.attributes.get("uv")
        _write_rows(out, "v", v_rows)
        if uv is not None:
            t_ids, t_rows = _unique_values(uv)
            _write_rows(out, "vt", t_rows)
        _write_rows(out, "vn", n_rows)
        corner = [v_ids + 1 + offset[0]]
        corner.append(t_ids + 1 + offset[1] if uv is not None else None)
        corner.append(n_ids + 1 + offset[2])
        offset += (len(v_rows), len(t_rows) if uv is not None else 0, len(n_rows))
        refs = np.char.add(np.char.add(corner[0].astype(str), "/"),
                           corner[1].astype(str) if uv is not None else "")
        refs = np.char.add(np.char.add(refs, "/"), corner[2].astype(str))
        names = mesh.group_names
        for group in np.unique(mesh.face_groups):
            if names:
                out.write(f"usemtl {names[group]}\n")
            tri = refs[mesh.faces[mesh.face_groups == group]]
            out.write("\n".join("f " + " ".join(row) for row in tri.tolist()))
            out.write("\n")
    return out.getvalue().encode()


def _unique_values(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of each row into the distinct rows (first-occurrence order), and those rows."""
    ids, first = unique_rows_in_order(rows)
    return ids, rows[first]


def _write_rows(out: io.StringIO, kind: str, rows: np.ndarray) -> None:
    if len(rows):
        out.write("\n".join(f"{kind} " + " ".join(map(repr, r)) for r in rows.tolist()))
        out.write("\n")


# ---------------------------------------------------------------------------------------
