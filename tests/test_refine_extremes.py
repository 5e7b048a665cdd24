"""meshprep.refine at the extremes: Θ near and at 1, float32 storage, and the memory limit."""

from __future__ import annotations

import re
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh
from test_refine import MESHES, bunny_scan, load

from meshprep import export, io
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene
from meshprep.refine import MAX_REACHABLE_THETA, limits, refine

EXTREME_THETAS = (0.999, 0.9999, 0.99999, 1 - 1e-6)


def real_patch(name: str, count: int = 10) -> Mesh:
    """``count`` faces of a real mesh (its own float64 normals), each failing Θ = 0.999.

    The faces with the smallest angles among those that fail, so that reaching
    1 − 10⁻⁶ stays a few hundred thousand faces.
    """
    (mesh,) = load(MESHES / name)
    cos_phi = face_cos_phi(mesh.normals, mesh.faces)[0]
    order = np.argsort(cos_phi)
    pick = order[np.searchsorted(cos_phi[order], 0.995):][:count]
    patch = mesh.copy()
    patch.faces, patch.face_groups = mesh.faces[pick], mesh.face_groups[pick]
    return patch


@pytest.mark.parametrize("name", ["spot.obj", "duck.glb"])
@pytest.mark.parametrize("theta", EXTREME_THETAS)
def test_refined_mesh_meets_theta_as_stored_in_float32(tmp_path: Path, name: str,
                                                        theta: float) -> None:
    patch = real_patch(name)
    assert not np.array_equal(patch.normals, patch.normals.astype(np.float32))
    out, report = refine(patch, theta, max_faces=10**7)
    assert report["rounds"] > 0
    stored = out.normals.astype(np.float32).astype(np.float64)
    assert face_cos_phi(stored, out.faces)[0].min() >= theta
    assert face_cos_phi(out.normals, out.faces)[0].min() >= theta
    tags = export.make_tags([out], theta)  # refused before: "the mesh meets only Θ = ..."
    assert tags["theta"] >= theta
    target = tmp_path / "out.glb"
    io.save(Scene(meshes=[out]), target)
    (written,) = load(target)
    assert face_cos_phi(written.normals, written.faces)[0].min() >= theta


def test_scan_refined_to_0_999_can_be_tagged() -> None:
    """The issue's case: the bunny scan at Θ = 0.999 was refined, then refused as stored."""
    out, _ = refine(bunny_scan(), 0.999, max_faces=2_000_000)
    assert export.make_tags([out], 0.999)["theta"] >= 0.999


def test_new_normals_are_float32_values() -> None:
    out, _ = refine(real_patch("spot.obj"), 0.9999)
    new = out.normals[len(real_patch("spot.obj").positions):]
    np.testing.assert_array_equal(new, new.astype(np.float32))
    np.testing.assert_allclose(np.linalg.norm(new, axis=1), 1, atol=2.0 ** -22)


def large_sphere(subdivisions: int) -> Mesh:
    sphere = trimesh.creation.icosphere(subdivisions)
    positions = np.asarray(sphere.vertices)
    return Mesh(positions, np.asarray(sphere.faces), positions / np.linalg.norm(
        positions, axis=1, keepdims=True))


def peak_memory(call: Callable[[], object]) -> tuple[object, int]:
    """What ``call()`` returns (or the MeshprepError it raises) and its traced peak, bytes."""
    tracemalloc.start()
    try:
        try:
            result: object = call()
        except MeshprepError as error:
            result = error
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_theta_one_on_a_curved_mesh_is_refused_at_once() -> None:
    """The issue's case: a 1.3M-face sphere at Θ = 1 went past 4 GB before any error."""
    sphere = large_sphere(8)
    assert sphere.face_count == 1_310_720
    error, peak = peak_memory(lambda: refine(sphere, 1.0))
    assert isinstance(error, MeshprepError)
    assert re.search(r"Θ = 1 cannot be reached: .* 1,310,720 triangles fail.* never end",
                     str(error))
    assert peak < 4 * sphere.faces.nbytes  # a few passes over the input, no round


def test_theta_one_on_a_flat_mesh_passes() -> None:
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], [[0, 0, 1.0]] * 3)
    out, report = refine(mesh, 1.0)
    assert report["rounds"] == 0 and out.face_count == 1


@pytest.mark.parametrize("theta", [MAX_REACHABLE_THETA + 2.0 ** -50, 1 - 1e-7])
def test_theta_beyond_float32_resolution_is_refused_at_once(theta: float) -> None:
    with pytest.raises(MeshprepError, match=r"float32 normals resolve dot products"):
        refine(large_sphere(1), theta)


def test_theta_at_the_float32_limit_is_reached() -> None:
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]],
                [[0, 0, 1.0], [np.sin(1e-3), 0, np.cos(1e-3)], [0, 0, 1.0]])
    out, _ = refine(mesh, MAX_REACHABLE_THETA)
    assert export.achieved_theta([out]) >= MAX_REACHABLE_THETA


def test_normals_too_short_for_theta_are_refused_at_once() -> None:
    short = 1 - 5e-4  # within the accepted unit tolerance, but shorter than Θ
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]],
                [[0, 0, short], [0.6, 0, 0.8], [0, 0, 1.0]])
    with pytest.raises(MeshprepError, match=r"normals shorter than Θ \(vertex 0"):
        refine(mesh, 0.9999)
    assert refine(mesh, 0.999)[1]["min_cos_phi_out"] >= 0.999


def test_default_face_limit_follows_available_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    """With little memory available a default run stops before using it, saying why."""
    available = 40 * 2**20
    monkeypatch.setattr(limits, "available_memory", lambda: available)
    sphere = large_sphere(3)
    limit = limits.default_max_faces(sphere.face_count)
    assert limit == available // 2 // limits.BYTES_PER_OUTPUT_FACE
    error, peak = peak_memory(lambda: refine(sphere, 0.99999))
    assert isinstance(error, MeshprepError)
    assert re.search(rf"limit of {limit:,} faces .*of the 0\.04 GiB of memory available "
                     r".*--max-faces", str(error))
    assert peak < available
    # the count rule still caps it where memory is plentiful, and the input always fits
    monkeypatch.setattr(limits, "available_memory", lambda: 2**50)
    assert limits.default_max_faces(10**6) == 16 * 10**6
    monkeypatch.setattr(limits, "available_memory", lambda: 0)
    assert limits.default_max_faces(1234) == 1234


def test_bytes_per_output_face_covers_a_measured_run() -> None:
    """The default limit's cost model is an upper bound of what refine allocates."""
    sphere = large_sphere(4)
    result, peak = peak_memory(lambda: refine(sphere, 0.9999, max_faces=10**7))
    out, _ = result
    assert out.face_count >= 40 * sphere.face_count
    assert peak <= limits.BYTES_PER_OUTPUT_FACE * out.face_count
