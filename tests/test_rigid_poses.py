"""Rows posed rigidly are bounded from rest: the same refinement and minima, far less posing.

A vertex bound to one joint alone turns with it: every pose maps its normal by that
joint's matrix, so two such normals can only move apart by the matrix's distortion
(``poses.rigid_turns``). The refiner bounds those rows from rest where the bound clears Θ,
and ``pose_minima`` leaves out the edges that cannot be a pose's lowest. The characters
people have are often rigid: the Khronos BrainStem (59 primitives, 1,309 keyframes) has a
single joint per vertex, and refining it to Θ = 7/8 went from 160 s to 11 s, to the same
bytes.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation
from test_poses import SAMPLES, Builder, reference_worst

from meshprep import io, poses
from meshprep.check import check_file
from meshprep.pipeline import RefineSettings, refine_file
from meshprep.refine import criterion


def angles(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Angles between the rows of two (N, 3) arrays, by atan2 (accurate near 0 and π)."""
    cross = np.linalg.norm(np.cross(first, second), axis=1)
    return np.arctan2(cross, np.einsum("ij,ij->i", first, second))


def test_the_turn_bounds_how_far_a_map_moves_two_normals_apart():
    """For random maps near a similarity (any rotation, mirror and scale, a stretch of up
    to 40 %) and unit normals both random and placed where the map moves them apart most
    (in the plane of its extreme singular vectors, 45° either side), the angle grows by
    at most the turn, and by more than half of it on the worst placed pair."""
    rng = np.random.default_rng(3)
    for stretch in np.r_[0.0, 1e-9, 1e-5, rng.uniform(0, 0.4, 40)]:
        basis = Rotation.random(random_state=rng).as_matrix()
        spread = np.diag(1 + stretch * rng.uniform(-1, 1, 3))
        spread[0, 0], spread[2, 2] = 1 + stretch, 1 - stretch
        mirror = np.diag([1, 1, rng.choice([-1, 1])])
        linear = (10.0 ** rng.uniform(-3, 3)) * Rotation.random(random_state=rng).as_matrix() \
            @ mirror @ basis @ spread @ basis.T
        turn = poses._turn(linear[None])
        u, v = (trimesh.unitize(rng.normal(size=(2000, 3))) for _ in range(2))
        high, low = basis[:, 0], basis[:, 2]  # the stretched and the squeezed direction
        at = rng.uniform(0, np.pi, 200)[:, None]
        worst_u = np.cos(at / 2 + np.pi / 4) * high + np.sin(at / 2 + np.pi / 4) * low
        worst_v = np.cos(np.pi / 4 - at / 2) * high - np.sin(np.pi / 4 - at / 2) * low
        u, v = np.concatenate([u, worst_u]), np.concatenate([v, worst_v])
        grown = angles(u @ linear.T, v @ linear.T) - angles(u, v)
        assert grown.max() <= turn + 1e-12
        if stretch > 1e-6:
            assert grown[2000:].max() > 0.5 * turn


def test_a_singular_or_broken_map_has_no_bound():
    assert poses._turn(np.zeros((1, 3, 3))) == pytest.approx(np.pi)
    assert poses._turn(np.full((1, 3, 3), np.nan)) == pytest.approx(np.pi)
    assert poses._turn(np.eye(3)[None] * 5) < 1e-11  # a uniform scale turns nothing
    assert poses._turn(np.eye(3)[None] * 1e300) < 1e-11  # nor a huge one


def rigid_limbs_file(path, stretch: float = 0.03, keyframes: int = 24):
    """A smooth sphere cut into three bands by height, each vertex bound to one joint of a
    chain: the middle joint swings about z, the top one also stretches by up to
    ``stretch`` along y (so its band's turn is not 0)."""
    sphere = trimesh.creation.icosphere(3)
    band = np.digitize(sphere.vertices[:, 1], [-0.35, 0.35])
    builder = Builder()
    import pygltflib

    joints = np.zeros((len(band), 4), np.uint8)
    joints[:, 0] = band
    weights = np.zeros((len(band), 4), np.float32)
    weights[:, 0] = 1.0
    primitive = pygltflib.Primitive(attributes=pygltflib.Attributes(
        POSITION=builder.accessor(sphere.vertices), NORMAL=builder.accessor(sphere.vertex_normals),
        JOINTS_0=builder.accessor(joints, pygltflib.UNSIGNED_BYTE),
        WEIGHTS_0=builder.accessor(weights)),
        indices=builder.accessor(sphere.faces.reshape(-1), pygltflib.UNSIGNED_SHORT))
    document = builder.document
    document.meshes = [pygltflib.Mesh(name="limbs", primitives=[primitive])]
    document.nodes = [pygltflib.Node(name="skinned", mesh=0, skin=0),
                      pygltflib.Node(name="hip", children=[2]),
                      pygltflib.Node(name="waist", children=[3]), pygltflib.Node(name="neck")]
    document.skins = [pygltflib.Skin(joints=[1, 2, 3])]
    times = np.arange(keyframes) / 10.0
    swing = Rotation.from_rotvec(np.outer(0.4 * np.sin(times * 2.1), [0, 0, 1])).as_quat()
    scale = np.stack([np.ones(keyframes), 1 + stretch * np.sin(times * 1.3) ** 2,
                      np.ones(keyframes)], axis=1)
    time_accessor = builder.accessor(times, kind="SCALAR")
    document.animations = [pygltflib.Animation(
        name="sway", samplers=[pygltflib.AnimationSampler(input=time_accessor,
                                                          output=builder.accessor(swing)),
                               pygltflib.AnimationSampler(input=time_accessor,
                                                          output=builder.accessor(scale))],
        channels=[pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(
            node=2, path="rotation")),
            pygltflib.AnimationChannel(sampler=1, target=pygltflib.AnimationChannelTarget(
                node=3, path="scale"))])]
    document.scenes, document.scene = [pygltflib.Scene(nodes=[0, 1])], 0
    return builder.save(path)


def unbounded(monkeypatch):
    """Every row posed in every pose, every edge measured (the code before the bounds)."""
    monkeypatch.setattr(poses.PoseNormals, "rigid", lambda self, vertices: None)
    monkeypatch.setattr(poses, "_edges_that_can_be_lowest",
                        lambda mesh, *_: poses.edges_of(mesh.faces, mesh.vertex_count))


@pytest.mark.parametrize("theta", [0.9, 0.96875, 0.99])
@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_a_rigid_character_refines_to_the_same_bytes_posing_few_rows(tmp_path, monkeypatch,
                                                                    theta, triangles):
    source = rigid_limbs_file(tmp_path / "limbs.glb")
    settings = RefineSettings(theta=theta, poses="keyframes", triangles=triangles)
    bounded_rows = []
    honest = criterion._rigid_bounds

    def counted(sets, index, *args, **kwargs):
        least, posed = honest(sets, index, *args, **kwargs)
        if getattr(sets, "rigid", None) is not None:
            bounded_rows.append((len(index) - len(posed), len(index)))
        return least, posed

    monkeypatch.setattr(criterion, "_rigid_bounds", counted)
    report = refine_file(source, tmp_path / "bounded.glb", settings)
    bounded, rows = map(sum, zip(*bounded_rows))
    assert bounded > 0.25 * rows  # many rows need no posing
    monkeypatch.undo()
    unbounded(monkeypatch)
    exact = refine_file(source, tmp_path / "posed.glb", settings)
    assert (tmp_path / "bounded.glb").read_bytes() == (tmp_path / "posed.glb").read_bytes()
    # the reported least cos φ is the exact one too: the least of all rows is always
    # evaluated (a least over finished faces alone may be a bound below it, not here)
    assert (report["min_cos_phi_in"], report["min_cos_phi_out"]) == (
        exact["min_cos_phi_in"], exact["min_cos_phi_out"])
    # and the tag is true by the tests' own vertex stage and by check
    tags = io.load(tmp_path / "bounded.glb").meshes[0].tags
    assert reference_worst(tmp_path / "bounded.glb") >= tags["theta"] >= theta - 2**-19
    monkeypatch.undo()
    assert check_file(tmp_path / "bounded.glb")["ok"]


@pytest.mark.parametrize("sample", ["rigid", "RiggedSimple/glTF-Binary/RiggedSimple.glb",
                                    "SimpleSkin/glTF/SimpleSkin.gltf",
                                    "AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb",
                                    "Fox/glTF-Binary/Fox.glb"])
@pytest.mark.parametrize("as_read", [False, True])
def test_pose_minima_are_the_same_numbers_with_edges_left_out(shared_meshes, tmp_path,
                                                              monkeypatch, sample, as_read):
    path = (rigid_limbs_file(tmp_path / "limbs.glb", stretch=0.2) if sample == "rigid"
            else shared_meshes / SAMPLES / sample)
    scene = io.load(path)
    found = poses.scene_poses(scene, "keyframes")
    bounded = [poses.pose_minima([mesh], found[m], as_read) for m, mesh in enumerate(scene.meshes)]
    unbounded(monkeypatch)
    posed = [poses.pose_minima([mesh], found[m], as_read) for m, mesh in enumerate(scene.meshes)]
    for mine, theirs in zip(bounded, posed):
        assert np.array_equal(mine, theirs)


def test_a_blended_skin_refines_to_the_same_bytes(shared_meshes, tmp_path, monkeypatch):
    """RiggedSimple blends two joints along most of its length: only its vertices bound to
    one joint alone are bounded, and the result is the same."""
    source = shared_meshes / SAMPLES / "RiggedSimple/glTF-Binary/RiggedSimple.glb"
    settings = RefineSettings(theta=0.99, poses="keyframes")
    refine_file(source, tmp_path / "bounded.glb", settings)
    unbounded(monkeypatch)
    refine_file(source, tmp_path / "posed.glb", settings)
    assert (tmp_path / "bounded.glb").read_bytes() == (tmp_path / "posed.glb").read_bytes()


@pytest.mark.parametrize("theta", [0.875, 0.96875])
def test_a_rigid_character_simplifies_to_the_same_bytes(tmp_path, monkeypatch, theta):
    """simplify checks every collapse in every pose: rows of one joint are bounded there
    too (``simplify.posed_sets``), with the same result."""
    from meshprep.simplify import simplify_file

    source = rigid_limbs_file(tmp_path / "limbs.glb")
    settings = RefineSettings(theta=theta, poses="keyframes")
    simplify_file(source, tmp_path / "bounded.glb", settings, "1%")
    unbounded(monkeypatch)
    simplify_file(source, tmp_path / "posed.glb", settings, "1%")
    bounded = (tmp_path / "bounded.glb").read_bytes()
    assert bounded == (tmp_path / "posed.glb").read_bytes()
    refine_file(source, tmp_path / "refined.glb", settings)
    faces = [len(io.load(tmp_path / name).meshes[0].faces) for name in ("bounded.glb", "refined.glb")]
    assert faces[0] < faces[1]  # it did simplify


@pytest.mark.parametrize("sample", ["rigid", "RiggedSimple/glTF-Binary/RiggedSimple.glb",
                                    "Fox/glTF-Binary/Fox.glb"])
def test_posed_checks_posed_on_demand_simplify_as_the_arrays_do(shared_meshes, tmp_path,
                                                              monkeypatch, sample):
    """A mesh whose normals in every pose would take more than POSED_ARRAY_BYTES is posed
    for the vertices each check asks for instead: the same numbers, the same file."""
    import meshprep.simplify as simplifier

    source = (rigid_limbs_file(tmp_path / "limbs.glb") if sample == "rigid"
              else shared_meshes / SAMPLES / sample)
    settings = RefineSettings(theta=0.96875, poses="keyframes")
    simplifier.simplify_file(source, tmp_path / "arrays.glb", settings, "1%")
    monkeypatch.setattr(simplifier, "POSED_ARRAY_BYTES", 0)
    simplifier.simplify_file(source, tmp_path / "on-demand.glb", settings, "1%")
    assert (tmp_path / "arrays.glb").read_bytes() == (tmp_path / "on-demand.glb").read_bytes()


def test_a_skin_naming_a_joint_it_lacks_is_one_line(tmp_path):
    """The bounds look at the joints before posing does: a joint index past the skin's
    joints is still the posing's one-line error, not an internal one."""
    from click.testing import CliRunner
    from meshprep_cli.commands import main
    from test_poses import bent_skin_file

    path = bent_skin_file(tmp_path / "bent.glb")
    data = bytearray(path.read_bytes())
    joints = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]], np.uint8).tobytes()
    at = data.find(joints)
    data[at + 4] = 9  # vertex 1 names joint 9 of a 2-joint skin
    path.write_bytes(bytes(data))
    for command in (["inspect", str(path)], ["refine", str(path), str(tmp_path / "out.glb"),
                                             "--theta", "0.9"]):
        result = CliRunner().invoke(main, command)
        assert result.exit_code == 1
        assert "names joint 9, its skin has 2" in result.output
        assert "internal error" not in result.output and "Traceback" not in result.output
    assert not (tmp_path / "out.glb").exists()


def test_skins_of_the_same_joints_and_binds_are_posed_once_and_alike(shared_meshes, tmp_path):
    """BrainStem gives each of its 59 nodes a skin of its own, all of the same joints and
    inverse binds: those are posed once (``_Drawing.same_skin``), to the same poses."""
    import pygltflib

    source = shared_meshes / SAMPLES / "RiggedSimple/glTF-Binary/RiggedSimple.glb"
    document = pygltflib.GLTF2().load(str(source))
    document.skins.append(pygltflib.Skin(**{k: v for k, v in vars(document.skins[0]).items()
                                            if k in ("joints", "inverseBindMatrices", "skeleton")}))
    skinned = next(node for node in document.nodes if node.skin is not None)
    skinned.skin = 1
    copy = tmp_path / "two-skins.glb"
    document.save(str(copy))
    scene, twin = io.load(source), io.load(copy)
    drawing = poses._Drawing(twin.document["gltf"], twin.document["buffers"], copy)
    assert drawing.same_skin == [0, 0]
    mine, theirs = poses.scene_poses(scene, "keyframes"), poses.scene_poses(twin, "keyframes")
    assert [len(p) for p in mine] == [len(p) for p in theirs]
    for ours, copied in zip(mine[0], theirs[0]):
        assert np.array_equal(ours.linear, copied.linear) and ours.label == copied.label
