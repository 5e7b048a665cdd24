"""Loading and saving meshes faithfully: OBJ, PLY (ASCII and binary), STL, OFF, glTF and GLB.

The authored vertex normals are the data meshprep is about, so loading never merges
vertices that differ in normal, UV or colour: a vertex is one distinct corner record of
the file (an OBJ ``v/vt/vn`` triple, a PLY/glTF vertex). Polygons are fan-triangulated in
file order. After loading, every mesh's normals are unit length (see
:func:`repair_normals`) and ``Mesh.info`` says what was done:

- ``normals_source``: ``"file"`` or ``"computed"`` (angle-weighted, over vertices merged
  by position so that UV seams do not crease the shading)
- ``normals_renormalized``: normals present but not unit length, now normalized
- ``normals_repaired``: zero-length or non-finite normals, replaced by the area-weighted
  face normal of the faces around that position
- ``polygons_triangulated``: face records with more than three corners

glTF and GLB are edited in place with pygltflib: only the primitives whose data changed
get new accessors, so node transforms, materials, textures, cameras, extensions and extras
survive a round trip. Writes are atomic (a temporary file in the target folder, then a
rename) and never replace an existing file unless asked to.

trimesh's OBJ loader is not used: it drops normals and UVs when the material library is
missing and keeps quads untriangulated with ``maintain_order``. Its PLY reader is used for
parsing the elements, and its OFF and STL readers as they are.
"""

from __future__ import annotations

import base64
import copy
import io
import json
import os
import re
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from urllib.parse import quote, unquote

import numpy as np
import pygltflib
import trimesh
from trimesh.exchange import ply as trimesh_ply
from trimesh.exchange import stl as trimesh_stl

from meshprep import export
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene, join, position_ids, unique_rows_in_order

#: File suffix -> format name.
FORMATS = {
    ".obj": "obj",
    ".ply": "ply",
    ".stl": "stl",
    ".off": "off",
    ".gltf": "gltf",
    ".glb": "glb",
}

#: A normal whose length differs from 1 by more than float32 rounding explains (4 units
#: of 2**-24) is renormalized.
UNIT_TOLERANCE = 2.0**-22


# ---------------------------------------------------------------------------------------
# Public entry points


def load(path: str | os.PathLike) -> Scene:
    """Load a mesh file into a :class:`~meshprep.mesh.Scene`.

    Raises :class:`MeshprepError` naming the file for every problem: missing, unreadable,
    truncated, unknown format, no faces, non-finite positions, indices out of range.
    """
    path = Path(path)
    fmt = format_of(path)
    if path.is_symlink() and not path.exists():
        raise MeshprepError(f"{path}: cannot read: broken symbolic link to {os.readlink(path)}")
    if not path.is_file():
        raise MeshprepError(f"{path}: no such file")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise MeshprepError(f"{path}: cannot read: {error.strerror or error}") from error
    if not data.strip():
        raise MeshprepError(f"{path}: file is empty")
    reader = _READERS[fmt]
    try:
        scene = reader(path, data)
    except MeshprepError:
        raise
    except Exception as error:  # a parser's own failure means a malformed file
        raise MeshprepError(f"{path}: not a readable {fmt.upper()} file ({error})") from error
    if not scene.meshes:
        raise MeshprepError(f"{path}: contains no triangle mesh")
    for mesh in scene.meshes:
        _validate(path, mesh)
        repair_normals(mesh)
    return scene


def save(scene: Scene, path: str | os.PathLike, force: bool = False) -> None:
    """Write ``scene`` in the format ``path``'s suffix names, atomically.

    An existing ``path`` is replaced only with ``force``; the scene's own source file is
    never replaced.
    """
    path = Path(path)
    fmt = format_of(path)
    if scene.source and path.exists() and Path(scene.source).exists():
        if os.path.samefile(scene.source, path):
            raise MeshprepError(f"{path}: is the input file; write the output elsewhere")
    if path.exists() and not force:
        raise MeshprepError(f"{path}: already exists (use --force to overwrite)")
    if not path.parent.is_dir():
        raise MeshprepError(f"{path}: folder {path.parent} does not exist")
    sidecar = sidecar_path(path) if fmt in _SIDECAR_FORMATS and _file_tags(scene) else None
    if sidecar is not None and sidecar.exists() and not force:
        raise MeshprepError(f"{sidecar}: already exists (use --force to overwrite)")
    payload = _WRITERS[fmt](scene, path)
    write_atomic(path, payload)
    if sidecar is not None:
        write_atomic(sidecar, (json.dumps(_file_tags(scene), indent=2) + "\n").encode())


def sidecar_path(path: str | os.PathLike) -> Path:
    """Where OBJ, OFF and STL outputs keep their tags as JSON: ``OUT.meshprep.json``."""
    path = Path(path)
    return path.with_name(path.name + ".meshprep.json")


def _file_tags(scene: Scene) -> dict | None:
    """The tag of a single-mesh file format: the first mesh's (all carry the file's)."""
    return scene.meshes[0].tags if scene.meshes else None


def _read_tags(path: Path, comment_lines: Sequence[str]) -> dict | None:
    """Tags from a file's comment lines, else from its sidecar, else None."""
    try:
        tags = export.parse_tag_lines(comment_lines)
        if tags is None and path.suffix.lower()[1:] in _SIDECAR_FORMATS:
            sidecar = sidecar_path(path)
            if sidecar.is_file():
                tags = json.loads(sidecar.read_text())
    except (MeshprepError, json.JSONDecodeError) as error:
        raise MeshprepError(f"{path}: unreadable meshprep tags ({error})") from error
    return tags


def format_of(path: str | os.PathLike) -> str:
    """The format name for ``path``'s suffix, or a :class:`MeshprepError`."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(FORMATS))
        raise MeshprepError(f"{path}: unknown format {path.suffix or '(no suffix)'!r}; "
                            f"known: {known}")
    return fmt


def write_atomic(path: Path, payload: bytes) -> None:
    """Write ``payload`` to a temporary file beside ``path``, then rename it over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# ---------------------------------------------------------------------------------------
# Normals


def repair_normals(mesh: Mesh) -> Mesh:
    """Make every normal of ``mesh`` unit length, in place, and record what was done.

    A mesh without normals (``normals`` empty) gets angle-weighted vertex normals,
    computed over vertices merged by position. Non-unit normals are normalized; zero or
    non-finite ones are replaced by the area-weighted normal of the faces at that position.
    """
    info = mesh.info
    if len(mesh.normals) != mesh.vertex_count:
        mesh.normals = computed_normals(mesh.positions, mesh.faces)
        info.update(normals_source="computed", normals_renormalized=0, normals_repaired=0)
        return mesh
    info.setdefault("normals_source", "file")
    normals = mesh.normals
    length = np.linalg.norm(normals, axis=1)
    broken = ~np.isfinite(length) | (length < 1e-12)
    off_unit = ~broken & (np.abs(length - 1.0) > UNIT_TOLERANCE)
    if off_unit.any():
        normals[off_unit] /= length[off_unit, None]
    if broken.any():
        normals[broken] = _area_weighted_normals(mesh.positions, mesh.faces)[broken]
    info["normals_renormalized"] = int(off_unit.sum())
    info["normals_repaired"] = int(broken.sum())
    return mesh


def computed_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Angle-weighted vertex normals, shared by all vertices at one position.

    Returns
    -------
    normals : (V, 3) float64, unit length (area-weighted where angles give nothing)
    """
    ids = position_ids(positions)
    merged = trimesh.Trimesh(
        vertices=np.zeros((ids.max() + 1, 3)), faces=ids[faces], process=False
    )
    merged.vertices[ids] = positions
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = trimesh.geometry.weighted_vertex_normals(
            len(merged.vertices), merged.faces, merged.face_normals, merged.face_angles
        )[ids]
    return _fill_degenerate(normals, positions, faces)


def _area_weighted_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Sum of the (area-scaled) face normals around each position, normalized; (V, 3)."""
    ids = position_ids(positions)
    cross = np.cross(
        positions[faces[:, 1]] - positions[faces[:, 0]],
        positions[faces[:, 2]] - positions[faces[:, 0]],
    )
    sums = np.zeros((ids.max() + 1, 3))
    np.add.at(sums, ids[faces].ravel(), np.repeat(cross, 3, axis=0))
    length = np.linalg.norm(sums, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(length > 0, sums / length, np.nan)
    return unit[ids]


def _fill_degenerate(normals: np.ndarray, positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Replace non-unit rows by area-weighted normals, then by +Z where nothing is defined."""
    bad = ~np.isfinite(normals).all(axis=1) | (np.abs(np.linalg.norm(normals, axis=1) - 1) > 1e-6)
    if bad.any():
        normals[bad] = _area_weighted_normals(positions, faces)[bad]
        still = ~np.isfinite(normals).all(axis=1)
        normals[still] = (0.0, 0.0, 1.0)
    return normals


def _validate(path: Path, mesh: Mesh) -> None:
    label = f"{path}" + (f" (mesh {mesh.name!r})" if mesh.name else "")
    if mesh.vertex_count == 0:
        raise MeshprepError(f"{label}: mesh has no vertices")
    if mesh.face_count == 0:
        raise MeshprepError(f"{label}: mesh has no faces")
    if not np.isfinite(mesh.positions).all():
        bad = int((~np.isfinite(mesh.positions).all(axis=1)).sum())
        raise MeshprepError(f"{label}: {bad} vertex positions are NaN or infinite")
    low, high = int(mesh.faces.min()), int(mesh.faces.max())
    if low < 0 or high >= mesh.vertex_count:
        raise MeshprepError(
            f"{label}: face index {high if high >= mesh.vertex_count else low} out of range "
            f"(mesh has {mesh.vertex_count} vertices)"
        )
    for key, values in mesh.attributes.items():
        if not np.isfinite(values).all():
            raise MeshprepError(f"{label}: vertex attribute {key!r} has NaN or infinite values")


def fan_triangulate(polygons: Sequence[Sequence[int]]) -> tuple[np.ndarray, int]:
    """Fan-triangulate polygons in order.

    Returns
    -------
    faces : (F, 3) int64
    triangulated : number of input polygons with more than three corners
    """
    lengths = np.fromiter((len(p) for p in polygons), dtype=np.int64, count=len(polygons))
    if len(lengths) and (lengths < 3).any():
        raise MeshprepError(f"face {int(np.argmax(lengths < 3))} has fewer than 3 corners")
    if len(lengths) and (lengths == 3).all():
        return np.asarray(polygons, dtype=np.int64).reshape(-1, 3), 0
    flat = np.fromiter((i for p in polygons for i in p), dtype=np.int64, count=int(lengths.sum()))
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    tri_counts = lengths - 2
    owner = np.repeat(np.arange(len(lengths)), tri_counts)
    within = np.arange(int(tri_counts.sum())) - np.repeat(np.cumsum(tri_counts) - tri_counts,
                                                           tri_counts)
    base = starts[owner]
    faces = np.stack([flat[base], flat[base + within + 1], flat[base + within + 2]], axis=1)
    return faces, int((lengths > 3).sum())


# ---------------------------------------------------------------------------------------
# OBJ

_OBJ_NUMBER = re.compile(rb"\s+")


def _read_obj(path: Path, data: bytes) -> Scene:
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
    mesh.tags = _read_tags(path, re.findall(r"^#\s?(meshprep .*)$", text, flags=re.M))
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


def _write_obj(scene: Scene, path: Path) -> bytes:
    out = io.StringIO()
    out.write("# written by meshprep\n")
    tags = _file_tags(scene)
    if tags:
        out.writelines(f"# {line}\n" for line in export.tag_lines(tags))
    for name in (scene.document or {}).get("mtllib", []) if scene.format == "obj" else []:
        out.write(f"mtllib {_relocated(name, Path(scene.source).parent, path.parent)}\n")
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
# PLY

_PLY_POSITION = ("x", "y", "z")
_PLY_NORMAL = ("nx", "ny", "nz")
_PLY_UV = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
_PLY_COLOR = ("red", "green", "blue", "alpha")


def _read_ply(path: Path, data: bytes) -> Scene:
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
        tags=_read_tags(path, re.findall(r"^comment (meshprep .*?)\r?$", header, flags=re.M)),
        info={"polygons_triangulated": triangulated},
    )
    return Scene([mesh], source=str(path), format="ply")


def _grouped_columns(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Join properties ``name_0 … name_k`` (as :func:`_write_ply` splits them) into one array."""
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


def _write_ply(scene: Scene, path: Path) -> bytes:
    mesh = _single(scene, path)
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


def _single(scene: Scene, path: Path) -> Mesh:
    """The scene as one mesh, for formats that hold one (faces grouped by source mesh)."""
    if len(scene.meshes) == 1:
        return scene.meshes[0]
    return concatenate(scene.meshes)


def concatenate(meshes: Sequence[Mesh]) -> Mesh:
    """One mesh holding all of ``meshes`` for a one-mesh format: each source mesh becomes a
    face group named after it; attributes are kept where every mesh has them."""
    joined, width = join(meshes)
    if joined is meshes[0]:  # join hands a single mesh back as it is; don't edit the caller's
        joined = joined.copy()
    common = set.intersection(*(set(m.attributes) for m in meshes))
    joined.attributes = {k: v for k, v in joined.attributes.items() if k in common}
    joined.face_groups = joined.face_groups // width
    joined.group_names = [m.name or f"mesh{i}" for i, m in enumerate(meshes)]
    return joined


# ---------------------------------------------------------------------------------------
# STL and OFF (no authored normals: positions are shared, normals computed)


def _read_stl(path: Path, data: bytes) -> Scene:
    raw = trimesh_stl.load_stl(io.BytesIO(data))
    # STL stores every facet's corners separately and carries no vertex data: weld them.
    ids = position_ids(raw["vertices"])
    positions = np.zeros((ids.max() + 1, 3))
    positions[ids] = raw["vertices"]
    mesh = Mesh(positions=positions, faces=ids[raw["faces"]], normals=np.empty((0, 3)),
                name=path.stem, tags=_read_tags(path, []), info={"polygons_triangulated": 0})
    return Scene([mesh], source=str(path), format="stl")


def _write_stl(scene: Scene, path: Path) -> bytes:
    mesh = _single(scene, path)
    return trimesh_stl.export_stl(trimesh.Trimesh(mesh.positions, mesh.faces, process=False))


def _read_off(path: Path, data: bytes) -> Scene:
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
                tags=_read_tags(path, re.findall(r"^#\s?(meshprep .*)$", text, flags=re.M)),
                info={"polygons_triangulated": triangulated})
    return Scene([mesh], source=str(path), format="off")


def _write_off(scene: Scene, path: Path) -> bytes:
    mesh = _single(scene, path)
    out = io.StringIO()
    out.write("OFF\n")
    if mesh.tags:
        out.writelines(f"# {line}\n" for line in export.tag_lines(mesh.tags))
    out.write(f"{mesh.vertex_count} {mesh.face_count} 0\n")
    _write_rows_plain(out, mesh.positions)
    out.write("\n".join("3 " + " ".join(map(str, f)) for f in mesh.faces.tolist()) + "\n")
    return out.getvalue().encode()


def _write_rows_plain(out: io.StringIO, rows: np.ndarray) -> None:
    out.write("\n".join(" ".join(map(repr, r)) for r in rows.tolist()) + "\n")


# ---------------------------------------------------------------------------------------
# glTF / GLB

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16,
              5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORMALIZE = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}
#: glTF attribute name -> Mesh.attributes key (others keep their glTF name).
_GLTF_ATTRIBUTE_KEYS = {"TEXCOORD_0": "uv", "TEXCOORD_1": "uv1", "COLOR_0": "color",
                        "TANGENT": "tangent"}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
#: Extensions whose geometry lives in compressed blobs this reader does not decode.
_COMPRESSION_EXTENSIONS = {"KHR_draco_mesh_compression", "EXT_meshopt_compression",
                           "KHR_meshopt_compression"}


def _read_gltf(path: Path, data: bytes) -> Scene:
    if path.suffix.lower() == ".glb":
        if data[:4] != b"glTF":
            raise MeshprepError(f"{path}: not a GLB file (no 'glTF' magic)")
        declared = int.from_bytes(data[8:12], "little") if len(data) >= 12 else -1
        if declared != len(data):
            raise MeshprepError(f"{path}: truncated or padded GLB: header says {declared} bytes, "
                                f"file has {len(data)}")
        document = pygltflib.GLTF2.load_from_bytes(data)
    else:
        document = pygltflib.GLTF2.gltf_from_json(data.decode("utf-8"))
    compressed = sorted(set(document.extensionsUsed or []) & _COMPRESSION_EXTENSIONS)
    if compressed:
        raise MeshprepError(f"{path}: compressed glTF ({', '.join(compressed)}) is not "
                            "supported; decompress it first (e.g. gltf-transform copy)")
    buffers = [_buffer_bytes(path, document, i) for i in range(len(document.buffers))]
    for index, (buffer, blob) in enumerate(zip(document.buffers, buffers)):
        if len(blob) < buffer.byteLength:
            raise MeshprepError(f"{path}: buffer {index} holds {len(blob)} bytes, "
                                f"{buffer.byteLength} declared (truncated file?)")
    meshes, sources = [], []
    for mesh_index, gltf_mesh in enumerate(document.meshes):
        for prim_index, primitive in enumerate(gltf_mesh.primitives):
            if primitive.mode not in (_TRIANGLES, _STRIP, _FAN, None):
                continue  # points and lines carry no shading normals to approximate
            name = gltf_mesh.name or f"mesh{mesh_index}"
            if len(gltf_mesh.primitives) > 1:
                name = f"{name}/{prim_index}"
            mesh = _primitive_mesh(path, document, buffers, primitive, name)
            mesh.info["source_mesh"] = mesh_index  # primitives of one mesh share edges
            extras = gltf_mesh.extras if isinstance(gltf_mesh.extras, dict) else {}
            mesh.tags = extras.get("meshprep")
            meshes.append(mesh)
            sources.append((mesh_index, prim_index))
    stretched = _stretching_nodes(document)
    for mesh in meshes:
        nodes = stretched.get(mesh.info["source_mesh"])
        if nodes:
            mesh.info["nonuniform_scale_nodes"] = nodes
    originals = [m.copy() for m in meshes]
    return Scene(meshes, source=str(path), format=path.suffix.lower()[1:],
                 document={"gltf": document, "buffers": buffers, "sources": sources,
                           "originals": originals})


def _stretching_nodes(document: pygltflib.GLTF2) -> dict[int, list[str]]:
    """glTF mesh index -> the nodes that draw it with a non-uniform world scale.

    A shader transforms normals by the inverse transpose of such a node's matrix, which
    changes the angles between them: cos φ measured on the mesh does not hold there.
    """
    local = []
    for node in document.nodes:
        if node.matrix is not None:
            local.append(np.asarray(node.matrix, dtype=float).reshape(4, 4).T[:3, :3])
        else:
            x, y, z, w = node.rotation if node.rotation is not None else (0.0, 0.0, 0.0, 1.0)
            rotation = np.array([
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            local.append(rotation * np.asarray(node.scale or (1.0, 1.0, 1.0), dtype=float))
    parents = {child: index for index, node in enumerate(document.nodes)
               for child in node.children or []}
    found: dict[int, list[str]] = {}
    for index, node in enumerate(document.nodes):
        if node.mesh is None:
            continue
        world, at = local[index], index
        while at in parents and len(world):  # walk up to the root
            at = parents[at]
            world = local[at] @ world
        singular = np.linalg.svd(world, compute_uv=False)
        if singular.max() > (1 + 1e-6) * singular.min():
            found.setdefault(node.mesh, []).append(node.name or f"node {index}")
    return found


def _buffer_bytes(path: Path, document: pygltflib.GLTF2, index: int) -> bytes:
    buffer = document.buffers[index]
    if buffer.uri is None:
        blob = document.binary_blob()
        if blob is None:
            raise MeshprepError(f"{path}: buffer {index} has no data")
        return blob
    if buffer.uri.startswith("data:"):
        return base64.b64decode(buffer.uri.split(",", 1)[1])
    target = path.parent / buffer.uri
    if not target.is_file():
        raise MeshprepError(f"{path}: buffer file {buffer.uri!r} is missing")
    return target.read_bytes()


def _accessor(path: Path, document: pygltflib.GLTF2, buffers: list[bytes],
              index: int) -> np.ndarray:
    """Decode accessor ``index`` to an (count, width) float64 or int64 array."""
    accessor = document.accessors[index]
    dtype = np.dtype(_COMPONENT[accessor.componentType]).newbyteorder("<")
    width = _WIDTH[accessor.type]
    count = accessor.count
    values = np.zeros((count, width), dtype=dtype)
    if accessor.bufferView is not None:
        view = document.bufferViews[accessor.bufferView]
        blob = buffers[view.buffer]
        start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
        item = dtype.itemsize * width
        stride = view.byteStride or item
        end = start + stride * (count - 1) + item
        if count and end > len(blob):
            raise MeshprepError(f"{path}: accessor {index} runs past the end of its buffer "
                                "(truncated file?)")
        raw = np.frombuffer(blob, dtype=np.uint8, count=end - start, offset=start) if count \
            else np.empty(0, np.uint8)
        if count:
            rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1))
            values = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
    if accessor.sparse is not None:
        sparse = accessor.sparse
        idx_view = document.bufferViews[sparse.indices.bufferView]
        idx_type = np.dtype(_COMPONENT[sparse.indices.componentType]).newbyteorder("<")
        idx = np.frombuffer(buffers[idx_view.buffer], dtype=idx_type, count=sparse.count,
                            offset=(idx_view.byteOffset or 0) + (sparse.indices.byteOffset or 0))
        val_view = document.bufferViews[sparse.values.bufferView]
        vals = np.frombuffer(buffers[val_view.buffer], dtype=dtype, count=sparse.count * width,
                             offset=(val_view.byteOffset or 0) + (sparse.values.byteOffset or 0))
        values = values.copy()
        values[idx] = vals.reshape(-1, width)
    if dtype.kind == "f":
        return values.astype(np.float64)
    if accessor.normalized:
        return np.maximum(values.astype(np.float64) / _NORMALIZE[dtype.type], -1.0)
    return values.astype(np.int64)


def _primitive_mesh(path: Path, document: pygltflib.GLTF2, buffers: list[bytes],
                    primitive: pygltflib.Primitive, name: str) -> Mesh:
    attributes = {k: v for k, v in vars(primitive.attributes).items() if v is not None}
    if "POSITION" not in attributes:
        raise MeshprepError(f"{path}: mesh {name!r} has no POSITION attribute")
    read = lambda i: _accessor(path, document, buffers, i)  # noqa: E731
    positions = read(attributes.pop("POSITION"))
    normals = read(attributes.pop("NORMAL")) if "NORMAL" in attributes else np.empty((0, 3))
    data = {_GLTF_ATTRIBUTE_KEYS.get(k, k): read(i) for k, i in sorted(attributes.items())}
    for t, target in enumerate(primitive.targets or []):
        for key, index in sorted(target.items()):
            data[f"target{t}:{key}"] = read(index)
    if primitive.indices is not None:
        indices = read(primitive.indices).reshape(-1)
    else:
        indices = np.arange(len(positions))
    mode = _TRIANGLES if primitive.mode is None else primitive.mode
    faces, triangulated = _gltf_triangles(indices, mode)
    info = {"polygons_triangulated": triangulated}
    if mode != _TRIANGLES:
        info["triangulated_from"] = {_STRIP: "TRIANGLE_STRIP", _FAN: "TRIANGLE_FAN"}[mode]
    return Mesh(positions=positions, faces=faces, normals=normals, attributes=data,
                name=name, info=info)


def _gltf_triangles(indices: np.ndarray, mode: int) -> tuple[np.ndarray, int]:
    if mode == _TRIANGLES:
        if len(indices) % 3:
            raise MeshprepError(f"index count {len(indices)} is not a multiple of 3")
        return indices.reshape(-1, 3), 0
    k = np.arange(max(0, len(indices) - 2))
    if mode == _STRIP:
        even = (k % 2) == 0
        a, b = np.where(even, k, k + 1), np.where(even, k + 1, k)
        faces = np.stack([indices[a], indices[b], indices[k + 2]], axis=1)
    else:
        faces = np.stack([np.full_like(k, indices[0]), indices[k + 1], indices[k + 2]], axis=1)
    return faces, 1


def _write_gltf(scene: Scene, path: Path) -> bytes:
    binary = path.suffix.lower() == ".glb"
    if scene.format in ("gltf", "glb") and scene.document:
        document, blob = _edited_document(scene)
        _relocate_image_uris(document, Path(scene.source).parent, path.parent)
    else:
        document, blob = _new_document(scene)
    document.buffers = [pygltflib.Buffer(byteLength=len(blob))] if blob else []
    if binary:
        document.set_binary_blob(blob)
        return b"".join(document.save_to_bytes())
    if blob:
        document.buffers[0].uri = ("data:application/octet-stream;base64,"
                                   + base64.b64encode(blob).decode("ascii"))
    return document.gltf_to_json().encode("utf-8")


def _relocate_image_uris(document: pygltflib.GLTF2, source_dir: Path, target_dir: Path) -> None:
    """Point relative image URIs at the same files from ``target_dir``."""
    for image in document.images:
        if image.uri and not image.uri.startswith("data:") and "://" not in image.uri:
            image.uri = quote(_relocated(unquote(image.uri), source_dir, target_dir))


def _relocated(reference: str, source_dir: Path, target_dir: Path) -> str:
    """A relative file reference (texture, material library) that resolves from
    ``source_dir``, rewritten to resolve to the same file from ``target_dir``, so that it
    stays found when the output is written elsewhere; other references are kept."""
    original = source_dir / reference
    if Path(reference).is_absolute() or not original.is_file():
        return reference
    return Path(os.path.relpath(original.resolve(), target_dir.resolve())).as_posix()


class _BlobWriter:
    """Appends aligned bufferViews and accessors to a document being written."""

    def __init__(self, document: pygltflib.GLTF2) -> None:
        self.document = document
        self.parts: list[bytes] = []
        self.size = 0

    def view(self, payload: bytes, target: int | None = None) -> int:
        pad = (-self.size) % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        self.document.bufferViews.append(pygltflib.BufferView(
            buffer=0, byteOffset=self.size, byteLength=len(payload), target=target))
        self.parts.append(payload)
        self.size += len(payload)
        return len(self.document.bufferViews) - 1

    def accessor(self, values: np.ndarray, indices: bool = False, bounds: bool = False) -> int:
        if indices:
            dtype = np.uint16 if values.max(initial=0) < 65535 else np.uint32
            values = values.reshape(-1).astype(dtype)
            kind, component, target = "SCALAR", 5123 if dtype == np.uint16 else 5125, 34963
        else:
            values = np.asarray(values, dtype=np.float32).reshape(len(values), -1)
            kind = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[values.shape[1]]
            component, target = 5126, 34962
        accessor = pygltflib.Accessor(
            bufferView=self.view(np.ascontiguousarray(values).tobytes(), target),
            componentType=component, count=len(values), type=kind)
        if bounds:
            accessor.min = values.min(axis=0).astype(float).tolist()
            accessor.max = values.max(axis=0).astype(float).tolist()
        self.document.accessors.append(accessor)
        return len(self.document.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.parts) + b"\0" * ((-self.size) % 4)


def _encode_primitive(writer: _BlobWriter, mesh: Mesh, faces: np.ndarray,
                      primitive: pygltflib.Primitive) -> None:
    """Point ``primitive`` at new accessors holding ``mesh``'s data for ``faces``."""
    used, local = np.unique(faces, return_inverse=True)
    keys = {v: k for k, v in _GLTF_ATTRIBUTE_KEYS.items()}
    attributes = pygltflib.Attributes(
        POSITION=writer.accessor(mesh.positions[used], bounds=True),
        NORMAL=writer.accessor(mesh.normals[used]))
    targets: dict[int, dict[str, int]] = {}
    for key, values in mesh.attributes.items():
        index = writer.accessor(values[used])
        if key.startswith("target") and ":" in key:
            number, name = key[len("target"):].split(":", 1)
            targets.setdefault(int(number), {})[name] = index
        else:
            setattr(attributes, keys.get(key, key), index)
    primitive.attributes = attributes
    primitive.targets = [targets[t] for t in sorted(targets)]
    primitive.indices = writer.accessor(local.reshape(-1, 3), indices=True)
    primitive.mode = _TRIANGLES


def _edited_document(scene: Scene) -> tuple[pygltflib.GLTF2, bytes]:
    """The source document with changed primitives re-encoded and the buffer repacked."""
    state = scene.document
    document = copy.deepcopy(state["gltf"])
    replaced: set[int] = set()
    changed = []
    for mesh, original, (mesh_index, prim_index) in zip(
            scene.meshes, state["originals"], state["sources"]):
        if not _same_mesh(mesh, original):
            primitive = document.meshes[mesh_index].primitives[prim_index]
            replaced.update(_primitive_accessors(primitive))
            changed.append((mesh, primitive))
    for mesh, (mesh_index, _) in zip(scene.meshes, state["sources"]):
        _set_tags(document.meshes[mesh_index], mesh.tags)
    writer = _BlobWriter(document)
    _repack_views(document, state["buffers"], writer)
    for mesh, primitive in changed:
        _encode_primitive(writer, mesh, mesh.faces, primitive)
    _prune(document, replaced)
    return document, writer.blob()


def _set_tags(gltf_mesh: pygltflib.Mesh, tags: dict | None) -> None:
    """Put ``tags`` at ``extras.meshprep``, keeping every other extra."""
    if tags is not None:
        extras = gltf_mesh.extras if isinstance(gltf_mesh.extras, dict) else {}
        gltf_mesh.extras = {**extras, "meshprep": tags}


def _same_mesh(a: Mesh, b: Mesh) -> bool:
    return (a.faces.shape == b.faces.shape and np.array_equal(a.faces, b.faces)
            and np.array_equal(a.positions, b.positions) and np.array_equal(a.normals, b.normals)
            and a.attributes.keys() == b.attributes.keys()
            and all(np.array_equal(a.attributes[k], b.attributes[k]) for k in a.attributes))


def _primitive_accessors(primitive: pygltflib.Primitive) -> list[int]:
    found = [v for v in vars(primitive.attributes).values() if v is not None]
    found += [v for target in primitive.targets or [] for v in target.values()]
    if primitive.indices is not None:
        found.append(primitive.indices)
    return found


def _repack_views(document: pygltflib.GLTF2, buffers: list[bytes], writer: _BlobWriter) -> None:
    """Copy every bufferView into the writer's single buffer, in order (indices kept)."""
    views = document.bufferViews
    document.bufferViews = []
    for view in views:
        start = view.byteOffset or 0
        payload = buffers[view.buffer][start:start + view.byteLength]
        index = writer.view(payload, view.target)
        new = document.bufferViews[index]
        new.byteStride, new.name, new.extras = view.byteStride, view.name, view.extras
        new.extensions = view.extensions


def _prune(document: pygltflib.GLTF2, candidates: set[int]) -> None:
    """Remove replaced accessors nothing refers to any more, and their bufferViews."""
    referenced: set[int] = set()
    for gltf_mesh in document.meshes:
        for primitive in gltf_mesh.primitives:
            referenced.update(_primitive_accessors(primitive))
    for skin in document.skins:
        if skin.inverseBindMatrices is not None:
            referenced.add(skin.inverseBindMatrices)
    for animation in document.animations:
        for sampler in animation.samplers:
            referenced.update((sampler.input, sampler.output))
    drop = sorted(candidates - referenced)
    if not drop:
        return
    keep = [i for i in range(len(document.accessors)) if i not in set(drop)]
    remap = {old: new for new, old in enumerate(keep)}
    dropped_views = {document.accessors[i].bufferView for i in drop} - {None}
    document.accessors = [document.accessors[i] for i in keep]
    _remap_accessor_refs(document, remap)
    used_views = {a.bufferView for a in document.accessors} | {
        v for a in document.accessors if a.sparse
        for v in (a.sparse.indices.bufferView, a.sparse.values.bufferView)}
    used_views |= {image.bufferView for image in document.images}
    _drop_views(document, sorted(dropped_views - used_views))


def _remap_accessor_refs(document: pygltflib.GLTF2, remap: dict[int, int]) -> None:
    for gltf_mesh in document.meshes:
        for primitive in gltf_mesh.primitives:
            for key, value in vars(primitive.attributes).items():
                if value is not None:
                    setattr(primitive.attributes, key, remap[value])
            primitive.targets = [{k: remap[v] for k, v in t.items()}
                                 for t in primitive.targets or []]
            if primitive.indices is not None:
                primitive.indices = remap[primitive.indices]
    for skin in document.skins:
        if skin.inverseBindMatrices is not None:
            skin.inverseBindMatrices = remap[skin.inverseBindMatrices]
    for animation in document.animations:
        for sampler in animation.samplers:
            sampler.input, sampler.output = remap[sampler.input], remap[sampler.output]


def _drop_views(document: pygltflib.GLTF2, drop: list[int]) -> None:
    if not drop:
        return
    keep = [i for i in range(len(document.bufferViews)) if i not in set(drop)]
    remap = {old: new for new, old in enumerate(keep)}
    document.bufferViews = [document.bufferViews[i] for i in keep]
    for accessor in document.accessors:
        if accessor.bufferView is not None:
            accessor.bufferView = remap[accessor.bufferView]
        if accessor.sparse:
            accessor.sparse.indices.bufferView = remap[accessor.sparse.indices.bufferView]
            accessor.sparse.values.bufferView = remap[accessor.sparse.values.bufferView]
    for image in document.images:
        if image.bufferView is not None:
            image.bufferView = remap[image.bufferView]


def _new_document(scene: Scene) -> tuple[pygltflib.GLTF2, bytes]:
    """A fresh glTF document for a scene loaded from another format."""
    document = pygltflib.GLTF2(asset=pygltflib.Asset(generator="meshprep", version="2.0"))
    writer = _BlobWriter(document)
    for mesh in scene.meshes:
        gltf_mesh = pygltflib.Mesh(name=mesh.name or None)
        _set_tags(gltf_mesh, mesh.tags)
        for group in np.unique(mesh.face_groups):
            primitive = pygltflib.Primitive()
            name = mesh.group_names[group] if group < len(mesh.group_names) else None
            if name is not None:
                primitive.material = len(document.materials)
                document.materials.append(pygltflib.Material(name=name))
            _encode_primitive(writer, mesh, mesh.faces[mesh.face_groups == group], primitive)
            gltf_mesh.primitives.append(primitive)
        document.nodes.append(pygltflib.Node(mesh=len(document.meshes), name=mesh.name or None))
        document.meshes.append(gltf_mesh)
    document.scenes = [pygltflib.Scene(nodes=list(range(len(document.nodes))))]
    document.scene = 0
    return document, writer.blob()


#: Formats whose tags also go to a JSON sidecar file.
_SIDECAR_FORMATS = ("obj", "off", "stl")

_READERS: dict[str, Callable[[Path, bytes], Scene]] = {
    "obj": _read_obj, "ply": _read_ply, "stl": _read_stl, "off": _read_off,
    "gltf": _read_gltf, "glb": _read_gltf,
}
_WRITERS: dict[str, Callable[[Scene, Path], bytes]] = {
    "obj": _write_obj, "ply": _write_ply, "stl": _write_stl, "off": _write_off,
    "gltf": _write_gltf, "glb": _write_gltf,
}
