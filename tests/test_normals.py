"""Normals computed for inputs without them (issue 22): ``--normals smooth|flat|angle:DEG``,
the default ``angle:30`` keeping every corner normal within 30° of its face's (so a cube
stays flat and no edge gets opposite end normals), and the plain-numpy angle weighting."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from meshprep_cli.commands import main

from meshprep import io
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.normals import (
    DEFAULT_NORMALS,
    _face_geometry,
    computed_normals,
    crease_angle,
    with_computed_normals,
)


def _refine(source, target, *options):
    result = CliRunner().invoke(main, ["refine", str(source), str(target), "--theta", "0.875",
                                       "--force", *options])
    return result.exit_code, result.output + (result.stderr if result.stderr_bytes else "")


def _hairpin(path):
    """Two fans joined by a two-sided triangle, symmetric under a half turn that swaps the
    ends of its edge 0-1: smooth normals there are exactly +z and -z (as on the
    ``shared.STL``-like inputs of issue 22)."""
    p = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [-1, 0, 0], [-0.5, -1, 0]], float)
    turned = np.c_[1 - p[3:, 0], p[3:, 1], -p[3:, 2]]
    swap = {0: 1, 1: 0, 2: 2, 3: 5, 4: 6}
    faces = [[0, 1, 2], [0, 3, 4], [0, 4, 1]]
    faces += [[swap[i] for i in face] for face in faces]
    trimesh.Trimesh(np.r_[p, turned], faces, process=False).export(path)
    return path


def test_a_cube_stays_twelve_flat_faces(tmp_path):
    source = tmp_path / "cube.stl"
    trimesh.creation.box().export(source)
    mesh = io.load(source).meshes[0]
    assert mesh.info["normals_mode"] == DEFAULT_NORMALS == "angle:30"
    assert mesh.vertex_count == 24  # each face's corners split off at the 90° edges
    _, unit, _ = _face_geometry(mesh.positions, mesh.faces)
    assert np.allclose(mesh.normals[mesh.faces], unit[:, None, :])
    code, out = _refine(source, tmp_path / "cube.ply")
    assert code == 0 and "12 -> 12 faces" in out, out
    code, out = _refine(source, tmp_path / "smooth.ply", "--normals", "smooth")
    assert code == 0 and "12 -> 12 faces" not in out, out  # smooth: shaded like a sphere


def test_the_default_never_leaves_opposite_end_normals(tmp_path):
    source = _hairpin(tmp_path / "hairpin.stl")
    code, out = _refine(source, tmp_path / "smooth.ply", "--normals", "smooth")
    assert code == 1 and "opposite end normals" in out, out
    code, out = _refine(source, tmp_path / "out.ply")
    assert code == 0, out


def _noisy_shapes():
    rng = np.random.default_rng(7)
    sphere = trimesh.creation.icosphere(subdivisions=2)
    yield "noisy sphere", sphere.vertices * (1 + 0.2 * rng.random((len(sphere.vertices), 1))), sphere.faces
    cylinder = trimesh.creation.cylinder(radius=1, height=2, sections=12)
    yield "cylinder", cylinder.vertices, cylinder.faces
    for seed in range(5):  # crumpled sheets: every dihedral angle there is
        grid = trimesh.creation.box().subdivide().subdivide()
        local = np.random.default_rng(seed)
        yield f"crumpled {seed}", grid.vertices + 0.3 * local.standard_normal(grid.vertices.shape), grid.faces


@pytest.mark.parametrize("degrees", [0, 10, 30, 60, 120])
def test_every_corner_normal_is_within_the_angle_of_its_face(degrees):
    mode = "flat" if degrees == 0 else f"angle:{degrees}"
    for name, positions, faces in _noisy_shapes():
        uv = np.random.default_rng(1).random((len(positions), 2))
        mesh = Mesh(positions, faces, np.empty((0, 3)), attributes={"uv": uv})
        out = with_computed_normals(mesh.copy(), mode)
        # the same triangles, in order, with the same data at their corners
        assert np.array_equal(out.positions[out.faces], mesh.positions[mesh.faces]), name
        assert np.array_equal(out.attributes["uv"][out.faces], uv[mesh.faces]), name
        assert np.allclose(np.linalg.norm(out.normals, axis=1), 1.0)
        _, unit, _ = _face_geometry(mesh.positions, mesh.faces)
        dots = np.einsum("fkx,fx->fk", out.normals[out.faces], unit)
        assert dots.min() >= np.cos(np.radians(degrees)) - 1e-9, (name, dots.min())
        # vertices are split only where corners differ: one vertex per distinct (corner
        # vertex, normal) pair
        corner_normals = out.normals[out.faces].reshape(-1, 3)
        pairs = {(int(v), tuple(n)) for v, n in zip(mesh.faces.ravel(), corner_normals)}
        assert out.vertex_count == len(pairs), name


def test_smooth_edges_stay_smooth_and_sharp_ones_split():
    cylinder = trimesh.creation.cylinder(radius=1, height=2, sections=64)  # sides 5.6° apart
    mesh = Mesh(cylinder.vertices, cylinder.faces, np.empty((0, 3)))
    out = with_computed_normals(mesh.copy(), "angle:30")
    # each cap its own flat vertices (64 + centre), the side one smooth ring at each end
    assert out.vertex_count == 2 * 65 + 2 * 64
    smooth = with_computed_normals(mesh.copy(), "smooth")
    assert smooth.vertex_count == mesh.vertex_count and smooth.info["normals_mode"] == "smooth"


def test_angle_weighted_normals_match_the_reference_weighting():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    positions = sphere.vertices * np.random.default_rng(2).uniform(0.5, 1.5, (len(sphere.vertices), 1))
    thin = trimesh.Trimesh(positions, sphere.faces, process=False)
    reference = trimesh.geometry.weighted_vertex_normals(
        len(positions), thin.faces, thin.face_normals, thin.face_angles)
    assert np.allclose(computed_normals(positions, sphere.faces), reference, atol=1e-12)


@pytest.mark.parametrize("mode", ["angle", "angle:180", "angle:-1", "sharp", "angle:x"])
def test_bad_modes_are_one_line_errors(mode, tmp_path):
    with pytest.raises(MeshprepError, match="expected one of smooth, flat, angle:DEGREES"):
        crease_angle(mode)
    result = CliRunner().invoke(main, ["inspect", str(tmp_path / "none.stl"), "--normals", mode])
    assert result.exit_code == 2 and "Invalid value for '--normals'" in result.output


def test_normals_computed_in_blocks_match_the_reference_on_every_block():
    """The corner arithmetic runs in blocks of faces: a mesh of several blocks, with
    degenerate faces in each, gets the reference weighting everywhere and the crease test
    per corner of every block (a bump on one face far from the first block splits it)."""
    from meshprep.normals import _BLOCK

    sphere = trimesh.creation.icosphere(subdivisions=6)
    assert len(sphere.faces) > 4 * _BLOCK
    rng = np.random.default_rng(3)
    positions = sphere.vertices * rng.uniform(0.9, 1.1, (len(sphere.vertices), 1))
    faces = np.array(sphere.faces)
    last = faces[-1]
    faces = np.r_[faces, [[last[0], last[0], last[1]]] * 3]  # zero-area faces at the end
    cross = np.cross(positions[faces[:, 1]] - positions[faces[:, 0]],
                     positions[faces[:, 2]] - positions[faces[:, 0]])
    with np.errstate(invalid="ignore"):
        unit = np.nan_to_num(cross / np.linalg.norm(cross, axis=1, keepdims=True))
    reference = trimesh.geometry.weighted_vertex_normals(
        len(positions), faces, unit, np.nan_to_num(trimesh.triangles.angles(positions[faces])))
    assert np.allclose(computed_normals(positions, faces), reference, atol=1e-12)
    assert with_computed_normals(Mesh(sphere.vertices, faces, np.empty((0, 3)))).vertex_count \
        == len(sphere.vertices)  # smooth: nothing split
    spike = np.array(sphere.vertices)
    tip = faces[3 * _BLOCK + 5, 0]
    spike[tip] *= 1.5  # a sharp tip in the fourth block: its corners split, nowhere else
    out = with_computed_normals(Mesh(spike, faces, np.empty((0, 3))), "angle:30")
    moved = np.flatnonzero((out.faces >= len(spike)).any(axis=1))
    ring = np.unique(faces[(faces == tip).any(axis=1)])
    assert len(moved) and np.isin(faces[moved], ring).any(axis=1).all()


def test_corner_sums_in_blocks_add_in_the_order_of_one_pass():
    """The weighted corner sums go block by block, in place: each id's sum must still add
    its corners in corner order over the whole mesh, as one ``bincount`` does (the bits
    that earlier outputs hold); values of wildly different scales make any other order
    round differently."""
    from meshprep.normals import _BLOCK, _corner_sums

    rng = np.random.default_rng(7)
    faces = rng.integers(0, 1000, (3 * _BLOCK + 17, 3))  # every id in every block
    vectors = tuple(rng.standard_normal(len(faces)) * 10.0 ** rng.integers(-8, 8, len(faces))
                    for _ in range(3))
    weights = rng.uniform(0, np.pi, faces.shape)
    for weight in (weights, None):
        for column, total in zip(vectors, _corner_sums(faces, vectors, weight, 1003)):
            values = np.repeat(column, 3) if weight is None else (column[:, None] * weight).ravel()
            assert np.array_equal(total, np.bincount(faces.ravel(), values, minlength=1003))
