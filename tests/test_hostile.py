"""Hostile and unlucky input (issue 19): files the input reads are never written over,
nothing outside the input's folder tree is read, every number from a file is checked
against the bytes that exist, and every failure is one line naming the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hostile_files import TRI_BLOB, data_uri, glb_bytes, meshopt_bomb, tri_document, write_gltf
from meshprep_cli.commands import main

from meshprep import io
from meshprep.io import common


def cli(*args: str) -> tuple[int, str]:
    """``meshprep ARGS`` in this process: (exit status, stderr)."""
    getattr(common, "_INPUTS", set()).clear()  # a fresh process's state: no file loaded yet
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stderr


def one_line_naming(err: str, name: str) -> bool:
    lines = err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("meshprep: error: ") and name in lines[0]


# --- files the input reads are inputs ------------------------------------------------------

@pytest.mark.parametrize(("buffer", "command"), [
    ("o.obj.meshprep.json", ["refine", "{in}", "{dir}/o.obj", "--theta", "0.5", "--force"]),
    ("o.glb.glsl", ["refine", "{in}", "{dir}/o.glb", "--theta", "0.5", "--shader", "glsl",
                    "--force"]),
    ("o.bin", ["refine", "{in}", "{dir}/o.gltf", "--theta", "0.5", "--force"]),
    ("plot.png", ["inspect", "{in}", "--theta", "0.5", "--plot", "{dir}/plot.png", "--force"]),
    ("r.html", ["report", "{in}", "{dir}/r.html", "--theta", "0.5", "--force"]),
])
def test_a_file_the_input_reads_is_never_overwritten(tmp_path: Path, buffer: str,
                                                     command: list[str]) -> None:
    source = write_gltf(tmp_path, "in.gltf", buffer=buffer)
    args = [a.format(**{"in": source, "dir": tmp_path}) for a in command]
    code, err = cli(*args)
    assert code == 1 and one_line_naming(err, buffer), err
    assert (tmp_path / buffer).read_bytes() == TRI_BLOB
    assert io.load(source).meshes[0].face_count == 1


def test_batch_never_overwrites_a_buffer_of_its_input(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    write_gltf(tmp_path / "in", "m.gltf", buffer="out/m.gltf.glsl")
    code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "in" / "out"),
                    "--theta", "0.5", "--shader", "glsl", "--force", "--workers", "1")
    assert (tmp_path / "in" / "out" / "m.gltf.glsl").read_bytes() == TRI_BLOB
    assert code == 1 and "m.gltf.glsl" in err


def test_the_sidecar_the_input_reads_is_an_input(tmp_path: Path) -> None:
    source = tmp_path / "a.obj"
    source.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "a.obj.meshprep.json").write_text("{}")
    common._INPUTS.clear()
    io.load(source)
    assert common.is_input(tmp_path / "a.obj.meshprep.json")


def test_a_new_file_on_a_deleted_input_s_inode_is_no_input(tmp_path: Path) -> None:
    # A long-lived process (the API, a batch, a test run) loads a file that is deleted; a
    # later file may get its inode. It was refused as "an input file" (a batch's manifest,
    # seen in a full test run).
    source = tmp_path / "a.obj"
    source.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    io.load(source)
    assert common.is_input(source)
    source.unlink()
    io.write_atomic(source, b"new")  # the same path, perhaps the same inode
    assert source.read_bytes() == b"new" and not common.is_input(source)


# --- nothing outside the input's folder tree ------------------------------------------------

@pytest.mark.parametrize("where", ["../secret.bin", "{abs}", "sub/../../secret.bin"])
def test_a_buffer_outside_the_input_folder_is_refused(tmp_path: Path, where: str) -> None:
    (tmp_path / "secret.bin").write_bytes(TRI_BLOB)
    (tmp_path / "in" / "sub").mkdir(parents=True)
    uri = where.format(abs=tmp_path / "secret.bin")
    (tmp_path / "in" / "m.gltf").write_text(json.dumps(tri_document(uri)))
    code, err = cli("inspect", str(tmp_path / "in" / "m.gltf"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "outside the input's folder"), err
    code, err = cli("--allow-outside-uris", "inspect", str(tmp_path / "in" / "m.gltf"),
                    "--theta", "0.5")
    assert code == 0, err


def test_an_image_outside_the_input_folder_is_never_embedded(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    secret = tmp_path / "passwd"
    secret.write_bytes(b"root:x:0:0:root:/root:/bin/sh\n")
    document = tri_document("m.bin")
    document["images"] = [{"uri": "../passwd"}]
    source = write_gltf(tmp_path / "in", "m.gltf", document, buffer="m.bin")
    code, err = cli("refine", str(source), str(tmp_path / "o.glb"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "../passwd"), err
    assert not (tmp_path / "o.glb").exists()


def test_a_link_inside_the_tree_to_a_file_outside_is_refused(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    (tmp_path / "secret.bin").write_bytes(TRI_BLOB)
    (tmp_path / "in" / "m.bin").symlink_to(tmp_path / "secret.bin")
    (tmp_path / "in" / "m.gltf").write_text(json.dumps(tri_document("m.bin")))
    code, err = cli("inspect", str(tmp_path / "in" / "m.gltf"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "outside"), err


def test_only_the_declared_bytes_of_a_buffer_are_read(tmp_path: Path) -> None:
    source = write_gltf(tmp_path, "m.gltf", buffer="m.bin")
    with open(tmp_path / "m.bin", "r+b") as handle:  # 3 GiB, sparse: reading it all is a blow-up
        handle.truncate(3 << 30)
    assert io.load(source).document["buffers"][0] == TRI_BLOB


def test_a_fifo_as_a_buffer_is_refused_not_waited_on(tmp_path: Path) -> None:
    import os

    os.mkfifo(tmp_path / "m.bin")
    (tmp_path / "m.gltf").write_text(json.dumps(tri_document("m.bin")))
    code, err = cli("inspect", str(tmp_path / "m.gltf"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "m.bin"), err


def test_glb_fixture_reads(tmp_path: Path) -> None:
    (tmp_path / "t.glb").write_bytes(glb_bytes(tri_document(None)))
    assert io.load(tmp_path / "t.glb").meshes[0].face_count == 1


# --- every number from a glTF is checked against the bytes that exist ----------------------

def _edit(path: str, value: object):
    """A change to the one-triangle document: set the field at ``path`` (``a.0.b``)."""
    def apply(document: dict) -> dict:
        *parents, last = path.split(".")
        node = document
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        node[int(last) if isinstance(node, list) else last] = value
        return document
    return apply


def _nested(depth: int) -> dict:
    value: dict = {}
    for _ in range(depth):
        value = {"a": value}
    return value


BAD_DOCUMENTS = {  # name -> (edit, what the one line says)
    "stride_int_min": (_edit("bufferViews.0.byteStride", -2147483648), "byteStride"),
    "stride_negative": (_edit("bufferViews.0.byteStride", -12), "byteStride"),
    "stride_true": (_edit("bufferViews.0.byteStride", True), "byteStride"),
    "stride_short": (_edit("bufferViews.0.byteStride", 8), "byteStride 8 is less"),
    "view_3_bytes": (_edit("bufferViews.0.byteLength", 3), "bufferView 0"),
    "view_length_true": (_edit("bufferViews.0.byteLength", True), "byteLength"),
    "view_no_length": (lambda d: d["bufferViews"][0].pop("byteLength") and d, "byteLength"),
    "view_past_buffer": (_edit("bufferViews.1.byteOffset", 76), "runs past the end of buffer"),
    "buffer_5_bytes": (_edit("buffers.0.byteLength", 5), "runs past the end of buffer"),
    "buffer_length_true": (_edit("buffers.0.byteLength", True), "byteLength"),
    "count_huge": (_edit("accessors.0.count", 2**63), "accessor 0 needs"),
    "count_float": (_edit("accessors.0.count", 3.0), "count"),
    "offset_negative": (_edit("accessors.1.byteOffset", -36), "byteOffset"),
    "view_index_string": (_edit("accessors.0.bufferView", "0"), "bufferView"),
    "attribute_missing": (_edit("meshes.0.primitives.0.attributes.NORMAL", 7), "NORMAL"),
    "self_parent": (_edit("nodes.0.children", [0]), "parent"),
    "cycle": (lambda d: {**d, "nodes": [{"mesh": 0, "children": [1]}, {"children": [0]}]},
              "ancestor"),
    "two_parents": (lambda d: {**d, "nodes": [{"mesh": 0}, {"children": [0]}, {"children": [0]}]},
                    "parent"),
    "scale_nan": (_edit("nodes.0.scale", [float("nan"), 1, 1]), "scale"),
    "scale_zero": (_edit("nodes.0.scale", [0, 0, 0]), "singular"),  # was LinAlgError
    # beyond float32 (the normals overflowed or underflowed to zero: cos φ 0 under exit 0)
    "scale_1e200": (_edit("nodes.0.scale", [1e200, 1e200, 1e200]), "float32's range"),
    "scale_1e300_x": (_edit("nodes.0.scale", [1e300, 1, 1]), "float32's range"),
    "scale_1e-200": (_edit("nodes.0.scale", [1e-200, 1e-200, 1e-200]), "singular"),
    "matrix_short": (_edit("nodes.0.matrix", [1, 0, 0]), "matrix"),
    "extras_500_deep": (_edit("meshes.0.extras", _nested(500)), "nested deeper"),
    "mode_99": (_edit("meshes.0.primitives.0.mode", 99), "mode"),
    "skin_joint_missing": (lambda d: {**d, "skins": [{"joints": [5]}]}, "joint"),
    "not_an_object": (lambda d: [d], "not an object"),
}


@pytest.mark.parametrize("name", sorted(BAD_DOCUMENTS))
@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_a_bad_number_is_one_line_never_a_crash(tmp_path: Path, name: str, suffix: str) -> None:
    edit, message = BAD_DOCUMENTS[name]
    if suffix == ".glb":
        document = edit(tri_document(None))
        (tmp_path / "m.glb").write_bytes(glb_bytes(document))
    else:
        write_gltf(tmp_path, "m.gltf", edit(tri_document("m.bin")), buffer="m.bin")
    for command in (["inspect", str(tmp_path / f"m{suffix}")],
                    ["refine", str(tmp_path / f"m{suffix}"), str(tmp_path / "o.glb")]):
        code, err = cli(*command, "--theta", "0.5")
        assert code == 1 and one_line_naming(err, f"m{suffix}") and message in err, err
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.parametrize("chunk_length", [0xFFFFFFFF, 2**31, 7])
def test_a_glb_chunk_longer_than_the_file_is_refused(tmp_path: Path, chunk_length: int) -> None:
    data = bytearray(glb_bytes(tri_document(None)))
    data[12:16] = chunk_length.to_bytes(4, "little")
    (tmp_path / "m.glb").write_bytes(bytes(data))
    code, err = cli("inspect", str(tmp_path / "m.glb"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "m.glb"), err


# --- batch -----------------------------------------------------------------------------------

def _two_triangles(folder: Path, *names: str) -> None:
    folder.mkdir(exist_ok=True)
    for number, name in enumerate(names):
        document = tri_document(None)
        document["meshes"][0]["name"] = f"mesh {number}"
        document["buffers"][0]["uri"] = data_uri()
        (folder / name).write_text(json.dumps(document))


def test_batch_refuses_outputs_that_differ_only_in_case(tmp_path: Path) -> None:
    _two_triangles(tmp_path / "in", "m.gltf", "m.GLTF")
    code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--theta",
                    "0.5", "--force", "--workers", "1")
    assert code == 1 and one_line_naming(err, "m.bin"), err
    assert not (tmp_path / "out" / "m.bin").exists()


def test_a_fifo_among_the_batch_inputs_fails_alone(tmp_path: Path) -> None:
    import os

    _two_triangles(tmp_path / "in", "a.gltf")
    os.mkfifo(tmp_path / "in" / "b.obj")
    code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--theta",
                    "0.5", "--workers", "1")
    assert code == 1 and one_line_naming(err, "b.obj: not a regular file"), err
    assert io.load(tmp_path / "out" / "a.gltf").meshes[0].tags is not None


@pytest.mark.parametrize("manifest", ["[]", "null", "NaN", '{"files": [1]}',
                                      '{"files": [{"output": 3}]}', '{"files": {}}',
                                      '{"files": [], "earlier": null}'])
def test_a_manifest_of_the_wrong_shape_is_one_line(tmp_path: Path, manifest: str) -> None:
    _two_triangles(tmp_path / "in", "a.gltf")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "meshprep-manifest.json").write_text(manifest)
    code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--theta",
                    "0.5", "--workers", "1")
    assert code == 1 and one_line_naming(err, "unreadable manifest"), err


def test_a_second_batch_into_one_folder_at_once_is_refused(tmp_path: Path) -> None:
    import fcntl
    import os

    _two_triangles(tmp_path / "in", "a.gltf")
    (tmp_path / "out").mkdir()
    handle = os.open(tmp_path / "out", os.O_RDONLY)  # as a running batch holds it
    fcntl.flock(handle, fcntl.LOCK_EX)
    try:
        code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"),
                        "--theta", "0.5", "--workers", "1")
    finally:
        os.close(handle)
    assert code == 1 and one_line_naming(err, "another batch"), err
    assert list((tmp_path / "out").iterdir()) == []
    code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--theta",
                    "0.5", "--workers", "1")
    assert code == 0, err


# --- options: one line at once, exit 2 -------------------------------------------------------

CUBE = str(Path(__file__).resolve().parents[2] / "shared" / "meshes" / "cube.obj")


@pytest.mark.parametrize("args", [
    ["refine", CUBE, "{dir}/o.ply", "--theta", "2"],
    ["refine", CUBE, "{dir}/o.ply", "--theta", "nan"],
    ["inspect", CUBE, "--theta", "inf"],
    ["refine", CUBE, "{dir}/o.ply", "--theta", "1e999999999/2"],  # hung: an exact 10**999999999
    ["refine", CUBE, "{dir}/o.ply", "--theta", "0.9", "--degree", "0-99999999"],  # 8.6 GB
    ["batch", CUBE, "--out", "{dir}/out", "--theta", "0.9", "--scheduler", "garbage"],
    ["batch", CUBE, "--out", "{dir}/out", "--theta", "0.9", "--scheduler", "tcp://h:99999"],
    ["batch", CUBE, "--out", "{dir}/out", "--theta", "0.9", "--workers", str(10**20)],
])
def test_a_bad_option_value_is_a_usage_error_at_once(tmp_path: Path, args: list[str]) -> None:
    code, err = cli(*[a.format(dir=tmp_path) for a in args])
    assert code == 2 and one_line_naming(err, "Invalid value"), err
    assert list(tmp_path.iterdir()) == []


# --- wrong results ---------------------------------------------------------------------------

def test_a_fan_of_opposite_normals_reports_cos_phi_of_at_least_minus_one(tmp_path: Path) -> None:
    """float32 (0.6, 0.8, 0) is 1 + 4.8e-8 long: its dot with its opposite was -1.0000000477."""
    import numpy as np

    normals = np.array([[0.6, 0.8, 0], [-0.6, -0.8, 0], [0.6, 0.8, 0]], np.float32)
    blob = TRI_BLOB[:36] + normals.tobytes() + TRI_BLOB[72:]
    document = tri_document("m.bin")
    document["meshes"][0]["primitives"][0]["mode"] = 6  # TRIANGLE_FAN
    source = write_gltf(tmp_path, "m.gltf", document, buffer="m.bin", blob=blob)
    code, err = cli("inspect", str(source), "--json")
    assert code == 0, err
    from meshprep.analysis import face_cos_phi

    mesh = io.load(source).meshes[0]
    assert face_cos_phi(mesh.normals, mesh.faces)[0].min() == -1.0


PLY_INT = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
           b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
           b"0 0 0\n1 0 0\n0 1 0\n3 0 1 {index}\n")
OFF_TRI = "OFF\n{counts}\n0 0 0\n1 0 0\n0 1 0\n{face}\n"


@pytest.mark.parametrize(("name", "data", "message"), [
    ("wrap.ply", PLY_INT.replace(b"{index}", b"4294967298"), "4294967298"),  # int: wrapped to 2
    ("neg.ply", PLY_INT.replace(b"{index}", b"-4294967294"), "int32"),
    ("len.ply", PLY_INT.replace(b"{index}", b"2").replace(b"\n3 0 1", b"\n259 0 1"), "uint8"),
    ("neg.off", OFF_TRI.format(counts="-2 1 0", face="3 0 1 2").encode(), "negative"),
    ("few.off", (OFF_TRI.format(counts="3 1 0", face="3 0 1 2") + "3 0 2 1\n").encode(),
     "more data lines"),
    ("huge.off", OFF_TRI.format(counts="3 1 0", face="4000000000 0 1 2").encode(), "corners"),
    ("two.off", OFF_TRI.format(counts="3 1 0", face="2 0 1").encode(), "corners"),
])
def test_a_count_or_index_that_does_not_fit_is_refused(tmp_path: Path, name: str, data: bytes,
                                                       message: str) -> None:
    (tmp_path / name).write_bytes(data)
    code, err = cli("inspect", str(tmp_path / name))
    assert code == 1 and one_line_naming(err, name) and message in err, err


# --- file names ------------------------------------------------------------------------------

@pytest.mark.parametrize("length", [238, 245, 251])
def test_a_name_too_long_for_a_companion_is_refused_before_the_work(tmp_path: Path,
                                                                    length: int) -> None:
    source = write_gltf(tmp_path, "m.gltf", buffer="m.bin")
    target = tmp_path / ("a" * (length - 4) + ".obj")  # its sidecar adds 14 bytes
    code, err = cli("refine", str(source), str(target), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "file name too long"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.bin", "m.gltf"]


@pytest.mark.parametrize("suffix", [".obj", ".gltf", ".glb", ".ply"])
def test_an_undecodable_file_name_reads_and_writes(tmp_path: Path, suffix: str) -> None:
    import os

    folder = os.fsencode(tmp_path)
    source = os.fsdecode(folder + b"/c\xffube.obj")
    Path(source).write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")
    target = os.fsdecode(folder + b"/o\xfe" + suffix.encode())
    code, err = cli("refine", source, target, "--theta", "0.5")
    assert code == 0, err
    assert io.load(target).meshes[0].tags is not None


def test_an_input_a_manifest_records_as_an_output_is_named_not_dropped(tmp_path: Path) -> None:
    _two_triangles(tmp_path / "in", "a.gltf", "b.gltf")
    code, err = cli("batch", str(tmp_path / "in" / "a.gltf"), "--out", str(tmp_path / "in" / "o"),
                    "--theta", "0.5", "--workers", "1")
    assert code == 0, err
    (tmp_path / "in" / "o" / "a.gltf").rename(tmp_path / "in" / "again.gltf")  # its content
    code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--theta",
                    "0.5", "--workers", "1")
    assert code == 0
    assert err.strip().splitlines() == [f"meshprep: warning: {tmp_path / 'in' / 'again.gltf'}: "
                                        "left out: a manifest records it as a batch's output"]
    manifest = json.loads((tmp_path / "out" / "meshprep-manifest.json").read_text())
    assert manifest["left_out"] == [str(tmp_path / "in" / "again.gltf")]


# --- coordinates float32 cannot hold -----------------------------------------------------

def _scaled_sphere_obj(path: Path, scale: float) -> Path:
    import trimesh
    sphere = trimesh.creation.icosphere(2)
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in (sphere.vertices * scale).tolist()]
    lines += [f"f {a} {b} {c}" for a, b, c in (sphere.faces + 1).tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("scale", [1e300, 1e39, 1e-39, 1e-300])
def test_coordinates_float32_cannot_hold_are_one_line(tmp_path: Path, scale: float) -> None:
    # They were written with exit 0: infinite or all-zero float32 positions (min/max
    # "inf" in the glTF), every computed normal lost to overflow or underflow.
    source = _scaled_sphere_obj(tmp_path / "m.obj", scale)
    for command in (["inspect", str(source)], ["refine", str(source), str(tmp_path / "o.glb")]):
        code, err = cli(*command, "--theta", "0.99")
        assert code == 1 and one_line_naming(err, "m.obj") and "float32" in err, err
    assert not (tmp_path / "o.glb").exists()


def test_a_node_scale_at_either_end_of_float32s_range_keeps_the_rest_pose(tmp_path: Path) -> None:
    # a uniform scale moves no normal: the poses measured equal the rest pose's
    for scale in (1e30, 1e-30):
        document = tri_document(None)
        document["nodes"][0]["scale"] = [scale] * 3
        (tmp_path / "m.glb").write_bytes(glb_bytes(document))
        code, err = cli("refine", str(tmp_path / "m.glb"), str(tmp_path / "o.glb"), "--theta",
                        "0.9", "--force")
        assert code == 0, err
        assert io.load(tmp_path / "o.glb").meshes[0].tags["theta"] >= 0.9


def test_refinement_is_the_same_at_both_ends_of_float32s_range(tmp_path: Path) -> None:
    faces = {}
    for scale in (1e-37, 1.0, 3e38):
        source = _scaled_sphere_obj(tmp_path / f"m{scale}.obj", scale)
        out = tmp_path / f"o{scale}.glb"
        code, err = cli("refine", str(source), str(out), "--theta", "0.999", "--normals", "smooth")
        assert code == 0, err
        scene = io.load(out)
        assert np.isfinite(scene.meshes[0].positions).all()
        faces[scale] = scene.meshes[0].face_count
    assert len(set(faces.values())) == 1 and faces[1.0] > 320, faces


# --- memory --------------------------------------------------------------------------------

def test_compressed_data_that_decodes_past_memory_is_refused_before_decoding(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A 376 KB meshopt file declares 24 MB of positions: with less memory left than the
    decoding needs it is one line, before any allocation (a 28 MB file of 1.8 GB
    decoded, under a 3 GB address-space limit, read 'not a readable GLB file ()')."""
    from meshprep.refine import limits

    path = tmp_path / "bomb.glb"
    path.write_bytes(meshopt_bomb(2_000_000))
    assert path.stat().st_size < 24_000_000 / 50
    assert cli("inspect", str(path))[0] == 0  # with the memory it needs, it reads
    monkeypatch.setattr(limits, "available_memory", lambda *args: 50_000_000)
    status, err = cli("inspect", str(path))
    assert status == 1 and one_line_naming(err, str(path))
    assert "decodes to 24,000,012 bytes" in err


@pytest.mark.parametrize("command", [["inspect"], ["refine", "{dir}/out.glb", "--theta", "0.9"]])
def test_running_out_of_memory_is_one_line_not_a_malformed_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command: list[str]) -> None:
    """An allocation refused while reading (a MemoryError) said 'not a readable GLB file
    ()', as if the file were broken; elsewhere it was an 'internal error'."""
    from meshprep.io import gltf

    path = tmp_path / "tri.glb"
    path.write_bytes(glb_bytes(tri_document()))

    def refused(*args: object) -> None:
        raise MemoryError

    monkeypatch.setattr(gltf, "read", refused)
    status, err = cli(command[0], str(path), *(a.format(dir=tmp_path) for a in command[1:]))
    assert status == 1 and one_line_naming(err, str(path))
    assert "ran out of memory" in err and "GiB available" in err
    assert not (tmp_path / "out.glb").exists()


def test_a_batch_job_out_of_memory_fails_alone_with_its_line(tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    from meshprep.batch import run_job
    from meshprep.io import gltf
    from meshprep.pipeline import RefineSettings

    path = tmp_path / "tri.glb"
    path.write_bytes(glb_bytes(tri_document()))

    def refused(*args: object) -> None:
        raise MemoryError

    monkeypatch.setattr(gltf, "read", refused)
    result = run_job(str(path), str(tmp_path / "out.glb"), RefineSettings(theta=0.9), force=False)
    assert result["status"] == "failed" and result["error"].startswith(f"{path}: ran out of memory")
