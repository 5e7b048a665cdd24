"""Scenes of many nodes, instances, meshes and keyframes: evaluated in batches, equal
meshes refined once (the refiner's poses in bounded memory: tests/test_pose_memory.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib
import pytest
from test_poses import SAMPLES, Builder, bend_triangle

from meshprep import io, pipeline, poses
from meshprep.errors import MeshprepError

RIGGED = SAMPLES / "RiggedSimple/glTF-Binary/RiggedSimple.glb"


def test_equal_meshes_are_refined_once_and_keep_their_names(shared_meshes, monkeypatch):
    scene = io.load(shared_meshes / RIGGED)
    (mesh,) = scene.meshes
    found = poses.scene_poses(scene)[0]
    other = mesh.copy()
    other.name, other.info = "copy", {**mesh.info, "source_mesh": 7}
    calls = []
    refine = pipeline.refine
    monkeypatch.setattr(pipeline, "refine", lambda *a, **k: calls.append(1) or refine(*a, **k))
    meshes, reports = pipeline.refine_meshes([mesh, other], 0.96875, mesh_poses=[found, found])
    assert len(calls) == 1 and [r["name"] for r in reports] == [mesh.name, "copy"]
    assert [m.name for m in meshes] == [mesh.name, "copy"]
    assert meshes[1].info["source_mesh"] == 7
    for key in ("positions", "faces", "normals"):
        assert np.array_equal(getattr(meshes[0], key), getattr(meshes[1], key))
    assert meshes[0].face_count > mesh.face_count
    # the same mesh in other poses is refined again
    calls.clear()
    pipeline.refine_meshes([mesh, other], 0.96875, mesh_poses=[found, found[:1]])
    assert len(calls) == 2


def test_many_nodes_give_one_pose_each(tmp_path: Path):
    """Every node with its own non-uniform scale is one pose, in node order (the first,
    unscaled, acts as mesh space and is left out), each measured as it is alone."""

    builder = Builder()
    primitive, _ = bend_triangle(builder, morph=False)
    document = builder.document
    document.meshes = [pygltflib.Mesh(name="t", primitives=[primitive])]
    stretch = np.linspace(1.0, 3.0, 500)
    document.nodes = [pygltflib.Node(mesh=0, scale=[float(s), 1.0, 1.0]) for s in stretch]
    document.scenes, document.scene = [pygltflib.Scene(nodes=list(range(500)))], 0
    scene = io.load(builder.save(tmp_path / "nodes.glb"))
    (found,) = poses.scene_poses(scene)
    assert [p.label["node"] for p in found] == [f"node {i}" for i in range(1, 500)]
    minima = poses.pose_minima(scene.meshes, found)[0]
    alone = [poses.pose_minima(scene.meshes, [p])[0, 0] for p in found]
    assert np.array_equal(minima, alone)


def test_a_hundred_thousand_nodes_pose_as_the_reference_draws_them(tmp_path: Path):
    """Issue 19: ``inspect`` of one triangle drawn by 100,000 nodes did not finish in 120 s
    (pygltflib's JSON decoding; 10,000 took 23 s). Here 100,000 nodes in a tree 17 levels
    deep (node i the child of node (i - 1) // 2), each with its own turn and non-uniform
    scale, load and give one pose per node in node order, and the minima of a sample of
    them equal the tests' own reader's, each node's world matrix multiplied up its chain."""
    from gltf_reference import Gltf, _local, min_cos_phi

    count = 100_000
    builder = Builder()
    leaning = np.array([[-0.2, -0.2, 1.0], [0.2, 0.0, 1.0], [0.0, 0.2, 1.0]])  # cos φ ≈ 0.96
    primitive = pygltflib.Primitive(attributes=pygltflib.Attributes(
        POSITION=builder.accessor(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])),
        NORMAL=builder.accessor(leaning / np.linalg.norm(leaning, axis=1, keepdims=True))))
    builder.document.meshes = [pygltflib.Mesh(name="t", primitives=[primitive])]
    builder.document.nodes = [pygltflib.Node(mesh=0)]
    builder.document.scenes, builder.document.scene = [pygltflib.Scene(nodes=[0])], 0
    gltf = Gltf(builder.save(tmp_path / "one.glb"))
    rng = np.random.default_rng(19)
    turns = rng.normal(size=(count, 4))
    scales = rng.uniform(0.5, 2.0, (count, 3))
    gltf.json["nodes"] = [
        {"mesh": 0, "rotation": turn.tolist(), "scale": scale.tolist(),
         "translation": [float(i), 0.0, 0.0],
         **({"children": [c for c in (2 * i + 1, 2 * i + 2) if c < count]} if 2 * i + 1 < count
            else {})}
        for i, (turn, scale) in enumerate(zip(turns / np.linalg.norm(turns, axis=1, keepdims=True),
                                              scales))]
    scene = io.load(gltf.save_glb(tmp_path / "nodes.glb"))
    (found,) = poses.scene_poses(scene)
    assert [p.label["node"] for p in found] == [f"node {i}" for i in range(count)]
    minima = poses.pose_minima(scene.meshes, found)[0]
    normals = gltf.accessor(gltf.json["meshes"][0]["primitives"][0]["attributes"]["NORMAL"])
    for node in [0, 1, 2, count - 1, *rng.integers(0, count, 200)]:
        world, up = np.eye(4), int(node)
        while True:
            world = _local(gltf.json["nodes"][up], {}, up) @ world
            if up == 0:
                break
            up = (up - 1) // 2
        drawn = normals @ np.linalg.inv(world[:3, :3])  # n M⁻¹ = (M⁻ᵀ nᵀ)ᵀ
        assert minima[node] == pytest.approx(min_cos_phi(drawn, np.array([[0, 1, 2]])), abs=1e-12)
    assert minima.min() < 0.5 < minima.max()  # the poses differ widely


def test_pose_work_over_the_limit_is_refused_at_once(shared_meshes, monkeypatch):
    """Issue 19: the work (poses × faces) is planned like the face limit: over the limit,
    refused before any measurement or round, with the numbers; within it, done."""
    from meshprep.refine import Knobs, limits, rounds

    scene = io.load(shared_meshes / RIGGED)
    (mesh,) = scene.meshes
    (found,) = poses.scene_poses(scene)
    work = len(found) * mesh.face_count

    def never(*_):
        raise AssertionError("measured")
    with monkeypatch.context() as patch:
        patch.setattr(rounds, "Criterion", never)
        with pytest.raises(MeshprepError, match=rf"^{len(found)} poses × {mesh.face_count:,} faces "
                                                rf"are {work:,} face measurements, more than "
                                                rf"the limit of {work - 1:,}: measure fewer"):
            pipeline.refine_meshes([mesh], 0.96875, mesh_poses=[found],
                                   knobs=Knobs(max_pose_work=work - 1))
    # the input's faces fit, the faces refinement must reach do not: refused at round 0
    least = max(limits._least_faces(mesh.normals, mesh.faces, 0.9999, False),
                limits._least_faces_by_area(mesh.normals, mesh.faces, 0.9999)[0])
    with monkeypatch.context() as patch:
        patch.setattr(rounds, "_cut_edges", never)
        with pytest.raises(MeshprepError, match=rf"poses × at least {least:,} faces \("):
            pipeline.refine_meshes([mesh], 0.9999, mesh_poses=[found],
                                   knobs=Knobs(max_pose_work=len(found) * least - 1))
    meshes, _ = pipeline.refine_meshes([mesh], 0.96875, mesh_poses=[found],
                                       knobs=Knobs(max_pose_work=100 * work))
    assert meshes[0].face_count > mesh.face_count
    # inspect plans the same work
    monkeypatch.setattr(limits, "MAX_POSE_WORK", work - 1)
    with pytest.raises(MeshprepError, match=rf"{len(found)} poses × {mesh.face_count:,} faces of "
                                            rf"mesh {mesh.name!r}"):
        poses.scene_summary(scene)
    monkeypatch.setattr(limits, "MAX_POSE_WORK", work)
    assert poses.scene_summary(scene)[1]["count"] == 1 + len(found)
