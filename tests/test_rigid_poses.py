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

import importlib
import json
from pathlib import Path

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


def rigid_limbs_file(path, stretch: float = 0.03, keyframes: int = 24, bands: bool = True):
    """A smooth sphere cut into three bands by height, each vertex bound to one joint of a
    chain: the middle joint swings about z, the top one also stretches by up to
    ``stretch`` along y (so its band's turn is not 0). ``bands`` False: every vertex
    bound to the middle joint."""
    sphere = trimesh.creation.icosphere(3)
    band = np.digitize(sphere.vertices[:, 1], [-0.35, 0.35]) if bands else \
        np.ones(len(sphere.vertices), dtype=np.int64)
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
    simplifier = importlib.import_module("meshprep.simplify")  # (meshprep.simplify: the API function)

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


# Between the keyframes (``--poses animation``): the proof leaves out edges of one joint


def dense_edge_dots(scene, between: int = 63) -> np.ndarray:
    """(E,) the lowest dot of each edge's posed unit normals at the keyframes and
    ``between`` times inside every interval, in the order of ``poses.edges_of``."""
    mesh = scene.meshes[0]
    edges = poses.edges_of(mesh.faces, mesh.vertex_count)
    normals = poses.posed_normals(mesh, poses.scene_poses(scene, "keyframes", between)[0])
    return np.einsum("pij,pij->pi", normals[:, edges[:, 0]], normals[:, edges[:, 1]]).min(axis=0)


def rigid_lows(scene) -> np.ndarray:
    from meshprep import motion

    document = scene.document["gltf"]
    drawing = poses._Drawing(document, scene.document["buffers"], Path(scene.source))
    channels = drawing.channels(document.animations[0])
    mesh = scene.meshes[0]
    return motion._rigid_lows(mesh, 0, drawing, motion._node_conditions(drawing, channels),
                              poses.edges_of(mesh.faces, mesh.vertex_count))


def test_the_node_tree_bounds_every_joint_s_distortion_between_keyframes(tmp_path):
    """A joint's condition number at 16 times in every interval (its scale stretching
    by up to 20 %, under a swinging parent) stays within the bound of the tree's scales,
    and reaches it where the stretch peaks."""
    from meshprep import motion

    scene = io.load(rigid_limbs_file(tmp_path / "limbs.glb", stretch=0.2))
    document = scene.document["gltf"]
    drawing = poses._Drawing(document, scene.document["buffers"], Path(scene.source))
    channels = drawing.channels(document.animations[0])
    bound = motion._node_conditions(drawing, channels)
    keys = np.unique(np.concatenate([c[2] for c in channels]))
    times = np.concatenate([np.linspace(a, b, 16, endpoint=False) for a, b in zip(keys, keys[1:])])
    (_, joints, *_), = list(drawing.draws(channels, times))
    world = joints[:, 0] @ np.linalg.inv(drawing.inverse_binds[0])  # (T, J, 3, 3) joints' world maps
    kappa = np.linalg.cond(world.reshape(-1, 3, 3)).reshape(len(times), -1)
    assert (kappa <= bound[document.skins[0].joints] * (1 + 1e-12)).all()
    assert kappa[:, 2].max() > bound[document.skins[0].joints[2]] * (1 - 1e-3)
    assert bound[1] == pytest.approx(1.0) and bound[2] == pytest.approx(1.0)  # turns alone


@pytest.mark.parametrize("stretch", [0.0, 0.03, 0.2])
def test_an_edge_of_one_joint_stays_above_its_rigid_bound_between_keyframes(tmp_path, stretch):
    """Every edge whose ends are bound to one joint alone is, at every time sampled 64 per
    interval, at or above its bound from rest; on joints that only turn the bound is
    that rest dot (within 10⁻⁸); edges across two joints have none."""
    scene = io.load(rigid_limbs_file(tmp_path / "limbs.glb", stretch=stretch))
    lows, dense = rigid_lows(scene), dense_edge_dots(scene)
    mesh = scene.meshes[0]
    edges = poses.edges_of(mesh.faces, mesh.vertex_count)
    group, _ = poses.joint_groups(mesh, 3)
    same = group[edges[:, 0]] == group[edges[:, 1]]
    assert same.mean() > 0.8 and np.isneginf(lows[~same]).all()
    assert (lows[same] <= dense[same]).all()
    turning = same & (group[edges[:, 0]] < 4)  # joints 0 and 1: no scale
    assert np.abs(lows[turning] - dense[turning]).max() < 1e-8
    if stretch:
        top = same & ~turning
        assert (dense[top] - lows[top]).max() > 1e-3 * stretch  # the stretch costs bound


@pytest.mark.parametrize("bands", [True, False])
def test_the_proof_between_keyframes_leaves_out_rigid_edges_to_the_same_verdicts(
        tmp_path, monkeypatch, bands):
    """With the rigid bound, the proof between keyframes samples only the edges across
    joints (none on a mesh of one joint, where the bound is the lowest's or a target is
    proven), and says what it says without it: a bound at
    most the motion's lowest, within 2⁻¹¹ of it, and a target 2⁻⁹ below it proven, 2⁻⁹
    above it failed."""
    from meshprep import motion

    scene = io.load(rigid_limbs_file(tmp_path / "limbs.glb", stretch=0.03, bands=bands))
    truth = float(dense_edge_dots(scene, 255).min())
    found, pairs, honest = {}, [], motion._edge_bounds

    def counted(*args, **kwargs):
        low, dot = honest(*args, **kwargs)
        pairs.append(low.size)
        return low, dot

    monkeypatch.setattr(motion, "_edge_bounds", counted)
    for kind in ("bounded", "sampled"):
        pairs.clear()
        (close,) = motion.between_bounds(scene)
        (proven,) = motion.between_bounds(scene, target=truth - 2**-9)
        found[kind] = sum(pairs)  # (step, edge) pairs evaluated
        (failed,) = motion.between_bounds(scene, target=truth + 2**-9)  # (samples its edges)
        assert truth - 2**-11 <= close["cos_phi"] <= truth
        assert proven["cos_phi"] >= truth - 2**-9 and not proven["failing"]
        assert failed["failing"] and failed["cos_phi"] < truth + 2**-9
        monkeypatch.setattr(motion, "_rigid_lows", lambda *_: None)
    assert found["bounded"] < found["sampled"] / 3
    if not bands:
        assert found["bounded"] == 0


def test_a_rigid_character_refines_for_its_motion_to_the_same_mesh(tmp_path, monkeypatch):
    """``refine --poses animation`` of the rigid character: the same mesh with and without
    the rigid bound in its proof; the tag's Θ, the proven bound, is at least as high
    with it (a closer bound), and true at 255 times per interval."""
    from meshprep import motion

    source = rigid_limbs_file(tmp_path / "limbs.glb")
    settings = RefineSettings(theta=0.96875, poses="animation")
    refine_file(source, tmp_path / "bounded.glb", settings)
    monkeypatch.setattr(motion, "_rigid_lows", lambda *_: None)
    refine_file(source, tmp_path / "sampled.glb", settings)
    bounded, sampled = (io.load(tmp_path / name) for name in ("bounded.glb", "sampled.glb"))
    for field in ("positions", "normals", "faces"):
        assert np.array_equal(getattr(bounded.meshes[0], field), getattr(sampled.meshes[0], field))
    tags, theirs = bounded.meshes[0].tags, sampled.meshes[0].tags
    assert tags["poses"]["mode"] == "animation"
    assert dense_edge_dots(bounded, 255).min() >= tags["theta"] >= theirs["theta"] >= 0.96875


def test_a_part_s_skin_weight_rows_are_those_it_would_build(tmp_path):
    """The proof's halvings pose a few vertices at a time from rows of the weights made
    once: the same sparse rows as weights built for those vertices alone."""
    from meshprep import motion

    mesh = io.load(rigid_limbs_file(tmp_path / "limbs.glb")).meshes[0]
    part = motion._Part(mesh, poses.edges_of(mesh.faces, mesh.vertex_count)[::3])
    vertices = np.random.default_rng(1).choice(part.mesh.vertex_count, 40, replace=False)
    rows = part.skin_weights(3, vertices)
    built = poses._weight_matrix(poses._posing_part(part.mesh, vertices), 3)
    for field in ("data", "indices", "indptr"):
        assert np.array_equal(getattr(rows, field), getattr(built, field))


def test_a_proof_from_rest_alone_says_so(tmp_path):
    """A character of one joint is proven between keyframes without a sample: ``refine``
    and ``inspect`` say it was proven from rest, over the whole motion (the JSON gives no
    time: the bound holds at every one), and ``check`` calls the tag true."""
    from click.testing import CliRunner
    from meshprep_cli.commands import main

    source = rigid_limbs_file(tmp_path / "limbs.glb", bands=False)
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.96875",
                                       "--poses", "animation"])
    assert result.exit_code == 0, result.output
    assert "between keyframes (proven from rest: every edge turns with one joint" in result.output
    text = CliRunner().invoke(main, ["inspect", str(out), "--poses", "animation"]).output
    assert "between keyframes (proven from rest" in text and "over its whole motion" in text
    assert " near t = " not in text.split("between keyframes (proven from rest")[1].splitlines()[0]
    report = json.loads(CliRunner().invoke(main, ["inspect", str(out), "--poses", "animation",
                                                  "--json"]).output)
    proven = report["poses"]["between_proven"]
    assert proven["samples"] == 0 and proven["time"] is None
    assert check_file(out)["ok"]


@pytest.mark.parametrize("case", ["rigid", "rigid tilted", "rigid quantized", "RiggedSimple", "Fox"])
def test_check_measures_only_faces_that_can_be_low_to_the_same_verdict(shared_meshes, tmp_path,
                                                                       monkeypatch, case):
    """``check`` poses only the faces that can be a pose's lowest or below the tag's Θ in
    some reader (``poses.faces_that_can_be_low``): its entries are the same as when it
    poses every face, for a true tag, a false one (a normal tilted after refining: the
    same count below), normals stored as snorm16, a blended skin and a faceted one (no
    face posed)."""
    from meshprep.check import check_scene

    source = (shared_meshes / SAMPLES / f"{case}/glTF-Binary/{case}.glb"
              if case in ("RiggedSimple", "Fox") else rigid_limbs_file(tmp_path / "limbs.glb"))
    refined = tmp_path / "refined.glb"
    extra = {"normal_bits": 16} if case == "rigid quantized" else {}
    refine_file(source, refined, RefineSettings(theta=0.96875, poses="keyframes", **extra))
    scene = io.load(refined)
    if case == "rigid tilted":
        mesh = scene.meshes[0]
        tilted = mesh.normals.copy()
        tilted[np.argmax(mesh.positions[:, 1])] = trimesh.unitize([0.3, 1.0, 0.0])  # (top band)
        scene = scene.with_meshes([type(mesh)(**{**vars(mesh), "normals": tilted})])
    chosen, honest = [], poses.faces_that_can_be_low

    def counted(mesh, *args):
        found = honest(mesh, *args)
        chosen.append((len(found), len(mesh.faces)))
        return found

    monkeypatch.setattr(poses, "faces_that_can_be_low", counted)
    fewer = check_scene(scene)
    monkeypatch.setattr(poses, "faces_that_can_be_low", lambda mesh, *_: np.arange(len(mesh.faces)))
    assert fewer == check_scene(scene)
    assert fewer[0]["status"] == ("false" if case == "rigid tilted" else "true")
    if case == "rigid tilted":
        assert fewer[0]["below"] > 0
    if case.startswith("rigid"):  # (the icosphere's many faces tied at its lowest are kept)
        kept, faces = map(sum, zip(*chosen))
        assert kept < 0.6 * faces


def test_draws_of_some_meshes_evaluate_only_the_nodes_they_read(tmp_path):
    """The proof between keyframes asks for the draws of the meshes it poses, and of a
    skin for the joints their vertices weigh: only those nodes and their ancestors are
    evaluated, to the same numbers as the whole tree."""
    import pygltflib

    document = pygltflib.GLTF2().load(str(rigid_limbs_file(tmp_path / "limbs.glb")))
    document.meshes.append(pygltflib.Mesh(name="hat", primitives=document.meshes[0].primitives))
    document.nodes.append(pygltflib.Node(name="hat", mesh=1))
    document.nodes[3].children = [4]  # the hat rides on the neck, unskinned
    path = tmp_path / "hat.glb"
    document.save(str(path))
    scene = io.load(path)
    drawing = poses._Drawing(scene.document["gltf"], scene.document["buffers"], path)
    channels = drawing.channels(scene.document["gltf"].animations[0])
    at = np.linspace(0.0, 2.3, 37)
    whole = list(drawing.draws(channels, at))
    for mesh, nodes in ((0, [0, 1, 2, 3]), (1, [1, 2, 3, 4])):
        needed, _ = drawing._reading(frozenset([mesh]))
        assert np.flatnonzero(needed).tolist() == nodes
        (mine,) = drawing.draws(channels, at, frozenset([mesh]))
        (theirs,) = [draw for draw in whole if draw[0] == mesh]
        assert np.array_equal(mine[1], theirs[1]) and np.array_equal(mine[3], theirs[3])
    # of a skin, only the joints asked for (the hip alone: the rest of the chain not read)
    needed, _ = drawing._reading(frozenset([0]), {0: np.array([0])})
    assert np.flatnonzero(needed).tolist() == [0, 1]
    (mine,) = drawing.draws(channels, at, frozenset([0]), {0: np.array([0, 2])})
    (theirs,) = [draw for draw in whole if draw[0] == 0]
    assert np.array_equal(mine[1][:, :, [0, 2]], theirs[1][:, :, [0, 2]])
    assert not mine[1][:, :, 1].any()


def test_a_few_vertices_are_posed_by_the_joints_they_weigh_to_the_same_numbers(tmp_path):
    """The proof's halvings pose a few vertices at a time, inverting only the joint
    matrices their weights read: the same normals as posing the whole mesh."""
    from meshprep import motion

    scene = io.load(rigid_limbs_file(tmp_path / "limbs.glb"))
    mesh = scene.meshes[0]
    drawing = poses._Drawing(scene.document["gltf"], scene.document["buffers"], Path(scene.source))
    channels = drawing.channels(scene.document["gltf"].animations[0])
    part = motion._Part(mesh, poses.edges_of(mesh.faces, mesh.vertex_count))
    _, joint = poses.joint_groups(mesh, 3)
    at = np.linspace(0.0, 2.3, 29)
    for band in range(3):
        few = np.flatnonzero(joint == band)[:7]
        ((_, (mine,), _),) = motion._posed_blocks(drawing, channels, at, [(0, 0, part, few, 1, None)])
        ((_, (whole,), _),) = motion._posed_blocks(drawing, channels, at, [(0, 0, part, None, 1, None)])
        assert np.array_equal(mine, whole[:, few])


def test_inverse_bind_matrices_past_the_skin_s_joints_are_not_read(tmp_path):
    """glTF lets a skin's inverseBindMatrices accessor hold more matrices than it has
    joints (count ≥ joints): the extra ones are not read. A character of one joint whose
    skin loses its last joint (three matrices, two joints) poses, and is proven between
    keyframes, as before (it was an internal error: the matrices were broadcast)."""
    import pygltflib

    from meshprep import motion

    document = pygltflib.GLTF2().load(str(rigid_limbs_file(tmp_path / "limbs.glb", bands=False)))
    blob = document.binary_blob()
    binds = np.tile(np.diag([1.0, 2.0, 1.0, 1.0]).astype(np.float32), (3, 1, 1))
    document.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob),
                                                     byteLength=binds.nbytes))
    document.accessors.append(pygltflib.Accessor(bufferView=len(document.bufferViews) - 1,
                                                 componentType=pygltflib.FLOAT, count=3,
                                                 type="MAT4"))
    document.skins[0].inverseBindMatrices = len(document.accessors) - 1
    document.set_binary_blob(blob + binds.tobytes())
    document.buffers[0].byteLength = len(document.binary_blob())
    paths = [tmp_path / "three.glb", tmp_path / "two.glb"]
    document.save(str(paths[0]))
    document.skins[0].joints = document.skins[0].joints[:2]  # every vertex is on joint 1
    document.save(str(paths[1]))
    scenes = [io.load(path) for path in paths]
    minima = [poses.pose_minima(scene.meshes, poses.scene_poses(scene)[0]) for scene in scenes]
    assert np.array_equal(*minima) and minima[0].min() < 0.99  # (the bind's stretch shows)
    bounds = [motion.between_bounds(scene)[0]["cos_phi"] for scene in scenes]
    assert bounds[0] == bounds[1]
