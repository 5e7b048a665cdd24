"""Tags: written on every format, read back, schema-valid, validator-clean, extras kept."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import jsonschema
import numpy as np
import pygltflib
import pytest

from meshprep import approx, export, io
from meshprep.analysis import face_cos_phi
from meshprep.pipeline import RefineSettings, refine_file

JS_TOOLS = Path(__file__).parent / "js"
GLTF_MESHES = ["duck.glb", "boxtextured.glb", "block-coin.glb"]


def validate_gltf(*paths: Path) -> list[dict]:
    """The Khronos glTF-Validator's issues for each file (run under Node)."""
    node = shutil.which("node")
    assert node, "node is required (the glTF-Validator runs under Node.js)"
    assert (JS_TOOLS / "node_modules" / "gltf-validator").is_dir(), \
        "run `npm ci --prefix tests/js` first (.ci/run does)"
    result = subprocess.run([node, str(JS_TOOLS / "validate.mjs"), *map(str, paths)],
                            capture_output=True, text=True, check=True, timeout=120)
    return [report["issues"] for report in json.loads(result.stdout)]


def error_codes(issues: dict) -> set[str]:
    return {m["code"] for m in issues["messages"] if m["severity"] == 0}


@pytest.mark.parametrize("suffix", [".glb", ".gltf", ".ply", ".obj"])
def test_tags_are_written_read_back_and_match_the_schema(shared_meshes, tmp_path, suffix):
    out = tmp_path / f"spot{suffix}"
    report = refine_file(shared_meshes / "spot.obj", out, RefineSettings(theta=0.9, degrees=(1, 2)))
    tags = io.load(out).meshes[0].tags
    assert tags is not None
    jsonschema.validate(tags, export.schema())
    assert tags["theta_requested"] == 0.9 and tags["theta"] >= 0.9
    assert [a["degree"] for a in tags["approximations"]] == [1, 2]
    for entry in tags["approximations"]:
        assert all(float(np.float32(c)) == c for c in entry["coefficients"])
        expected = approx.fit(tags["theta"], entry["degree"], "minimax", "triangle")
        assert entry["coefficients"] == list(expected.coefficients_f32)
        assert entry["max_rel_error_f32"] == expected.max_rel_error_f32
    assert report["faces_out"] == io.load(out).meshes[0].face_count
    if suffix == ".obj":
        assert json.loads(io.sidecar_path(out).read_text()) == tags


def test_tag_theta_is_the_level_the_stored_mesh_meets(shared_meshes, tmp_path):
    out = tmp_path / "duck.glb"
    refine_file(shared_meshes / "duck.glb", out, RefineSettings(theta=0.875))
    mesh = io.load(out).meshes[0]
    assert mesh.tags["theta"] <= face_cos_phi(mesh.normals, mesh.faces)[0].min()
    assert mesh.tags["theta"] >= 0.875


def test_already_fine_mesh_gets_tighter_coefficients(shared_meshes, tmp_path):
    out = tmp_path / "cube.ply"
    refine_file(shared_meshes / "cube.obj", out, RefineSettings(theta=0.5, degrees=(1,)))
    tags = io.load(out).meshes[0].tags
    assert tags["theta"] == 1.0 and tags["theta_requested"] == 0.5  # flat sides: cos φ = 1
    assert tags["approximations"][0]["max_rel_error"] < approx.fit(0.5, 1).max_rel_error


def test_auto_degree_is_the_lowest_meeting_the_budget(shared_meshes, tmp_path):
    out = tmp_path / "spot.glb"
    report = refine_file(shared_meshes / "spot.obj", out,
                         RefineSettings(theta=0.75, max_error=0.5 / 255))
    tags = io.load(out).meshes[0].tags
    degree = tags["recommended_degree"]
    assert report["degree"] == degree and report["max_rel_error_f32"] <= 0.5 / 255
    assert approx.fit(tags["theta"], degree).max_rel_error_f32 <= 0.5 / 255
    assert approx.fit(tags["theta"], degree - 1).max_rel_error_f32 > 0.5 / 255


def test_shader_snippet_is_written_next_to_the_output(shared_meshes, tmp_path):
    out = tmp_path / "spot.glb"
    report = refine_file(shared_meshes / "spot.obj", out,
                         RefineSettings(theta=0.875, shader="glsl", degrees="auto"))
    snippet = Path(report["shader"]).read_text()
    assert Path(report["shader"]).name == "spot.glb.glsl" and "fastNormalize" in snippet


@pytest.mark.parametrize("name", GLTF_MESHES)
def test_gltf_outputs_pass_the_khronos_validator(shared_meshes, tmp_path, name):
    out_glb, out_gltf = tmp_path / name, tmp_path / (Path(name).stem + ".gltf")
    for out in (out_glb, out_gltf):
        refine_file(shared_meshes / name, out, RefineSettings(theta=0.9375))
    source, *outputs = validate_gltf(shared_meshes / name, out_glb, out_gltf)
    for issues in outputs:
        # block-coin.glb refers to a texture file its source does not ship (IO_ERROR in the
        # input too); nothing else may fail.
        assert error_codes(issues) <= error_codes(source) <= {"IO_ERROR"}, issues["messages"]
        assert issues["numErrors"] <= source["numErrors"]


def test_refined_gltf_keeps_materials_textures_nodes_and_extras(shared_meshes, tmp_path):
    source = pygltflib.GLTF2().load(str(shared_meshes / "duck.glb"))
    source.meshes[0].extras = {"lod": 3}
    source.nodes[0].extras = {"note": "root"}
    tagged_input = tmp_path / "duck_in.glb"
    source.save(str(tagged_input))
    out = tmp_path / "duck_out.glb"
    refine_file(tagged_input, out, RefineSettings(theta=0.9375))
    result = pygltflib.GLTF2().load(str(out))
    assert result.meshes[0].extras["lod"] == 3 and "meshprep" in result.meshes[0].extras
    assert result.nodes[0].extras == {"note": "root"}
    assert [n.matrix for n in result.nodes] == [n.matrix for n in source.nodes]
    assert [m.to_dict() for m in result.materials] == [m.to_dict() for m in source.materials]
    assert [t.to_dict() for t in result.textures] == [t.to_dict() for t in source.textures]
    assert len(result.images) == 1
    assert io.load(out).meshes[0].face_count > source.accessors[
        source.meshes[0].primitives[0].indices].count // 3


def test_force_and_atomic_writes(shared_meshes, tmp_path, monkeypatch):
    out = tmp_path / "spot.ply"
    out.write_bytes(b"keep me")
    settings = RefineSettings(theta=0.875)
    with pytest.raises(io.MeshprepError, match="already exists"):
        refine_file(shared_meshes / "spot.obj", out, settings)
    assert out.read_bytes() == b"keep me"

    def interrupted(src, dst):  # the rename never happens: as if killed mid-write
        raise KeyboardInterrupt

    monkeypatch.setattr(io.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        refine_file(shared_meshes / "spot.obj", out, settings, force=True)
    assert out.read_bytes() == b"keep me" and sorted(p.name for p in tmp_path.iterdir()) == ["spot.ply"]
    monkeypatch.undo()
    refine_file(shared_meshes / "spot.obj", out, settings, force=True)
    assert io.load(out).meshes[0].tags["theta"] >= 0.875


def test_auto_refuses_a_budget_no_degree_meets(shared_meshes, tmp_path):
    with pytest.raises(io.MeshprepError, match="no polynomial"):
        refine_file(shared_meshes / "cube.obj", tmp_path / "x.ply",
                    RefineSettings(theta=0.0, max_error=1e-9))
    assert not (tmp_path / "x.ply").exists()


@pytest.mark.parametrize("suffix", [".glb", ".ply", ".obj"])
def test_inspect_shows_the_tags(shared_meshes, tmp_path, suffix):
    from click.testing import CliRunner
    from meshprep_cli.commands import main

    out = tmp_path / f"spot{suffix}"
    refine_file(shared_meshes / "spot.obj", out, RefineSettings(theta=0.9, degrees=(2,)))
    tags = io.load(out).meshes[0].tags
    report = json.loads(CliRunner().invoke(main, ["inspect", str(out), "--json"]).output)
    assert report["meshes"][0]["tags"] == tags
    text = CliRunner().invoke(main, ["inspect", str(out)]).output
    assert "meshprep tag v1" in text and "degree 2 (minimax)" in text


def test_external_textures_stay_found_or_are_embedded(shared_meshes, tmp_path):
    # block-coin.glb refers to Textures/colormap.png, which its source does not ship:
    # give it one, then write the refined outputs into a different folder. A .gltf
    # output gets its own copy beside it (self-contained: no path back into the input's
    # folder); a .glb output embeds it.
    source_dir = tmp_path / "assets"
    (source_dir / "Textures").mkdir(parents=True)
    shutil.copy(shared_meshes / "block-coin.glb", source_dir / "coin.glb")
    png = (shared_meshes / "boxtextured.glb").read_bytes()
    png = png[png.index(b"\x89PNG"):]  # any valid PNG will do
    png = png[:png.index(b"IEND") + 8]
    (source_dir / "Textures" / "colormap.png").write_bytes(png)
    out_dir = tmp_path / "out" / "deeper"
    out_dir.mkdir(parents=True)
    out_gltf, out_glb = out_dir / "coin.gltf", out_dir / "coin.glb"
    for out in (out_gltf, out_glb):
        refine_file(source_dir / "coin.glb", out, RefineSettings(theta=0.9375))
    uri = pygltflib.GLTF2().load(str(out_gltf)).images[0].uri
    assert ".." not in uri and not uri.startswith("/")
    assert (out_dir / uri).read_bytes() == png
    embedded = pygltflib.GLTF2().load(str(out_glb))
    image = embedded.images[0]
    view = embedded.bufferViews[image.bufferView]
    assert image.uri is None and image.mimeType == "image/png"
    assert embedded.binary_blob()[view.byteOffset:view.byteOffset + view.byteLength] == png
    for issues in validate_gltf(out_gltf, out_glb):
        assert issues["numErrors"] == 0, issues["messages"]


def test_primitives_of_one_gltf_mesh_are_refined_together(tmp_path):
    """A hard edge where two primitives meet: smooth normals above, flat below.

    The upper side's edges along the equator fail Θ and the lower side's pass; refined
    apart, only the upper side would split them and leave T-junctions. Together, both
    sides split alike and the closed surface stays closed.
    """
    import trimesh

    from meshprep.mesh import Mesh, Scene, position_ids

    sphere = trimesh.creation.icosphere(subdivisions=2)
    positions, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    upper = positions[faces].mean(axis=1)[:, 2] > 0
    # Give every face its own three vertices so each side has its own normals.
    corners = positions[faces].reshape(-1, 3)
    normals = corners / np.linalg.norm(corners, axis=1, keepdims=True)
    normals[np.repeat(~upper, 3)] = (0.0, 0.0, -1.0)
    mesh = Mesh(positions=corners, faces=np.arange(len(corners)).reshape(-1, 3),
                normals=normals, face_groups=(~upper).astype(int), group_names=["top", "base"],
                name="ball")
    two_primitives = tmp_path / "ball.glb"
    io.save(Scene([mesh]), two_primitives)
    assert len(io.load(two_primitives).meshes) == 2
    out = tmp_path / "ball_refined.glb"
    report = refine_file(two_primitives, out, RefineSettings(theta=0.99))
    parts = io.load(out).meshes
    assert report["faces_out"] == sum(p.face_count for p in parts) > mesh.face_count
    merged = np.concatenate([p.positions for p in parts])
    offsets = np.cumsum([0] + [p.vertex_count for p in parts[:-1]])
    ids = position_ids(merged)
    welded = trimesh.Trimesh(np.zeros((ids.max() + 1, 3)),
                             ids[np.concatenate([p.faces + o for p, o in zip(parts, offsets)])],
                             process=False)
    assert welded.is_watertight
    for part in parts:
        assert face_cos_phi(part.normals, part.faces)[0].min() >= 0.99
