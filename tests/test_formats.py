"""What each output format can carry: no false tags on OFF and STL, application-specific
attribute names in glTF (issue 9)."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
import trimesh
from click.testing import CliRunner
from meshprep_cli.commands import main
from test_export import validate_gltf

from meshprep import io
from meshprep.batch import run_batch
from meshprep.pipeline import RefineSettings, refine_file


@pytest.mark.parametrize("suffix", [".stl", ".off"])
def test_refine_refuses_outputs_that_store_no_normals(shared_meshes, tmp_path, suffix):
    out = tmp_path / f"spot{suffix}"
    result = CliRunner().invoke(main, ["refine", str(shared_meshes / "spot.obj"), str(out),
                                       "--theta", "0.875"])
    assert result.exit_code == 1
    (line,) = result.output.strip().splitlines()
    assert str(out) in line and "stores no vertex normals" in line and ".ply" in line
    assert list(tmp_path.iterdir()) == []  # neither the mesh nor a sidecar


def test_trimesh_reads_no_normals_from_noff(tmp_path):
    """Why OFF is refused rather than written as NOFF: trimesh, one of the readers that
    matter, reads a NOFF file's positions but computes its own normals."""
    path = tmp_path / "tilted.off"
    path.write_text("NOFF\n3 1 0\n0 0 0 0 0.6 0.8\n1 0 0 0 0.6 0.8\n0 1 0 0 0.6 0.8\n3 0 1 2\n")
    loaded = trimesh.load(path, process=False)
    assert not np.allclose(loaded.vertex_normals, [0.0, 0.6, 0.8])


@pytest.mark.parametrize("suffix", [".stl", ".off"])
def test_tagged_scene_is_never_written_to_stl_or_off(shared_meshes, tmp_path, suffix):
    refined = tmp_path / "spot.ply"
    refine_file(shared_meshes / "spot.obj", refined, RefineSettings(theta=0.875))
    with pytest.raises(io.MeshprepError, match="stores no vertex normals"):
        io.save(io.load(refined), tmp_path / f"spot{suffix}")


def test_batch_writes_stl_and_off_inputs_as_ply(shared_meshes, tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    spot = io.load(shared_meshes / "spot.ply")
    io.save(spot, inputs / "a.stl")
    io.save(spot, inputs / "b.off")
    manifest = run_batch([str(inputs)], tmp_path / "out", RefineSettings(theta=0.875))
    outputs = sorted(p.name for p in (tmp_path / "out").iterdir() if p.suffix != ".json")
    assert outputs == ["a.ply", "b.ply"], manifest
    for name in outputs:
        mesh = io.load(tmp_path / "out" / name).meshes[0]
        assert mesh.tags["theta"] >= 0.875
    help_text = CliRunner().invoke(main, ["batch", "--help"]).output
    assert "STL and OFF" in help_text and ".ply" in help_text


def test_custom_ply_properties_get_application_specific_gltf_names(tmp_path):
    box = trimesh.creation.box()
    confidence = np.linspace(0, 1, len(box.vertices))
    header = ["ply", "format ascii 1.0", f"element vertex {len(box.vertices)}",
              "property float x", "property float y", "property float z",
              "property float confidence", f"element face {len(box.faces)}",
              "property list uchar int vertex_indices", "end_header"]
    rows = [f"{x} {y} {z} {c}" for (x, y, z), c in zip(box.vertices, confidence)]
    rows += ["3 " + " ".join(map(str, f)) for f in box.faces]
    source = tmp_path / "box.ply"
    source.write_text("\n".join(header + rows) + "\n")
    glb = tmp_path / "box.glb"
    io.save(io.load(source), glb)
    attributes = vars(pygltflib.GLTF2().load(str(glb)).meshes[0].primitives[0].attributes)
    assert "_CONFIDENCE" in attributes and "confidence" not in attributes
    (issues,) = validate_gltf(glb)
    assert issues["numErrors"] == 0, issues["messages"]
    back = io.load(glb).meshes[0]
    loaded = io.load(source).meshes[0]  # (the cube's corners split by its crease normals)
    assert loaded.vertex_count == 24
    assert set(loaded.attributes["confidence"][:, 0]) == set(confidence.astype(np.float32))
    assert np.allclose(back.attributes["confidence"], loaded.attributes["confidence"].astype(np.float32))
    ply = tmp_path / "back.ply"
    io.save(io.load(glb), ply)
    assert b"property float confidence" in ply.read_bytes()[:400]
    report = json.loads(CliRunner().invoke(main, ["inspect", str(glb), "--json"]).output)
    assert report["normals_source"] == "file"  # the glTF carries the computed normals


def test_a_skinned_gltf_written_as_ply_is_tagged_for_its_rest_pose(tmp_path, shared_meshes):
    """A PLY keeps a skin's joints and weights as plain properties, but no reader of it
    poses them: its tag says rest (issue 22), a glTF output's says keyframes."""
    source = next((shared_meshes / "gltf-samples" / "RiggedSimple").rglob("*.glb"))
    modes = {}
    for suffix in (".ply", ".glb"):
        out = tmp_path / f"rigged{suffix}"
        result = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.875"])
        assert result.exit_code == 0, result.output
        modes[suffix] = io.load(out).meshes[0].tags["poses"]
        assert f"({modes[suffix]['mode']})" in result.output
    assert modes[".ply"]["mode"] == "rest" and modes[".ply"]["animations"] == []
    assert modes[".glb"]["mode"] == "keyframes" and modes[".glb"]["animations"]
