"""``refine --poses animation``: a tag whose Θ is proven at every time a player draws
between keyframes (meshprep.motion), refined where the proof needs it, checked by
``meshprep check`` and sampled far more densely than the proof samples."""

from __future__ import annotations

import json

import jsonschema
import pygltflib
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main
from test_motion import dense_lowest, turning_under_a_squash
from test_poses import bent_skin_file, swinging_morph_file

import meshprep
from meshprep import export, io, pipeline
from meshprep.check import check_file


def refined(source, target, theta: float, *extra: str) -> dict:
    result = CliRunner().invoke(main, ["refine", str(source), str(target), "--theta", str(theta),
                                       "--json", *extra])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


@pytest.mark.parametrize(("make", "theta"), [
    (swinging_morph_file, 0.99), (bent_skin_file, 0.99), (turning_under_a_squash, 0.97)])
def test_the_motion_between_keyframes_meets_the_tag(tmp_path, make, theta):
    """Every time sampled 1,023 times per interval, far denser than the proof, meets the
    tag's Θ, which is at least the requested one; the tag says ``animation``, validates
    against the schema, and ``check`` finds it true."""
    source, target = make(tmp_path / "in.glb"), tmp_path / "out.glb"
    refined(source, target, theta, "--poses", "animation")
    scene = io.load(target)
    tags = scene.meshes[0].tags
    jsonschema.validate(tags, export.schema())
    assert tags["poses"]["mode"] == "animation" and tags["poses"]["samples"] > 0
    assert tags["theta"] >= theta - 2**-19
    assert dense_lowest(scene) >= tags["theta"]
    assert check_file(target)["ok"]


def test_keyframes_alone_miss_the_dip_that_animation_refines(tmp_path):
    """The swinging morph is parallel at both keyframes: ``--poses keyframes`` leaves its
    one triangle (a true tag for the keyframes, false between them), ``animation`` refines
    it until the dip between them meets Θ, at the times where its proof failed."""
    source = swinging_morph_file(tmp_path / "swing.glb")
    keyframes = refined(source, tmp_path / "k.glb", 0.99)
    animation = refined(source, tmp_path / "a.glb", 0.99, "--poses", "animation")
    assert keyframes["faces_out"] == 1 < animation["faces_out"]
    assert dense_lowest(io.load(tmp_path / "k.glb")) < 0.99 <= dense_lowest(io.load(tmp_path / "a.glb"))
    assert animation["poses"]["mode"] == "animation"


def test_check_finds_an_animation_tag_false_between_keyframes(tmp_path):
    """A tag that claims the motion for data refined at the keyframes only is false:
    ``check`` says where the proof fails, one line, exit 1."""
    source = swinging_morph_file(tmp_path / "swing.glb")
    refined(source, tmp_path / "k.glb", 0.99)
    document = pygltflib.GLTF2().load(str(tmp_path / "k.glb"))
    document.meshes[0].extras["meshprep"]["poses"]["mode"] = "animation"
    document.save(str(tmp_path / "lie.glb"))
    (entry,) = check_file(tmp_path / "lie.glb")["meshes"]
    assert entry["status"] == "false" and entry["measured"] < 0.99
    assert any("between keyframes" in problem for problem in entry["problems"])
    result = CliRunner().invoke(main, ["check", str(tmp_path / "lie.glb")])
    assert result.exit_code == 1 and "between keyframes: only cos φ ≥" in result.output


def test_normals_stored_quantized_are_proven_as_stored(tmp_path):
    """12-bit normals move each normal by up to a quantization step: the proof measures
    the dequantized normals too, so the tag holds for what a reader decodes."""
    source, target = bent_skin_file(tmp_path / "in.glb"), tmp_path / "out.glb"
    refined(source, target, 0.99, "--poses", "animation", "--normal-bits", "12")
    scene = io.load(target)
    assert scene.meshes[0].tags["poses"]["mode"] == "animation"
    assert check_file(target)["ok"]


def test_inspect_warns_only_when_the_proof_of_the_tag_fails(tmp_path):
    """The close bound ``inspect`` reports stops within 2⁻¹² of the lowest sample, which
    can sit just under a tag's Θ that a proof of Θ itself reaches: no warning for that
    tag, one for the tag refined at the keyframes only."""
    source = turning_under_a_squash(tmp_path / "turn.glb")
    refined(source, tmp_path / "a.glb", 0.99, "--poses", "animation")
    refined(source, tmp_path / "k.glb", 0.99)
    texts = {name: CliRunner().invoke(main, ["inspect", str(tmp_path / name), "--poses",
                                             "animation"]).output for name in ("a.glb", "k.glb")}
    assert "between keyframes (proven" in texts["a.glb"] and "only cos φ ≥" not in texts["a.glb"]
    if dense_lowest(io.load(tmp_path / "k.glb")) < 0.99:
        assert "only cos φ ≥" in texts["k.glb"]


def test_a_scene_without_animation_is_tagged_rest(shared_meshes, tmp_path):
    report = refined(shared_meshes / "duck.glb", tmp_path / "duck.glb", 0.9, "--poses", "animation")
    assert report["poses"]["mode"] == "rest"
    assert io.load(tmp_path / "duck.glb").meshes[0].tags["poses"]["mode"] == "rest"


def test_the_api_refines_for_the_animation(tmp_path):
    scene = io.load(swinging_morph_file(tmp_path / "swing.glb"))
    out, report = meshprep.prepare(scene, pipeline.RefineSettings(theta=0.99, poses="animation"))
    assert report["poses"]["mode"] == "animation"
    assert dense_lowest(out) >= out.meshes[0].tags["theta"] >= 0.99 - 2**-19


@pytest.mark.parametrize("command", ["refine", "simplify"])
def test_motion_it_cannot_prove_is_one_line_and_nothing_is_written(tmp_path, command):
    """A scale through 0 between keyframes (no normals there) for refine; simplify, whose
    collapses are checked at the keyframes, refuses the mode."""
    source = turning_under_a_squash(tmp_path / "in.glb", scale_to=-0.5 if command == "refine" else 0.5)
    target = tmp_path / "out.glb"
    extra = ["--max-distance", "1%"] if command == "simplify" else []
    result = CliRunner().invoke(main, [command, str(source), str(target), "--theta", "0.9",
                                       "--poses", "animation", *extra])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 1 and len(lines) == 1 and str(source) in lines[0], result.output
    assert ("through 0" if command == "refine" else "--poses keyframes") in lines[0]
    assert not target.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["in.glb"]


def test_a_proof_still_failing_after_the_last_round_is_one_line(tmp_path, monkeypatch):
    """The swinging morph needs a second refinement (with the poses where the first proof
    failed); allowed one, refine says what is proven and where, and writes nothing."""
    monkeypatch.setattr(pipeline, "MAX_PROOF_ROUNDS", 1)
    source, target = swinging_morph_file(tmp_path / "swing.glb"), tmp_path / "out.glb"
    result = CliRunner().invoke(main, ["refine", str(source), str(target), "--theta", "0.99",
                                       "--poses", "animation"])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 1 and len(lines) == 1 and str(source) in lines[0], result.output
    assert "not proven after 1 refinement(s)" in lines[0] and "animation 'swing'" in lines[0]
    assert not target.exists()
