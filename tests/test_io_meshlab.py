"""Formats read through MeshLab (the [meshlab] extra): small files pymeshlab writes itself,
read back by meshprep with the positions, faces, UVs and colours MeshLab sees; the
normals MeshLab makes for a file without any are recognized and replaced by meshprep's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymeshlab
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main

from meshprep import io
from meshprep.io import meshlab

ROOT = Path(__file__).resolve().parents[1]
WRITTEN = ["dae", "x3d", "wrl", "ctm", "3ds"]  # what pymeshlab writes of MeshLab's read-only formats


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A sphere with a UV per corner (seams everywhere), in each format of :data:`WRITTEN`."""
    folder = tmp_path_factory.mktemp("meshlab")
    meshes = pymeshlab.MeshSet()
    meshes.create_sphere(subdiv=1)
    meshes.compute_texcoord_parametrization_triangle_trivial_per_wedge()
    out = {}
    for fmt in WRITTEN:
        out[fmt] = folder / f"sphere.{fmt}"
        meshes.save_current_mesh(str(out[fmt]))
    return out


def _meshlab_view(path: Path) -> tuple[pymeshlab.MeshSet, pymeshlab.Mesh]:
    """The mesh as pymeshlab reads it (with its MeshSet, which owns it)."""
    meshes = pymeshlab.MeshSet()
    meshes.load_new_mesh(str(path))
    return meshes, meshes.current_mesh()


@pytest.mark.parametrize("fmt", WRITTEN)
def test_reads_what_meshlab_reads(files, fmt):
    path = files[fmt]
    mesh = io.load(path).meshes[0]
    _, seen = _meshlab_view(path)
    corners = seen.face_matrix().reshape(-1)
    # The same triangles, corner by corner (vertices may be split at UV seams).
    np.testing.assert_array_equal(mesh.positions[mesh.faces.reshape(-1)], seen.vertex_matrix()[corners])
    if seen.has_wedge_tex_coord():
        np.testing.assert_array_equal(mesh.attributes["uv"][mesh.faces.reshape(-1)],
                                      seen.wedge_tex_coord_matrix())
        # one vertex per distinct (MeshLab vertex, corner UV) pair
        pairs = np.column_stack([corners, seen.wedge_tex_coord_matrix()])
        assert len(np.unique(pairs, axis=0)) == mesh.vertex_count
    elif seen.has_vertex_tex_coord():
        np.testing.assert_array_equal(mesh.attributes["uv"], seen.vertex_tex_coord_matrix())
    if seen.has_vertex_color():
        np.testing.assert_array_equal(mesh.attributes["color"][mesh.faces.reshape(-1)],
                                      seen.vertex_color_matrix()[corners])
    # pymeshlab writes no normals of its own making: MeshLab's made-up ones are replaced
    assert mesh.info["normals_source"] == "computed"
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-12)


def test_normals_a_file_stores_are_kept(tmp_path):
    """The same reader keeps normals that are the file's (here a PLY MeshLab reads too)."""
    path = tmp_path / "normals.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nproperty float nx\nproperty float ny\nproperty float nz\n"
                    "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                    "0 0 0 1 0 0\n1 0 0 0 1 0\n0 1 0 0.6 0.8 0\n3 0 1 2\n")
    mesh = meshlab.read(path, path.read_bytes()).meshes[0]
    np.testing.assert_allclose(mesh.normals, [[1, 0, 0], [0, 1, 0], [0.6, 0.8, 0]], atol=1e-7)


def test_refine_a_collada_file_to_a_tagged_ply(files, tmp_path):
    out = tmp_path / "sphere.ply"
    result = CliRunner().invoke(main, ["refine", str(files["dae"]), str(out), "--theta", "0.96875",
                                       "--json"])
    assert result.exit_code == 0, result.output
    tags = io.load(out).meshes[0].tags
    assert tags["theta"] >= 0.96875


def test_these_formats_are_never_written(files, tmp_path):
    result = CliRunner().invoke(main, ["refine", str(files["dae"]), str(tmp_path / "out.dae"),
                                       "--theta", "0.5"])
    assert result.exit_code == 1
    assert "does not write them; write .ply, .obj, .glb or .gltf instead" in result.output
    assert not (tmp_path / "out.dae").exists()


def test_without_the_extra_one_line_names_it(files):
    """With pymeshlab missing (blocked here), reading such a file is one line naming the extra."""
    probe = ("import sys; sys.modules['pymeshlab'] = None\n"
             "from meshprep_cli.commands import run\n"
             f"sys.argv = ['meshprep', 'inspect', {str(files['wrl'])!r}, '--json']\nrun()")
    env = {"PYTHONPATH": f"{ROOT}:{ROOT / 'cli'}", "PATH": "/usr/bin:/bin"}
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"meshprep: error: {files['wrl']}: reading .wrl files needs MeshLab: "
        "pip install 'meshprep[meshlab]'"]
    assert json.loads(done.stdout or "null") is None
