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


def _face_data_ply(fmt: str = "ascii") -> bytes:
    """A quad and a triangle with face colours (RGBA), a per-face ``quality`` and a
    two-item ``flags`` list, as MeshLab and scanners write them."""
    header = (f"ply\nformat {fmt} 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
              "property float z\nelement face 2\nproperty list uchar int vertex_indices\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
              "property float quality\nproperty list uchar short flags\nend_header\n").encode()
    vertices = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0)]
    records = [([0, 1, 2, 3], (255, 0, 0, 128), 0.5, (7, -8)), ([1, 4, 2], (0, 255, 0, 255), 1.5, (9, 9))]
    if fmt == "ascii":
        body = "".join(f"{x} {y} {z}\n" for x, y, z in vertices)
        body += "".join(f"{len(v)} {' '.join(map(str, v))} {' '.join(map(str, c))} {q} 2 {f[0]} {f[1]}\n"
                        for v, c, q, f in records)
        return header + body.encode()
    body = b"".join(struct.pack("<3f", *v) for v in vertices)
    body += b"".join(struct.pack(f"<B{len(v)}i4BfB2h", len(v), *v, *c, q, 2, *f)
                     for v, c, q, f in records)
    return header + body


def _face_records(path) -> list[tuple]:
    """Every face's (red, green, blue, alpha, quality, flags) as read back from ``path``."""
    mesh = io.load(path).meshes[0]
    table = {name: values[mesh.face_groups] for name, _, _, values in mesh.info["ply_face_properties"]}
    return [(*(int(table[c][f]) for c in ("red", "green", "blue", "alpha")),
             float(table["quality"][f]), tuple(int(i) for i in table["flags"][f]))
            for f in range(mesh.face_count)]


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_face_colours_and_properties_survive_ply_to_ply(tmp_path, fmt):
    (tmp_path / "m.ply").write_bytes(_face_data_ply(fmt))
    expected = [(255, 0, 0, 128, 0.5, (7, -8))] * 2 + [(0, 255, 0, 255, 1.5, (9, 9))]
    assert _face_records(tmp_path / "m.ply") == expected  # the quad's two triangles: its data
    out = tmp_path / "out.ply"
    io.save(io.load(tmp_path / "m.ply"), out)
    header = out.read_bytes().split(b"end_header")[0]
    for line in (b"property uchar red", b"property uchar alpha", b"property float quality",
                 b"property list uchar short flags"):
        assert line in header
    assert _face_records(out) == expected


def test_refined_faces_inherit_their_parents_face_properties(tmp_path):
    """Faces made by refinement carry the record of the face they came from."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=1)
    faces = sphere.faces
    red = (np.arange(len(faces)) % 3 == 0).astype(int) * 255  # every third face red
    header = ("ply\nformat ascii 1.0\n"
              f"element vertex {len(sphere.vertices)}\nproperty double x\nproperty double y\n"
              f"property double z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\n"
              "property uchar red\nproperty int label\nend_header\n")
    body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in sphere.vertices.tolist())
    body += "".join(f"3 {a} {b} {c} {r} {i}\n" for (a, b, c), r, i in zip(faces, red, range(len(faces))))
    source = tmp_path / "sphere.ply"
    source.write_text(header + body)
    from meshprep.pipeline import RefineSettings, refine_file

    out = tmp_path / "refined.ply"
    refine_file(source, out, RefineSettings(theta=0.99, normals="smooth"))
    mesh = io.load(out).meshes[0]
    assert mesh.face_count > len(faces)
    table = {name: values[mesh.face_groups] for name, _, _, values in mesh.info["ply_face_properties"]}
    label = table["label"].astype(np.int64)
    assert sorted(set(label.tolist())) == list(range(len(faces)))  # every input face's label
    assert np.array_equal(table["red"], red[label])  # and each its parent's colour
    # each new face lies inside its parent: its centroid's nearest input face is the parent
    centroids = mesh.positions[mesh.faces].mean(axis=1)
    parent_centroids = sphere.vertices[faces].mean(axis=1)
    nearest = np.argmax(centroids @ parent_centroids.T
                        / np.linalg.norm(parent_centroids, axis=1), axis=1)
    assert (nearest == label).mean() > 0.9


def test_face_colours_become_vertex_colours_in_gltf(tmp_path):
    """glTF has no face data: the vertices are split so that each face's colour is its
    corners' COLOR_0 (and other properties ``_NAME`` attributes); the output is valid."""
    from test_export import validate_gltf

    (tmp_path / "m.ply").write_bytes(_face_data_ply("binary_little_endian"))
    source = io.load(tmp_path / "m.ply").meshes[0]
    out = tmp_path / "out.glb"
    io.save(io.load(tmp_path / "m.ply"), out)
    mesh = io.load(out).meshes[0]
    color = mesh.attributes["color"][mesh.faces]  # (F, 3 corners, 4)
    assert np.allclose(color, [[[1, 0, 0, 128 / 255]] * 3] * 2 + [[[0, 1, 0, 1]] * 3], atol=1e-6)
    assert np.allclose(mesh.attributes["quality"][mesh.faces][..., 0], [[0.5] * 3] * 2 + [[1.5] * 3])
    assert np.array_equal(mesh.positions[mesh.faces], source.positions[source.faces])
    assert mesh.vertex_count == 7  # vertices 1 and 2 split: the two faces' colours differ there
    (issues,) = validate_gltf(out)
    assert issues["numErrors"] == 0, issues["messages"]


def test_texture_file_becomes_a_gltf_material(tmp_path):
    """A MeshLab PLY's ``comment TextureFile`` becomes the glTF material's
    baseColorTexture: embedded in a GLB, copied beside a ``.gltf``; ``texnumber`` picks
    each face's texture where there are several."""
    import json

    from test_export import validate_gltf

    folder = tmp_path / "scan"
    folder.mkdir()
    (folder / "skin.png").write_bytes(_png_1x1())
    (folder / "eyes.png").write_bytes(_png_1x1() + b"\0")  # another file (trailing byte)
    header = (b"ply\nformat ascii 1.0\ncomment TextureFile skin.png\ncomment TextureFile eyes.png\n"
              b"element vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
              b"element face 2\nproperty list uchar int vertex_indices\n"
              b"property list uchar float texcoord\nproperty int texnumber\nend_header\n")
    body = (b"0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
            b"3 0 1 2 6 0 0 1 0 1 1 0\n3 0 2 3 6 0 0 1 1 0 1 1\n")
    (folder / "scan.ply").write_bytes(header + body)
    glb, gltf = tmp_path / "out.glb", tmp_path / "out" / "out.gltf"
    gltf.parent.mkdir()
    io.save(io.load(folder / "scan.ply"), glb)
    io.save(io.load(folder / "scan.ply"), gltf)
    document = json.loads(gltf.read_text())
    primitives = document["meshes"][0]["primitives"]
    assert len(primitives) == 2
    images = [document["images"][document["textures"][
        document["materials"][p["material"]]["pbrMetallicRoughness"]["baseColorTexture"]["index"]]
        ["source"]]["uri"] for p in primitives]
    assert images == ["skin.png", "eyes.png"]
    for name in images:  # beside the output, not referring back into the input's folder
        assert (gltf.parent / name).read_bytes() == (folder / name).read_bytes()
    data = glb.read_bytes()
    (length,) = struct.unpack_from("<I", data, 12)
    embedded = json.loads(data[20:20 + length])
    assert [i.get("uri") for i in embedded["images"]] == [None, None]  # in the GLB's buffer
    assert all(i["mimeType"] == "image/png" and "bufferView" in i for i in embedded["images"])
    for issues in validate_gltf(glb, gltf):
        assert issues["numErrors"] == 0, issues["messages"]


def test_face_colours_and_texture_file_reach_an_obj(tmp_path):
    """OBJ has no face data either: face colours become `v x y z r g b` colours (vertices
    split), a TextureFile texture an `OUT.mtl` material with `map_Kd`, copied beside."""
    (tmp_path / "m.ply").write_bytes(_face_data_ply())
    out = tmp_path / "out" / "c.obj"
    out.parent.mkdir()
    io.save(io.load(tmp_path / "m.ply"), out)
    mesh = io.load(out).meshes[0]
    assert np.allclose(mesh.attributes["color"][mesh.faces],
                       [[[1, 0, 0]] * 3] * 2 + [[[0, 1, 0]] * 3])
    folder = tmp_path / "scan"
    folder.mkdir()
    (folder / "skin.png").write_bytes(_png_1x1())
    (folder / "scan.ply").write_bytes(
        b"ply\nformat ascii 1.0\ncomment TextureFile skin.png\nelement vertex 3\n"
        b"property float x\nproperty float y\nproperty float z\nelement face 1\n"
        b"property list uchar int vertex_indices\nproperty list uchar float texcoord\n"
        b"end_header\n0 0 0\n1 0 0\n1 1 0\n3 0 1 2 6 0 0 1 0 1 1\n")
    out = tmp_path / "out" / "scan.obj"
    io.save(io.load(folder / "scan.ply"), out)
    assert "usemtl skin.png" in out.read_text() and "mtllib scan.mtl" in out.read_text()
    assert "map_Kd skin.png" in (out.parent / "scan.mtl").read_text()
    assert (out.parent / "skin.png").read_bytes() == (folder / "skin.png").read_bytes()


def test_texture_file_without_texture_coordinates_gives_no_material(tmp_path):
    """A TextureFile no corner maps (no ``texcoord``) stays a comment: a glTF material
    with a texture on a primitive without TEXCOORD_0 would be invalid."""
    from test_export import validate_gltf

    (tmp_path / "skin.png").write_bytes(_png_1x1())
    (tmp_path / "m.ply").write_bytes(
        b"ply\nformat ascii 1.0\ncomment TextureFile skin.png\nelement vertex 3\n"
        b"property float x\nproperty float y\nproperty float z\nelement face 1\n"
        b"property list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n3 0 1 2\n")
    out = tmp_path / "out.glb"
    io.save(io.load(tmp_path / "m.ply"), out)
    (issues,) = validate_gltf(out)
    assert issues["numErrors"] == 0, issues["messages"]
    assert b"baseColorTexture" not in out.read_bytes()


def test_a_face_property_named_like_vertex_data_keeps_both(tmp_path):
    """A face ``quality`` beside a vertex ``quality`` (and one named ``normals``) becomes
    ``face_quality`` in a glTF: neither replaces the vertex data."""
    (tmp_path / "m.ply").write_bytes(
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        b"property float z\nproperty float quality\nelement face 1\n"
        b"property list uchar int vertex_indices\nproperty float quality\nproperty float normals\n"
        b"end_header\n0 0 0 1\n1 0 0 2\n1 1 0 3\n3 0 1 2 0.25 7\n")
    out = tmp_path / "out.glb"
    io.save(io.load(tmp_path / "m.ply"), out)
    mesh = io.load(out).meshes[0]
    assert mesh.attributes["quality"].ravel().tolist() == [1, 2, 3]
    assert mesh.attributes["face_quality"].ravel().tolist() == [0.25] * 3
    assert mesh.attributes["face_normals"].ravel().tolist() == [7] * 3
    assert np.allclose(mesh.normals, [0, 0, 1])


def test_each_column_gets_its_own_type_and_the_record_layout_of_the_header(tmp_path):
    """Columns of one array are filled together where they share a type: a position whose
    x and z are float32 values but y is not, normals as float32, a float64 UV, uchar
    colours and a two-column attribute come back bit for bit, each property typed as its
    own column needs, and the bytes are where the header says (read back by numpy)."""
    from meshprep.mesh import Mesh, Scene

    positions = np.array(VERTICES[:4], float) + [0.5, 1e-9, 0.25]  # y: no float32 value
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    attributes = {"uv": np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8]]),
                  "color": np.array([[255, 0, 7, 255], [1, 128, 254, 0], [0, 0, 0, 9],
                                     [9, 9, 9, 9]]) / 255,
                  "weight": np.array([[0.5, 2.0], [0.25, 1.0], [1.5, 3.0], [0.75, 4.0]])}
    mesh = Mesh(positions, np.array([[0, 1, 2], [2, 1, 3]]), normals, attributes)
    out = tmp_path / "out.ply"
    io.save(Scene([mesh]), out)
    data = out.read_bytes()
    head, body = data.split(b"end_header\n")
    types = dict(line.split()[:0:-1] for line in head.decode().splitlines()
                 if line.startswith("property ") and " list " not in line)
    assert types == {"x": "float", "y": "double", "z": "float", "nx": "float", "ny": "float",
                     "nz": "float", "s": "double", "t": "double", "red": "uchar",
                     "green": "uchar", "blue": "uchar", "alpha": "uchar",
                     "weight_0": "float", "weight_1": "float"}
    codes = {"float": "<f4", "double": "<f8", "uchar": "u1"}
    records = np.frombuffer(body, np.dtype([(n, codes[t]) for n, t in types.items()]), 4)
    assert np.array_equal(records["y"], positions[:, 1])
    assert np.array_equal(records["weight_1"], attributes["weight"][:, 1])
    back = io.load(out).meshes[0]
    assert np.array_equal(back.positions, positions) and np.array_equal(back.normals, normals)
    for key, values in attributes.items():
        assert np.array_equal(back.attributes[key], values), key
