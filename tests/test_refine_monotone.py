"""Every round of the refiner keeps or raises the worst cos φ (issue 22: joined
tetrahedra ran 64 rounds and ended worse than their input, −0.50 → −0.62)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_refine_properties import meshes, modes, thetas

from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.normals import computed_normals
from meshprep.refine import Knobs, refine, rounds

TETRAHEDRON = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
TETRAHEDRON_FACES = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])


def worst_by_round(mesh: Mesh, theta: float, **options: object) -> list[float]:
    """The worst cos φ before each round (as the round limit's message states it, to
    six decimals), until the refinement ends."""
    _, report = refine(mesh, theta, **options)
    worst = []
    for count in range(report["rounds"]):
        with pytest.raises(MeshprepError, match="not reached after") as error:
            refine(mesh, theta, knobs=Knobs(max_rounds=count), **options)
        worst.append(float(re.search(r"worst cos φ = (-?[\d.]+)", str(error.value)).group(1)))
    return [*worst, round(report["min_cos_phi_out"], 6)]


def joined_tetrahedra(shared: str) -> Mesh:
    """Two tetrahedra sharing a face or a vertex (8 faces), normals as meshprep computes
    them for a file without any."""
    if shared == "face":  # the second's apex: the first's reflected through face 1-3-2
        centre = TETRAHEDRON[1:].mean(axis=0)
        axis = centre / np.linalg.norm(centre)
        apex = TETRAHEDRON[0] - 2 * np.dot(TETRAHEDRON[0] - centre, axis) * axis
        positions, second = np.concatenate([TETRAHEDRON, [apex]]), np.array([4, 1, 2, 3])
    else:  # the second: the first reflected through vertex 0
        positions = np.concatenate([TETRAHEDRON, (2 * TETRAHEDRON[0] - TETRAHEDRON)[1:]])
        second = np.array([0, 4, 5, 6])
    faces = np.concatenate([TETRAHEDRON_FACES, second[TETRAHEDRON_FACES][:, ::-1]])
    return Mesh(positions, faces, computed_normals(positions, faces))


@settings(max_examples=60, deadline=None)
@given(mesh=meshes, theta=thetas, position=st.sampled_from(["flat", "phong", "pn"]),
       triangles=modes)
def test_no_round_lowers_the_worst_cos_phi(mesh: Mesh, theta: float, position: str,
                                           triangles: str) -> None:
    try:
        worst = worst_by_round(mesh, theta, position=position, triangles=triangles)
    except MeshprepError as error:  # the one refusal a wide mesh may get
        assume("cancel inside them" not in str(error))
        raise
    assert worst == sorted(worst)


def normals_triangle(seed: int) -> Mesh:
    """One triangle with three random unit normals (often more than 90° apart)."""
    normals = np.random.default_rng(seed).normal(size=(3, 3))
    return Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0.3, 0.8, 0]]), np.array([[0, 1, 2]]),
                normals / np.linalg.norm(normals, axis=1, keepdims=True))


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), theta=st.floats(-0.9, 0.97), triangles=modes)
def test_no_round_lowers_the_worst_cos_phi_of_a_wide_triangle(seed: int, theta: float,
                                                              triangles: str) -> None:
    mesh = normals_triangle(seed)
    try:
        worst = worst_by_round(mesh, theta, triangles=triangles)
    except MeshprepError as error:
        assume("cancel inside them" not in str(error) and "opposite end normals" not in str(error))
        raise
    assert worst == sorted(worst)


def test_a_two_edge_split_of_a_wide_triangle_keeps_its_worst_dot() -> None:
    """Dots −0.6, −0.6 and 0 at Θ = −0.05: two edges fail, and the diagonal of the old
    two-edge pattern had dot −0.67, below the triangle's −0.6."""
    gram = np.array([[1, -0.6, 0], [-0.6, 1, -0.6], [0, -0.6, 1]])
    normals = np.linalg.cholesky(gram)
    mesh = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0.3, 0.8, 0]]), np.array([[0, 1, 2]]),
                normals)
    worst = worst_by_round(mesh, -0.05)
    assert worst[0] == pytest.approx(-0.6) and worst == sorted(worst)


@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_smooth_tetrahedron_rises_round_by_round(triangles: str) -> None:
    """Its corner normals span 109.5° (cos φ = −1/3): a median of a face is worse
    (−0.577), so wide faces split on all three edges at their midpoints."""
    shape = trimesh.Trimesh(TETRAHEDRON, TETRAHEDRON_FACES)
    mesh = Mesh(shape.vertices, shape.faces, shape.vertex_normals)
    worst = worst_by_round(mesh, 0.99, triangles=triangles)
    assert worst[0] == pytest.approx(-1 / 3, abs=1e-6) and worst[-1] >= 0.99
    assert all(after > before for before, after in zip(worst, worst[1:]))


@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_tetrahedra_joined_at_a_vertex_rise_round_by_round(triangles: str) -> None:
    worst = worst_by_round(joined_tetrahedra("vertex"), 0.9, triangles=triangles)
    assert worst[0] < 0 and worst[-1] >= 0.9 and worst == sorted(worst)


@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_joined_tetrahedra_are_refused_at_once_saying_why(monkeypatch: pytest.MonkeyPatch,
                                                          triangles: str) -> None:
    """Their computed normals at the shared face lie in its plane, 120° apart, and cancel
    inside it: no refinement reaches Θ there (a midpoint split's middle child is the face
    again)."""
    mesh = joined_tetrahedra("face")
    cuts = []

    def cut(*args: object) -> np.ndarray:
        cuts.append(1)
        return cut_edges(*args)
    cut_edges = rounds._cut_edges
    monkeypatch.setattr(rounds, "_cut_edges", cut)
    with pytest.raises(MeshprepError, match=r"^\d triangle\(s\) to split have normals that "
                                            r"cancel inside them .*: vertices \d-\d-\d"):
        refine(mesh, 0.5, triangles=triangles)
    assert len(cuts) == 1  # in the first round


def test_a_midpoint_split_never_lowers_a_triangles_worst_dot() -> None:
    """The claim :mod:`meshprep.refine.wide` rests on, sampled: three unit normals, every
    edge of the four children of a split at the arc midpoints has a dot at least the
    triangle's smallest (the one-edge pattern's median does not: the tetrahedron)."""
    rng = np.random.default_rng(22)
    normals = rng.normal(size=(200_000, 3, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    a, b, c = normals[:, 0], normals[:, 1], normals[:, 2]

    def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", u, v)

    def mid(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        s = u + v
        return s / np.linalg.norm(s, axis=1, keepdims=True)

    worst = np.minimum.reduce([dot(a, b), dot(b, c), dot(a, c)])
    ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
    children = np.minimum.reduce([dot(ab, bc), dot(bc, ca), dot(ca, ab), dot(a, ab),
                                  dot(ab, b), dot(b, bc), dot(bc, c), dot(c, ca), dot(ca, a)])
    assert (children >= worst - 1e-12).all()
    assert (dot(ab, c) < worst - 0.01).any()


def test_widening_brings_back_a_finished_neighbour() -> None:
    """A wide face split on one edge is split on all three; a face that had left the
    front (finished in an earlier round) across one of those edges comes back, split on
    it, so no T-junction is left (poses can make a child wide beside a finished face)."""
    from meshprep.refine.criterion import Criterion
    from meshprep.refine.vertices import Vertices

    positions = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [-1, 0, 0]])
    normals = np.array([[0, 0, 1.0], [0.8, 0, -0.6], [0.6, 0.8, 0], [0.6, 0.8, 0],
                        [0, 0.6, 0.8]])  # only face 0 is wide (dot -0.6)
    faces = np.array([[0, 1, 2], [2, 1, 3], [4, 0, 2]])
    mesh = Mesh(positions, faces, normals)
    vertices = Vertices.of(mesh)
    front = rounds.Front(faces[[0]], np.array([0]), np.array([True]), None, np.array([True]))
    done = [rounds.Front(faces[[1]], np.array([1]), np.array([False]), None,
                         np.array([False]))]
    untouched = np.array([False, False, True])
    split = np.array([[True, False, False]])
    criterion = Criterion([normals], 0.5, False)
    front, split, pulled = rounds._widen(front, split, done, untouched, faces, vertices,
                                         criterion, 1)
    assert pulled == 2 and len(done[0].faces) == 0 and not untouched.any()
    np.testing.assert_array_equal(front.faces, faces[[0, 1, 2]])
    np.testing.assert_array_equal(front.roots, [0, 1, 2])
    # the wide face on all edges; each neighbour on the edge it shares with it
    np.testing.assert_array_equal(split, [[True, True, True], [True, False, False],
                                          [False, True, False]])
