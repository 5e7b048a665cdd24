"""Valid files as other tools write them are read (issue 22, "valid files refused"): each
case is a small file of the kind that was refused, made here, with what it must give."""

from __future__ import annotations

import numpy as np
import pytest

from meshprep import io
from meshprep.errors import MeshprepError

TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
PLY_HEAD = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\n")


def _load(tmp_path, name, payload):
    path = tmp_path / name
    path.write_bytes(payload.encode() if isinstance(payload, str) else payload)
    return io.load(path).meshes[0]


def test_multi_solid_ascii_stl_reads_every_solid_as_a_group(tmp_path):
    def solid(name, corners):
        facet = "".join(f"vertex {x} {y} {z}\n" for x, y, z in corners)
        return f"solid {name}\nfacet normal 0 0 1\nouter loop\n{facet}endloop\nendfacet\nendsolid {name}\n"
    text = solid("a", [(0, 0, 0), (1, 0, 0), (0, 1, 0)]) + solid("b", [(1, 0, 0), (1, 1, 0), (0, 1, 0)])
    mesh = _load(tmp_path, "two.stl", text)
    assert mesh.face_count == 2 and mesh.vertex_count == 4  # welded across the solids
    assert mesh.group_names == ["a", "b"] and mesh.face_groups.tolist() == [0, 1]


def test_ascii_ply_with_two_list_properties(tmp_path):
    text = (PLY_HEAD + "element face 2\nproperty list uchar int vertex_indices\n"
            "property list uchar float texcoord\nproperty uchar flags\nend_header\n"
            "0 0 0\n1 0 0\n0 1 0\n3 0 1 2 6 0 0 1 0 0 1 7\n4 0 1 2 0 0 5\n")
    mesh = _load(tmp_path, "lists.ply", text)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 1, 2], [0, 2, 0]]
    with pytest.raises(MeshprepError, match="list length does not match"):
        _load(tmp_path, "bad.ply", text.replace("4 0 1 2 0 0 5", "4 0 1 2 0 0 5 9"))


def test_ply_header_with_cr_line_ends(tmp_path):
    text = PLY_HEAD + "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    mesh = _load(tmp_path, "cr.ply", (text + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").replace("\n", "\r"))
    assert mesh.faces.tolist() == [[0, 1, 2]]
    binary = (text.replace("ascii", "binary_little_endian").replace("\n", "\r").encode()
              + np.eye(3, dtype="<f4").tobytes() + b"\x03" + np.arange(3, dtype="<i4").tobytes())
    assert np.array_equal(_load(tmp_path, "crb.ply", binary).positions, np.eye(3))


@pytest.mark.parametrize("body", [
    "element vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 0\nproperty list uchar int vertex_indices\nend_header\n",
    "element vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n",
])
@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_empty_and_point_only_plys_contain_no_faces(tmp_path, body, fmt):
    if fmt != "ascii":
        points = body.count("0 0 0")
        body = body.replace("0 0 0\n1 0 0\n", "").encode() + np.zeros(6 * points, "<f4").tobytes()
    head = f"ply\nformat {fmt} 1.0\n"
    path = tmp_path / "points.ply"
    path.write_bytes(head.encode() + (body if isinstance(body, bytes) else body.encode()))
    with pytest.raises(MeshprepError, match=r"points.ply: contains no faces$"):
        io.load(path)


def test_obj_line_continued_with_a_backslash(tmp_path):
    mesh = _load(tmp_path, "cont.obj", "v 0 0 \\\n0\nv 1 0 0\nv 0 1 0\r\nf 1 2 \\\r\n 3\n")
    assert mesh.faces.tolist() == [[0, 1, 2]] and np.array_equal(mesh.positions[0], [0, 0, 0])


def test_obj_v_lines_with_and_without_colours_mix(tmp_path):
    mesh = _load(tmp_path, "mixed.obj", "v 0 0 0\nv 1 0 0 1 0 0\nv 0 1 0 0 0.5 1\nf 1 2 3\n")
    assert np.array_equal(mesh.positions, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    # the vertex without a colour is white, the others keep theirs
    assert np.array_equal(mesh.attributes["color"], [[1, 1, 1], [1, 0, 0], [0, 0.5, 1]])
    with pytest.raises(MeshprepError, match=r"line 2: 'v' line with 4 numbers \(expected 3 or 6\)"):
        _load(tmp_path, "bad.obj", "v 0 0 0\nv 1 0 0 1\nv 0 1 0\nf 1 2 3\n")


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-be", "utf-32", "utf-8-sig"])
def test_obj_in_unicode_encodings_with_a_byte_order_mark(tmp_path, encoding):
    text = "# \u00e9t\u00e9\n" + TRIANGLE
    payload = text.encode(encoding)
    if encoding == "utf-16-be":
        payload = b"\xfe\xff" + payload
    mesh = _load(tmp_path, "wide.obj", payload)
    assert mesh.faces.tolist() == [[0, 1, 2]] and mesh.vertex_count == 3
