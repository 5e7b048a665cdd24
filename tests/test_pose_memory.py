"""The refiner's poses in bounded memory: posed normals evaluated on demand, a block of
poses at a time, for the faces a check asks for; the same results as every pose's
normals held, and as every set checked one by one."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
import trimesh
from test_poses import SAMPLES

from meshprep import io, pipeline, poses
from meshprep.analysis import face_cos_phi, face_edge_dots
from meshprep.mesh import Mesh
from meshprep.normals import as_float32
from meshprep.refine import Criterion, refine
from meshprep.refine.criterion import ArraySets

SKINNED = ("RiggedSimple/glTF-Binary/RiggedSimple.glb",
           "AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb")


class _HeldPoses:
    """The hook's posings with every pose's normals of every vertex held, (P, V, 3) each."""

    def __init__(self, hook: pipeline._PoseHook) -> None:
        self.hook = hook

    def __call__(self, mesh: Mesh) -> list[ArraySets]:
        every = np.arange(mesh.vertex_count)
        return [ArraySets(np.concatenate(list(posing.blocks(every, 0))), as_read=True)
                for posing in self.hook(mesh)]


@pytest.mark.parametrize("sample", SKINNED)
@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_poses_streamed_a_pose_at_a_time_refine_as_every_pose_held(shared_meshes, monkeypatch,
                                                                   sample, triangles):
    scene = io.load(shared_meshes / SAMPLES / sample)
    found = poses.scene_poses(scene)[0]
    (mesh,) = scene.meshes[:1]
    assert len(found) > 1
    def hook() -> pipeline._PoseHook:
        return pipeline._PoseHook(found, mesh.vertex_count, None, np.zeros(mesh.vertex_count, bool))

    held, _ = refine(mesh, 0.999, pose_normals=_HeldPoses(hook()), triangles=triangles)
    monkeypatch.setattr(poses, "BLOCK_BYTES", 1)  # blocks of one pose
    streamed, _ = refine(mesh, 0.999, pose_normals=hook(), triangles=triangles)
    assert streamed.face_count > mesh.face_count
    for key in ("positions", "faces", "normals"):
        assert np.array_equal(getattr(streamed, key), getattr(held, key))


def _stretched_sphere_poses(count: int) -> tuple[Mesh, list[poses.Pose]]:
    """An icosphere and ``count`` node poses, each its own non-uniform scale."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    mesh = Mesh(positions=np.asarray(sphere.vertices, float), faces=np.asarray(sphere.faces, np.int64),
                normals=np.asarray(sphere.vertex_normals, float))
    found = [poses.Pose({"animation": None, "time": None, "node": str(k), "instance": None},
                        np.diag([1.0 + k / count, 1.0, 1.0 - 0.5 * k / count]))
             for k in range(1, count + 1)]
    return mesh, found


def test_refining_in_many_poses_holds_no_pose_by_vertex_array(monkeypatch):
    """2,000 poses of 642 vertices are 31 MB of posed normals; refined in blocks of 1 MiB,
    the refiner's memory stays a fraction of that (it held all of them before)."""
    mesh, found = _stretched_sphere_poses(2000)
    monkeypatch.setattr(poses, "BLOCK_BYTES", 1 << 20)
    hook = pipeline._PoseHook(found, mesh.vertex_count, None, np.zeros(mesh.vertex_count, bool))
    tracemalloc.start()
    try:
        refined, _ = refine(mesh, 0.95, pose_normals=hook)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert refined.face_count > mesh.face_count
    assert peak < len(found) * mesh.vertex_count * 24 / 3
    lowest = poses.pose_minima([refined], found).min()
    assert lowest >= 0.95


def test_the_batched_checks_are_the_set_by_set_checks():
    """cos φ, the split decision and pair dots over sets in blocks equal the minimum of
    face_cos_phi, face_edge_dots and the pair dots of each set alone, exactly (pair dots
    where the mesh's own normals meet Θ)."""
    rng = np.random.default_rng(3)
    sets = rng.normal(size=(7, 400, 3))
    sets /= np.linalg.norm(sets, axis=2, keepdims=True)
    faces = rng.integers(0, 400, (900, 3))
    first, second = rng.integers(0, 400, (2, 300))
    theta = float(np.median(face_cos_phi(sets[3], faces)[0]))
    batched = Criterion([sets[0]], theta, False, [ArraySets(sets[1:])])
    one_by_one = [Criterion([normals], theta, False) for normals in sets]
    assert np.array_equal(batched.cos_phi(faces),
                          np.min([c.cos_phi(faces) for c in one_by_one], axis=0))
    assert np.array_equal(batched.edges_failing(faces),
                          np.any([face_edge_dots(n, faces) < theta for n in sets], axis=0))
    # pair dots: exact where the mesh's own pair meets Θ; where it fails, the pair is not
    # posed (only a bound below is given) and fails all the same
    dots, exact = batched.pair_dots(first, second), np.min(
        [c.pair_dots(first, second) for c in one_by_one], axis=0)
    own = one_by_one[0].pair_dots(first, second) >= theta
    assert 0 < own.sum() < len(own)
    assert np.array_equal(dots[own], exact[own])
    assert (dots[~own] <= exact[~own]).all() and (dots[~own] < theta).all()


def _every_form_minima(mesh: Mesh, found: list[poses.Pose]) -> np.ndarray:
    """(P,) lowest cos φ over every face and every form a reader holds posed normals in
    (as computed, float32, and each scaled to unit length), all computed in full."""
    out = []
    for normals in poses.posed_normals(mesh, found):
        single = as_float32(normals)
        forms = [normals, single,
                 *(f / np.linalg.norm(f, axis=1, keepdims=True) for f in (normals, single))]
        low = 1.0
        for form in forms:
            for i, j in ((0, 1), (1, 2), (2, 0)):
                a, b = form[mesh.faces[:, i]], form[mesh.faces[:, j]]
                low = min(low, float((a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]).min()))
        out.append(low)
    return np.array(out)


@pytest.mark.parametrize("sample", SKINNED)
def test_as_read_minima_near_the_lowest_are_the_minima_of_every_form(shared_meshes, sample):
    """pose_minima reads the float32 forms of the edges near each pose's lowest only; the
    minima are those of every form of every face (to a rounding of the test's own sums)."""
    scene = io.load(shared_meshes / SAMPLES / sample)
    found = poses.scene_poses(scene)[0]
    mesh = scene.meshes[0]
    windowed = poses.pose_minima([mesh], found, as_read=True)[0]
    plain = poses.pose_minima([mesh], found)[0]
    every = _every_form_minima(mesh, found)
    assert np.all(windowed <= plain) and (windowed < plain).any()  # the forms do read lower
    assert np.allclose(windowed, every, rtol=0, atol=4e-16)
