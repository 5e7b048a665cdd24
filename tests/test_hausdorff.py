"""meshprep.hausdorff: the certified bound is never beaten by a point's exact distance (brute
force over every triangle, with trimesh's closest-point routine as the reference), is at
least pymeshlab's measured distance, and close to it on a real scan and its simplification."""

from __future__ import annotations

import numpy as np
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from meshprep import hausdorff
from meshprep.refine import refine
from meshprep.simplify import MEASURE_ROUNDING, distance_budget, simplify
from meshprep.simplify import hausdorff as measured


def exact_distance(points: np.ndarray, positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) each point's distance to the mesh: brute force over every triangle."""
    triangles = np.repeat(positions[faces][None], len(points), axis=0).reshape(-1, 3, 3)
    near = trimesh.triangles.closest_point(triangles, np.repeat(points, len(faces), axis=0))
    gaps = np.linalg.norm(near - np.repeat(points, len(faces), axis=0), axis=1)
    return gaps.reshape(len(points), len(faces)).min(axis=1)


def bumpy_sphere(seed: int, level: int, bump: float, shift: float) -> tuple[np.ndarray, np.ndarray]:
    sphere = trimesh.creation.icosphere(level)
    rng = np.random.default_rng(seed)
    positions = sphere.vertices * (1 + bump * rng.normal(size=(len(sphere.vertices), 1)))
    return positions + shift * rng.normal(size=3), np.asarray(sphere.faces, dtype=np.int64)


def samples_on(positions: np.ndarray, faces: np.ndarray, per_face: int, seed: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Random points on every face (corners and edges included), and the face of each."""
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet([0.5, 0.5, 0.5], size=(len(faces), per_face))  # near edges too
    weights[:, :3] = np.eye(3)
    points = np.einsum("fsk,fkd->fsd", weights, positions[faces])
    return points.reshape(-1, 3), np.repeat(np.arange(len(faces)), per_face)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-3, 1.0, 1e3]),
       kind=st.sampled_from(["random", "sliver", "segment", "point"]))
def test_point_triangle_distance_is_exact_and_never_below(seed, scale, kind):
    rng = np.random.default_rng(seed)
    triangles = scale * rng.normal(size=(64, 3, 3))
    if kind == "sliver":  # the third corner a hair off the first edge
        triangles[:, 2] = triangles[:, 0] + 0.3 * (triangles[:, 1] - triangles[:, 0]) + 1e-9 * scale
    elif kind == "segment":
        triangles[:, 2] = triangles[:, 1]
    elif kind == "point":
        triangles[:, 1:] = triangles[:, :1]
    points = scale * rng.normal(size=(64, 3)) * rng.choice([1e-3, 1.0, 10.0], size=(64, 1))
    ours = hausdorff.point_triangle_distance(points, triangles)
    reference = np.linalg.norm(points - trimesh.triangles.closest_point(triangles, points), axis=1)
    slack = 1e-12 * scale
    assert (ours >= reference - slack).all()  # a distance to a point of the triangle
    # exact: a sliver is measured to its edges only, at most its width above
    width = 2e-9 * scale if kind == "sliver" else 0.0
    assert (ours <= reference + slack + width).all()


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bump=st.floats(0.0, 0.2), shift=st.floats(0.0, 0.3),
       levels=st.sampled_from([(1, 2), (2, 1), (0, 2)]), tolerance=st.sampled_from([0.01, 0.05, 1.0]),
       per_face=st.booleans())
def test_the_bound_is_never_beaten_by_a_sampled_point(seed, bump, shift, levels, tolerance, per_face):
    a_positions, a_faces = bumpy_sphere(seed, levels[0], bump, shift)
    b_positions, b_faces = bumpy_sphere(seed + 1, levels[1], bump, 0.0)
    result = hausdorff.directed(a_positions, a_faces, b_positions, b_faces, tolerance, per_face)
    points, owner = samples_on(a_positions, a_faces, 12, seed)
    distance = exact_distance(points, b_positions, b_faces)
    assert (distance <= result.face_bound[owner]).all()
    assert result.bound == result.face_bound.max() >= distance.max()
    # the pieces cover each face: a point lies in one, within its bound of its target
    triangles = b_positions[b_faces]
    for face in np.unique(owner)[:12]:
        mine = np.flatnonzero(result.piece_face == face)
        here = points[owner == face]
        gaps = hausdorff.point_triangle_distance(
            here[:, None], triangles[result.piece_target[mine]][None]) - result.piece_bound[mine]
        assert (gaps.min(axis=1) <= 0).all()


def test_empty_meshes():
    positions, faces = bumpy_sphere(0, 1, 0.0, 0.0)
    nothing = np.zeros((0, 3), dtype=np.int64)
    assert hausdorff.directed(positions, nothing, positions, faces, 0.01).bound == 0.0
    assert hausdorff.directed(positions, faces, positions, nothing, 0.01).bound == np.inf


def test_the_bound_holds_and_is_close_on_a_simplified_scan(shared_meshes):
    from meshprep import io

    spot = io.load(shared_meshes / "spot.obj").meshes[0]
    budget = distance_budget("0.5%", [spot])
    refined, _ = refine(spot, 0.875)
    out, _ = simplify(refined, 0.875, budget)
    assert out.face_count < refined.face_count
    found = measured(spot, out)  # pymeshlab, float32
    rounding = MEASURE_ROUNDING * float(np.abs(spot.positions).max())
    proven = hausdorff.bound(spot.positions, spot.faces, out.positions, out.faces, 0.01 * budget)
    assert found - rounding <= proven <= 1.05 * found + rounding
    # per face as well: on the faces farthest from the scan, no sampled point beats its
    # face's bound
    rough = hausdorff.directed(out.positions, out.faces, spot.positions, spot.faces, 0.05 * budget,
                               per_face=False)
    worst = out.faces[np.argsort(rough.face_bound)[-4:]]
    there = hausdorff.directed(out.positions, worst, spot.positions, spot.faces, 0.02 * budget)
    points, owner = samples_on(out.positions, worst, 60, 0)
    distance = exact_distance(points, spot.positions, spot.faces)
    assert (distance <= there.face_bound[owner]).all()
