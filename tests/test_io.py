"""Mesh I/O: round trips keep authored data, normals are repaired and reported, bad input fails clearly."""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pygltflib
import pytest
from conftest import REAL_MESHES, corner_records, hard_edged_quad_strip

from meshprep import io
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene, position_ids

ROUND_TRIP_FORMATS = [".obj", ".ply", ".glb", ".gltf"]


def _save_load(scene: Scene, path) -> Mesh:
    io.save(scene, path)
    loaded = io.load(path)
    assert len(loaded.meshes) == len(scene.meshes)
    return loaded.meshes[0]


@pytest.mark.parametrize("suffix", ROUND_TRIP_FORMATS)
def test_round_trip_keeps_split_vertices_bit_for_bit(tmp_path, suffix):
    mesh = hard_edged_quad_strip()
    back = _save_load(Scene([mesh]), tmp_path / f"strip{suffix}")
    assert back.vertex_count == mesh.vertex_count  # crease vertices stay split
    assert back.face_count == mesh.face_count
    assert np.array_equal(corner_records(back), corner_records(mesh))
    assert back.info["normals_source"] == "file"


def test_ply_keeps_vertex_order_and_extra_properties(tmp_path):
    mesh = hard_edged_quad_strip()
    mesh.attributes["quality"] = np.linspace(0, 1, mesh.vertex_count)[:, None]
    mesh.attributes["color"] = np.tile([0.25, 0.5, 1.0], (mesh.vertex_count, 1))
    back = _save_load(Scene([mesh]), tmp_path / "strip.ply")
    assert np.array_equal(back.positions, mesh.positions)
    assert np.array_equal(back.normals, mesh.normals)
    for key in ("uv", "quality", "color"):
        assert np.array_equal(back.attributes[key], mesh.attributes[key]), key


def test_float64_values_survive_where_format_allows(tmp_path):
    mesh = hard_edged_quad_strip()
    mesh.positions = mesh.positions + 1e-9  # not representable in float32
    for suffix in (".obj", ".ply"):
        back = _save_load(Scene([mesh]), tmp_path / f"fine{suffix}")
        assert np.array_equal(corner_records(back), corner_records(mesh)), suffix


#: Attributes each format can store; PLY and glTF store all of them.
OBJ_ATTRIBUTES = {"uv", "color"}


@pytest.mark.parametrize("name", REAL_MESHES)
@pytest.mark.parametrize("suffix", ROUND_TRIP_FORMATS)
def test_real_meshes_round_trip(shared_meshes, tmp_path, name, suffix):
    scene = io.load(shared_meshes / name)
    out = tmp_path / f"copy{suffix}"
    io.save(scene, out)
    loaded, again = scene.meshes[0], io.load(out).meshes[0]
    if suffix == ".obj":
        loaded = loaded.copy()
        loaded.attributes = {k: v for k, v in loaded.attributes.items() if k in OBJ_ATTRIBUTES}
    assert sorted(again.attributes) == sorted(loaded.attributes)
    if (scene.format in ("gltf", "glb")) != (suffix in (".glb", ".gltf")) and "uv" in again.attributes:
        # glTF's v runs down from the image's top, OBJ's and PLY's up from its bottom: the
        # turned v, 1 - v, is as exact as float32 holds it
        again, loaded = again.copy(), loaded.copy()
        uv, flipped = again.attributes.pop("uv"), loaded.attributes.pop("uv")
        flipped[:, 1] = 1 - flipped[:, 1]
        assert np.allclose(uv[again.faces.ravel()], flipped[loaded.faces.ravel()], rtol=0, atol=2.0**-23)
    records, expected = corner_records(again), corner_records(loaded)
    if suffix in (".glb", ".gltf"):
        # glTF stores float32: normals renormalized in float64 are rounded, and a normal at
        # the edge of the unit tolerance may be renormalized again on reload.
        expected = expected.astype(np.float32).astype(np.float64)
        assert np.allclose(records[:, 3:6], expected[:, 3:6], rtol=0, atol=2.0**-21)
        records, expected = np.delete(records, [3, 4, 5], 1), np.delete(expected, [3, 4, 5], 1)
    assert np.array_equal(records, expected)


def test_glb_edit_keeps_nodes_materials_textures_and_extras(shared_meshes, tmp_path):
    source = pygltflib.GLTF2().load(str(shared_meshes / "duck.glb"))
    source.meshes[0].extras = {"studio": {"lod": 3}}
    source.nodes[0].extras = {"note": "root"}
    source.scenes[0].extras = {"scene_tag": 1}
    tagged = tmp_path / "duck_extras.glb"
    source.save(str(tagged))
    scene = io.load(tagged)
    mesh = scene.meshes[0].copy()
    mesh.faces = mesh.faces[::-1].copy()  # a real change: the primitive is re-encoded
    out = tmp_path / "duck_edited.glb"
    io.save(scene.with_meshes([mesh]), out)
    edited = pygltflib.GLTF2().load(str(out))
    assert edited.meshes[0].extras == {"studio": {"lod": 3}}
    assert edited.nodes[0].extras == {"note": "root"}
    assert edited.scenes[0].extras == {"scene_tag": 1}
    assert [n.matrix for n in edited.nodes] == [n.matrix for n in source.nodes]
    assert [n.children for n in edited.nodes] == [n.children for n in source.nodes]
    assert len(edited.cameras) == len(source.cameras) == 1
    assert edited.materials[0].to_dict() == source.materials[0].to_dict()
    assert len(edited.images) == 1 and len(edited.textures) == 1
    image = edited.images[0]
    view = edited.bufferViews[image.bufferView]
    blob = edited.binary_blob()
    assert blob[view.byteOffset:view.byteOffset + 8] == b"\x89PNG\r\n\x1a\n"
    assert np.array_equal(io.load(out).meshes[0].faces, mesh.faces)
    assert len(edited.accessors) == len(source.accessors)  # replaced accessors pruned


def test_unchanged_glb_keeps_its_accessors(shared_meshes, tmp_path):
    scene = io.load(shared_meshes / "block-coin.glb")
    out = tmp_path / "coin.glb"
    io.save(scene, out)
    before = pygltflib.GLTF2().load(str(shared_meshes / "block-coin.glb"))
    after = pygltflib.GLTF2().load(str(out))
    assert [a.to_dict() for a in after.accessors] == [a.to_dict() for a in before.accessors]
    assert after.extensionsUsed == ["KHR_texture_transform"]
    assert after.materials[0].to_dict() == before.materials[0].to_dict()


def test_tangents_and_uvs_loaded_from_gltf(shared_meshes):
    mesh = io.load(shared_meshes / "block-coin.glb").meshes[0]
    assert mesh.attributes["tangent"].shape == (mesh.vertex_count, 4)
    assert set(np.unique(mesh.attributes["tangent"][:, 3])) <= {-1.0, 1.0}
    assert mesh.attributes["uv"].shape == (mesh.vertex_count, 2)


def test_unnormalized_normals_are_normalized_and_counted(tmp_path):
    mesh = hard_edged_quad_strip()
    mesh.normals[:3] *= 2.5
    back = _save_load(Scene([mesh]), tmp_path / "long.ply")
    assert back.info["normals_renormalized"] == 3
    assert np.allclose(np.linalg.norm(back.normals, axis=1), 1.0)
    assert np.allclose(back.normals[:3], [[0, 0, 1]] * 3)


def test_zero_and_nan_normals_are_replaced_by_face_normals(tmp_path):
    mesh = hard_edged_quad_strip()
    mesh.normals[0] = 0.0
    mesh.normals[5] = np.nan
    path = tmp_path / "broken.ply"
    io.save(Scene([mesh]), path)
    back = io.load(path).meshes[0]
    assert back.info["normals_repaired"] == 2
    # Vertex 0 is on the floor only. Vertex 5 is on the crease at (1, 1, 0): two floor
    # triangles (area 1/2 each, +z) and one wall triangle (area 1/2, -y) meet there.
    assert np.allclose(back.normals[0], [0, 0, 1])
    assert np.allclose(back.normals[5], np.array([0, -1, 2]) / np.sqrt(5))


def test_missing_normals_are_computed_and_shared_across_uv_seams(shared_meshes):
    mesh = io.load(shared_meshes / "spot.obj", normals="smooth").meshes[0]
    assert mesh.info["normals_source"] == "computed"
    ids = position_ids(mesh.positions)
    assert len(np.unique(ids)) < mesh.vertex_count  # the seams split vertices
    first = np.zeros(ids.max() + 1, dtype=int)
    first[ids[::-1]] = np.arange(mesh.vertex_count)[::-1]
    assert np.array_equal(mesh.normals, mesh.normals[first[ids]])
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    welded = io.load(shared_meshes / "spot.ply", normals="smooth").meshes[0]
    assert np.allclose(np.sort(welded.normals, axis=0), np.sort(
        mesh.normals[np.unique(ids, return_index=True)[1]], axis=0), atol=1e-4)


def test_computed_normals_are_angle_weighted(tmp_path):
    # A corner of a cube where one side is cut into two triangles and the other two are
    # single triangles: area or count weighting would tilt the normal, angle weighting
    # gives the diagonal (1, 1, 1)/sqrt(3) exactly.
    path = tmp_path / "corner.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 1 1 0\n"
                    "f 1 3 5\nf 1 5 2\nf 1 2 4\nf 1 4 3\n")
    mesh = io.load(path, normals="smooth").meshes[0]
    assert np.allclose(mesh.normals[0], -np.ones(3) / np.sqrt(3))


def test_polygons_are_triangulated_and_reported(tmp_path):
    obj = tmp_path / "poly.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\n"
                   "vn 0 0 1\nf 1//1 2//1 3//1 5//1 4//1\nf 1//1 2//1 3//1\n")
    mesh = io.load(obj).meshes[0]
    assert mesh.face_count == 4 and mesh.info["polygons_triangulated"] == 1
    assert mesh.faces.tolist()[:3] == [[0, 1, 2], [0, 2, 3], [0, 3, 4]]
    off = tmp_path / "quad.off"
    off.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n3 0 1 2\n")
    mesh = io.load(off).meshes[0]
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    assert mesh.info["polygons_triangulated"] == 1
    ply = tmp_path / "quad.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                   "end_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    mesh = io.load(ply).meshes[0]
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert mesh.info["polygons_triangulated"] == 1


def test_obj_materials_become_face_groups_and_survive(tmp_path):
    path = tmp_path / "two.obj"
    path.write_text("mtllib two.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                    "usemtl red\nf 1 2 3\nusemtl blue\nf 1 3 4\n")
    mesh = io.load(path).meshes[0]
    assert mesh.group_names == ["red", "blue"] and mesh.face_groups.tolist() == [0, 1]
    out = tmp_path / "copy.obj"
    io.save(io.load(path), out)
    text = out.read_text()
    assert "mtllib two.mtl" in text and "usemtl red" in text and "usemtl blue" in text
    assert io.load(out).meshes[0].group_names == ["red", "blue"]


def test_stl_is_welded_and_gets_computed_normals(tmp_path):
    mesh = hard_edged_quad_strip()
    path = tmp_path / "strip.stl"
    io.save(Scene([mesh]), path)
    back = io.load(path, normals="smooth").meshes[0]
    assert back.vertex_count == 6  # the crease is welded: STL has no normals to keep apart
    assert back.info["normals_source"] == "computed"
    creased = io.load(path).meshes[0]  # the default, angle:30, splits the 90° crease again
    assert creased.vertex_count == 8 and creased.info["normals_mode"] == "angle:30"


def test_save_refuses_to_overwrite_without_force(tmp_path):
    scene = Scene([hard_edged_quad_strip()])
    path = tmp_path / "out.ply"
    path.write_bytes(b"precious")
    with pytest.raises(MeshprepError, match="already exists"):
        io.save(scene, path)
    assert path.read_bytes() == b"precious"
    io.save(scene, path, force=True)
    assert io.load(path).meshes[0].face_count == 4


def test_save_never_replaces_its_input(shared_meshes, tmp_path):
    path = tmp_path / "cube.obj"
    path.write_bytes((shared_meshes / "cube.obj").read_bytes())
    scene = io.load(path)
    with pytest.raises(MeshprepError, match="input file"):
        io.save(scene, path, force=True)
    assert path.read_bytes() == (shared_meshes / "cube.obj").read_bytes()


def test_failed_save_leaves_no_partial_file(tmp_path, monkeypatch):
    path = tmp_path / "out.ply"

    def exploding_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(io.os, "replace", exploding_replace)
    with pytest.raises(MeshprepError, match="out.ply: cannot write: disk full"):
        io.save(Scene([hard_edged_quad_strip()]), path)
    assert list(tmp_path.iterdir()) == []


def test_a_failed_sync_to_disk_fails_the_save_and_leaves_nothing(tmp_path, monkeypatch):
    """An fsync error (a full disk reported only at the flush) fails the save, naming the
    target, with no file or temporary file left."""
    import errno

    synced = []

    def full_disk(fd):
        synced.append(fd)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(io.os, "fsync", full_disk)
    path = tmp_path / "out.obj"
    with pytest.raises(MeshprepError, match="out.obj: cannot write: No space left on device"):
        io.save(Scene([hard_edged_quad_strip()]), path)
    assert synced and list(tmp_path.iterdir()) == []


def test_the_folder_is_synced_after_the_renames(tmp_path, monkeypatch):
    """The files are synced before they are renamed, their folder after (else a power cut
    can leave the old file, or none, under the output's name)."""
    import stat

    order = []
    real_fsync, real_replace = io.os.fsync, io.os.replace

    def fsync(fd):
        order.append("folder" if stat.S_ISDIR(io.os.fstat(fd).st_mode) else "file")
        real_fsync(fd)

    def replace(source, target):
        order.append("rename")
        real_replace(source, target)

    monkeypatch.setattr(io.os, "fsync", fsync)
    monkeypatch.setattr(io.os, "replace", replace)
    io.save(Scene([hard_edged_quad_strip()]), tmp_path / "out.gltf")
    assert order == ["file", "file", "rename", "rename", "folder"]


def test_a_folder_that_cannot_be_synced_still_gets_its_outputs(tmp_path, monkeypatch):
    import errno
    import stat

    real_fsync = io.os.fsync

    def fsync(fd):
        if stat.S_ISDIR(io.os.fstat(fd).st_mode):
            raise OSError(errno.EINVAL, "Invalid argument")
        real_fsync(fd)

    monkeypatch.setattr(io.os, "fsync", fsync)
    io.save(Scene([hard_edged_quad_strip()]), tmp_path / "out.ply")
    assert io.load(tmp_path / "out.ply").meshes[0].face_count == hard_edged_quad_strip().face_count
    assert [p.name for p in tmp_path.iterdir()] == ["out.ply"]


def test_save_returns_the_digests_of_the_bytes_it_wrote(tmp_path):
    path = tmp_path / "out.gltf"
    written = io.save(Scene([hard_edged_quad_strip()]), path)
    assert set(written) == {path, path.with_suffix(".bin")}  # (two files, one unit)
    assert written == io.digests({p: p.read_bytes() for p in written})


def _bad_inputs(tmp_path, shared_meshes):
    glb = (shared_meshes / "boxtextured.glb").read_bytes()
    ply = (shared_meshes / "spot.ply").read_bytes()
    cases = {
        "missing.obj": (None, "no such file"),
        "empty.obj": (b"", "empty"),
        "unknown.xyz": (b"1 2 3\n", "unknown format"),
        "garbage.glb": (b"\x00\x01garbage" * 10, "not a GLB"),
        "truncated.glb": (glb[: len(glb) // 2], "glb"),
        "truncated.ply": (ply[: len(ply) // 2], "ply"),
        "nofaces.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
        "nan.obj": (b"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN"),
        "inf.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                    b"end_header\n0 0 inf\n1 0 0\n0 1 0\n3 0 1 2\n", "infinite"),
        "range.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "out of range"),
        "range.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                      b"property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                      b"end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "out of range"),
        "range.off": (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n", "out of range"),
        "short.off": (b"OFF\n3 1 0\n0 0 0\n1 0 0\n", "truncated"),
        "text.stl": (b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n", "stl"),
    }
    for name, (payload, message) in cases.items():
        if payload is not None:
            (tmp_path / name).write_bytes(payload)
        yield tmp_path / name, message


def test_bad_inputs_raise_one_line_errors_naming_the_file(tmp_path, shared_meshes):
    seen = 0
    for path, message in _bad_inputs(tmp_path, shared_meshes):
        with pytest.raises(MeshprepError) as caught:
            io.load(path)
        text = str(caught.value)
        assert str(path) in text, text
        assert message.lower() in text.lower(), text
        assert "\n" not in text
        seen += 1
    assert seen == 14


def test_directory_is_not_a_mesh(tmp_path):
    folder = tmp_path / "folder.obj"
    folder.mkdir()
    with pytest.raises(MeshprepError, match="no such file"):
        io.load(folder)


def test_glb_header_length_is_consistent(tmp_path):
    out = tmp_path / "strip.glb"
    io.save(Scene([hard_edged_quad_strip()]), out)
    data = out.read_bytes()
    magic, version, length = struct.unpack("<4sII", data[:12])
    assert (magic, version, length) == (b"glTF", 2, len(data))
    chunk_length, chunk_type = struct.unpack("<I4s", data[12:20])
    assert chunk_type == b"JSON"
    assert json.loads(data[20:20 + chunk_length])["asset"]["version"] == "2.0"


def test_outputs_get_the_usual_file_mode(tmp_path):
    path = tmp_path / "strip.ply"
    io.save(Scene([hard_edged_quad_strip()]), path)
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("suffix", [".off", ".stl"])
def test_position_only_formats_round_trip_their_geometry(shared_meshes, tmp_path, suffix):
    source = io.load(shared_meshes / "spot.ply")  # welded, no normals: all these formats hold
    out = tmp_path / f"spot{suffix}"
    io.save(source, out)
    back = io.load(out).meshes[0]
    mesh = source.meshes[0]
    assert back.face_count == mesh.face_count
    if suffix == ".off":  # text with shortest round-trip reprs: bit for bit, same order
        assert np.array_equal(back.positions, mesh.positions)
        assert np.array_equal(back.faces, mesh.faces)
    else:  # STL stores float32 facets; welding gives the same positions per corner
        assert np.array_equal(back.positions[back.faces], mesh.positions[mesh.faces])
    assert np.allclose(back.normals[back.faces], mesh.normals[mesh.faces], atol=1e-6)


def test_obj_material_library_is_written_beside_the_output(tmp_path):
    source = tmp_path / "assets" / "two.obj"
    source.parent.mkdir()
    (source.parent / "two.mtl").write_text("newmtl red\nKd 1 0 0\n")
    source.write_text("mtllib two.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n")
    out = tmp_path / "out" / "two.obj"
    out.parent.mkdir()
    io.save(io.load(source), out)
    assert "mtllib two.mtl" in out.read_text()  # self-contained: no ../assets/
    assert "newmtl red\nKd 1 0 0" in (out.parent / "two.mtl").read_text()
    same_folder = source.parent / "copy.obj"
    io.save(io.load(source), same_folder)
    assert "mtllib copy.mtl" in same_folder.read_text()
    assert (source.parent / "two.mtl").read_text() == "newmtl red\nKd 1 0 0\n"  # input kept


def test_concatenate_keeps_common_attributes_and_leaves_inputs_alone():
    a, b = hard_edged_quad_strip(), hard_edged_quad_strip()
    b.attributes["quality"] = np.ones((b.vertex_count, 1))
    b.name = "other"
    joined = io.concatenate([a, b])
    assert sorted(joined.attributes) == ["uv"]
    assert joined.face_groups.tolist() == [0] * 4 + [1] * 4
    assert joined.group_names == ["strip", "other"]
    assert np.array_equal(joined.faces[4:], b.faces + a.vertex_count)
    alone = io.concatenate([a])
    alone.group_names.append("x")
    assert a.group_names == [] and alone is not a
