"""Skinned meshes are refined: new vertices blend their ends' joint influences (meshprep.skin)."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest

from meshprep import io, skin
from meshprep.mesh import Mesh
from meshprep.pipeline import RefineSettings, refine_file, refine_meshes
from meshprep.refine import refine

RIGGED = "gltf-samples/RiggedSimple/glTF-Binary/RiggedSimple.glb"


def bent_skinned_strip(sets: int = 1) -> Mesh:
    """A strip bent round the y axis (normals 0°..90°), each column bound to its own joints.

    Column c (of 5) is bound to joints g and g + 1, g = c // 2 (and, with two sets,
    g + 10 and g + 11), with weights that change from group to group: the edges between
    columns 0 and 1, and 2 and 3, have ends of identical influences.
    """
    angles = np.radians(np.linspace(0.0, 90.0, 5))
    positions, normals, joints, weights = [], [], [], []
    for c, angle in enumerate(angles):
        for y in (0.0, 1.0):
            positions.append([np.sin(angle), y, np.cos(angle)])
            normals.append([np.sin(angle), 0.0, np.cos(angle)])
            g = c // 2
            slots = [g, g + 1, 0, 0] + ([g + 10, g + 11, 0, 0] if sets == 2 else [])
            share = [0.7 - 0.2 * g, 0.3 + 0.2 * g, 0.0, 0.0]
            if sets == 2:
                share = [0.5 * s for s in share] * 2
            joints.append(slots)
            weights.append(share)
    faces = [[2 * c, 2 * c + 2, 2 * c + 3] for c in range(4)] + \
            [[2 * c, 2 * c + 3, 2 * c + 1] for c in range(4)]
    joints, weights = np.array(joints, float), np.array(weights)
    attributes = {f"JOINTS_{n}": joints[:, 4 * n:4 * n + 4] for n in range(sets)}
    attributes |= {f"WEIGHTS_{n}": weights[:, 4 * n:4 * n + 4] for n in range(sets)}
    return Mesh(positions=positions, faces=faces, normals=normals, attributes=attributes)


def skinned_positions(mesh: Mesh, joint_matrices: np.ndarray) -> np.ndarray:
    """Linear blend skinning: Σ_k w_k · J[j_k] · p, (V, 3)."""
    joints, weights = skin.influences(mesh.attributes)
    homogeneous = np.concatenate([mesh.positions, np.ones((mesh.vertex_count, 1))], axis=1)
    blended = np.einsum("vk,vkab->vab", weights, joint_matrices[joints])
    return np.einsum("vab,vb->va", blended, homogeneous)[:, :3]


def random_affine(rng: np.random.Generator, count: int) -> np.ndarray:
    matrices = np.tile(np.eye(4), (count, 1, 1))
    matrices[:, :3, :] += rng.normal(scale=0.3, size=(count, 3, 4))
    return matrices


def test_midpoint_keeps_the_largest_of_the_union_and_renormalizes() -> None:
    joints = np.array([[0, 1, 2, 3], [1, 4, 5, 6]])
    weights = np.array([[0.4, 0.3, 0.2, 0.1], [0.5, 0.2, 0.2, 0.1]])
    new_j, new_w = skin.midpoint_influences(joints, weights, np.array([0]), np.array([1]))
    # means: 1 -> 0.4, 0 -> 0.2, then 0.1 for joints 2, 4 and 5 (lower index first)
    assert new_j.tolist() == [[1, 0, 2, 4]]
    np.testing.assert_allclose(new_w, [[0.5, 0.25, 0.125, 0.125]], rtol=0, atol=1e-15)


def test_a_joint_missing_at_one_end_counts_zero_there() -> None:
    joints = np.array([[3, 0, 0, 0], [5, 0, 0, 0]])
    weights = np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    new_j, new_w = skin.midpoint_influences(joints, weights, np.array([0]), np.array([1]))
    assert new_j.tolist() == [[3, 5, 0, 0]]  # unused slots: joint 0, weight 0
    assert new_w.tolist() == [[0.5, 0.5, 0.0, 0.0]]


@pytest.mark.parametrize("levels", [255, 65535])
def test_quantized_weights_sum_to_exactly_one_level_count(levels: int) -> None:
    rng = np.random.default_rng(3)
    weights = rng.dirichlet(np.full(8, 0.4), size=2000)
    snapped = skin.quantize_weights(weights, levels)
    steps = snapped * levels
    np.testing.assert_array_equal(steps, np.rint(steps))
    assert (steps.sum(axis=1) == levels).all() and (steps >= 0).all()
    assert np.abs(snapped - weights).max() <= 4.5 / levels  # at most K/2 levels moved


@pytest.mark.parametrize("sets", [1, 2])
def test_refined_skin_sits_where_its_weights_put_it(sets: int) -> None:
    mesh = bent_skinned_strip(sets)
    out, report = refine(mesh, 0.999)
    assert report["rounds"] > 0 and out.vertex_count > mesh.vertex_count
    new = slice(mesh.vertex_count, None)
    joints, weights = skin.influences(out.attributes)
    np.testing.assert_allclose(weights[new].sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.array_equal(joints, np.rint(joints)) and joints.shape[1] == 4 * sets
    assert set(joints[new][weights[new] > 0].tolist()) <= set(
        skin.influences(mesh.attributes)[0].ravel().tolist())
    rng = np.random.default_rng(5)
    # Bind pose: every joint matrix is world · inverse bind = identity, so a vertex
    # (new ones included) stays where it is only if its weights sum to 1.
    inverse_binds = random_affine(rng, 16)
    bind = np.linalg.inv(inverse_binds) @ inverse_binds
    np.testing.assert_allclose(skinned_positions(out, bind), out.positions, atol=1e-12)
    # Any pose: a midpoint between ends of identical influences moves with them.
    pose = skinned_positions(out, random_affine(rng, 16))
    first, second = np.triu_indices(out.vertex_count, 1)
    same = (joints[first] == joints[second]).all(axis=1) & np.isclose(
        weights[first], weights[second], rtol=0, atol=1e-12).all(axis=1)
    first, second = first[same], second[same]
    middle = (out.positions[first] + out.positions[second]) / 2
    checked = 0
    for vertex in range(mesh.vertex_count, out.vertex_count):
        parents = np.flatnonzero((np.abs(middle - out.positions[vertex]).max(axis=1) < 1e-12)
                                 & (second < vertex))
        for p in parents:
            a, b = first[p], second[p]
            np.testing.assert_allclose(pose[vertex], (pose[a] + pose[b]) / 2, atol=1e-12)
            checked += 1
    assert checked >= 8  # the edges within columns 0-1 and 2-3, and their halves


def test_new_weights_go_on_the_stored_grid() -> None:
    mesh = bent_skinned_strip()
    mesh.attributes["WEIGHTS_0"] = np.rint(mesh.attributes["WEIGHTS_0"] * 255) / 255
    (out,), _ = refine_meshes([mesh], 0.999, weight_levels=[255])
    steps = out.attributes["WEIGHTS_0"][mesh.vertex_count:] * 255
    np.testing.assert_array_equal(steps, np.rint(steps))
    assert (steps.sum(axis=1) == 255).all()
    (floating,), _ = refine_meshes([mesh], 0.999)
    assert not np.array_equal(floating.attributes["WEIGHTS_0"] * 255,
                              np.rint(floating.attributes["WEIGHTS_0"] * 255))


def test_weight_levels_follow_the_accessor_type(shared_meshes) -> None:
    scene = io.load(shared_meshes / RIGGED)
    document, sources = scene.document["gltf"], scene.document["sources"]
    assert skin.weight_levels(document, sources) == [None]  # float weights
    weights = document.meshes[0].primitives[0].attributes.WEIGHTS_0
    document.accessors[weights].componentType = pygltflib.UNSIGNED_BYTE
    assert skin.weight_levels(document, sources) == [255]


def test_rigged_simple_is_refined_not_refused(shared_meshes, tmp_path) -> None:
    out = tmp_path / "rigged.glb"
    report = refine_file(shared_meshes / RIGGED, out, RefineSettings(theta=0.99, poses="rest"))
    assert report["faces_out"] > report["faces_in"]
    (before,), (after,) = io.load(shared_meshes / RIGGED).meshes, io.load(out).meshes
    joints, weights = skin.influences(after.attributes)
    new = slice(before.vertex_count, None)
    np.testing.assert_allclose(weights[new].sum(axis=1), 1.0, atol=1e-6)  # float32 storage
    assert joints.min() >= 0 and joints.max() < 2
    for key in before.attributes:
        np.testing.assert_array_equal(after.attributes[key][: before.vertex_count],
                                      before.attributes[key])
