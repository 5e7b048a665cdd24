"""Issue 22: inputs with quantized (KHR_mesh_quantization) positions and skin weights.

New vertices of an 8-bit position grid used to be snapped to it: off the surface (area
+8.85 % on the issue's file) and a watertight input came back open. They are written in
float32 instead, which holds the grid's values exactly; and a new vertex's joint whose
weight rounds to zero on the stored weight grid is joint 0, as unused slots are.
"""

from __future__ import annotations

import numpy as np
import trimesh
from click.testing import CliRunner
from gltf_reference import Gltf
from meshprep_cli.commands import main
from test_export import error_codes, validate_gltf
from test_gltf import build_glb

from meshprep import skin
from meshprep.mesh import Mesh
from meshprep.normals import computed_normals


def _drawn(path) -> trimesh.Trimesh:
    """The file's first primitive as a reader positions it (dequantized), merged by position."""
    gltf = Gltf(path)
    primitive = gltf.json["meshes"][0]["primitives"][0]
    mesh = trimesh.Trimesh(gltf.accessor(primitive["attributes"]["POSITION"]),
                           gltf.triangles(primitive), process=False)
    mesh.merge_vertices()
    return mesh


def _distance_to_surface(surface: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Each point's distance to the nearest of ``surface``'s triangles (exact per pair,
    over every triangle: the meshes here are small)."""
    triangles = surface.triangles
    pairs_t = np.repeat(triangles[None], len(points), axis=0).reshape(-1, 3, 3)
    pairs_p = np.repeat(points, len(triangles), axis=0)
    closest = trimesh.triangles.closest_point(pairs_t, pairs_p)
    return np.linalg.norm(closest - pairs_p, axis=1).reshape(len(points), -1).min(axis=1)


def test_new_vertices_of_an_8_bit_position_grid_stay_on_the_surface(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=1)
    stored = np.rint(np.asarray(sphere.vertices) * 127).astype(np.int8)  # normalized int8
    faces = np.asarray(sphere.faces, np.uint16)
    normals = computed_normals(stored / 127.0, faces.astype(np.int64)).astype(np.float32)
    source = tmp_path / "q8.glb"
    build_glb(source, {"POSITION": (stored, True), "NORMAL": (normals, False)}, faces,
              extensions=["KHR_mesh_quantization"])
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.995"])
    assert result.exit_code == 0, result.output
    before, after = _drawn(source), _drawn(out)
    assert before.is_watertight and after.is_watertight
    assert len(after.faces) > len(before.faces)
    assert abs(after.area / before.area - 1) < 1e-6
    diagonal = np.linalg.norm(np.ptp(before.vertices, axis=0))
    assert _distance_to_surface(before, after.vertices).max() < 1e-6 * diagonal
    # the input's grid vertices are where a float32 reader put them (q / 127 in float32)
    rows = lambda v: np.ascontiguousarray(v, np.float32).view("f4,f4,f4")  # noqa: E731
    assert np.isin(rows(before.vertices), rows(after.vertices)).all()
    assert not error_codes(validate_gltf(out)[0])


def test_a_new_joint_whose_weight_rounds_to_zero_is_joint_0():
    """The validator's ACCESSOR_JOINTS_USED_ZERO_WEIGHT: new vertices blend their ends'
    joints; one whose weight is below half a level of the stored grid must not stay."""
    joints = np.array([[3, 5, 0, 0], [3, 7, 0, 0], [3, 5, 7, 0]], np.int64)
    weights = np.array([[0.999, 0.001, 0, 0], [1.0, 0, 0, 0], [0.9995, 0.0004, 0.0001, 0]])
    mesh = Mesh(positions=np.zeros((3, 3)), faces=np.array([[0, 1, 2]]),
                normals=np.tile([0.0, 0.0, 1.0], (3, 1)),
                attributes={"JOINTS_0": joints, "WEIGHTS_0": weights})
    snapped = skin.snap_new_weights(mesh, 2, 255)
    new_joints, new_weights = snapped.attributes["JOINTS_0"][2], snapped.attributes["WEIGHTS_0"][2]
    assert np.array_equal(new_weights, [1.0, 0, 0, 0])
    assert np.array_equal(new_joints, [3, 0, 0, 0])
    assert np.array_equal(snapped.attributes["JOINTS_0"][:2], joints[:2])  # inputs as they were
