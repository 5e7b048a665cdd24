"""A tag's Θ over poses is the Θ asked for: the refiner checks posed normals near Θ in
the forms the tag measures them in (stored, unit, less the float32 normalizations' spread)."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest
import trimesh
from test_poses import Builder

import meshprep
from meshprep.pipeline import RefineSettings, refine_file


def _scene(scale: float) -> trimesh.Scene:
    """An icosphere drawn as it is and by a node scaled ``scale`` along y."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    scene = trimesh.Scene()
    scene.add_geometry(sphere, node_name="plain")
    scene.add_geometry(sphere, node_name="scaled", transform=np.diag([1.0, scale, 1.0, 1.0]))
    return scene


@pytest.mark.parametrize("scale", [2.0, 5.0])
def test_a_trimesh_node_scaled_non_uniformly_is_tagged_the_theta_asked(scale):
    """Reproduces the session's finding: refined to 0.999 in poses, a node scale of 5 was
    tagged 0.9989987 (the posed faces met Θ in float64, the tag reads them lower)."""
    refined, _ = meshprep.prepare(_scene(scale), theta=0.999)
    tags = [mesh.metadata["meshprep"]["theta"] for mesh in refined.geometry.values()]
    assert len(tags) == 2 and min(tags) >= 0.999


def _sphere_glb(path, scales: dict[str, float]):
    """A GLB of an icosphere (subdivided twice, float32 normals) drawn by one node per
    ``scales`` entry, scaled that much along y."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    builder = Builder()
    primitive = pygltflib.Primitive(attributes=pygltflib.Attributes(
        POSITION=builder.accessor(sphere.vertices), NORMAL=builder.accessor(sphere.vertex_normals)),
        indices=builder.accessor(np.asarray(sphere.faces).reshape(-1), pygltflib.UNSIGNED_INT))
    builder.document.meshes = [pygltflib.Mesh(name="sphere", primitives=[primitive])]
    builder.document.nodes = [pygltflib.Node(name=name, mesh=0, scale=[1.0, scale, 1.0])
                              for name, scale in scales.items()]
    builder.document.scenes = [pygltflib.Scene(nodes=list(range(len(scales))))]
    return builder.save(path)


@pytest.mark.parametrize("scale", [2.0, 5.0])
def test_a_gltf_node_scaled_non_uniformly_is_tagged_the_theta_asked(tmp_path, scale):
    """The same sphere as a glTF mesh (float32 normals) drawn by a plain node and by one
    scaled non-uniformly: its one tag was 0.9989991 at a scale of 2 before."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    path = _sphere_glb(tmp_path / "scaled.glb", {"plain": 1.0, "scaled": scale})
    refine_file(path, tmp_path / "out.glb", RefineSettings(theta=0.999))
    (mesh,) = meshprep.load(tmp_path / "out.glb").meshes
    assert mesh.face_count > len(sphere.faces) and mesh.tags["theta"] >= 0.999
    checked = meshprep.check(tmp_path / "out.glb")
    assert checked["ok"] and [entry["status"] for entry in checked["meshes"]] == ["true"]


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("scale", [2.0, 3.0])
def test_quantized_normals_drawn_by_a_scaled_node_are_tagged_the_theta_asked(tmp_path, scale, bits):
    """``--normal-bits`` on a mesh in one pose (a node scaled along y): the refiner got the
    stored forms and the posed normals as one plain array, without the as-read lowering of
    posed sets, and the tag was 0.9989988 at 0.999 (scale 3, 8 or 16 bits), on float
    normals (a mesh in poses was written with float normals whatever was asked)."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    path = _sphere_glb(tmp_path / "scaled.glb", {"scaled": scale})
    refine_file(path, tmp_path / "out.glb", RefineSettings(theta=0.999, normal_bits=bits))
    written = pygltflib.GLTF2().load(tmp_path / "out.glb")
    normal = written.accessors[written.meshes[0].primitives[0].attributes.NORMAL]
    assert normal.normalized and normal.componentType == {8: pygltflib.BYTE, 16: pygltflib.SHORT}[bits]
    (mesh,) = meshprep.load(tmp_path / "out.glb").meshes
    assert mesh.face_count > len(sphere.faces) and mesh.tags["theta"] >= 0.999
    assert meshprep.check(tmp_path / "out.glb")["ok"]


def test_quantized_normals_a_pose_stretches_past_theta_give_one_line_saying_so(tmp_path):
    """Squashed 5:1 by its node, a sphere's 8-bit normals stay up to 0.99845 apart however
    fine it gets (a pose stretches the quantization steps): one line that names the
    encoding it was measured on, nothing written; 16 bits reach Θ = 0.999."""
    path = _sphere_glb(tmp_path / "squashed.glb", {"squashed": 5.0})
    with pytest.raises(meshprep.MeshprepError) as caught:
        refine_file(path, tmp_path / "out.glb", RefineSettings(theta=0.999, normal_bits=8,
                                                               max_faces=400_000))
    message = str(caught.value)
    assert "\n" not in message and str(path) in message
    assert "8-bit snorm" in message and "poses" in message
    assert not (tmp_path / "out.glb").exists()
    refine_file(path, tmp_path / "out16.glb", RefineSettings(theta=0.999, normal_bits=16))
    assert meshprep.load(tmp_path / "out16.glb").meshes[0].tags["theta"] >= 0.999
