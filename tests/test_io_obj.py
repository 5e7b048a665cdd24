"""The vectorized OBJ reader: same meshes as line-by-line reading, chunk boundaries
invisible, every malformed line one error naming the file and the line, partial normals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import corner_records
from meshprep_cli.commands import main
from test_export import error_codes, validate_gltf

from meshprep import io
from meshprep.errors import MeshprepError
from meshprep.io import obj
from meshprep.normals import computed_normals

MIXED = (
    "mtllib m.mtl\n"
    "# made by hand\n"
    "v 0 0 0\nv 1 0 0\r\nv 1 1 0\n  v 0 1 0\n\tv 0.5 1.5 0.25\n"
    "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
    "vn 0 0 1\nvn 0 0.6 0.8\n"
    "usemtl red\n"
    "f 1/1/1 2/2/1 3/3/1\n"
    "f 1//2 3//2 4//2\n"
    "usemtl blue\n"
    "f -5/1 -4/2 -3/3 -1/4\n"
    "s off\n"
    "f 1 2 5\n"
)


def _write(tmp_path, text, name="m.obj"):
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def test_every_corner_layout_groups_and_relative_indices(tmp_path):
    mesh = io.load(_write(tmp_path, MIXED)).meshes[0]
    assert mesh.face_count == 1 + 1 + 2 + 1
    assert mesh.info["polygons_triangulated"] == 1
    assert mesh.group_names == ["red", "blue"]
    assert mesh.face_groups.tolist() == [0, 0, 1, 1, 1]
    # corner triples (v, vt, vn) numbered in order of first use, never merged
    assert mesh.vertex_count == 3 + 3 + 4 + 3  # each face line adds new triples
    assert mesh.faces.tolist()[2:4] == [[6, 7, 8], [6, 8, 9]]  # -5/1 is v1/vt1
    assert np.array_equal(mesh.positions[6], [0, 0, 0])


def test_line_ends_of_every_kind(tmp_path):
    lf = io.load(_write(tmp_path, MIXED, "lf.obj")).meshes[0]
    for name, text in (("crlf.obj", MIXED.replace("\n", "\r\n")), ("cr.obj", MIXED.replace("\n", "\r"))):
        other = io.load(_write(tmp_path, text, name)).meshes[0]
        assert np.array_equal(corner_records(other), corner_records(lf)), name
        assert other.face_groups.tolist() == lf.face_groups.tolist()


def test_chunk_boundaries_are_invisible(tmp_path, monkeypatch, shared_meshes):
    for path, sizes in ((_write(tmp_path, MIXED * 3), (7, 64)), (shared_meshes / "spot.obj", (4096,))):
        whole = io.load(path).meshes[0]
        for size in sizes:
            monkeypatch.setattr(obj, "CHUNK_BYTES", size)
            pieces = io.load(path).meshes[0]
            assert np.array_equal(corner_records(pieces), corner_records(whole))
            assert np.array_equal(pieces.faces, whole.faces)
            assert pieces.face_groups.tolist() == whole.face_groups.tolist()
            assert pieces.group_names == whole.group_names
        monkeypatch.undo()


def test_numbers_are_correctly_rounded(tmp_path):
    values = np.random.default_rng(3).standard_normal(3000) * 10.0 ** np.arange(-30, 30, 0.02)
    spellings = [repr(float(x)) for x in values] + [f"{x:.6f}" for x in values[:996]]  # 1332 rows
    rows = len(spellings) // 3
    text = "".join(f"v {a} {b} {c}\n" for a, b, c in zip(*[iter(spellings)] * 3))
    text += "".join(f"f {i} {i + 1} {i + 2}\n" for i in range(1, rows + 1, 3))
    mesh = io.load(_write(tmp_path, text)).meshes[0]
    expected = np.array([float(s) for s in spellings]).reshape(-1, 3)
    assert mesh.positions.tobytes() == expected.tobytes()


@pytest.mark.parametrize("body, line, problem", [
    ("v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", 2, "malformed number"),
    ("v 0 0 0\nv 1 0 0 x\nv 0 1 0\nf 1 2 3\n", 2, "with 4 numbers"),
    ("v 0 0 0\nv 1-2 0 0\nv 0 1 0\nf 1 2 3\n", 2, "malformed number"),  # no silent split
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1e5x 0 0\nf 1 2 3\n", 4, "malformed number"),
    ("v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", 2, "with 2 numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", 4, "fewer than 3 corners"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.5\n", 4, "malformed number"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", 4, "malformed number"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", 4, "face index 0"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1/1/1 2 3\n", 4, "malformed face corner"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf /1 2 3\n", 4, "malformed face corner"),
    # as many numbers and slashes as three v/vt/vn corners, laid out otherwise
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1/1 2/1 3/1/1\n", 6, "malformed face corner"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2/1/ 3//1\n", 5, "malformed face corner"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", 4, "before the first vertex"),
    ("vn 0 0 1 1\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", 1, "'vn' line with 4 numbers"),
])
def test_malformed_lines_name_file_and_line(tmp_path, body, line, problem):
    path = _write(tmp_path, "# header\n" + body)
    with pytest.raises(MeshprepError) as caught:
        io.load(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: line {line + 1}: ") and problem in message, message
    assert "\n" not in message


def test_out_of_range_names_the_kind(tmp_path):
    path = _write(tmp_path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//2\n")
    with pytest.raises(MeshprepError, match=r"face index 2 out of range \(file has 1 'vn' lines\)"):
        io.load(path)


TILTED = np.array([0.0, 0.6, 0.8])
#: Two triangles with authored (tilted) normals, two without.
PARTIAL_NORMALS = ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
                   f"vn {TILTED[0]} {TILTED[1]} {TILTED[2]}\n"
                   "f 1//1 2//1 3//1\nf 1//1 3//1 4//1\nf 2 5 6\nf 2 6 3\n")


def test_faces_without_vn_keep_the_authored_normals(tmp_path):
    tilted = TILTED
    mesh = io.load(_write(tmp_path, PARTIAL_NORMALS)).meshes[0]
    assert mesh.info["normals_source"] == "file+computed"
    assert mesh.info["normals_computed"] == 4  # v2, v5, v6, v3 without vn
    authored = np.isin(np.arange(mesh.vertex_count), mesh.faces[:2].ravel())
    assert authored.sum() == 4
    assert np.array_equal(mesh.normals[authored], np.tile(tilted, (4, 1)))
    computed = computed_normals(mesh.positions, mesh.faces)
    assert np.array_equal(mesh.normals[~authored], computed[~authored])
    assert np.allclose(mesh.normals[~authored], [0, 0, 1])


def test_inspect_shows_authored_and_computed_normals(tmp_path):
    result = CliRunner().invoke(main, ["inspect", str(_write(tmp_path, PARTIAL_NORMALS))])
    assert result.exit_code == 0, result.output
    assert "normals: file+computed (angle:30) (4 computed," in result.output
    result = CliRunner().invoke(main, ["inspect", str(tmp_path / "m.obj"), "--json"])
    assert '"normals_computed": 4' in result.output


def test_write_is_shortest_round_trip_and_reads_back(tmp_path):
    mesh = io.load(_write(tmp_path, MIXED)).meshes[0]
    mesh.positions[0] = [0.1, 1e-300, -2.5e17]
    out = tmp_path / "out.obj"
    io.save(io.Scene([mesh]), out)
    tokens = next(line for line in out.read_text().splitlines() if line.startswith("v ")).split()[1:]
    # Exact round trip in the fewest significant digits (repr's), whatever the exponent's
    # spelling (orjson 3.13 writes -2.5e+17, older releases -2.5e17).
    assert [float(t) for t in tokens] == [0.1, 1e-300, -2.5e17]
    assert [_significant_digits(t) for t in tokens] == [_significant_digits(repr(v))
                                                        for v in (0.1, 1e-300, -2.5e17)]
    back = io.load(out).meshes[0]
    assert np.array_equal(corner_records(back), corner_records(mesh))
    assert back.group_names == mesh.group_names
    assert back.face_groups.tolist() == mesh.face_groups.tolist()


def _significant_digits(text: str) -> int:
    """How many significant decimal digits a number's text spells."""
    mantissa = text.lstrip("+-").lower().split("e")[0].replace(".", "")
    return len(mantissa.strip("0")) or 1


def test_objects_and_groups_survive_obj_to_obj(tmp_path):
    text = ("o table\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\ng top\nusemtl wood\nf 1 2 3\n"
            "g leg\nf 1 3 4\no chair\ng seat\nusemtl wood\nf 2 3 4\n")
    mesh = io.load(_write(tmp_path, text)).meshes[0]
    assert mesh.group_names == ["wood", "wood", "wood"] and mesh.face_groups.tolist() == [0, 1, 2]
    out = tmp_path / "copy.obj"
    io.save(io.load(tmp_path / "m.obj"), out)
    heads = [line for line in out.read_text().splitlines() if line[:2] in ("o ", "g ", "us")]
    assert heads == ["o table", "g top", "usemtl wood", "g leg", "usemtl wood", "o chair",
                     "g seat", "usemtl wood"]
    again = io.load(out)
    assert again.document["objects"] == io.load(tmp_path / "m.obj").document["objects"]


def test_interleaved_kinds_read_as_line_by_line(tmp_path):
    """Kinds gathered over a chunk (MeshLab's ``vn``/``v`` in turn, faces between vertex
    blocks) give what reading line by line gives: relative indices count back from the
    lines before each face, not from the end of the chunk."""
    text = ("vn 0 0 1\nv 0 0 0\nvn 0 1 0\nv 1 0 0\nvn 1 0 0\nv 0 1 0\nf -3//-3 -2//-2 -1//-1\n"
            "v 5 0 0\nvn 0 0 -1\nv 6 0 0\nv 5 1 0\nf -3//-1 -2//-1 -1//-1\nf 1//1 4//4 2//2\n")
    for size in (7, 64, 1 << 20):
        mesh = obj_load_with_chunk(tmp_path, text, size)
        assert np.array_equal(mesh.positions[mesh.faces[1]], [[5, 0, 0], [6, 0, 0], [5, 1, 0]])
        assert np.array_equal(mesh.normals[mesh.faces[0]], [[0, 0, 1], [0, 1, 0], [1, 0, 0]])
        assert np.array_equal(mesh.normals[mesh.faces[1]], [[0, 0, -1]] * 3)
        assert np.array_equal(mesh.positions[mesh.faces[2]], [[0, 0, 0], [5, 0, 0], [1, 0, 0]])
    with pytest.raises(MeshprepError, match=r"line 10: 'v' line with 2 numbers"):
        obj_load_with_chunk(tmp_path, text.replace("v 6 0 0", "v 6 0"), 1 << 20)


def obj_load_with_chunk(tmp_path, text, size):
    original = obj.CHUNK_BYTES
    obj.CHUNK_BYTES = size
    try:
        return io.load(_write(tmp_path, text)).meshes[0]
    finally:
        obj.CHUNK_BYTES = original


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_continued_lines_keep_the_line_numbers_after_them(tmp_path, newline):
    """A ``\\`` continuation joins two lines into one; the lines after it keep the numbers
    an editor shows (issue 22: every later error was one line early)."""
    lines = ["v 0 0 \\", "0", "v 1 \\", "0 \\", "0", "v 0 1 0", "f 1 2 3", "v 1 x 0", "f 1 2 4"]
    path = _write(tmp_path, newline.join(lines) + newline)
    with pytest.raises(MeshprepError, match=r"line 8: malformed number: 'v 1 x 0'"):
        io.load(path)
    # an error in a joined line names its first line, and shows it joined
    lines[3] = "y \\"
    with pytest.raises(MeshprepError, match=r"line 3: malformed number: 'v 1  y  0'"):
        io.load(_write(tmp_path, newline.join(lines) + newline))


def test_every_spelling_of_a_number_reads_as_float_does(tmp_path):
    """Numbers are read as one JSON array where the text allows (orjson) and by numpy where
    it does not: either way each value is ``float()`` of its text, bit for bit (the sign
    of a zero too: JSON's ``-0`` is an integer)."""
    spellings = ["-0", "-0.0", "0", "1.", ".5", "+1", "-.5", "1E+2", "-0e0", "4.9e-324", "1e-400",
                 "1e400", "-1e400", "inf", "nan", "18446744073709551616", "123456789012345678901",
                 "0.30000000000000004", "007", "1e5"]
    for chunk in (spellings, spellings[:1] + ["1", "2"], ["-0", "-0", "-0"]):  # mixed, all JSON
        rows = [chunk[i:i + 3] + ["0"] * (3 - len(chunk[i:i + 3])) for i in range(0, len(chunk), 3)]
        text = "".join(f"v {' '.join(row)}\n" for row in rows) + "f 1 1 1\n"
        positions = io.load(_write(tmp_path, text)).meshes[0].positions
        expected = np.array([float(s) for s in sum(rows, [])]).reshape(-1, 3)[:1]
        assert positions.tobytes() == expected.tobytes(), chunk


@pytest.mark.parametrize("token", ["true", "null", "[1]", '"1"', "1,2", "{}", "1-2", "0x10"])
def test_json_that_is_no_number_is_a_malformed_number(tmp_path, token):
    text = f"v 0 0 0\nv 1 0 0\nv 0 {token} 0\nf 1 2 3\n"
    with pytest.raises(MeshprepError, match=r"line 3: malformed number"):
        io.load(_write(tmp_path, text))


LINES_AND_POINTS = (
    "o wire\n"
    "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 2 2\nv 3 3 3\nvt 0 0\nvt 1 0\n"
    "f 1 2 3\nf 1 3 4\n"
    "g edges\n"
    "l 1/1 2/2 3\n"
    "l -2 -1\n"
    "p 5 6\n"
)


def _elements(scene):
    """The l/p elements of a read OBJ as (head, (o, g), positions as lists)."""
    return [(head, objects, positions.tolist()) for head, objects, positions in scene.document["elements"]]


def test_lines_and_points_survive_obj_to_obj(tmp_path):
    source = io.load(_write(tmp_path, LINES_AND_POINTS))
    expected = [("l", ("wire", "edges"), [[0, 0, 0], [1, 0, 0], [1, 1, 0]]),
                ("l", ("wire", "edges"), [[2, 2, 2], [3, 3, 3]]),
                ("p", ("wire", "edges"), [[2, 2, 2], [3, 3, 3]])]
    assert _elements(source) == expected
    out = tmp_path / "out.obj"
    io.save(source, out)
    again = io.load(out)
    assert _elements(again) == expected
    assert again.meshes[0].face_count == 2 and again.meshes[0].vertex_count == 4
    text = out.read_text()
    assert "\nl 5 6 7\n" in text and "\np 10 11\n" in text


def test_lines_and_points_survive_refine(tmp_path, shared_meshes):
    text = (shared_meshes / "spot.obj").read_text()
    count = text.count("\nv ") + text.startswith("v ")
    source = _write(tmp_path, text + f"l 1 2 3\np -1 {count}\n", "spot.obj")
    out = tmp_path / "refined.obj"
    result = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.875"])
    assert result.exit_code == 0, result.output
    # (the output names its object after the file, so the elements are in 'o spot')
    assert [(h, pos) for h, _, pos in _elements(io.load(out))] == \
        [(h, pos) for h, _, pos in _elements(io.load(source))]


@pytest.mark.parametrize("line, problem", [("l 1 x", "line 5: malformed 'l' element"),
                                           ("p -4", "line 5: 'p' element without valid vertex indices"),
                                           ("l", "line 5: 'l' element without valid vertex indices"),
                                           ("p 0", "line 5: 'p' element without valid vertex indices"),
                                           ("l 1 9", "line 5: 'l' index 9 out of range")])
def test_bad_lines_and_points_are_errors_naming_the_line(tmp_path, line, problem):
    with pytest.raises(MeshprepError, match=problem):
        io.load(_write(tmp_path, f"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n{line}\n"))


def test_lines_and_points_not_carried_to_gltf_are_a_warning(tmp_path):
    source = _write(tmp_path, LINES_AND_POINTS)
    for suffix, warned in ((".glb", True), (".ply", True), (".obj", False)):
        result = CliRunner().invoke(main, ["refine", str(source), str(tmp_path / f"out{suffix}"),
                                           "--theta", "0.875"])
        assert result.exit_code == 0, result.output
        line = f"warning: {source}: 3 OBJ 'l'/'p' (polyline, point) element(s) not carried to {suffix}"
        assert (line in result.stderr) == warned, result.stderr


@pytest.mark.parametrize("text, node, extras", [
    ("o robot\n{v}g arm\nf 1 2 3\ng leg\nusemtl red\nf 2 4 3\n", "robot",
     [{"object": "robot", "group": "arm"}, {"object": "robot", "group": "leg"}]),
    ("o one\n{v}f 1 2 3\no two\nf 2 4 3\n", "m", [{"object": "one"}, {"object": "two"}]),
    ("{v}f 1 2 3\nf 2 4 3\n", "m", [None])])
def test_object_and_group_names_reach_gltf(tmp_path, text, node, extras):
    """OBJ -> glTF keeps the o and g names: the one o names the node and mesh (as Blender
    names its object), and every primitive (one per o, g, usemtl group) has its o and g
    in extras; a file without either is named after the file."""
    source = _write(tmp_path, text.format(v="v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"))
    out = tmp_path / "out.gltf"
    io.save(io.load(source), out)
    document = json.loads(out.read_text())
    assert [n["name"] for n in document["nodes"]] == [node] and document["meshes"][0]["name"] == node
    assert [p.get("extras") for p in document["meshes"][0]["primitives"]] == extras
    assert not error_codes(validate_gltf(out)[0])


#: A unit cube whose top (two triangles) has authored normals, the other ten faces none.
CUBE_TOP_NORMALS = (
    "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nvn 0 0 1\n"
    "f 5//1 6//1 7//1\nf 5//1 7//1 8//1\n"
    "f 1 3 2\nf 1 4 3\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n")


def test_corners_without_vn_follow_the_normals_mode(tmp_path):
    """The corners a file gives no vn get normals as --normals says: at the default crease
    angle a cube's faces without vn stay flat (their vertices split), with smooth they
    share one normal per corner of the cube, as before; the authored ones are kept."""
    path = _write(tmp_path, CUBE_TOP_NORMALS)
    for mode in (None, "angle:30", "smooth"):
        mesh = io.load(path, normals=mode).meshes[0]
        top = np.isin(np.arange(mesh.vertex_count), mesh.faces[:2].ravel())
        assert np.array_equal(mesh.normals[top], np.tile([0.0, 0.0, 1.0], (4, 1)))
        corner = mesh.normals[mesh.faces[2:]]  # (10, 3, 3)
        e1 = mesh.positions[mesh.faces[2:, 1]] - mesh.positions[mesh.faces[2:, 0]]
        e2 = mesh.positions[mesh.faces[2:, 2]] - mesh.positions[mesh.faces[2:, 0]]
        face = np.cross(e1, e2)
        flat = np.allclose(corner, np.broadcast_to(face[:, None, :], corner.shape))
        assert mesh.info["normals_source"] == "file+computed"
        assert mesh.info["normals_mode"] == (mode or "angle:30")
        if mode == "smooth":
            assert not flat and mesh.vertex_count == 4 + 8 and mesh.info["normals_computed"] == 8
            computed = computed_normals(mesh.positions, mesh.faces)
            assert np.array_equal(mesh.normals[~top], computed[~top])
        else:
            assert flat and mesh.vertex_count == 4 + 5 * 4 and mesh.info["normals_computed"] == 20
