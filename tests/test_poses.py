"""cos φ of the normals that reach the rasterizer: nodes, GPU instances, skins, morph keyframes.

The expected values come from the tests' own glTF reader and vertex stage
(``gltf_reference``: plain JSON, numpy and scipy's rotations), not from meshprep's.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from click.testing import CliRunner
from gltf_reference import Gltf, drawn_normals, min_cos_phi
from meshprep_cli.commands import main
from scipy.spatial.transform import Rotation

from meshprep import analysis, io, poses
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.pipeline import RefineSettings, refine_file

SAMPLES = Path("gltf-samples")
ALPHA = math.radians(60.0)  # the bend of the built skin and morph: cos φ = 1/2 at t = 1
_TYPES = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}


class Builder:
    """A GLB document assembled from numpy arrays."""

    def __init__(self) -> None:
        self.document = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0"))
        self.blob = b""

    def accessor(self, values: np.ndarray, component: int = pygltflib.FLOAT,
                 kind: str | None = None) -> int:
        values = np.asarray(values, dtype=_TYPES[component])
        values = values.reshape(len(values), -1)
        self.blob += b"\0" * (-len(self.blob) % 4)
        self.document.bufferViews.append(pygltflib.BufferView(
            buffer=0, byteOffset=len(self.blob), byteLength=values.nbytes))
        self.blob += values.tobytes()
        accessor = pygltflib.Accessor(
            bufferView=len(self.document.bufferViews) - 1, componentType=component,
            count=len(values), type=kind or {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[
                values.shape[1]])
        if kind is None and values.shape[1] == 3:
            accessor.min, accessor.max = values.min(0).tolist(), values.max(0).tolist()
        self.document.accessors.append(accessor)
        return len(self.document.accessors) - 1

    def save(self, path: Path) -> Path:
        self.document.buffers = [pygltflib.Buffer(byteLength=len(self.blob))]
        self.document.set_binary_blob(self.blob)
        self.document.save(str(path))
        return path


def bend_triangle(builder: Builder, morph: bool) -> tuple[pygltflib.Primitive, np.ndarray]:
    """A flat triangle (normals +z) whose corner 1 is to tilt by ALPHA round y."""
    positions = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    normals = np.tile([0.0, 0.0, 1.0], (3, 1))
    primitive = pygltflib.Primitive(attributes=pygltflib.Attributes(
        POSITION=builder.accessor(positions), NORMAL=builder.accessor(normals)),
        indices=builder.accessor(np.array([0, 1, 2]), pygltflib.UNSIGNED_SHORT))
    if morph:
        delta = np.zeros((3, 3))
        delta[1] = [math.sin(ALPHA), 0.0, math.cos(ALPHA) - 1.0]
        primitive.targets = [{"NORMAL": builder.accessor(delta, kind="VEC3")}]
    return primitive, positions


def bent_skin_file(path: Path, weights: int = pygltflib.FLOAT) -> Path:
    """Joint 1 (corner 1's only joint) turns by ALPHA/2 at t = 0.5 s and ALPHA at 1 s.

    ``weights``: the weights' component type (FLOAT, or normalized UNSIGNED_BYTE).
    """
    builder = Builder()
    primitive, _ = bend_triangle(builder, morph=False)
    primitive.attributes.JOINTS_0 = builder.accessor(
        np.array([[0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]]), pygltflib.UNSIGNED_BYTE)
    scale = 1.0 if weights == pygltflib.FLOAT else 255.0
    primitive.attributes.WEIGHTS_0 = builder.accessor(np.tile([scale, 0, 0, 0], (3, 1)), weights)
    builder.document.accessors[-1].normalized = weights != pygltflib.FLOAT or None
    document = builder.document
    document.meshes = [pygltflib.Mesh(name="bent", primitives=[primitive])]
    document.nodes = [pygltflib.Node(name="skinned", mesh=0, skin=0),
                      pygltflib.Node(name="root", children=[2]), pygltflib.Node(name="tip")]
    document.skins = [pygltflib.Skin(joints=[1, 2])]
    turns = Rotation.from_rotvec([[0, a, 0] for a in (0.0, ALPHA / 2, ALPHA)]).as_quat()
    document.animations = [pygltflib.Animation(
        name="bend", samplers=[pygltflib.AnimationSampler(
            input=builder.accessor(np.array([0.0, 0.5, 1.0]), kind="SCALAR"),
            output=builder.accessor(turns))],
        channels=[pygltflib.AnimationChannel(
            sampler=0, target=pygltflib.AnimationChannelTarget(node=2, path="rotation"))])]
    document.scenes, document.scene = [pygltflib.Scene(nodes=[0, 1])], 0
    return builder.save(path)


def bent_morph_file(path: Path) -> Path:
    """The morph target tilts corner 1's normal by ALPHA; its weight goes 0 -> 1 in 1 s."""
    builder = Builder()
    primitive, _ = bend_triangle(builder, morph=True)
    return morphed_in_one_second(builder, primitive, "bent", "bend", path)


def morphed_in_one_second(builder: Builder, primitive: pygltflib.Primitive, mesh: str,
                          animation: str, path: Path) -> Path:
    """``primitive`` as mesh ``mesh`` on node "morphed", its one target weight animated
    0 -> 1 in 1 s (LINEAR) by ``animation``; saved to ``path``."""
    document = builder.document
    document.meshes = [pygltflib.Mesh(name=mesh, primitives=[primitive], weights=[0.0])]
    document.nodes = [pygltflib.Node(name="morphed", mesh=0)]
    document.animations = [pygltflib.Animation(
        name=animation, samplers=[pygltflib.AnimationSampler(
            input=builder.accessor(np.array([0.0, 1.0]), kind="SCALAR"),
            output=builder.accessor(np.array([0.0, 1.0]), kind="SCALAR"))],
        channels=[pygltflib.AnimationChannel(
            sampler=0, target=pygltflib.AnimationChannelTarget(node=0, path="weights"))])]
    document.scenes, document.scene = [pygltflib.Scene(nodes=[0])], 0
    return builder.save(path)


def written_mesh(path: Path) -> dict[str, np.ndarray]:
    """The first primitive of a written GLB, decoded by this file's reader."""
    gltf = Gltf(path)
    primitive = gltf.json["meshes"][0]["primitives"][0]
    out = {key: gltf.accessor(index) for key, index in primitive["attributes"].items()}
    out["faces"] = gltf.accessor(primitive["indices"]).astype(np.int64).reshape(-1, 3)
    for t, target in enumerate(primitive.get("targets", [])):
        out[f"target{t}:NORMAL"] = gltf.accessor(target["NORMAL"])
    out["tag"] = gltf.json["meshes"][0]["extras"]["meshprep"]
    return out


def inspect_json(path: Path, *options: str) -> dict:
    result = CliRunner().invoke(main, ["inspect", str(path), "--json", *options])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


@pytest.mark.parametrize("kind", ["skin", "morph"])
def test_keyframes_are_measured_and_refined_until_every_pose_meets_theta(tmp_path, kind):
    source = (bent_skin_file if kind == "skin" else bent_morph_file)(tmp_path / "in.glb")
    report = inspect_json(source)
    assert report["cos_phi"]["min"] == 1.0  # flat in mesh space
    worst = report["poses"]["worst"]
    assert (worst["animation"], worst["time"]) == ("bend", 1.0)
    assert worst["cos_phi"] == pytest.approx(math.cos(ALPHA), abs=1e-7)  # float32 data
    assert report["poses"]["mode"] == "keyframes" and report["warnings"]
    text = CliRunner().invoke(main, ["inspect", str(source)]).output
    assert "worst pose" in text and "animation 'bend' at t = 1 s" in text

    out = tmp_path / "out.glb"
    result = refine_file(source, out, RefineSettings(theta=0.9))
    assert result["poses"]["mode"] == "keyframes" and result["poses"]["animations"] == ["bend"]
    data = written_mesh(out)
    assert data["tag"]["poses"]["mode"] == "keyframes" and data["tag"]["theta"] >= 0.9
    # The last keyframe, by this file's own vertex stage.
    if kind == "skin":
        joints = data["JOINTS_0"].astype(int)
        turn = np.stack([np.eye(3), Rotation.from_rotvec([0, ALPHA, 0]).as_matrix()])
        # the weight-blended normal matrices of the joints, R^-T = R for rotations
        blended = np.einsum("vk,vkab->vab", data["WEIGHTS_0"], turn[joints])
        posed = np.einsum("vab,vb->va", blended, data["NORMAL"])
    else:
        posed = data["NORMAL"] + data["target0:NORMAL"]
    assert min_cos_phi(posed, data["faces"]) >= data["tag"]["theta"] - 1e-6
    assert min_cos_phi(data["NORMAL"], data["faces"]) >= data["tag"]["theta"] - 1e-6
    after = inspect_json(out)["poses"]["worst"]
    assert after["cos_phi"] >= 0.9


def test_byte_weights_are_measured_as_they_will_be_stored(tmp_path):
    source = bent_skin_file(tmp_path / "in.glb", pygltflib.UNSIGNED_BYTE)
    out = tmp_path / "out.glb"
    refine_file(source, out, RefineSettings(theta=0.9))
    data = written_mesh(out)
    steps = data["WEIGHTS_0"][3:] * 255  # the new vertices
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-4)
    assert (np.rint(steps).sum(axis=1) == 255).all()
    turn = np.stack([np.eye(3), Rotation.from_rotvec([0, ALPHA, 0]).as_matrix()])
    blended = np.einsum("vk,vkab->vab", data["WEIGHTS_0"], turn[data["JOINTS_0"].astype(int)])
    posed = np.einsum("vab,vb->va", blended, data["NORMAL"])
    assert min_cos_phi(posed, data["faces"]) >= data["tag"]["theta"] - 1e-6 >= 0.9 - 1e-6


def test_rest_poses_ignore_animation(tmp_path):
    source = bent_skin_file(tmp_path / "in.glb")
    assert inspect_json(source, "--poses", "rest")["poses"]["worst"]["cos_phi"] == 1.0
    out = tmp_path / "out.glb"
    run = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.9",
                                    "--poses", "rest", "--json"])
    assert run.exit_code == 0, run.output
    result = json.loads(run.output)
    assert result["rounds"] == 0 and result["poses"]["mode"] == "rest"
    tag = written_mesh(out)["tag"]["poses"]
    assert (tag["mode"], tag["count"]) == ("rest", 2)  # mesh space and the bind pose


def stretched_spot(tmp_path: Path, shared_meshes: Path, scale: list[float]) -> Path:
    """spot.obj as a GLB whose one node scales it by ``scale``."""
    plain = tmp_path / "spot.glb"
    io.save(io.load(shared_meshes / "spot.obj"), plain)
    document = pygltflib.GLTF2().load(str(plain))
    document.nodes[0].scale = scale
    document.save(str(tmp_path / "stretched.glb"))
    return tmp_path / "stretched.glb"


def test_nonuniform_node_scale_is_measured_and_refined(shared_meshes, tmp_path):
    stretched = stretched_spot(tmp_path, shared_meshes, [1.0, 3.0, 1.0])
    normal_matrix = np.linalg.inv(np.diag([1.0, 3.0, 1.0])).T
    (mesh,) = io.load(stretched).meshes
    drawn = min_cos_phi(mesh.normals @ normal_matrix.T, mesh.faces)
    assert drawn < min_cos_phi(mesh.normals, mesh.faces) - 0.01  # the scale matters
    report = inspect_json(stretched)
    worst = report["poses"]["worst"]
    node = pygltflib.GLTF2().load(str(stretched)).nodes[0].name
    assert worst["node"] == node and worst["cos_phi"] == pytest.approx(drawn, abs=1e-9)
    assert f"node {node!r}" in report["warnings"][0]

    out = tmp_path / "out.glb"
    refine_file(stretched, out, RefineSettings(theta=0.9))
    data = written_mesh(out)
    assert data["tag"]["theta"] >= 0.9
    assert min_cos_phi(data["NORMAL"] @ normal_matrix.T, data["faces"]) >= data["tag"]["theta"] - 1e-6
    # Refined in mesh space only, the stretched spot would not meet Θ on screen.
    plain = tmp_path / "plain.glb"
    refine_file(tmp_path / "spot.glb", plain, RefineSettings(theta=0.9))
    flat = written_mesh(plain)
    assert min_cos_phi(flat["NORMAL"] @ normal_matrix.T, flat["faces"]) < 0.9


def test_uniform_scales_and_rotations_add_no_pose(shared_meshes, tmp_path):
    stretched = stretched_spot(tmp_path, shared_meshes, [2.0, 2.0, 2.0])
    assert poses.scene_poses(io.load(stretched)) == [[]]


def test_every_gpu_instance_is_measured(shared_meshes):
    path = shared_meshes / SAMPLES / "SimpleInstancing/glTF-Binary/SimpleInstancing.glb"
    scene = io.load(path)
    (found,) = poses.scene_poses(scene)
    gltf = Gltf(path)
    attributes = gltf.json["nodes"][0]["extensions"]["EXT_mesh_gpu_instancing"]["attributes"]
    rotations = gltf.accessor(attributes["ROTATION"])
    scales = gltf.accessor(attributes["SCALE"])
    measured = {p.label["instance"] for p in found}
    uniform = {k for k, s in enumerate(scales) if np.ptp(s) == 0}  # rotation · uniform scale
    assert len(found) == len(measured) and measured == set(range(len(scales))) - uniform
    assert len(measured) > 100
    (mesh,) = scene.meshes
    for pose, normals in zip(found, poses.posed_normals(mesh, found)):
        k = pose.label["instance"]
        linear = Rotation.from_quat(rotations[k]).as_matrix() * scales[k]
        expected = mesh.normals @ np.linalg.inv(linear)
        expected /= np.linalg.norm(expected, axis=1, keepdims=True)
        np.testing.assert_allclose(normals, expected, atol=1e-6)


def test_the_worst_instance_decides(shared_meshes, tmp_path):
    (mesh,) = io.load(shared_meshes / "spot.obj").meshes
    calm = poses.Pose({"animation": None, "time": None, "node": "n", "instance": 0},
                      np.diag([1.0, 1.2, 1.0]))
    wild = poses.Pose({"animation": None, "time": None, "node": "n", "instance": 1},
                      np.diag([1.0, 4.0, 1.0]))
    worst = poses.worst_pose(mesh, [calm, wild])
    assert worst["instance"] == 1
    stretched = mesh.normals @ np.linalg.inv(np.diag([1.0, 4.0, 1.0]))
    assert worst["cos_phi"] == pytest.approx(min_cos_phi(stretched, mesh.faces), abs=1e-12)


def test_a_mirror_keeps_every_dot_product() -> None:
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(30, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    mesh = Mesh(positions=rng.normal(size=(30, 3)), faces=rng.integers(0, 30, (40, 3)),
                normals=normals)
    mirror = Rotation.random(random_state=2).as_matrix() @ np.diag([-1.0, 1.0, 1.0]) * 2.5
    pose = poses.Pose({"animation": None, "time": None, "node": "m", "instance": None}, mirror)
    (posed,) = poses.posed_normals(mesh, [pose])
    np.testing.assert_allclose(posed @ posed.T, normals @ normals.T, atol=1e-12)


def test_negative_scales_come_through_unchanged(shared_meshes, tmp_path):
    path = shared_meshes / SAMPLES / "NegativeScaleTest/glTF-Binary/NegativeScaleTest.glb"
    scene = io.load(path)
    for mesh, found in zip(scene.meshes, poses.scene_poses(scene)):
        assert poses.worst_pose(mesh, found)["cos_phi"] == pytest.approx(
            min_cos_phi(mesh.normals, mesh.faces), abs=1e-6)  # mirrors change no dot
    out = tmp_path / "out.glb"
    result = refine_file(path, out, RefineSettings(theta=0.999))
    assert result["faces_out"] > result["faces_in"]
    before, after = pygltflib.GLTF2().load(str(path)), pygltflib.GLTF2().load(str(out))
    assert [n.to_dict() for n in after.nodes] == [n.to_dict() for n in before.nodes]
    for mesh in io.load(out).meshes:  # winding still agrees with the normals
        p = mesh.positions[mesh.faces]
        geometric = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        assert (np.einsum("ij,ij->i", geometric, mesh.normals[mesh.faces].mean(axis=1)) > 0).all()


def test_rigged_simple_meets_theta_in_every_keyframe(shared_meshes, tmp_path):
    source = shared_meshes / SAMPLES / "RiggedSimple/glTF-Binary/RiggedSimple.glb"
    before = inspect_json(source)
    assert before["poses"]["worst"]["cos_phi"] < 0.96875 < before["cos_phi"]["min"]
    out, rest = tmp_path / "keyframes.glb", tmp_path / "rest.glb"
    result = refine_file(source, out, RefineSettings(theta=0.96875))
    assert result["faces_out"] > result["faces_in"] and result["poses"]["count"] > 40
    after = inspect_json(out)
    tag = after["meshes"][0]["tags"]
    assert tag["poses"]["mode"] == "keyframes" and tag["theta"] >= 0.96875
    assert after["poses"]["worst"]["cos_phi"] >= tag["theta"] - 1e-6
    # Refined for the rest pose alone, the animation still breaks Θ.
    refine_file(source, rest, RefineSettings(theta=0.96875, poses="rest"))
    assert inspect_json(rest)["poses"]["worst"]["cos_phi"] < 0.96875


def test_batch_covers_the_keyframes_unless_told_rest(shared_meshes, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "rigged.glb").write_bytes(
        (shared_meshes / SAMPLES / "RiggedSimple/glTF-Binary/RiggedSimple.glb").read_bytes())
    entries = {}
    for mode in ("keyframes", "rest"):
        result = CliRunner().invoke(main, ["batch", str(folder), "--out", str(tmp_path / mode),
                                           "--theta", "0.96875", "--workers", "1",
                                           "--poses", mode, "--json"])
        assert result.exit_code == 0, result.output
        (entries[mode],) = json.loads(result.output)["files"]
    assert entries["keyframes"]["poses"]["mode"] == "keyframes"
    assert entries["rest"]["poses"]["mode"] == "rest"
    assert entries["keyframes"]["faces_out"] > entries["rest"]["faces_out"]


def reference_worst(path: Path, mode: str = "keyframes") -> float:
    """The lowest cos φ of every mesh of ``path`` over the poses of ``mode``, mesh space
    included, by the tests' own reader and vertex stage."""
    gltf = Gltf(path)
    lows = []
    for index, mesh in enumerate(gltf.json["meshes"]):
        triangles = [gltf.triangles(p) for p in mesh["primitives"]]
        stored = [gltf.accessor(p["attributes"]["NORMAL"]) if "NORMAL" in p["attributes"] else None
                  for p in mesh["primitives"]]
        for normals in [stored, *(n for _, n in drawn_normals(gltf, index, mode))]:
            lows += [min_cos_phi(n, t) for n, t in zip(normals, triangles)
                     if n is not None and t is not None]
    return min(lows)


@pytest.mark.parametrize("sample", ["RiggedSimple/glTF-Binary/RiggedSimple.glb",
                                    "SimpleInstancing/glTF-Binary/SimpleInstancing.glb"])
def test_the_reference_vertex_stage_agrees_and_the_corpus_check_bites(shared_meshes, tmp_path,
                                                                     sample):
    source = shared_meshes / SAMPLES / sample
    assert inspect_json(source)["poses"]["worst"]["cos_phi"] == pytest.approx(
        reference_worst(source), abs=1e-9)
    theta = 0.96875
    out, rest = tmp_path / "keyframes.glb", tmp_path / "rest.glb"
    refine_file(source, out, RefineSettings(theta=theta))
    assert reference_worst(out) >= written_mesh(out)["tag"]["theta"] >= theta
    if "Rigged" in sample:  # refined for the rest pose alone, the keyframes break Θ
        refine_file(source, rest, RefineSettings(theta=theta, poses="rest"))
        assert reference_worst(rest, "rest") >= theta > reference_worst(rest)


def test_node_weights_are_the_rest_morph_weights_and_survive(tmp_path):
    """glTF node.weights (which pygltflib drops) override the mesh's weights at rest."""
    built = Gltf(bent_morph_file(tmp_path / "built.glb"))
    built.json["nodes"][0]["weights"] = [1.0]  # the mesh says 0: the bend is at rest
    del built.json["animations"]
    source = built.save_glb(tmp_path / "in.glb")
    assert reference_worst(source, "rest") == pytest.approx(math.cos(ALPHA), abs=1e-7)
    worst = inspect_json(source, "--poses", "rest")["poses"]["worst"]
    assert worst["cos_phi"] == pytest.approx(math.cos(ALPHA), abs=1e-7)
    out = tmp_path / "out.glb"
    result = refine_file(source, out, RefineSettings(theta=0.9))
    assert result["faces_out"] > result["faces_in"]
    written = Gltf(out).json
    assert written["nodes"][0]["weights"] == [1.0] and written["meshes"][0]["weights"] == [0.0]
    assert reference_worst(out, "rest") >= written_mesh(out)["tag"]["theta"] >= 0.9


@pytest.mark.parametrize("sample", ["AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb",
                                    "SimpleMorph/glTF/SimpleMorph.gltf"])
def test_the_samples_keep_node_and_mesh_weights(shared_meshes, tmp_path, sample):
    copied = tmp_path / "in"
    shutil.copytree((shared_meshes / SAMPLES / sample).parent, copied)
    source = copied / Path(sample).name
    gltf = Gltf(source)
    gltf.json["nodes"][0]["weights"] = [0.25, 0.75]
    source.write_text(json.dumps(gltf.json)) if source.suffix == ".gltf" \
        else gltf.save_glb(source)
    (found,) = poses.scene_poses(io.load(source), "rest")
    if "NORMAL" in gltf.json["meshes"][0]["primitives"][0]["targets"][0]:
        assert [list(p.morph_weights) for p in found] == [[0.25, 0.75]]
    for suffix in (".glb", ".gltf"):
        out = tmp_path / f"out{suffix}"
        run = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.96875"])
        assert run.exit_code == 0, run.output
        written = Gltf(out).json
        assert written["nodes"][0]["weights"] == [0.25, 0.75]
        assert written["meshes"][0].get("weights") == gltf.json["meshes"][0].get("weights")


def test_a_strong_stretch_is_tagged_for_its_float32_normals(shared_meshes, tmp_path):
    """Posing amplifies the float32 rounding of stored normals by the normal matrix's
    condition (here 100): the tag must cover the posed stored normals, not only the
    float32 rounding of posed float64 ones (which missed by 4e-9 here)."""
    stretched = stretched_spot(tmp_path, shared_meshes, [1.0, 100.0, 1.0])
    out = tmp_path / "out.glb"
    refine_file(stretched, out, RefineSettings(theta=0.875))
    assert reference_worst(out, "rest") >= written_mesh(out)["tag"]["theta"] >= 0.875


@pytest.mark.parametrize("sample", ["Fox/glTF-Binary/Fox.glb", "SimpleSkin/glTF/SimpleSkin.gltf"])
def test_skinned_flat_primitives_stay_flat_in_every_pose(shared_meshes, tmp_path, sample):
    """Without NORMAL the client computes flat normals from the posed positions: cos φ is 1
    in every keyframe, nothing splits, and the skin is written as it was read."""
    source = shared_meshes / SAMPLES / sample
    report = inspect_json(source)
    assert report["poses"]["mode"] == "keyframes" and report["poses"]["count"] > 1
    assert report["poses"]["worst"]["node"] is None and not report["warnings"]
    out = tmp_path / "out.glb"
    result = refine_file(source, out, RefineSettings(theta=0.96875))
    assert result["faces_out"] == result["faces_in"] and result["rounds"] == 0
    before, after = Gltf(source), Gltf(out)
    for mesh_in, mesh_out in zip(before.json["meshes"], after.json["meshes"]):
        for prim_in, prim_out in zip(mesh_in["primitives"], mesh_out["primitives"]):
            assert "NORMAL" not in prim_out["attributes"]
            for name in [k for k in prim_in["attributes"] if k.startswith(("JOINTS_", "WEIGHTS_"))]:
                a, b = prim_in["attributes"][name], prim_out["attributes"][name]
                assert np.array_equal(before.accessor(a, decode=False), after.accessor(b, decode=False))
                kind = ("componentType", "normalized", "type")
                assert [before.json["accessors"][a].get(k) for k in kind] == \
                    [after.json["accessors"][b].get(k) for k in kind]
                if name.startswith("WEIGHTS_"):  # unit sums, to float32 rounding of 4 terms
                    assert np.abs(after.accessor(b).sum(axis=1) - 1).max() <= 4 * 2.0**-24


@pytest.mark.parametrize(("scale", "theta"), [([1.0, 2.0, 1.0], 0.96875), ([1.0, 3.0, 1.0], 0.875)])
def test_quantized_normals_under_a_stretch_keep_their_encoding_and_a_true_tag(tmp_path, scale, theta):
    """int8 normals meet Θ in mesh space but, stretched by the node, missed the tag
    measured on the posed float normals (0.9680 against a tag of 0.9688 at 31/32); then they
    were written as float. Now the refiner and the tag pose the int8 normals as stored."""
    from test_gltf import quantized_dome

    source = tmp_path / "dome.glb"
    quantized_dome(source)
    gltf = Gltf(source)
    gltf.json["nodes"][0]["scale"] = scale
    gltf.save_glb(source)
    out = tmp_path / "out.glb"
    result = refine_file(source, out, RefineSettings(theta=theta))
    assert result["faces_out"] > result["faces_in"]
    written = Gltf(out)
    normal = written.json["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]
    assert written.json["accessors"][normal]["componentType"] == 5120  # int8, as read
    assert reference_worst(out, "rest") >= written_mesh(out)["tag"]["theta"] >= theta


MORPH_SPHERE = SAMPLES / "AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb"


def pointer_file(source: Path, path: Path, pointer: str) -> Path:
    """``source`` with its (first animation's) channels rewritten to KHR_animation_pointer
    channels at ``pointer``."""
    gltf = Gltf(source)
    for channel in gltf.json["animations"][0]["channels"]:
        channel["target"] = {"path": "pointer",
                             "extensions": {"KHR_animation_pointer": {"pointer": pointer}}}
    gltf.json["extensionsUsed"] = ["KHR_animation_pointer"]
    return gltf.save_glb(path)


@pytest.mark.parametrize("pointer", ["/nodes/0/weights", "/meshes/0/weights"])
def test_morph_weights_moved_by_an_animation_pointer_are_posed(shared_meshes, tmp_path, pointer):
    """Issue 22: weights animated through KHR_animation_pointer were tagged as rest only.

    On the shared morph sample and on the built bend (cos φ 1/2 at t = 1 s, 1 at rest)."""
    for number, built in enumerate((shared_meshes / MORPH_SPHERE,
                                    bent_morph_file(tmp_path / "bent.glb"))):
        source = pointer_file(built, tmp_path / f"pointer{number}.glb", pointer)
        channel = inspect_json(built)["poses"]
        pointed = inspect_json(source)["poses"]
        rest = inspect_json(source, "--poses", "rest")["poses"]
        assert pointed == channel  # the same poses, worst pose and cos φ as the channel's
        assert pointed["worst"]["cos_phi"] < rest["worst"]["cos_phi"]
        out = tmp_path / f"out{number}.glb"
        refine_file(source, out, RefineSettings(theta=0.96875))
        tag = written_mesh(out)["tag"]
        assert tag["poses"]["animations"] and tag["poses"]["count"] == channel["count"] > 1
    assert pointed["worst"]["cos_phi"] == pytest.approx(math.cos(ALPHA))
    assert reference_worst(out) >= tag["theta"] >= 0.96875  # the bend refined in every pose


def test_a_pointer_meshprep_cannot_pose_is_refused_and_inert_ones_are_not(shared_meshes, tmp_path):
    source = pointer_file(shared_meshes / MORPH_SPHERE, tmp_path / "unknown.glb",
                          "/nodes/0/extensions/EXT_example/bend")
    for command in (["inspect", str(source)],
                    ["refine", str(source), str(tmp_path / "o.glb"), "--theta", "0.9"]):
        result = CliRunner().invoke(main, command)
        assert result.exit_code == 1
        assert "/nodes/0/extensions/EXT_example/bend" in result.output
        assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "o.glb").exists()
    assert inspect_json(source, "--poses", "rest")["poses"]["mode"] == "rest"
    inert = pointer_file(shared_meshes / MORPH_SPHERE, tmp_path / "inert.glb",
                         "/materials/0/pbrMetallicRoughness/baseColorFactor")
    assert inspect_json(inert)["poses"]["count"] == inspect_json(inert, "--poses", "rest")[
        "poses"]["count"]


CHARACTERS = ["RiggedSimple/glTF-Binary/RiggedSimple.glb", "Fox/glTF-Binary/Fox.glb",
              "SimpleSkin/glTF/SimpleSkin.gltf", str(MORPH_SPHERE.relative_to(SAMPLES)),
              "SimpleInstancing/glTF-Binary/SimpleInstancing.glb"]


@pytest.mark.parametrize("sample", CHARACTERS)
def test_poses_evaluated_together_are_the_poses_evaluated_one_by_one(shared_meshes, sample,
                                                                     monkeypatch):
    """Batched keyframes give every pose the numbers it gets alone, in blocks of any size,
    and the per-pose cos φ of the posed normals (the refiner's path)."""
    scene = io.load(shared_meshes / SAMPLES / sample)
    found = poses.scene_poses(scene)
    assert any(found)
    for mesh, mesh_poses in zip(scene.meshes, found):
        together = poses.pose_minima([mesh], mesh_poses)[0]
        alone = [poses.pose_minima([mesh], [pose])[0, 0] for pose in mesh_poses]
        posed = poses.posed_normals(mesh, mesh_poses)
        one_by_one = [analysis.face_cos_phi(normals, mesh.faces)[0].min() for normals in posed]
        assert np.array_equal(together, alone)
        np.testing.assert_allclose(together, one_by_one, rtol=0, atol=4e-16)
        monkeypatch.setattr(poses, "BLOCK_BYTES", 1)  # one pose per block
        assert np.array_equal(poses.pose_minima([mesh], mesh_poses)[0], together)
        monkeypatch.undo()


def test_a_node_that_is_its_own_ancestor_is_refused_in_one_line():
    document = pygltflib.GLTF2(nodes=[pygltflib.Node(children=[1]), pygltflib.Node(children=[2]),
                                      pygltflib.Node(children=[1])])
    with pytest.raises(MeshprepError, match=r"^f\.glb: node 1 is its own ancestor"):
        poses.document_poses(document, [], "rest", Path("f.glb"))


def test_sampling_between_keyframes_adds_the_times_inside_each_interval(tmp_path):
    """``between`` samples the interpolated motion too: the keyframe poses stay, each
    interval gains its evenly spaced times, and the bend (a slerp from 0 to ALPHA)
    reaches its lowest at the last keyframe either way."""
    scene = io.load(bent_skin_file(tmp_path / "bend.glb"))
    (keyframes,) = poses.scene_poses(scene)
    (dense,) = poses.scene_poses(scene, "keyframes", 3)
    times = [p.label["time"] for p in dense if p.label["animation"]]
    # t = 0 turns nothing: the rest pose, measured once
    assert times == pytest.approx([0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0])
    assert {p.label["time"] for p in keyframes} <= {p.label["time"] for p in dense}
    low = poses.worst_pose(scene.meshes[0], dense)
    assert low == poses.worst_pose(scene.meshes[0], keyframes)
    assert low["time"] == 1.0 and low["cos_phi"] == pytest.approx(math.cos(ALPHA))


def swinging_morph_file(path: Path) -> Path:
    """A flat triangle whose one morph target turns every normal from +z to +x as its
    weight goes 0 -> 1 in 1 s, corner 1's twice as long: parallel at both keyframes, but
    in between corner 1's turns ahead (at w = 1/2, 63.4° against 45°: cos φ 0.949)."""
    builder = Builder()
    positions = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    delta = np.array([[1.0, 0, -1], [2, 0, -1], [1, 0, -1]])
    primitive = pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=builder.accessor(positions),
                                        NORMAL=builder.accessor(np.tile([0.0, 0, 1], (3, 1)))),
        indices=builder.accessor(np.array([0, 1, 2]), pygltflib.UNSIGNED_SHORT),
        targets=[{"NORMAL": builder.accessor(delta, kind="VEC3")}])
    return morphed_in_one_second(builder, primitive, "swing", "swing", path)


def test_inspect_between_measures_the_motion_the_keyframes_miss(tmp_path):
    """At both keyframes the swinging morph's normals are parallel (cos φ 1): only the
    sampled motion between them shows the dip, at a time inside the interval; a tag true
    at the keyframes gets a warning line naming it."""
    source = swinging_morph_file(tmp_path / "swing.glb")
    plain = inspect_json(source)
    assert plain["poses"]["worst"]["cos_phi"] == pytest.approx(1.0)
    assert plain["poses"]["between"] == 0 and not plain["warnings"]
    dense = inspect_json(source, "--between", "15")  # t = 1/16 ... 15/16
    worst = dense["poses"]["worst"]
    times = np.arange(1, 16) / 16  # the weight is t: corner 1 at atan2(2t, 1 - t), the others atan2(t, 1 - t)
    expected = np.cos(np.arctan2(2 * times, 1 - times) - np.arctan2(times, 1 - times))
    assert worst["cos_phi"] == pytest.approx(expected.min(), abs=1e-6)
    assert worst["time"] == pytest.approx(times[np.argmin(expected)])
    assert dense["poses"]["between"] == 15
    assert dense["poses"]["count"] > plain["poses"]["count"]
    tagged = tmp_path / "tagged.glb"
    assert CliRunner().invoke(main, ["refine", str(source), str(tagged), "--theta", "0.99"]
                              ).exit_code == 0
    result = CliRunner().invoke(main, ["inspect", str(tagged), "--between", "15"])
    assert result.exit_code == 0, result.output
    warning = [line for line in result.output.splitlines() if "holds at the keyframes" in line]
    assert len(warning) == 1 and "'swing'" in warning[0] and f"{worst['cos_phi']:.6f}" in warning[0]
    assert "and 15 between each" in result.output
    assert "holds at the keyframes" not in CliRunner().invoke(main, ["inspect", str(tagged)]).output


def test_between_needs_keyframes(tmp_path):
    source = swinging_morph_file(tmp_path / "swing.glb")
    result = CliRunner().invoke(main, ["inspect", str(source), "--poses", "rest", "--between", "4"])
    assert result.exit_code == 2 and "--poses keyframes" in result.output
    import meshprep

    with pytest.raises(MeshprepError, match="between"):
        meshprep.analyze(io.load(source), poses="rest", between=4)
    with pytest.raises(MeshprepError, match="between -1"):
        meshprep.analyze(io.load(source), between=-1)
