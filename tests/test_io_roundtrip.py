"""Round trips over random meshes, for every format: what the format stores comes back
bit for bit (positions, normals, UVs and colours where it has them, faces in order)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from conftest import corner_records
from hypothesis import given, settings
from hypothesis import strategies as st

from meshprep import io
from meshprep.mesh import Mesh, Scene


@st.composite
def random_meshes(draw, float32: bool) -> Mesh:
    """A random triangle mesh with unit normals, UVs and colours; values float32 where the
    format stores float32, else any float64 of a wide range of magnitudes."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    vertices = draw(st.integers(3, 40))
    faces = np.array([rng.choice(vertices, 3, replace=False)
                      for _ in range(draw(st.integers(1, 60)))])
    scale = 10.0 ** rng.integers(-12, 12, (vertices, 1))
    positions = rng.standard_normal((vertices, 3)) * scale
    normals = rng.standard_normal((vertices, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    uv = rng.random((vertices, 2))
    color = rng.random((vertices, 3))
    if float32:
        positions, normals, uv, color = (a.astype(np.float32).astype(np.float64)
                                         for a in (positions, normals, uv, color))
        # keep normals that load renormalizes no further (within float32 rounding of 1)
        normals[np.abs(np.linalg.norm(normals, axis=1) - 1) > 2.0**-22] = (0.0, 0.0, 1.0)
    if draw(st.booleans()):
        positions[rng.integers(vertices)] = -0.0
    return Mesh(positions=positions, faces=faces, normals=normals,
                attributes={"uv": uv, "color": color}, name="random")


def _round_trip(mesh: Mesh, suffix: str) -> Mesh:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"m{suffix}"
        io.save(Scene([mesh]), path)
        return io.load(path, normals="smooth").meshes[0]  # (no vertex split where none are stored)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@settings(max_examples=40, deadline=None)
@given(mesh=random_meshes(float32=False))
def test_obj_keeps_every_corner_record(mesh):
    back = _round_trip(mesh, ".obj")
    assert back.face_count == mesh.face_count
    assert _same_bits(corner_records(back), corner_records(mesh))
    assert back.info["normals_source"] == "file"


@settings(max_examples=40, deadline=None)
@given(mesh=random_meshes(float32=False))
def test_binary_ply_keeps_vertices_in_order(mesh):
    back = _round_trip(mesh, ".ply")
    for name in ("positions", "normals", "faces"):
        assert _same_bits(getattr(back, name), getattr(mesh, name)), name
    for key in ("uv", "color"):
        assert _same_bits(back.attributes[key], mesh.attributes[key]), key


@settings(max_examples=40, deadline=None)
@given(mesh=random_meshes(float32=False), quads=st.booleans())
def test_ascii_ply_reads_back_its_shortest_decimals(mesh, quads):
    rows = np.concatenate([mesh.positions, mesh.normals, mesh.attributes["uv"]], axis=1)
    names = ["x", "y", "z", "nx", "ny", "nz", "s", "t"]
    polygons = [list(f) + ([int(f[0])] if quads and len(set(f)) == 3 and i % 2 else [])
                for i, f in enumerate(mesh.faces.tolist())]
    text = ["ply", "format ascii 1.0", f"element vertex {len(rows)}"]
    text += [f"property double {n}" for n in names]
    text += [f"element face {len(polygons)}", "property list uchar int vertex_indices", "end_header"]
    text += [" ".join(map(repr, row)) for row in rows.tolist()]
    text += [" ".join(map(str, [len(p), *p])) for p in polygons]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "m.ply"
        path.write_text("\n".join(text) + "\n")
        back = io.load(path).meshes[0]
    assert _same_bits(back.positions, mesh.positions)
    assert _same_bits(back.normals, mesh.normals)
    assert _same_bits(back.attributes["uv"], mesh.attributes["uv"])
    expected = [t for p in polygons for t in ([p[0], p[i], p[i + 1]] for i in range(1, len(p) - 1))]
    assert back.faces.tolist() == expected


@settings(max_examples=40, deadline=None)
@given(mesh=random_meshes(float32=False))
def test_off_keeps_positions_and_faces(mesh):
    back = _round_trip(mesh, ".off")
    assert _same_bits(back.positions, mesh.positions)
    assert back.faces.tolist() == mesh.faces.tolist()


@settings(max_examples=30, deadline=None)
@given(mesh=random_meshes(float32=True))
def test_stl_keeps_each_facet_s_float32_corners(mesh):
    back = _round_trip(mesh, ".stl")
    # welded by position: -0.0 and 0.0 are one position
    assert _same_bits((back.positions + 0.0)[back.faces], (mesh.positions + 0.0)[mesh.faces])


@settings(max_examples=30, deadline=None)
@given(mesh=random_meshes(float32=True), suffix=st.sampled_from([".glb", ".gltf"]))
def test_gltf_keeps_float32_vertex_data(mesh, suffix):
    back = _round_trip(mesh, suffix)  # (unused vertices are not written)
    assert back.face_count == mesh.face_count
    for name in ("positions", "normals"):
        assert _same_bits(getattr(back, name)[back.faces], getattr(mesh, name)[mesh.faces]), name
    assert _same_bits(back.attributes["uv"][back.faces], mesh.attributes["uv"][mesh.faces])
