"""Property-based tests of meshprep.refine on generated closed meshes.

Each generated mesh is a closed base shape whose vertices are split by random "charts"
(every face picks a chart; a vertex gets one copy per chart around it). Copies share
the position and get their own UV (seams); with ``hard`` they also get their own
normal (hard edges). Normals are the shape's normals plus random noise.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from test_refine import (
    assert_originals_kept,
    assert_same_mesh,
    edge_length_by_multiplicity,
    is_watertight,
    merged,
    surface_distance,
    total_area,
    unit,
)

from meshprep.analysis import PAPER_THETAS, face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.refine import TRIANGLE_MODES, Knobs, angle_report, refine
from meshprep.refine.wide import _blend_distance

BASES = {
    "tetrahedron": lambda: trimesh.Trimesh(
        [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]],
        [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]),
    "box": lambda: trimesh.creation.box(),
    "icosphere": lambda: trimesh.creation.icosphere(1),
    "torus": lambda: trimesh.creation.torus(1.0, 0.4, major_sections=8, minor_sections=5),
}


def generated_mesh(base: str, seed: int, charts: int, hard: bool, noise: float) -> Mesh:
    shape = BASES[base]()
    rng = np.random.default_rng(seed)
    chart = rng.integers(charts, size=len(shape.faces))
    corner_keys = shape.faces * charts + chart[:, None]  # (vertex, chart) per corner
    keys, faces = np.unique(corner_keys, return_inverse=True)
    faces = faces.reshape(-1, 3)
    original = keys // charts
    shared = shape.vertex_normals + noise * rng.normal(size=shape.vertices.shape)
    normals = shared[original]
    if hard:
        normals = normals + noise * rng.normal(size=normals.shape)
    tangent = np.concatenate([unit(rng.normal(size=(len(keys), 3))),
                              rng.choice([-1.0, 1.0], size=(len(keys), 1))], axis=1)
    return Mesh(
        positions=shape.vertices[original],
        faces=faces,
        normals=unit(normals),
        attributes={"uv": rng.random((len(keys), 2)), "color": rng.random((len(keys), 4)),
                    "tangent": tangent, "weight": rng.normal(size=(len(keys), 1))},
        face_groups=rng.integers(3, size=len(faces)),
    )


def has_nearly_opposite_normals(mesh: Mesh) -> bool:
    """Whether an edge's end normals are within 2° of opposite: the refiner refuses an edge
    past 179.94° (``test_opposite_normals_are_refused_naming_the_vertices``), and near it
    an edge the refiner creates can cross that."""
    normals = mesh.normals[mesh.faces]
    return bool((normals[:, [0, 1, 2]] * normals[:, [1, 2, 0]]).sum(axis=2).min() < -np.cos(np.radians(2)))


def has_cancelling_normals(mesh: Mesh) -> bool:
    """Whether a face's normals come within 2° of cancelling inside it (some blend of
    them shorter than sin 2°): no refinement reaches Θ there, and the refiner refuses it
    (``test_joined_tetrahedra_are_refused_at_once_saying_why``)."""
    return bool(_blend_distance(mesh.normals, mesh.faces).min() < np.sin(np.radians(2)))


# Heavy noise on hard edges now and then (about one mesh in 500) turns an edge's normals
# round to face each other: bad input, refused with its own message, not what these test
# (CI-style runs found icosphere seed 360, hard, noise 0.54: an edge at 179.96°).
meshes = st.builds(
    generated_mesh,
    base=st.sampled_from(sorted(BASES)),
    seed=st.integers(0, 2**32 - 1),
    charts=st.integers(1, 3),
    hard=st.booleans(),
    noise=st.floats(0.0, 0.6),
).filter(lambda mesh: not has_nearly_opposite_normals(mesh) and not has_cancelling_normals(mesh))
thetas = st.sampled_from(PAPER_THETAS) | st.floats(-0.9, 0.97)
modes = st.sampled_from(TRIANGLE_MODES)


@settings(max_examples=200, deadline=None)
@given(mesh=meshes, theta=thetas, position=st.sampled_from(["flat", "phong", "pn"]),
       triangles=modes)
def test_refined_mesh_meets_theta_and_stays_closed(mesh: Mesh, theta: float,
                                                   position: str, triangles: str) -> None:
    assert is_watertight(mesh)
    out, report = refine(mesh, theta, position=position, triangles=triangles)
    cos_phi = face_cos_phi(out.normals, out.faces)[0]
    assert cos_phi.min() >= theta
    assert report["faces_out"] == out.face_count and report["min_cos_phi_out"] >= theta
    assert is_watertight(out)
    assert merged(out).is_volume or position != "flat"
    assert_originals_kept(mesh, out)
    # every input face's index holds it or its first descendant (same group)
    np.testing.assert_array_equal(out.face_groups[:mesh.face_count], mesh.face_groups)
    new = slice(mesh.vertex_count, None)
    np.testing.assert_allclose(np.linalg.norm(out.normals[new], axis=1), 1, atol=2.0 ** -22)
    np.testing.assert_array_equal(out.normals[new], out.normals[new].astype(np.float32))
    stored = out.normals.astype(np.float32).astype(np.float64)  # as float32 formats store them
    assert face_cos_phi(stored, out.faces)[0].min() >= theta
    tangent = out.attributes["tangent"][new]
    np.testing.assert_allclose(np.linalg.norm(tangent[:, :3], axis=1), 1, rtol=1e-12)
    assert np.isin(tangent[:, 3], [-1.0, 1.0]).all()
    for key in ("uv", "color"):  # linear interpolation stays inside the input's range
        values = out.attributes[key]
        assert (values.min(axis=0) >= mesh.attributes[key].min(axis=0)).all()
        assert (values.max(axis=0) <= mesh.attributes[key].max(axis=0)).all()
    if report["rounds"] == 0:
        assert_same_mesh(mesh, out)


@settings(max_examples=120, deadline=None)
@given(mesh=meshes, theta=thetas, triangles=modes, retriangulate=st.booleans())
def test_flat_refinement_keeps_the_surface(mesh: Mesh, theta: float, triangles: str,
                                           retriangulate: bool) -> None:
    out, _ = refine(mesh, theta, triangles=triangles, knobs=Knobs(retriangulate=retriangulate))
    assert face_cos_phi(out.normals, out.faces)[0].min() >= theta
    assert is_watertight(out)
    assert np.isclose(total_area(out), total_area(mesh), rtol=1e-12)
    scale = np.abs(mesh.positions).max()
    distance = surface_distance(out.positions[mesh.vertex_count:], mesh)
    assert distance.max(initial=0.0) <= 1e-12 * scale
    assert np.isclose(merged(out).volume, merged(mesh).volume, rtol=1e-12)
    assert edge_length_by_multiplicity(out) == edge_length_by_multiplicity(mesh)
    for group in np.unique(mesh.face_groups):  # faces keep their group
        assert np.isclose(total_area(_group(out, group)), total_area(_group(mesh, group)),
                          rtol=1e-12, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(mesh=meshes, theta=thetas)
def test_flips_change_only_faces_and_keep_theta(mesh: Mesh, theta: float) -> None:
    plain, _ = refine(mesh, theta, knobs=Knobs(flips=False))
    out, report = refine(mesh, theta)
    np.testing.assert_array_equal(out.positions, plain.positions)
    np.testing.assert_array_equal(out.normals, plain.normals)
    np.testing.assert_array_equal(out.face_groups, plain.face_groups)
    assert out.face_count == plain.face_count
    assert face_cos_phi(out.normals, out.faces)[0].min() >= theta
    # the report's cos φ counts the normals as stored too
    assert theta <= report["min_cos_phi_out"] <= face_cos_phi(out.normals, out.faces)[0].min()
    # a flip keeps both faces inside their input face: each group keeps its area
    for group in np.unique(mesh.face_groups):
        assert np.isclose(total_area(_group(out, group)), total_area(_group(plain, group)),
                          rtol=1e-12, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(mesh=meshes, theta=thetas, position=st.sampled_from(["flat", "phong", "pn"]),
       triangles=modes)
def test_refinement_is_deterministic(mesh: Mesh, theta: float, position: str,
                                     triangles: str) -> None:
    one, report_one = refine(mesh, theta, position=position, triangles=triangles)
    two, report_two = refine(mesh.copy(), theta, position=position, triangles=triangles)
    assert_same_mesh(one, two)
    assert {k: v for k, v in report_one.items() if k != "seconds"} == {
        k: v for k, v in report_two.items() if k != "seconds"}


@settings(max_examples=60, deadline=None)
@given(mesh=meshes, theta=st.floats(-0.9, 0.9), step=st.floats(0.01, 0.07), triangles=modes)
def test_refined_mesh_meeting_theta_is_a_fixed_point(mesh: Mesh, theta: float,
                                                     step: float, triangles: str) -> None:
    out, _ = refine(mesh, theta + step, triangles=triangles)
    again, report = refine(out, theta, triangles=triangles)
    assert report["rounds"] == 0
    assert_same_mesh(out, again)


@settings(max_examples=120, deadline=None)
@given(mesh=meshes, theta=thetas, position=st.sampled_from(["flat", "phong", "pn"]))
def test_well_shaped_splits_through_longest_edges_and_keeps_angles(mesh: Mesh, theta: float,
                                                                   position: str) -> None:
    """Longest-edge closure: flat, the smallest angle stays at least half the input's
    (Rosenberg-Stenger; an equilateral triangle's bisection reaches exactly half)."""
    out, report = refine(mesh, theta, position=position, triangles="well-shaped")
    lowest = face_cos_phi(out.normals, out.faces)[0].min()
    assert theta <= report["min_cos_phi_out"] <= lowest  # the report counts stored normals too
    assert_originals_kept(mesh, out)
    if report["rounds"] == 0:
        assert_same_mesh(mesh, out)
    elif position == "flat":
        half = 0.5 * angle_report([mesh])["min_angle"]
        assert angle_report([out])["min_angle"] >= half * (1 - 1e-12)


def _group(mesh: Mesh, group: int) -> Mesh:
    keep = mesh.face_groups == group
    return Mesh(mesh.positions, mesh.faces[keep], mesh.normals)


def test_the_generator_leaves_out_meshes_the_refiner_rightly_refuses() -> None:
    mesh = generated_mesh("icosphere", seed=360, charts=1, hard=True, noise=0.5415933738918427)
    assert has_nearly_opposite_normals(mesh)
    with pytest.raises(MeshprepError, match="opposite end normals.*vertices 33-41"):
        refine(mesh, 0.0625)
