"""The numpy PLY reader: triangle strips, polygons of mixed sizes in binary, byte orders,
and element counts checked against the data (ASCII and binary)."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from meshprep import io
from meshprep.errors import MeshprepError

VERTICES = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0), (2, 0, 0), (2, 1, 0), (3, 0, 0)]


def _header(fmt: str, faces: str, count: int, list_types: str = "uchar int",
            vertex_count: int = len(VERTICES)) -> bytes:
    return (f"ply\nformat {fmt} 1.0\ncomment made by hand\nelement vertex {vertex_count}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element {faces} {count}\nproperty list {list_types} vertex_indices\nend_header\n").encode()


def _ascii(faces: str, records: list[list[int]], count: int | None = None) -> bytes:
    body = "".join(f"{x} {y} {z}\n" for x, y, z in VERTICES)
    body += "".join(f"{len(r)} {' '.join(map(str, r))}\n" for r in records)
    return _header("ascii", faces, len(records) if count is None else count) + body.encode()


def _binary(faces: str, records: list[list[int]], order: str = "<") -> bytes:
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    body = b"".join(struct.pack(order + "3f", *v) for v in VERTICES)
    body += b"".join(struct.pack(f"{order}B{len(r)}i", len(r), *r) for r in records)
    return _header(fmt, faces, len(records)) + body


def _load(tmp_path, payload: bytes, name: str = "m.ply"):
    path = tmp_path / name
    path.write_bytes(payload)
    return io.load(path).meshes[0]


STRIPS = [[0, 1, 2, 3, -1, 4, 6, 5], [1, 4, 3, 5]]
#: Every second triangle of a strip turned: (a, b, c), (c, b, d) ...; a record ends a strip.
STRIP_TRIANGLES = [[0, 1, 2], [2, 1, 3], [4, 6, 5], [1, 4, 3], [3, 4, 5]]


@pytest.mark.parametrize("encode", [_ascii, _binary], ids=["ascii", "binary"])
def test_tristrips_are_read_with_alternating_winding(tmp_path, encode):
    mesh = _load(tmp_path, encode("tristrips", STRIPS))
    assert mesh.faces.tolist() == STRIP_TRIANGLES
    # consistent winding: every triangle of this flat strip faces +z
    p = mesh.positions[mesh.faces]
    assert (np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2] > 0).all()


def test_strip_joins_with_repeated_indices_are_dropped(tmp_path):
    mesh = _load(tmp_path, _ascii("tristrips", [[0, 1, 2, 3, 3, 4, 4, 5, 6]]))
    assert all(len(set(face)) == 3 for face in mesh.faces.tolist())
    assert [0, 1, 2] in mesh.faces.tolist()


@pytest.mark.parametrize("order", ["<", ">"])
def test_binary_polygons_of_mixed_sizes_match_ascii(tmp_path, order):
    records = [[0, 1, 3, 2], [1, 4, 3], [4, 6, 5, 3]]
    ascii_mesh = _load(tmp_path, _ascii("face", records), "a.ply")
    binary_mesh = _load(tmp_path, _binary("face", records, order), "b.ply")
    assert binary_mesh.faces.tolist() == ascii_mesh.faces.tolist()
    assert binary_mesh.faces.tolist() == [[0, 1, 3], [0, 3, 2], [1, 4, 3], [4, 6, 5], [4, 5, 3]]
    assert binary_mesh.info["polygons_triangulated"] == 2
    assert np.array_equal(binary_mesh.positions, np.array(VERTICES, dtype=float))


def test_ascii_face_count_is_checked_against_the_data(tmp_path):
    path = tmp_path / "short.ply"
    path.write_bytes(_ascii("face", [[0, 1, 2]], count=5))
    with pytest.raises(MeshprepError) as caught:
        io.load(path)
    assert str(caught.value) == (f"{path}: truncated PLY: element 'face' announces 5 records, "
                                 "the file holds 1")


def test_ascii_extra_records_are_an_error(tmp_path):
    path = tmp_path / "long.ply"
    path.write_bytes(_ascii("face", [[0, 1, 2], [1, 3, 2]], count=1))
    with pytest.raises(MeshprepError, match=f"{path}: 1 data lines more than"):
        io.load(path)


@pytest.mark.parametrize("records", [[[0, 1, 2], [1, 3, 2]], [[0, 1, 3, 2], [1, 4, 3]]])
def test_truncated_binary_names_the_element(tmp_path, records):
    data = _binary("face", records)
    for cut in (1, 9, len(data) - len(_header("binary_little_endian", "face", 2)) - 1):
        path = tmp_path / "cut.ply"
        path.write_bytes(data[:-cut])
        with pytest.raises(MeshprepError) as caught:
            io.load(path)
        message = str(caught.value)
        assert message.startswith(f"{path}: truncated PLY: element ")
        assert ("'face'" in message) or ("'vertex'" in message), message
        assert "\n" not in message


def test_malformed_ascii_number_names_the_element(tmp_path):
    data = _ascii("face", [[0, 1, 2]]).replace(b"\n1 0 0\n", b"\n1 x 0\n")
    path = tmp_path / "bad.ply"
    path.write_bytes(data)
    with pytest.raises(MeshprepError, match=f"{path}: element 'vertex': malformed number"):
        io.load(path)


def test_uchar_colours_are_written_back_as_uchar(tmp_path):
    colors = [(255, 0, 7), (1, 128, 254), (0, 0, 0), (9, 9, 9), (10, 20, 30), (40, 50, 60), (7, 8, 9)]
    header = _header("ascii", "face", 1).replace(
        b"property float z\n", b"property float z\nproperty uchar red\nproperty uchar green\n"
        b"property uchar blue\n")
    body = "".join(f"{x} {y} {z} {r} {g} {b}\n" for (x, y, z), (r, g, b) in zip(VERTICES, colors))
    mesh = _load(tmp_path, header + (body + "3 0 1 2\n").encode())
    out = tmp_path / "out.ply"
    io.save(io.load(tmp_path / "m.ply"), out)
    text = out.read_bytes()
    assert b"property uchar red" in text and b"double red" not in text
    assert np.array_equal(io.load(out).meshes[0].attributes["color"], mesh.attributes["color"])
    assert np.array_equal(np.rint(mesh.attributes["color"] * 255), colors)


def test_meshlab_texture_mapping_and_comments_survive(tmp_path):
    """A MeshLab PLY keeps its texture in a ``comment TextureFile`` line and its mapping in
    a face ``texcoord`` list: both survive (the corners split where their UVs differ), the
    texture is written beside an output elsewhere, and other comments stay."""
    folder = tmp_path / "scan"
    folder.mkdir()
    (folder / "skin.png").write_bytes(_png_1x1())  # the base install has no PIL
    header = (b"ply\nformat ascii 1.0\ncomment VCGLIB generated\ncomment TextureFile skin.png\n"
              b"obj_info scanner 7\nelement vertex 4\nproperty float x\nproperty float y\n"
              b"property float z\nelement face 2\nproperty list uchar int vertex_indices\n"
              b"property list uchar float texcoord\nend_header\n")
    body = (b"0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
            b"3 0 1 2 6 0 0 1 0 1 1\n3 0 2 3 6 0.5 0.5 1 1 0 1\n")
    (folder / "scan.ply").write_bytes(header + body)
    mesh = io.load(folder / "scan.ply").meshes[0]
    expected = [[[0, 0], [1, 0], [1, 1]], [[0.5, 0.5], [1, 1], [0, 1]]]
    assert np.array_equal(mesh.attributes["uv"][mesh.faces], expected)
    assert mesh.vertex_count == 5  # vertex 0 has two UVs
    out = tmp_path / "out" / "copy.ply"
    out.parent.mkdir()
    io.save(io.load(folder / "scan.ply"), out)
    text = out.read_bytes().split(b"end_header")[0]
    assert b"comment TextureFile skin.png" in text and b"comment VCGLIB generated" in text
    assert b"obj_info scanner 7" in text
    assert (out.parent / "skin.png").read_bytes() == (folder / "skin.png").read_bytes()
    back = io.load(out).meshes[0]
    assert np.allclose(back.attributes["uv"][back.faces], expected)


def _png_1x1() -> bytes:
    """A valid 1×1 RGB PNG, built with zlib alone."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    header = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(b"\x00\x09\x63\xc7")) + chunk(b"IEND", b""))
