"""Scenes of many nodes, instances, meshes and keyframes: evaluated in batches, equal
meshes refined once (the refiner's poses in bounded memory: tests/test_pose_memory.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib
from test_poses import SAMPLES, Builder, bend_triangle

from meshprep import io, pipeline, poses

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
