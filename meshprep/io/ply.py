"""PLY, ASCII and binary: positions, normals, UVs, colours and any other vertex property
(properties ``name_0 … name_k`` join into one attribute); faces as ``face`` polygons or
``tristrips``; tags in ``comment meshprep`` header lines. Writing is binary
little-endian, float32 where every value is one (bits kept), float64 otherwise.

The reader is numpy over the bytes: a binary element whose lists all have the first
record's length (every triangle mesh) is one structured :func:`numpy.frombuffer`, an
ASCII element one :func:`numpy.fromstring`; other records are read one by one. Every
element's announced count is checked against the data: a short file is an error naming
the element, never fewer faces.
"""

from __future__ import annotations

import re
import struct
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from meshprep import tagtext
from meshprep.errors import MeshprepError
from meshprep.io import materials
from meshprep.io.common import (
    fan_triangulate_flat,
    flipped_uv,
    per_segment,
    read_tags,
    run_starts,
    single_mesh,
)
from meshprep.mesh import Mesh, Scene, split_by_corner, unique_rows_in_order

_PLY_POSITION = ("x", "y", "z")
_PLY_NORMAL = ("nx", "ny", "nz")
_PLY_UV = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
_PLY_COLOR = ("red", "green", "blue", "alpha")
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


@dataclass
class _Property:
    name: str
    dtype: str  # numpy type code without byte order (item type for lists)
    count_dtype: str | None = None  # a list's length type, None for a scalar


@dataclass
class _Element:
    name: str
    count: int
    properties: list[_Property] = field(default_factory=list)
    #: property name -> (N,) values, or for a list: (flat values, (N,) lengths)
    data: dict = field(default_factory=dict)


def read(path: Path, data: bytes) -> Scene:
    if not data.startswith(b"ply"):
        raise MeshprepError(f"{path}: not a PLY file (no 'ply' magic line)")
    end = re.search(rb"end_header[ \t]*(\r\n|\n|\r)", data)  # (CR only: old Mac tools)
    if end is None:
        raise MeshprepError(f"{path}: PLY header has no end_header line")
    header = data[:end.start()].decode("ascii", errors="replace")
    fmt, elements, comments = _parse_header(path, header)
    if fmt == "ascii":
        if b"\n" not in data:
            data = data.replace(b"\r", b"\n")
        _read_ascii(path, data, end.end(), elements)
    else:
        _read_binary(path, data, end.end(), elements, "<" if fmt == "binary_little_endian" else ">")
    by_name = {e.name: e for e in elements}
    vertex = by_name.get("vertex")
    if vertex is None:
        raise MeshprepError(f"{path}: PLY file has no vertex element")
    types = {p.name: p.dtype for p in vertex.properties if p.count_dtype is None}
    for name in _PLY_POSITION:
        if name not in types:
            raise MeshprepError(f"{path}: PLY vertices have no {name!r} property")
    positions = np.empty((vertex.count, 3))
    for axis, name in enumerate(_PLY_POSITION):  # (straight into place: no stacked copies)
        positions[:, axis] = vertex.data[name]
    columns = {name: vertex.data[name].astype(np.float64) for name in types
               if name not in _PLY_POSITION}
    used = set(_PLY_POSITION)
    normals = np.empty((0, 3))
    if all(n in columns for n in _PLY_NORMAL):
        normals = np.stack([columns[n] for n in _PLY_NORMAL], axis=1)
    # Some of nx, ny, nz are no normal: the mesh's are computed and written under those names.
    used.update(n for n in _PLY_NORMAL if n in columns)
    attributes: dict[str, np.ndarray] = {}
    for pair in _PLY_UV:
        if all(n in columns for n in pair):
            attributes["uv"] = np.stack([columns[n] for n in pair], axis=1)
            used.update(pair)
            break
    color = [n for n in _PLY_COLOR if n in columns]
    if len(color) >= 3:
        scale = 255.0 if np.dtype(types[color[0]]).kind in "ui" else 1.0
        attributes["color"] = np.stack([columns[n] for n in color], axis=1) / scale
        used.update(color)
    attributes.update(_grouped_columns({k: v for k, v in columns.items() if k not in used}))
    faces, triangulated = _faces(path, by_name)
    corner_uv = _corner_texcoords(by_name, len(faces), triangulated)
    groups, face_properties = _face_properties(by_name, len(faces))
    info = {"polygons_triangulated": triangulated}
    if face_properties:
        info[FACE_PROPERTIES] = face_properties
    mesh = Mesh(
        positions=positions,
        faces=faces,
        normals=normals,
        attributes=attributes,
        name=path.stem,
        tags=read_tags(path, [c for c in comments if c.startswith("meshprep ")]),
        face_groups=groups,
        info=info,
    )
    if corner_uv is not None:  # MeshLab's wedge texture coordinates: split where they differ
        mesh = split_by_corner(mesh, "uv", corner_uv)
    kept = [c for c in comments if not c.startswith(("meshprep ", "written by meshprep"))]
    library = materials.Library()
    for line in kept:
        if line.startswith("TextureFile "):  # MeshLab's texture: an input, carried along
            reference = line[len("TextureFile "):].strip()
            library.materials[reference] = [("map_Kd", reference)]
            library.folders[reference] = path.parent
    materials.texture_files(library)  # (the textures are inputs too: never overwritten)
    return Scene([mesh], source=str(path), format="ply",
                 document={"comments": kept, "library": library})


#: ``Mesh.info`` key of a PLY mesh's face properties (other than its vertex indices and
#: MeshLab's ``texcoord``): a list of ``(name, type, count type or None, values)``, the
#: values of each distinct face record ((G,), or (G, n) for a list of n items); the
#: mesh's ``face_groups`` say each face's record, so faces made by refinement inherit
#: their parent's.
FACE_PROPERTIES = "ply_face_properties"


def _face_properties(elements: dict[str, _Element], triangles: int
                     ) -> tuple[np.ndarray | None, list]:
    """Each triangle's face record number (F,) (None where there are no face properties)
    and the distinct records (see :data:`FACE_PROPERTIES`) of the ``face`` element's
    properties other than its indices and ``texcoord``: scalars, and lists whose records
    all have one length (a list of varying length is not kept)."""
    face = elements.get("face")
    if face is None or not face.count:
        return None, []
    key = next(k for k in ("vertex_indices", "vertex_index") if k in face.data)
    found = []
    for prop in face.properties:
        if prop.name in (key, "texcoord"):
            continue
        data = face.data[prop.name]
        if prop.count_dtype is None:
            found.append((prop, data))
            continue
        values, lengths = data
        if len(lengths) and (lengths == lengths[0]).all():
            found.append((prop, np.asarray(values).reshape(face.count, int(lengths[0]))))
    if not found:
        return None, []
    records = np.column_stack([values.astype(np.float64) for _, values in found])
    ids, first = unique_rows_in_order(records)
    corners = face.data[key][1]
    if len(ids) != triangles:  # polygons: each of its triangles has its record
        ids = np.repeat(ids, corners - 2)
    return ids, [(prop.name, prop.dtype, prop.count_dtype, values[first]) for prop, values in found]


def _corner_texcoords(elements: dict[str, _Element], faces: int, triangulated: int
                      ) -> np.ndarray | None:
    """(F, 3, 2) texture coordinates of the face corners from a ``face`` element's
    ``texcoord`` list (two numbers per corner, as MeshLab writes them), or None."""
    face = elements.get("face")
    data = face.data.get("texcoord") if face is not None else None
    if not isinstance(data, tuple) or triangulated:
        return None
    values, lengths = data
    if len(lengths) != faces or (lengths != 6).any():
        return None
    return values.astype(np.float64).reshape(faces, 3, 2)


def _parse_header(path: Path, header: str) -> tuple[str, list[_Element], list[str]]:
    fmt, elements, comments = None, [], []
    for number, line in enumerate(header.splitlines()[1:], start=2):
        words = line.split()
        if not words:
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
            elif words[0] in ("comment", "obj_info"):
                comments.append(line.strip() if words[0] == "obj_info"
                                else line.partition("comment")[2].strip())
            elif words[0] == "element":
                elements.append(_Element(words[1], int(words[2])))
            elif words[0] == "property" and words[1] == "list":
                elements[-1].properties.append(
                    _Property(words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]]))
            elif words[0] == "property":
                elements[-1].properties.append(_Property(words[2], _PLY_TYPES[words[1]]))
        except (IndexError, KeyError, ValueError) as error:
            raise MeshprepError(f"{path}: header line {number}: malformed: {line.strip()!r}") from error
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshprepError(f"{path}: PLY format {fmt!r} is not ascii or binary")
    if any(e.count < 0 for e in elements):
        raise MeshprepError(f"{path}: PLY element with a negative count")
    return fmt, elements, comments


def _short(path: Path, element: _Element, found: int) -> MeshprepError:
    return MeshprepError(f"{path}: truncated PLY: element {element.name!r} announces {element.count} "
                         f"records, the file holds {found}")


def _read_binary(path: Path, data: bytes, offset: int, elements: list[_Element], order: str) -> None:
    for element in elements:
        if element.count == 0 or not element.properties:
            element.data = {p.name: np.zeros(0, p.dtype) for p in element.properties}
            continue
        lengths = _first_list_lengths(data, offset, element, order)
        if lengths is None:
            raise _short(path, element, 0)
        dtype = _record_dtype(element, lengths, order)
        available = (len(data) - offset) // dtype.itemsize
        records = np.frombuffer(data, dtype, min(element.count, available), offset)
        uniform = all((records[f"_n_{p.name}"] == n).all() for p, n in zip(_lists(element), lengths))
        if uniform and available >= element.count:
            for prop in element.properties:
                values = records[prop.name]
                # (a list's values as (N, length) records, flattened where used: one copy)
                element.data[prop.name] = (values, np.full(element.count, values.shape[1])) \
                    if prop.count_dtype else values
            offset += element.count * dtype.itemsize
        else:
            offset = _read_binary_records(path, data, offset, element, order)


def _lists(element: _Element) -> list[_Property]:
    return [p for p in element.properties if p.count_dtype]


def _record_dtype(element: _Element, lengths: list[int], order: str) -> np.dtype:
    """A record of ``element`` with each list of the given length."""
    fields, lists = [], iter(lengths)
    for prop in element.properties:
        if prop.count_dtype:
            fields.append((f"_n_{prop.name}", order + prop.count_dtype))
            fields.append((prop.name, order + prop.dtype, (next(lists),)))
        else:
            fields.append((prop.name, order + prop.dtype))
    return np.dtype(fields)


def _first_list_lengths(data: bytes, offset: int, element: _Element, order: str) -> list[int] | None:
    """The list lengths of ``element``'s first record (None where the data ends first)."""
    lengths = []
    for prop in element.properties:
        if prop.count_dtype:
            size = np.dtype(prop.count_dtype).itemsize
            if offset + size > len(data):
                return None
            count = int(np.frombuffer(data, order + prop.count_dtype, 1, offset)[0])
            lengths.append(count)
            offset += size + count * np.dtype(prop.dtype).itemsize
        else:
            offset += np.dtype(prop.dtype).itemsize
    return lengths


def _read_binary_records(path: Path, data: bytes, offset: int, element: _Element, order: str) -> int:
    """Read ``element`` record by record (lists of differing lengths); the offset after it."""
    values: dict[str, list] = {p.name: [] for p in element.properties}
    lengths: dict[str, list[int]] = {p.name: [] for p in _lists(element)}
    formats = {p.name: struct.Struct(order + np.dtype(p.dtype).char) for p in element.properties}
    counts = {p.name: struct.Struct(order + np.dtype(p.count_dtype).char) for p in _lists(element)}
    try:
        for _ in range(element.count):
            for prop in element.properties:
                if prop.count_dtype:
                    (count,) = counts[prop.name].unpack_from(data, offset)
                    offset += counts[prop.name].size
                    items = struct.unpack_from(f"{order}{count}{np.dtype(prop.dtype).char}", data, offset)
                    values[prop.name].extend(items)
                    lengths[prop.name].append(count)
                    offset += count * formats[prop.name].size
                else:
                    values[prop.name].append(formats[prop.name].unpack_from(data, offset)[0])
                    offset += formats[prop.name].size
    except struct.error:
        raise _short(path, element, len(values[element.properties[0].name]) if element.properties
                     else 0) from None
    for prop in element.properties:
        array = np.array(values[prop.name], dtype=prop.dtype)
        element.data[prop.name] = (array, np.array(lengths[prop.name], dtype=np.int64)) \
            if prop.count_dtype else array
    return offset


def _read_ascii(path: Path, data: bytes, offset: int, elements: list[_Element]) -> None:
    chars = np.frombuffer(data, dtype=np.uint8, offset=offset)
    line_starts = np.concatenate([[0], np.flatnonzero(chars == ord("\n")) + 1])
    widths = per_segment(run_starts(chars > ord(" ")), line_starts)
    records = line_starts[widths > 0]  # blank lines hold no record
    widths = widths[widths > 0]
    first = 0
    for element in elements:
        rows = slice(first, first + element.count)
        if len(records[rows]) < element.count:
            raise _short(path, element, len(records[rows]))
        end = records[first + element.count] if first + element.count < len(records) else len(chars)
        text = data[offset + (records[first] if element.count else 0):offset + end]
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)  # where it stops at bad data
            try:
                values = np.fromstring(text, dtype=_ascii_type(element), sep=" ") \
                    if element.count else np.zeros(0)
            except (ValueError, DeprecationWarning):
                raise MeshprepError(f"{path}: element {element.name!r}: malformed number") from None
        if len(values) != widths[rows].sum():
            raise MeshprepError(f"{path}: element {element.name!r}: malformed number")
        _split_ascii(path, element, values, widths[rows] if _lists(element) else None)
        first += element.count
    if len(records) > first:
        raise MeshprepError(f"{path}: {len(records) - first} data lines more than the header's "
                            "elements announce")


def _ascii_type(element: _Element) -> type:
    """int64 for an element of integers only (faces: parsed several times faster), else
    float64 (exact for every PLY type)."""
    kinds = {np.dtype(t).kind for p in element.properties for t in (p.dtype, p.count_dtype) if t}
    return np.int64 if kinds <= {"i", "u"} else np.float64


def _split_ascii(path: Path, element: _Element, values: np.ndarray, widths: np.ndarray | None) -> None:
    """Share an element's numbers (in record order) out to its properties."""
    props = element.properties
    if widths is None:
        if len(values) != element.count * len(props):
            raise MeshprepError(f"{path}: element {element.name!r}: records do not have "
                                f"{len(props)} numbers each")
        table = values.reshape(element.count, len(props)) if props else values
        for i, prop in enumerate(props):
            element.data[prop.name] = _fitting(path, element, table[:, i], prop.dtype)
        return
    # Record by record in step: each property read at every record's cursor, which a
    # list moves on by its length (any number of lists, anywhere in the record).
    ends = np.cumsum(widths)
    cursor = ends - widths
    for prop in props:
        if np.any(cursor >= ends):
            raise MeshprepError(f"{path}: element {element.name!r}: a record has fewer "
                                "numbers than its properties")
        head = values[cursor]
        if prop.count_dtype is None:
            element.data[prop.name] = _fitting(path, element, head, prop.dtype)
            cursor = cursor + 1
            continue
        lengths = _fitting(path, element, head, prop.count_dtype).astype(np.int64)
        if (lengths < 0).any() or (cursor + 1 + lengths > ends).any():
            raise MeshprepError(f"{path}: element {element.name!r}: a record's list length does "
                                "not match its numbers")
        within = np.arange(int(lengths.sum())) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        items = values[np.repeat(cursor + 1, lengths) + within]
        element.data[prop.name] = (_fitting(path, element, items, prop.dtype), lengths)
        cursor = cursor + 1 + lengths
    if (cursor != ends).any():
        raise MeshprepError(f"{path}: element {element.name!r}: a record's list length does "
                            "not match its numbers")


def _fitting(path: Path, element: _Element, values: np.ndarray, dtype: str) -> np.ndarray:
    """ASCII numbers as their declared integer type, refused where one does not fit (a cast
    would wrap 4294967296 of an ``int`` to 0); floats are cast (overflow is then infinite,
    which loading refuses)."""
    target = np.dtype(dtype)
    if target.kind in "iu" and len(values):
        limits = np.iinfo(target)
        bad = (values < limits.min) | (values > limits.max) | (values != np.trunc(values))
        if bad.any():
            raise MeshprepError(f"{path}: element {element.name!r}: {values[bad][0]!r} is not "
                                f"a {target.name} value")
    return values.astype(target)


def _faces(path: Path, elements: dict[str, _Element]) -> tuple[np.ndarray, int]:
    """Triangles of the ``face`` element, or of ``tristrips``."""
    for name in ("face", "tristrips"):
        element = elements.get(name)
        if element is None or not element.count:
            continue
        key = next((k for k in ("vertex_indices", "vertex_index") if k in element.data), None)
        if key is None or not isinstance(element.data[key], tuple):
            raise MeshprepError(f"{path}: PLY {name} element has no vertex_indices list")
        flat, lengths = element.data[key]
        flat = flat.astype(np.int64).reshape(-1)
        if name == "face":
            return fan_triangulate_flat(flat, lengths)
        return _strip_triangles(flat, lengths), 0
    raise MeshprepError(f"{path}: contains no faces")


def _strip_triangles(flat: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Triangles of triangle strips: ``flat`` holds the strips' indices, -1 between strips
    and at the ends of records (``lengths``); every second triangle of a strip is turned
    to keep the strip's winding; triangles with a repeated index (strip joins) are dropped."""
    ends = np.cumsum(lengths)
    indices = np.insert(flat, ends, -1)  # a record ends a strip
    restart = indices < 0
    strip_start = np.maximum.accumulate(np.where(restart, np.arange(len(indices)), -1)) + 1
    a, b, c = indices[:-2], indices[1:-1], indices[2:]
    odd = (np.arange(len(a)) - strip_start[:-2]) % 2 == 1
    faces = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
    keep = (a >= 0) & (b >= 0) & (c >= 0) & (a != b) & (b != c) & (a != c)
    return faces[keep]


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


def write(scene: Scene, path: Path) -> memoryview | dict[Path, bytes | memoryview]:
    """The PLY file of ``scene``'s one mesh (a bytes-like view), and the textures its
    ``comment TextureFile`` lines name, placed beside ``path``."""
    mesh = single_mesh(scene)
    if scene.format in ("gltf", "glb"):  # v up from the image's bottom, as OBJ
        mesh = replace(mesh, attributes=flipped_uv(mesh.attributes))
    sources = [(_PLY_POSITION, mesh.positions), (_PLY_NORMAL, mesh.normals)]
    for key, values in mesh.attributes.items():
        names = ("s", "t") if key == "uv" else _PLY_COLOR[: values.shape[1]] if key == "color" \
            else [key] if values.shape[1] == 1 else [f"{key}_{i}" for i in range(values.shape[1])]
        sources.append((names, values))
    color = _color_bytes(mesh.attributes.get("color"))
    columns = []  # (name, type, the (V, k) values it is written from, its column there)
    for names, values in sources:
        if color is not None and all(name in _PLY_COLOR for name in names):
            columns += [(name, "u1", color, _PLY_COLOR.index(name)) for name in names]
            continue
        single = values.astype(np.float32)  # float32 where every value is one (bits kept)
        same = single == values
        # (all at once first: a reduction along the rows of a few columns is slow)
        exact = [True] * len(names) if same.all() else [bool(same[:, i].all()) for i in range(len(names))]
        for i, name in enumerate(names):
            columns.append((name, "u1", color, _PLY_COLOR.index(name))
                           if color is not None and name in _PLY_COLOR
                           else (name, "<f4", single, i) if exact[i] else (name, "<f8", values, i))
    dtype = [(name, kind) for name, kind, _, _ in columns]
    properties = _written_face_properties(mesh)
    face_fields = [("_n_vertex_indices", "u1"), ("vertex_indices", "<i4", (3,))]
    for name, kind, count_kind, values in properties:
        if count_kind is not None:
            face_fields.append((f"_n_{name}", "<" + count_kind))
        face_fields.append((name, "<" + kind, values.shape[1:]))
    header = ["ply", "format binary_little_endian 1.0", "comment written by meshprep"]
    document = (scene.document or {}) if scene.format == "ply" else {}
    names, files = materials.placed_textures(document.get("library") or materials.Library(), path)
    for line in document.get("comments", []):  # the input's comments, its texture beside us
        if line.startswith("TextureFile "):
            reference = line[len("TextureFile "):].strip().replace("\\", "/")
            line = f"TextureFile {names.get(reference, reference)}"
        header.append(line if line.startswith("obj_info") else f"comment {line}")
    if mesh.tags:
        header += [f"comment {line}" for line in tagtext.tag_lines(mesh.tags)]
    header.append(f"element vertex {mesh.vertex_count}")
    ply_names = {"<f4": "float", "<f8": "double", "u1": "uchar"}
    header += [f"property {ply_names[t]} {name}" for name, t in dtype]
    header += [f"element face {mesh.face_count}", "property list uchar int vertex_indices"]
    type_names = {t: name for name, t in _PLY_TYPES.items() if not name[-1].isdigit()}
    header += [f"property list {type_names[c]} {type_names[t]} {name}" if c else
               f"property {type_names[t]} {name}" for name, t, c, _ in properties]
    header.append("end_header")
    head = ("\n".join(header) + "\n").encode("ascii", "replace")
    # The records are filled in place in the file's bytes, a numpy buffer (its memory
    # comes in huge pages: a bytes object's would cost several times as much to fault in).
    vertex_type, face_type = np.dtype(dtype), np.dtype(face_fields)
    body = len(head) + vertex_type.itemsize * mesh.vertex_count
    data = np.empty(body + face_type.itemsize * mesh.face_count, dtype=np.uint8)
    data[:len(head)] = np.frombuffer(head, dtype=np.uint8)
    # Columns of one array written side by side with one type are filled as one (k,)
    # field (a third of the time of one field each).
    runs: list[list] = []  # [first name, type, values, first column, columns]
    for name, kind, values, column in columns:
        if runs and runs[-1][1] == kind and runs[-1][2] is values and sum(runs[-1][3:]) == column:
            runs[-1][4] += 1
        else:
            runs.append([name, kind, values, column, 1])
    vertices = data[len(head):body].view(np.dtype({
        "names": [run[0] for run in runs], "formats": [(run[1], (run[4],)) for run in runs],
        "offsets": [vertex_type.fields[run[0]][1] for run in runs], "itemsize": vertex_type.itemsize}))
    for name, _, values, column, count in runs:
        vertices[name] = values[:, column:column + count]
    faces = data[body:].view(face_type)
    faces["_n_vertex_indices"] = 3
    faces["vertex_indices"] = mesh.faces
    for name, _, count_kind, values in properties:
        if count_kind is not None:
            faces[f"_n_{name}"] = values.shape[1]
        faces[name] = values
    return {**files, path: data.data} if files else data.data


def faces_as_vertex_data(scene: Scene) -> Scene:
    """A PLY input's face data as formats without face properties hold it (glTF, OBJ):
    each face property becomes a vertex attribute, the vertices split where the faces
    around them differ, so every face keeps its value — face colours as the ``color``
    attribute (glTF ``COLOR_0``; ``face_color`` where the vertices have colours of their
    own), any other property under its name (glTF ``_NAME``); a MeshLab ``texnumber``
    picks each face's ``comment TextureFile`` texture: its face group, a material per
    texture (where the mesh has texture coordinates). ``scene`` itself where it has
    neither."""
    library = (scene.document or {}).get("library") if scene.format == "ply" else None
    textures = list(library.materials) if library is not None else []
    if not textures and not any(m.info.get(FACE_PROPERTIES) for m in scene.meshes):
        return scene
    return replace(scene, meshes=[_face_data_at_vertices(m, textures) for m in scene.meshes])


def _face_data_at_vertices(mesh: Mesh, textures: list[str]) -> Mesh:
    if "uv" not in mesh.attributes:  # a texture no corner maps (glTF would refuse it)
        textures = []
    properties = {name: (kind, values) for name, kind, _, values in _written_face_properties(mesh)}
    texture = properties.pop("texnumber", (None, np.zeros(mesh.face_count, np.int64)))[1]
    data = {}
    color = [n for n in _PLY_COLOR if n in properties]
    if len(color) >= 3:
        scale = 255.0 if np.dtype(properties[color[0]][0]).kind in "ui" else 1.0
        data["face_color" if "color" in mesh.attributes else "color"] = \
            np.stack([properties.pop(n)[1] for n in color], axis=1) / scale
    for name, (_, values) in properties.items():  # (a vertex datum's name: face_NAME)
        taken = name in mesh.attributes or name in data or name == "normals"
        data[f"face_{name}" if taken else name] = values.reshape(mesh.face_count, -1)
    info = {k: v for k, v in mesh.info.items() if k != FACE_PROPERTIES}
    texture = np.asarray(texture).reshape(mesh.face_count).astype(np.int64)
    mesh = replace(mesh, face_groups=np.where((texture >= 0) & (texture < max(len(textures), 1)),
                                              texture, 0),
                   group_names=list(textures), info=info)
    for name, values in data.items():
        corner = np.repeat(values.astype(np.float64)[:, None, :], 3, axis=1)
        mesh = split_by_corner(mesh, name, corner)
    return mesh


def _written_face_properties(mesh: Mesh) -> list[tuple[str, str, str | None, np.ndarray]]:
    """Each face's properties of a PLY input (:data:`FACE_PROPERTIES`) as
    ``(name, type, count type or None, values (F,) or (F, n))``: the record its face group
    names (a refined face's is its parent's)."""
    records = mesh.info.get(FACE_PROPERTIES) or []
    if not records or not mesh.face_count:
        return []
    groups = mesh.face_groups
    if groups.min() < 0 or groups.max() >= len(records[0][3]):  # (not the records' numbers)
        return []
    return [(name, kind, count, values[groups]) for name, kind, count, values in records]


def _color_bytes(color: np.ndarray | None) -> np.ndarray | None:
    """(V, k) uint8 colour values where every value of ``color`` is one of 0/255 … 255/255
    as read from a ``uchar`` colour (written back as ``uchar``, as it came: a quarter of
    the bytes, the same values), else None."""
    if color is None:
        return None
    scaled = np.rint(color * 255)
    if not ((scaled >= 0).all() and (scaled <= 255).all() and np.array_equal(scaled / 255, color)):
        return None
    return scaled.astype(np.uint8)
