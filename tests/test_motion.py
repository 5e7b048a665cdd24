"""The proven bound between keyframes (meshprep.motion, ``inspect --poses animation``):
never above cos φ at any time a player can draw (sampled far more densely than the bound
samples), close to it, and refused in one line for motion it does not bound."""

from __future__ import annotations

import json
import math

import numpy as np
import pygltflib
import pytest
import trimesh
from click.testing import CliRunner
from meshprep_cli.commands import main
from scipy.spatial.transform import Rotation
from test_poses import Builder, bent_morph_file, bent_skin_file, swinging_morph_file

from meshprep import io, motion, poses
from meshprep.errors import MeshprepError

SAMPLES = {"rigged": "gltf-samples/RiggedSimple/glTF-Binary/RiggedSimple.glb",
           "morph sphere": "gltf-samples/AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb"}


def turning_under_a_squash(path, interpolation: str = "LINEAR", scale_to: float | None = None):
    """A smooth sphere on a child node turning 0 → 120° round x in 1 s (two keyframes)
    under a parent squashed to (1, 1, 0.3): the squash turns the sphere's normals
    unevenly as it rotates, most in the middle of the turn. ``scale_to``: instead, the
    child's z scale goes 1 → ``scale_to`` (LINEAR) and nothing turns."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    builder = Builder()
    primitive = pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=builder.accessor(sphere.vertices),
                                        NORMAL=builder.accessor(sphere.vertex_normals)),
        indices=builder.accessor(sphere.faces.reshape(-1), pygltflib.UNSIGNED_SHORT))
    document = builder.document
    document.meshes = [pygltflib.Mesh(name="ball", primitives=[primitive])]
    document.nodes = [pygltflib.Node(name="squash", scale=[1.0, 1.0, 0.3], children=[1]),
                      pygltflib.Node(name="ball", mesh=0)]
    times = builder.accessor(np.array([0.0, 1.0]), kind="SCALAR")
    if scale_to is None:
        values = Rotation.from_rotvec([[0, 0, 0], [math.radians(120), 0, 0]]).as_quat()
        path_name = "rotation"
    else:
        values, path_name = np.array([[1.0, 1, 1], [1, 1, scale_to]]), "scale"
    document.animations = [pygltflib.Animation(
        name="turn", samplers=[pygltflib.AnimationSampler(
            input=times, output=builder.accessor(values, kind="VEC4" if scale_to is None else "VEC3"),
            interpolation=interpolation)],
        channels=[pygltflib.AnimationChannel(
            sampler=0, target=pygltflib.AnimationChannelTarget(node=1, path=path_name))])]
    document.scenes, document.scene = [pygltflib.Scene(nodes=[0])], 0
    return builder.save(path)


def dense_lowest(scene, between: int = 1023) -> float:
    """The lowest cos φ at the keyframes and ``between`` times inside every interval."""
    (found,) = [w["cos_phi"] for w in poses.scene_summary(scene, "keyframes", between)[0][:1]]
    return found


@pytest.mark.parametrize("name", ["swing", "skin", "morph", "turn", "turn step", "scale",
                                  "flatten", "rigged", "morph sphere"])
def test_the_bound_is_never_above_the_motion_and_close_to_it(shared_meshes, tmp_path, name):
    """Close: within 2⁻¹¹ (the refinement stops at 2⁻¹² below the lowest it samples), 2⁻¹⁰
    for the flattening to 6 % of the height in 1 s (the halvings reach their limit)."""
    if name in SAMPLES:
        path = shared_meshes / SAMPLES[name]
    else:
        path = {"swing": lambda p: swinging_morph_file(p), "skin": lambda p: bent_skin_file(p),
                "morph": lambda p: bent_morph_file(p),
                "turn": lambda p: turning_under_a_squash(p),
                "turn step": lambda p: turning_under_a_squash(p, "STEP"),
                "scale": lambda p: turning_under_a_squash(p, scale_to=0.5),
                "flatten": lambda p: turning_under_a_squash(p, scale_to=0.2)}[name](tmp_path / "in.glb")
    scene = io.load(path)
    (bound,) = motion.between_bounds(scene)[:1]
    truth = dense_lowest(scene)
    assert bound is not None and bound["samples"] > 0
    assert bound["cos_phi"] <= truth
    assert bound["cos_phi"] >= truth - (2**-10 if name == "flatten" else 2**-11), (bound, truth)


def test_a_dip_between_keyframes_is_below_the_bound_s_keyframes(tmp_path):
    """What the bound is for: the swinging morph is parallel at both keyframes (cos φ 1)
    and dips between them; the bound is below the dip, the keyframes are not."""
    scene = io.load(swinging_morph_file(tmp_path / "swing.glb"))
    keyframes = poses.scene_summary(scene, "keyframes")[0][0]["cos_phi"]
    (bound,) = motion.between_bounds(scene)
    assert keyframes == pytest.approx(1.0) and bound["cos_phi"] <= dense_lowest(scene) < 0.95
    assert 0 < bound["time"] < 1


def test_a_step_turn_holds_its_left_keyframe_inside_the_interval(tmp_path):
    """STEP: inside the interval the ball stays at its first keyframe (unturned: its
    cos φ is the squash's at rest), so the bound is that pose's, not the turn's."""
    scene = io.load(turning_under_a_squash(tmp_path / "step.glb", "STEP"))
    (bound,) = motion.between_bounds(scene)
    rest = poses.scene_summary(scene, "rest")[0][0]["cos_phi"]
    assert rest - 1e-3 <= bound["cos_phi"] <= rest


@pytest.mark.parametrize(("edit", "message"), [
    ("CUBICSPLINE", "by CUBICSPLINE, which the proof between keyframes does not bound"),
    ("through 0", "through 0 between keyframes"),
])
def test_motion_it_does_not_bound_is_one_line(tmp_path, edit, message):
    if edit == "CUBICSPLINE":
        path = bent_skin_file(tmp_path / "in.glb")
        document = pygltflib.GLTF2().load(str(path))
        sampler = document.animations[0].samplers[0]
        sampler.interpolation = "CUBICSPLINE"
        values = document.accessors[sampler.output]
        blob = document.binary_blob()
        view = document.bufferViews[values.bufferView]
        quats = np.frombuffer(blob, np.float32, values.count * 4, view.byteOffset).reshape(-1, 4)
        cubic = np.concatenate([np.zeros_like(quats), quats, np.zeros_like(quats)], axis=1)
        view.byteOffset, view.byteLength = len(blob), cubic.nbytes
        values.count *= 3
        document.set_binary_blob(blob + cubic.astype(np.float32).tobytes())
        document.buffers[0].byteLength = len(document.binary_blob())
        document.save(str(path))
    else:
        path = turning_under_a_squash(tmp_path / "in.glb", scale_to=-0.5)
    with pytest.raises(MeshprepError, match=message):
        motion.between_bounds(io.load(path))
    result = CliRunner().invoke(main, ["inspect", str(path), "--poses", "animation"])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 1 and len(lines) == 1, result.output
    assert str(path) in lines[0] and message in lines[0]


def test_inspect_poses_animation_reports_the_bound_and_warns_on_a_tag_it_does_not_cover(tmp_path):
    source = swinging_morph_file(tmp_path / "swing.glb")
    result = CliRunner().invoke(main, ["inspect", str(source), "--poses", "animation", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    proven = report["poses"]["between_proven"]
    assert report["poses"]["mode"] == "animation" and proven["mesh"] == "swing"
    assert proven["cos_phi"] <= dense_lowest(io.load(source)) and proven["samples"] > 0
    assert report["meshes"][0]["between_proven"]["cos_phi"] == proven["cos_phi"]
    tagged = tmp_path / "tagged.glb"
    assert CliRunner().invoke(main, ["refine", str(source), str(tagged), "--theta", "0.99"]
                              ).exit_code == 0
    text = CliRunner().invoke(main, ["inspect", str(tagged), "--poses", "animation"]).output
    assert "between keyframes (proven" in text and "cos φ ≥ 0.9" in text
    assert "only cos φ ≥" in text and "holds at the keyframes" in text
    still = CliRunner().invoke(main, ["inspect", str(tagged), "--poses", "animation", "--json"])
    assert json.loads(still.output)["poses"]["worst"]["cos_phi"] > 0.99  # the keyframes: true


def test_a_file_without_animation_proves_nothing_to_bound(shared_meshes):
    result = CliRunner().invoke(main, ["inspect", str(shared_meshes / "duck.glb"), "--poses",
                                       "animation"])
    assert result.exit_code == 0 and "nothing animated changes cos φ" in result.output
    assert motion.between_bounds(io.load(shared_meshes / "duck.glb")) == [None]


@pytest.mark.parametrize("name", ["swing", "skin", "turn", "scale", "rigged"])
def test_a_target_is_proven_below_the_motion_and_fails_above_it(shared_meshes, tmp_path, name):
    """Proving a target (refine's and check's use): a target 2⁻⁹ under the close bound is
    proven, with a bound at or above it and no failing time; one 2⁻⁹ above the lowest of
    1,023 samples per interval fails, naming times inside the animation."""
    if name == "rigged":
        path = shared_meshes / SAMPLES["rigged"]
    else:
        path = {"swing": swinging_morph_file, "skin": bent_skin_file,
                "turn": turning_under_a_squash,
                "scale": lambda p: turning_under_a_squash(p, scale_to=0.5)}[name](tmp_path / "in.glb")
    scene = io.load(path)
    (close,) = motion.between_bounds(scene)[:1]
    (proven,) = motion.between_bounds(scene, target=close["cos_phi"] - 2**-9)[:1]
    assert proven["cos_phi"] >= close["cos_phi"] - 2**-9 and not proven["failing"]
    truth = dense_lowest(scene)
    (failed,) = motion.between_bounds(scene, target=truth + 2**-9)[:1]
    times = np.concatenate(list(failed["failing"].values()))
    assert failed["cos_phi"] < truth + 2**-9 and len(times) and (times >= 0).all()
