"""The analyzer against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import hard_edged_quad_strip

from meshprep import io
from meshprep.analysis import (
    PAPER_THETAS,
    check_theta,
    edge_dots,
    face_cos_phi,
    halvings_needed,
    scene_report,
    summarize,
)
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_cos_phi_is_the_smallest_pairwise_dot_and_names_its_edge():
    a, b, c = _unit([0, 0, 1]), _unit([0.2, 0, 1]), _unit([0, -0.6, 1])
    normals = np.array([a, b, c])
    faces = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]])
    cos_phi, edge = face_cos_phi(normals, faces)
    expected = min(a @ b, b @ c, c @ a)  # b·c: the two tilted normals are farthest apart
    assert expected == pytest.approx(b @ c)
    assert np.allclose(cos_phi, expected)
    # Edge k joins corners (0,1), (1,2), (2,0): b-c is edge 1, then 0, then 2.
    assert edge.tolist() == [1, 0, 2]


def test_flat_and_hard_edged_triangles():
    mesh = hard_edged_quad_strip()
    cos_phi, _ = face_cos_phi(mesh.normals, mesh.faces)
    assert cos_phi.tolist() == [1.0, 1.0, 1.0, 1.0]  # the crease is split: each face flat
    normals = np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0.0]])
    assert face_cos_phi(normals, np.array([[0, 1, 2]]))[0][0] == 0.0


def test_edge_dots_lists_each_vertex_edge_once():
    normals = np.array([_unit([0, 0, 1]), _unit([1, 0, 1]), _unit([0, 1, 1]), _unit([1, 1, 1])])
    edges, dots = edge_dots(normals, np.array([[0, 1, 2], [2, 1, 3]]))
    assert edges.tolist() == [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    assert np.allclose(dots, [normals[i] @ normals[j] for i, j in edges])


@pytest.mark.parametrize(
    "angle_deg, theta, expected",
    [(90, 0.96875, 3), (90, 0.0, 0), (60, 0.5, 0), (61, 0.5, 1), (28.95, 0.875, 0), (28.96, 0.875, 1),
     (100, 0.875, 2), (10, 1.0, -1)],
)
def test_halvings_follow_the_log2_rule(angle_deg, theta, expected):
    cos = math.cos(math.radians(angle_deg))
    assert halvings_needed(cos, theta) == expected
    if expected > 0:  # that many halvings is enough, one fewer is not
        angle, target = math.radians(angle_deg), math.acos(theta)
        assert angle / 2**expected <= target + 1e-12 < angle / 2 ** (expected - 1)


def test_summary_statistics_match_numpy(shared_meshes):
    mesh = io.load(shared_meshes / "duck.glb").meshes[0]
    summary = summarize(mesh, thetas=(0.5, 0.875), bins=8)
    cos_phi, _ = face_cos_phi(mesh.normals, mesh.faces)
    assert summary["faces"] == mesh.face_count == 4212
    assert summary["vertices"] == 2399
    assert summary["cos_phi"]["min"] == cos_phi.min()
    assert summary["cos_phi"]["p05"] == pytest.approx(np.percentile(cos_phi, 5))
    assert summary["failing"]["0.875"]["count"] == int((cos_phi < 0.875).sum())
    assert summary["failing"]["0.5"]["fraction"] == pytest.approx((cos_phi < 0.5).mean())
    assert sum(summary["histogram"]["counts"]) == mesh.face_count
    assert len(summary["histogram"]["edges"]) == 9


def test_scene_report_has_one_report_per_mesh_and_a_total():
    strip = hard_edged_quad_strip()
    tilted = Mesh(positions=np.eye(3), faces=[[0, 1, 2]],
                  normals=[[0, 0, 1], [0, 1, 1 / 1.0], [1, 0, 0]], name="tilted",
                  info={"normals_source": "computed"})
    tilted.normals /= np.linalg.norm(tilted.normals, axis=1, keepdims=True)
    report = scene_report([strip, tilted])
    assert [m["name"] for m in report["meshes"]] == ["strip", "tilted"]
    assert report["faces"] == 5 and report["normals_source"] == "mixed"
    assert report["failing"]["0.0"]["count"] == 0
    assert report["failing"]["0.5"]["count"] == 1
    assert list(report["failing"]) == [repr(t) for t in PAPER_THETAS]


@pytest.mark.parametrize("bad", [1.5, -1.01, float("nan"), float("inf"), "x"])
def test_bad_theta_is_refused(bad):
    with pytest.raises(MeshprepError, match="theta"):
        check_theta(bad)


def test_bool_is_not_a_theta():
    with pytest.raises(MeshprepError, match="not a number"):
        check_theta(True)
