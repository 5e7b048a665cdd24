"""OBJ: one vertex per distinct ``v/vt/vn`` corner triple; a face group per (``o``, ``g``,
``usemtl``) survives a round trip, and so do ``l``/``p`` elements; the ``.mtl`` with its
textures is written beside the output (:mod:`meshprep.io.materials`); tags in
``# meshprep`` comments and a sidecar.

trimesh's OBJ loader is not used: it drops normals and UVs when the material library is
missing and keeps quads untriangulated with ``maintain_order``. tinyobjloader reads a
malformed number as a silent value. This reader is numpy over the file's bytes, a chunk
of lines at a time: every line is classified by its first bytes, then the lines of each
kind are gathered (however the kinds interleave: MeshLab writes ``vn`` and ``v`` in turn)
and converted in one call per kind (the floats as one JSON array by orjson, or by
:func:`numpy.fromstring` where the text is no JSON: correctly rounded either way, as
``float()``), the face indices in another, and every line's count of
numbers and every face corner's ``/`` layout is checked against what was converted, so
that a malformed line is an error naming its line number, never a silent zero.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from meshprep import tagtext
from meshprep.errors import MeshprepError
from meshprep.io import materials
from meshprep.io.common import (
    fan_triangulate_flat,
    file_tags,
    flipped_uv,
    float_lines,
    int_lines,
    per_segment,
    read_tags,
    relocated,
    run_starts,
)
from meshprep.mesh import Mesh, Scene, unique_rows_in_order

#: Bytes of file parsed per step: big enough that numpy's per-call cost vanishes, small
#: enough that the per-byte masks (about ten times the chunk) stay small beside the file.
CHUNK_BYTES = 1 << 20

#: Numbers per line each vertex-data kind may have (``v`` with an RGB colour: 6 or 7).
WIDTHS = {"v": (3, 4, 6, 7), "vt": (1, 2, 3), "vn": (3,)}
KINDS = ("v", "vt", "vn")

#: Bytes up to the space count as white space (tab, CR, newline and other controls).
_SPACE, _TAB, _NL, _SLASH = 32, 9, 10, 47
#: Line classes (0: anything else, ignored unless special).
_V, _VT, _VN, _F = 1, 2, 3, 4


class _Growing:
    """An array filled a chunk at a time, in place: room is reserved for as much again as
    the rest of the file could hold at this chunk's rate (pages become resident only when
    written), so the parts are never concatenated and the peak memory stays low."""

    def __init__(self) -> None:
        self.data: np.ndarray | None = None
        self.size = 0

    def append(self, rows: np.ndarray, rest_per_chunk: float) -> None:
        end = self.size + len(rows)
        if self.data is None or end > len(self.data):
            capacity = max(end + int(len(rows) * rest_per_chunk), 2 * self.size)
            grown = np.empty((capacity, *rows.shape[1:]), dtype=rows.dtype)
            if self.data is not None:
                grown[:self.size] = self.data[:self.size]
            self.data = grown
        self.data[self.size:end] = rows
        self.size = end

    def array(self, empty: np.ndarray) -> np.ndarray:
        """What was appended (``empty`` where nothing was)."""
        return empty if self.data is None else self.data[:self.size]


@dataclass
class _Parsed:
    """What the chunks of one file add up to."""

    rest_per_chunk: float = 0.0  # bytes after the current chunk over the chunk's bytes
    rows: dict[str, _Growing] = field(default_factory=lambda: {k: _Growing() for k in KINDS})
    widths: dict[str, int] = field(default_factory=dict)
    colors: _Growing = field(default_factory=_Growing)  # (V, 3) of v lines, NaN: none
    corners: _Growing = field(default_factory=_Growing)  # (C, 3) int32 one-based, 0 absent
    lengths: _Growing = field(default_factory=_Growing)  # corners per face line
    groups: _Growing = field(default_factory=_Growing)   # group per face line
    group_names: dict[tuple, int] = field(default_factory=dict)  # (o, g, usemtl) -> group
    state: list = field(default_factory=lambda: [None, None, None])  # the current o, g, usemtl
    counts: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=np.int64))
    lines: int = 0
    comments: list[str] = field(default_factory=list)
    mtllib: list[str] = field(default_factory=list)
    #: the ``l`` and ``p`` lines: (head, (o, g), one-based absolute ``v`` indices, line)
    elements: list[tuple[str, tuple, list[int], int]] = field(default_factory=list)


def read(path: Path, data: bytes) -> Scene:
    data = _utf8(path, data)
    if b"\n" not in data:  # old Mac line ends (CR only)
        data = data.replace(b"\r", b"\n")
    if b"\\" in data and (b"\\\n" in data or b"\\\r\n" in data):
        data = _joined(data)
    parsed = _Parsed()
    start = 0
    while start < len(data):
        stop = data.find(b"\n", min(start + CHUNK_BYTES, len(data)) - 1) + 1 or len(data)
        parsed.rest_per_chunk = (len(data) - stop) / (stop - start)
        _parse_chunk(path, data[start:stop], parsed)
        start = stop
    if not parsed.corners.size:
        raise MeshprepError(f"{path}: contains no faces")
    v, vt, vn = (parsed.rows[kind].array(np.empty((0, WIDTHS[kind][0]))) for kind in KINDS)
    colors = parsed.colors.array(None)
    triples = parsed.corners.array(np.empty((0, 3), np.int32))
    triples -= 1  # zero-based, -1 where absent
    lengths = parsed.lengths.array(np.empty(0, np.int64))
    _check_range(path, triples, (len(v), len(vt), len(vn)))
    # One vertex per distinct (v, vt, vn) triple, in order of first use.
    corner_vertex, first = _number_triples(triples)
    keys = triples[first]
    del triples
    faces, triangulated = fan_triangulate_flat(corner_vertex, lengths)
    del corner_vertex
    attributes = {}
    if colors is not None:  # (white where a v line of the file has no colour)
        attributes["color"] = np.nan_to_num(colors[keys[:, 0]], nan=1.0)
    if len(vt) and (keys[:, 1] >= 0).all():
        attributes["uv"] = vt[keys[:, 1], :2] if vt.shape[1] > 1 else np.c_[vt[keys[:, 1]], 0]
    with_normal = keys[:, 2] >= 0
    normals = np.empty((0, 3))
    if len(vn) and with_normal.any():
        normals = vn[np.maximum(keys[:, 2], 0)]
    mesh = Mesh(
        positions=v[keys[:, 0]],
        faces=faces,
        normals=normals,
        attributes=attributes,
        face_groups=np.repeat(parsed.groups.array(np.empty(0, np.int64)), lengths - 2),
        group_names=[material or "" for _, _, material in parsed.group_names]
        if any(any(key) for key in parsed.group_names) else [],
        name=path.stem,
        info={"polygons_triangulated": triangulated},
    )
    if len(normals) and not with_normal.all():  # keep the authored normals; the rest are
        mesh.info["normals_missing"] = ~with_normal  # computed as --normals says (io.accept)
    mesh.tags = read_tags(path, parsed.comments)
    library = materials.read_library(path, parsed.mtllib)
    materials.texture_files(library)  # (the textures are inputs too: never overwritten)
    return Scene([mesh], source=str(path), format="obj",
                 document={"mtllib": parsed.mtllib, "library": library,
                           "objects": [key[:2] for key in parsed.group_names],
                           "elements": _elements(path, parsed.elements, v)})


def elements_not_carried(scene: Scene, target_format: str) -> list[str]:
    """The one-line warning for an OBJ's ``l``/``p`` elements where the output format
    ``target_format`` (``"glb"``, ``"ply"``, …) has no place for them (none for OBJ)."""
    elements = (scene.document or {}).get("elements") if scene.format == "obj" else None
    if not elements or target_format == "obj":
        return []
    return [f"{scene.source}: {len(elements)} OBJ 'l'/'p' (polyline, point) element(s) not "
            f"carried to .{target_format} (an .obj output keeps them)"]


def _elements(path: Path, elements: list, v: np.ndarray) -> list[tuple[str, tuple, np.ndarray]]:
    """The ``l`` (polyline) and ``p`` (point) elements as (head, (o, g), (k, 3) float64
    positions): kept by position, as no face uses their vertices (an ``l``'s ``vt`` is
    not kept)."""
    kept = []
    for head, objects, indices, line in elements:
        if max(indices) > len(v):
            raise MeshprepError(f"{path}: line {line}: '{head}' index {max(indices)} out of range "
                                f"(file has {len(v)} 'v' lines)")
        kept.append((head, objects, v[np.array(indices) - 1]))
    return kept


#: Byte order marks of the Unicode encodings an OBJ may come in (UTF-32 before UTF-16:
#: its little-endian mark starts with UTF-16's).
_BOMS = ((b"\xef\xbb\xbf", "utf-8"), (b"\xff\xfe\x00\x00", "utf-32"), (b"\x00\x00\xfe\xff", "utf-32"),
         (b"\xff\xfe", "utf-16"), (b"\xfe\xff", "utf-16"))


def _utf8(path: Path, data: bytes) -> bytes:
    """The file as UTF-8 (the bytes this reader parses): a UTF-16 or UTF-32 file (with its
    byte order mark, as Windows tools write them) re-encoded, a UTF-8 mark dropped."""
    for mark, encoding in _BOMS:
        if data.startswith(mark):
            if encoding == "utf-8":
                return data[len(mark):]
            try:
                return data.decode(encoding).encode("utf-8")
            except UnicodeDecodeError as error:
                raise MeshprepError(f"{path}: not valid {encoding.upper()} text "
                                    f"(byte {error.start})") from None
    return data


def _joined(data: bytes) -> bytes:
    """``data`` with the lines continued by a ``\\`` at their end joined (with a space),
    and one empty line after the joined line per continuation, so that the lines after it
    keep their numbers in error messages (an error in it names its first line)."""
    pieces = re.split(rb"\\\r?\n", data)
    out, pending = [pieces[0]], 0
    for piece in pieces[1:]:
        pending += 1
        end = piece.find(b"\n") + 1
        if end:
            piece, pending = piece[:end] + b"\n" * pending + piece[end:], 0
        out += [b" ", piece]
    return b"".join(out) + b"\n" * pending


def _parse_chunk(path: Path, chunk: bytes, parsed: _Parsed) -> None:
    """Parse the whole lines of ``chunk`` into ``parsed``: the lines are classified once,
    then all lines of each kind are gathered and converted together (one numpy pass per
    kind, however the kinds interleave: MeshLab writes ``vn`` and ``v`` lines in turn)."""
    buf = np.frombuffer(chunk, dtype=np.uint8)
    ends = np.flatnonzero(buf == _NL)
    if not len(ends) or ends[-1] != len(buf) - 1:
        ends = np.append(ends, len(buf))
    starts = np.concatenate([[0], ends[:-1] + 1])
    end = len(buf) - 1  # (a line cut short by the end of the data reads its own bytes)
    b0, b1, b2 = buf[starts], buf[np.minimum(starts + 1, end)], buf[np.minimum(starts + 2, end)]
    if ((b0 == _SPACE) | (b0 == _TAB)).any():  # indented lines: strip them, then as usual
        _parse_chunk(path, b"\n".join(line.strip() for line in chunk.split(b"\n")), parsed)
        return
    vertex_like = b0 == ord("v")
    kind = np.zeros(len(starts), dtype=np.uint8)
    kind[vertex_like & (b1 <= _SPACE)] = _V
    kind[vertex_like & (b1 == ord("t")) & (b2 <= _SPACE)] = _VT
    kind[vertex_like & (b1 == ord("n")) & (b2 <= _SPACE)] = _VN
    kind[(b0 == ord("f")) & (b1 <= _SPACE)] = _F
    special = np.flatnonzero((kind == 0) & np.isin(b0, np.frombuffer(b"um#golp", np.uint8)))
    states = [tuple(parsed.state)]  # the (o, g, usemtl) before the chunk, then at each change
    context = _Context(path, chunk, starts, ends, parsed.lines)
    group_lines = _special_lines(context, special, kind, parsed, states)
    parsed.lines += len(starts)
    text = buf.copy()  # heads become spaces, and '/' in faces
    text[starts[kind > 0]] = _SPACE
    text[starts[(kind == _VT) | (kind == _VN)] + 1] = _SPACE
    owned = np.diff(np.append(starts, len(buf)))  # bytes of each line with its line end
    counts_before = parsed.counts.copy()
    for code in (_V, _VT, _VN, _F):
        lines = np.flatnonzero(kind == code)
        if not len(lines):
            continue
        if lines[-1] - lines[0] + 1 == len(lines):  # one run: a slice, no gathering
            run = text[starts[lines[0]]:ends[lines[-1]]]
        else:
            run = text[np.repeat(kind == code, owned)]
            run = run[:ends[lines[-1]] - starts[lines[-1]] + len(run) - owned[lines[-1]]]
        line_starts = np.cumsum(owned[lines]) - owned[lines]
        at = context.at(lines, line_starts)
        if code == _F:
            before = _counts_before(kind, lines, counts_before)
            _parse_faces(at, run, line_starts, before, parsed)
            # The group of a face line: the (o, g, usemtl) of the last such line before it,
            # numbered in the order faces first use it.
            state = np.searchsorted(group_lines, lines)
            used, first = np.unique(state, return_index=True)
            ids = np.zeros(len(states), dtype=np.int64)
            for index in used[np.argsort(first)].tolist():
                ids[index] = parsed.group_names.setdefault(states[index], len(parsed.group_names))
            parsed.groups.append(ids[state], parsed.rest_per_chunk)
        else:
            _parse_vertex_data(at, KINDS[code - 1], run, line_starts, parsed)


def _counts_before(kind: np.ndarray, lines: np.ndarray, counts: np.ndarray):
    """A function giving the (L, 3) counts of ``v``, ``vt`` and ``vn`` lines before each of
    the chunk's ``lines`` (``counts``: those before the chunk): what relative face indices
    count back from. Computed only when a file has relative indices."""
    def before() -> np.ndarray:
        seen = np.stack([np.cumsum(kind == code) for code in (_V, _VT, _VN)], axis=1)
        return seen[lines] + counts
    return before


@dataclass
class _Context:
    """Where gathered lines of one kind are in the file, for naming a bad line."""

    path: Path
    chunk: bytes
    starts: np.ndarray
    ends: np.ndarray
    line_base: int
    lines: np.ndarray | None = None        # the chunk's line numbers of the gathered lines
    line_starts: np.ndarray | None = None  # where each begins in the gathered bytes

    def at(self, lines: np.ndarray, line_starts: np.ndarray) -> _Context:
        return replace(self, lines=lines, line_starts=line_starts)

    def fail(self, position: int, problem: str) -> MeshprepError:
        """An error naming the line holding byte ``position`` of the gathered bytes."""
        return self.fail_line(int(self.lines[np.searchsorted(self.line_starts, position, side="right") - 1]),
                              problem)

    def fail_line(self, line: int, problem: str) -> MeshprepError:
        """An error naming line ``line`` of the chunk."""
        text = self.chunk[self.starts[line]:self.ends[line]].decode("utf-8", "replace").strip()
        if len(text) > 60:
            text = text[:57] + "..."
        return MeshprepError(f"{self.path}: line {self.line_base + line + 1}: {problem}: {text!r}")


def _parse_vertex_data(context: _Context, name: str, run: np.ndarray, line_starts: np.ndarray,
                       parsed: _Parsed) -> None:
    """The numbers of the ``name`` lines of a chunk (``run``: their bytes, heads blanked).

    ``v`` lines with and without a colour may mix (3 and 6, or 4 and 7 numbers): the
    positions go to ``parsed.rows["v"]``, the colours (the last three numbers) to
    ``parsed.colors``, NaN for vertices without one."""
    field_starts = run_starts(run > _SPACE)
    fields = np.flatnonzero(field_starts)
    width = parsed.widths.setdefault(name, int(np.searchsorted(fields, line_starts[1:2], "left")[0])
                                     if len(line_starts) > 1 else len(fields))
    allowed = (width,)
    if name == "v" and width in WIDTHS["v"]:
        allowed = (width, width + 3) if width < 6 else (width - 3, width)
    per_line = None
    if width not in WIDTHS[name] or not _grouped(fields, line_starts, len(run), width):
        per_line = per_segment(field_starts, line_starts)
        wrong = ~np.isin(per_line, allowed) if width in WIDTHS[name] else per_line >= 0
        if wrong.any():
            line = int(np.argmax(wrong))
            expected = " or ".join(map(str, allowed)) if width in WIDTHS[name] else WIDTHS[name]
            raise context.fail(int(line_starts[line]), f"'{name}' line with {per_line[line]} "
                               f"numbers (expected {expected})")
    values = _numbers(context, run, np.float64, fields)
    if name != "v":
        parsed.rows[name].append(values.reshape(-1, width), parsed.rest_per_chunk)
    else:
        if per_line is None:  # all lines alike
            rows = values.reshape(-1, width)
            positions, colors = rows[:, :3], rows[:, -3:] if width >= 6 else None
        else:
            first = np.cumsum(per_line) - per_line
            positions = values[first[:, None] + np.arange(3)]
            colors = values[(first + per_line - 3)[:, None] + np.arange(3)]
            colors[per_line < 6] = np.nan
        _append_colors(parsed, colors, len(positions))
        parsed.rows["v"].append(positions, parsed.rest_per_chunk)
    parsed.counts[KINDS.index(name)] += len(line_starts)


def _append_colors(parsed: _Parsed, colors: np.ndarray | None, count: int) -> None:
    """Keep ``parsed.colors`` beside the positions: started (NaN for the vertices before)
    at the first colour, NaN rows for ``v`` lines without one after that."""
    if colors is None and parsed.colors.data is None:
        return
    if parsed.colors.data is None:
        parsed.colors.append(np.full((parsed.counts[0], 3), np.nan), parsed.rest_per_chunk)
    parsed.colors.append(np.full((count, 3), np.nan) if colors is None else colors,
                         parsed.rest_per_chunk)


#: Face corner layouts by (numbers, slashes, double slashes) -> the (v, vt, vn) slots of
#: their numbers: ``v``, ``v/vt``, ``v//vn``, ``v/vt/vn``.
_LAYOUTS = {(1, 0, 0): (0,), (2, 1, 0): (0, 1), (2, 2, 1): (0, 2), (3, 2, 0): (0, 1, 2)}


def _parse_faces(context: _Context, run: np.ndarray, line_starts: np.ndarray,
                 counts_before, parsed: _Parsed) -> None:
    """Face lines as one-based (v, vt, vn) corner triples, 0 where absent;
    ``counts_before()``: the (L, 3) counts of vertex data before each line."""
    solid = run > _SPACE
    slash = run == _SLASH
    corner_starts = run_starts(solid)
    field_starts = run_starts(solid & ~slash)
    corners = np.flatnonzero(corner_starts)
    if _grouped(corners, line_starts, len(run), 3):  # all triangles (no searching needed)
        lengths = np.full(len(line_starts), 3)
    else:
        lengths = per_segment(corner_starts, line_starts)
    if (lengths < 3).any():
        raise context.fail(int(line_starts[np.argmax(lengths < 3)]), "face with fewer than 3 corners")
    fields = np.flatnonzero(field_starts)
    layout = _uniform_layout(corners, fields, np.flatnonzero(slash), len(run))
    uniform = layout is not None
    if layout is None:
        double = np.append(slash[1:] & slash[:-1], False)
        layout = np.stack([per_segment(mask, corners) for mask in (field_starts, slash, double)], axis=1)
        uniform = (layout == layout[0]).all()
    run[slash] = _SPACE
    values = _numbers(context, run, np.int64, fields)
    if len(values) and (values.max() >= 2**31 or values.min() <= -2**31):
        raise context.fail(int(fields[np.argmax(np.abs(values) >= 2**31)]), "face index out of range")
    triples = np.zeros((len(corners), 3), dtype=np.int32)  # (half the memory of int64)
    if uniform and tuple(layout[0]) in _LAYOUTS:
        triples[:, _LAYOUTS[tuple(layout[0])]] = values.reshape(len(corners), -1)
    else:
        code = layout @ [100, 10, 1]
        known = np.isin(code, [a * 100 + b * 10 + c for a, b, c in _LAYOUTS])
        if not known.all():
            raise context.fail(int(corners[np.argmax(~known)]), "malformed face corner")
        count = layout[:, 0]
        owner = np.repeat(np.arange(len(corners)), count)
        within = np.arange(len(values)) - np.repeat(np.cumsum(count) - count, count)
        triples[owner, within + ((code[owner] == 221) & (within == 1))] = values
    if (values == 0).any():  # OBJ counts from 1
        raise context.fail(int(fields[np.argmax(values == 0)]), "face index 0")
    negative = triples < 0
    if negative.any():  # relative indices count back from the data defined so far
        before = np.repeat(counts_before(), lengths, axis=0)
        triples[negative] += before[negative] + 1
        if (triples[negative] <= 0).any():
            bad = corners[np.argmax((negative & (triples <= 0)).any(axis=1))]
            raise context.fail(int(bad), "relative face index before the first vertex")
    parsed.corners.append(triples, parsed.rest_per_chunk)
    parsed.lengths.append(lengths, parsed.rest_per_chunk)


def _grouped(items: np.ndarray, spans: np.ndarray, end: int, size: int) -> bool:
    """Whether the sorted positions ``items`` fall ``size`` into each span (spans begin at
    the sorted ``spans`` and the last ends at ``end``): the cheap check of a uniform file."""
    if len(items) != size * len(spans):
        return False
    span_end = np.append(spans[1:], end)
    return bool((items[::size] >= spans).all() and (items[size - 1::size] < span_end).all())


def _uniform_layout(corners: np.ndarray, fields: np.ndarray, slashes: np.ndarray,
                    end: int) -> np.ndarray | None:
    """The (numbers, slashes, double slashes) of every corner, (C, 3), where all corners
    have the first one's layout (checked by position, not counted one by one), else None."""
    if not len(corners):
        return None
    count, slash_count = len(fields) // len(corners), len(slashes) // len(corners)
    key = (count, slash_count, int(slash_count == 2 and count == 2))
    if key not in _LAYOUTS or not _grouped(fields, corners, end, count):
        return None
    if not (fields[::count] == corners).all():  # every corner starts with a number
        return None
    if slash_count:  # and ends with one after its last slash
        last_field, last_slash = fields[count - 1::count], slashes[slash_count - 1::slash_count]
        if not (_grouped(slashes, corners, end, slash_count) and (last_field > last_slash).all()):
            return None
    if key == (2, 2, 1) and not (slashes[1::2] == slashes[::2] + 1).all():
        return None
    return np.broadcast_to(np.array(key), (len(corners), 3))


#: The lines that set part of a face's group: its object, group and material.
_STATE = {"o": 0, "g": 1, "usemtl": 2}


def _special_lines(context: _Context, lines: np.ndarray, kind: np.ndarray, parsed: _Parsed,
                   states: list[tuple]) -> np.ndarray:
    """Handle ``o``, ``g``, ``usemtl``, ``mtllib``, ``l``, ``p`` and ``# meshprep`` lines;
    returns the chunk's ``o``/``g``/``usemtl`` line numbers, appending the state each sets
    to ``states``."""
    group_lines = []
    v_before = None
    for line in lines.tolist():
        text = context.chunk[context.starts[line]:context.ends[line]].decode("utf-8", "replace").strip()
        head, _, rest = text.partition(" ")
        if head in _STATE:  # a new (o, g, usemtl): the group of the faces after it
            parsed.state[_STATE[head]] = rest.strip() or None
            group_lines.append(line)
            states.append(tuple(parsed.state))
        elif head == "mtllib":
            parsed.mtllib.append(rest.strip())
        elif head in ("l", "p"):
            if v_before is None:  # (relative indices count back from the v lines before)
                v_before = parsed.counts[0] + np.cumsum(kind == _V)
            try:
                indices = [int(corner.partition("/")[0]) for corner in rest.split()]
            except ValueError:
                raise context.fail_line(line, f"malformed '{head}' element") from None
            if not indices or 0 in indices or min(indices) < -v_before[line]:
                raise context.fail_line(line, f"'{head}' element without valid vertex indices")
            indices = [i if i > 0 else int(v_before[line]) + i + 1 for i in indices]
            parsed.elements.append((head, tuple(parsed.state[:2]), indices,
                                    context.line_base + line + 1))
        elif (match := re.match(r"#\s?(meshprep .*)$", text)) is not None:
            parsed.comments.append(match.group(1))
    return np.array(group_lines, dtype=np.int64)


def _numbers(context: _Context, run: np.ndarray, dtype: type, positions: np.ndarray) -> np.ndarray:
    """The numbers of ``run``, one per field (a run of non-space bytes; ``positions``: the
    sorted indices of their first bytes), or an error naming the line of the first that is
    no number."""
    count = len(positions)
    values = np.zeros(0, dtype=dtype)
    if count and dtype is np.float64:
        values = _json_floats(run, positions)
    if count and len(values) != count:  # (numpy reads a blank text as one -1)
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)  # it stops at unmatched data
            try:
                values = np.fromstring(run.tobytes(), dtype=dtype, sep=" ")
            except (ValueError, DeprecationWarning):
                pass
    if len(values) != count:
        convert = float if dtype is np.float64 else int
        for start, end in zip(positions.tolist(), np.append(positions[1:], len(run)).tolist()):
            try:
                convert(run[start:end].tobytes())
            except ValueError:
                raise context.fail(start, "malformed number") from None
        raise context.fail(int(positions[min(len(values), count - 1)]), "malformed number")
    return values


#: The bytes without which a JSON text holds nothing but numbers (no ``true``, ``false``,
#: ``null``, string, array or object).
_JSON_NON_NUMBERS = tuple(bytes([c]) for c in b'tfn"[{')


def _json_floats(run: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The numbers of ``run`` (fields starting at ``positions``, as in :func:`_numbers`)
    read as one JSON array by orjson (correctly rounded as ``float()``, two to three times
    faster than :func:`numpy.fromstring`), or an empty array where the run is no such array (``1.``,
    ``.5``, ``nan``, …: numpy converts those, as before; a field that JSON reads as more
    or fewer numbers than one is no such array either)."""
    text = run.tobytes()
    if any(c in text for c in _JSON_NON_NUMBERS):
        return np.zeros(0)
    import orjson  # (only where text numbers are read)

    commas = run.copy()
    commas[positions[1:] - 1] = ord(",")  # the space before each field after the first
    try:
        numbers = orjson.loads(b"[" + commas.tobytes() + b"]")
        if len(numbers) != len(positions):  # (a field such as 1,2)
            return np.zeros(0)
        values = np.fromiter(numbers, np.float64, len(numbers))
    except (orjson.JSONDecodeError, OverflowError):
        return np.zeros(0)
    zero = values == 0
    if zero.any():  # JSON's -0 is the integer 0: the sign of a zero is the text's
        values[zero & (run[positions] == ord("-"))] = -0.0
    return values


def _check_range(path: Path, triples: np.ndarray, counts: tuple[int, int, int]) -> None:
    for column, count in enumerate(counts):
        bad = triples[:, column] >= count
        if bad.any():
            index = int(triples[int(np.argmax(bad)), column])
            name = KINDS[column]
            raise MeshprepError(f"{path}: face index {index + 1} out of range "
                                f"(file has {count} '{name}' lines)")


def _number_triples(triples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~meshprep.mesh.unique_rows_in_order` of (C, 3) index triples, without
    sorting them all: a corner whose triple is that of the first corner with its ``v``
    (most corners, in most files) takes that corner's number; only the others are sorted.

    Returns ``ids`` (C,) int64 and ``first`` (U,) int64, as that function does.
    """
    count = len(triples)
    index = np.int32 if count < 2**31 else np.int64  # (half the memory where it fits)
    first_of_v = np.full(int(triples[:, 0].max()) + 1, count, dtype=index)
    np.minimum.at(first_of_v, triples[:, 0], np.arange(count, dtype=index))
    owner = first_of_v[triples[:, 0]]  # the corner that first has each triple
    del first_of_v
    differs = triples[:, 1] != triples[owner, 1]
    differs |= triples[:, 2] != triples[owner, 2]
    rest = np.flatnonzero(differs)
    del differs
    if len(rest):
        ids, first = unique_rows_in_order(triples[rest].astype(np.int64))
        owner[rest] = rest[first][ids]
    is_first = np.zeros(count, dtype=bool)
    is_first[owner] = True
    number = np.cumsum(is_first, dtype=index)
    number -= 1
    return number[owner].astype(np.int64), np.flatnonzero(is_first)


def companion_paths(path: Path) -> list[Path]:
    """The material library an OBJ output may write beside it: ``OUT.mtl``."""
    return [path.with_suffix(".mtl")]


def write(scene: Scene, path: Path) -> dict[Path, bytes]:
    """The OBJ, and where the input's ``.mtl`` was found, ``OUT.mtl`` beside it with the
    materials used and their textures (copied beside it where they lie elsewhere:
    :func:`meshprep.io.materials.placed_textures`)."""
    parts = [b"# written by meshprep\n"]
    files: dict[Path, bytes] = {}
    tags = file_tags(scene)
    if tags:
        parts.append("".join(f"# {line}\n" for line in tagtext.tag_lines(tags)).encode())
    # an OBJ's .mtl library, or a PLY's TextureFile textures as materials
    document = (scene.document or {}) if scene.format in ("obj", "ply") else {}
    library = document.get("library")
    if library is not None and library.materials:
        used = list(dict.fromkeys(name for mesh in scene.meshes for name in mesh.group_names))
        names, files = materials.placed_textures(library, path)
        files[path.with_suffix(".mtl")] = materials.mtl_text(library, names, used).encode()
        parts.append(f"mtllib {path.with_suffix('.mtl').name}\n".encode())
    else:  # a library that was not found stays referenced, as in the input
        for name in document.get("mtllib", []):
            parts.append(f"mtllib {relocated(name, Path(scene.source).parent, path.parent)}\n".encode())
    offset = np.zeros(3, dtype=np.int64)
    for index, mesh in enumerate(scene.meshes):
        objects = document.get("objects") or []  # each group's (o, g) names, as read
        if not any(o for o, _ in objects):
            parts.append(f"o {mesh.name or f'mesh{index}'}\n".encode())
        if scene.format in ("gltf", "glb"):
            mesh = replace(mesh, attributes=flipped_uv(mesh.attributes))
        color = mesh.attributes.get("color")
        vrows = mesh.positions if color is None else np.c_[mesh.positions, color[:, :3]]
        uv = mesh.attributes.get("uv")
        columns = [_unique_values(vrows), _unique_values(uv) if uv is not None else None,
                   _unique_values(mesh.normals)]
        for kind, column in zip(KINDS, columns):
            if column is not None:
                parts.append(float_lines(f"{kind} ", column[1]))
        corner = np.stack([c[0] + 1 + o for c, o in zip(columns, offset) if c is not None], axis=1)
        offset += [len(c[1]) if c is not None else 0 for c in columns]
        layout = "/".join(["{}", "{}", "{}"] if uv is not None else ["{}", "", "{}"])
        # All face lines at once, in group order, then cut at the groups (a file may have
        # thousands: one conversion, not one per group)
        order = np.argsort(mesh.face_groups, kind="stable")
        groups, firsts = np.unique(mesh.face_groups[order], return_index=True)
        faces = corner[mesh.faces[order]]  # (F, 3, k)
        lines = int_lines("f " + " ".join([layout] * 3), faces.reshape(len(faces), -1))
        ends = np.append(0, np.flatnonzero(np.frombuffer(lines, np.uint8) == _NL) + 1)
        cuts = np.append(ends[firsts], len(lines)).tolist()
        lines = memoryview(lines)  # (its slices are views: the join below copies once)
        names, now = mesh.group_names, (None, None)
        for group, start, stop in zip(groups.tolist(), cuts[:-1], cuts[1:]):
            named = objects[group] if group < len(objects) else (None, None)
            for head, name, before in zip(("o", "g"), named, now):
                if name is not None and name != before:
                    parts.append(f"{head} {name}\n".encode())
            now = named
            if names and names[group]:
                parts.append(f"usemtl {names[group]}\n".encode())
            parts.append(lines[start:stop])
    parts += _element_lines(document.get("elements") or [], int(offset[0]),
                            scene.meshes[-1].attributes.get("color") is not None)
    # the companions first: the output names them, so it is renamed into place last
    return {**files, path: b"".join(parts)}


def _element_lines(elements: list, offset: int, colored: bool) -> list[bytes]:
    """The ``v`` lines of the ``l``/``p`` elements' vertices (numbered after the
    ``offset`` before them; white where the ``v`` lines have colours), then the elements
    under their ``o``/``g``."""
    if not elements:
        return []
    rows = np.concatenate([positions for _, _, positions in elements])
    parts = [float_lines("v ", np.c_[rows, np.ones_like(rows)] if colored else rows)]
    now: tuple = (None, None)
    for head, objects, positions in elements:
        for name, before, key in zip(objects, now, ("o", "g")):
            if name is not None and name != before:
                parts.append(f"{key} {name}\n".encode())
        now = objects
        numbers = range(offset + 1, offset + 1 + len(positions))
        parts.append(f"{head} {' '.join(map(str, numbers))}\n".encode())
        offset += len(positions)
    return parts


def _unique_values(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of each row into the distinct rows (first-occurrence order), and those rows."""
    ids, first = unique_rows_in_order(rows)
    return ids, rows[first]
