"""The Python API (``import meshprep``): what ``meshprep refine`` and ``meshprep simplify``
write, in memory; meshprep's and trimesh's meshes in, the same kind out with a true tag; bad
input as the CLI's one line."""

from __future__ import annotations

import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from meshprep_cli.commands import main

import meshprep
from meshprep.analysis import face_cos_phi
from meshprep.pipeline import refine_meshes

ROOT = Path(__file__).resolve().parents[1]
SPOT = ROOT / "examples" / "spot.obj"
FUNCTIONS = ("load", "save", "analyze", "refine", "prepare", "simplify", "check", "fit", "snippet")


def _min_cos_phi(normals: np.ndarray, faces: np.ndarray) -> float:
    return float(face_cos_phi(np.asarray(normals, dtype=np.float64), np.asarray(faces))[0].min())


def test_exports_are_typed_and_documented():
    assert set(FUNCTIONS) <= set(meshprep.__all__) <= set(dir(meshprep))
    for name in meshprep.__all__:
        assert getattr(meshprep, name) is not None
    for name in FUNCTIONS:
        function = getattr(meshprep, name)
        assert inspect.isfunction(function) and function.__doc__
        assert inspect.signature(function).return_annotation is not inspect.Signature.empty


def test_refine_stays_the_function_once_the_refiner_is_imported():
    probe = ("import meshprep, meshprep.pipeline, meshprep.check, inspect, sys\n"
             "print(inspect.isfunction(meshprep.refine), inspect.ismodule(sys.modules['meshprep.refine']),"
             " inspect.isfunction(meshprep.check))")
    env = {"PYTHONPATH": f"{ROOT}:{ROOT / 'cli'}", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                         check=True).stdout.split()
    assert out == ["True", "True", "True"]
    probe = "import meshprep, meshprep.simplify, inspect\nprint(inspect.isfunction(meshprep.simplify))"
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                          check=True).stdout.split() == ["True"]


def test_prepare_is_what_the_refine_command_writes(tmp_path):
    by_cli = tmp_path / "cli.glb"
    result = CliRunner().invoke(main, ["refine", str(SPOT), str(by_cli), "--theta", "31/32",
                                       "--position", "pn", "--shader", "glsl"])
    assert result.exit_code == 0, result.output
    refined, report = meshprep.prepare(meshprep.load(SPOT), theta=31 / 32, position="pn")
    by_api = tmp_path / "api.glb"
    meshprep.save(refined, by_api)
    assert by_api.read_bytes() == by_cli.read_bytes()
    assert meshprep.snippet(refined.meshes[0].tags, "glsl") == Path(f"{by_cli}.glsl").read_text()
    assert report["faces_out"] == refined.meshes[0].face_count


def test_simplify_without_pymeshlab_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    """simplify measures its distance to the input with pymeshlab (the [meshlab] extra):
    without it, the API, the command, a simplifying batch and plan's coarsening side each
    refuse in one line naming the extra, before any work, and write nothing (they failed
    with an internal ModuleNotFoundError after the work). The API's simplify itself is
    tested in test_simplify.py, which needs the extra."""
    monkeypatch.setitem(sys.modules, "pymeshlab", None)  # what a core install has
    with pytest.raises(meshprep.MeshprepError, match=r"pymeshlab: pip install 'meshprep\[meshlab\]'"):
        meshprep.simplify(meshprep.load(SPOT), "0.5%", theta=0.875)
    for arguments in (["simplify", str(SPOT), str(tmp_path / "out.glb"), "--theta", "0.875",
                       "--max-distance", "0.5%"],
                      ["batch", str(SPOT), "--out", str(tmp_path / "batch"), "--theta", "0.875",
                       "--max-distance", "0.5%"],
                      ["plan", str(SPOT), "--max-error", "0.04", "--max-distance", "0.5%"]):
        result = CliRunner().invoke(main, arguments)
        assert result.exit_code == 1, (arguments, result.output)
        assert len(result.stderr.strip().splitlines()) == 1
        assert "meshprep[meshlab]" in result.stderr and "internal error" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_trimesh_comes_back_a_trimesh_with_a_true_tag(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    sphere.metadata["meshprep"] = {"theta": 1.0}  # a stale tag, which must not survive
    refined, report = meshprep.prepare(sphere, theta=0.999, target_format="ply")
    assert isinstance(refined, trimesh.Trimesh)
    tag = refined.metadata["meshprep"]
    assert tag["theta"] >= 0.999 and _min_cos_phi(refined.vertex_normals, refined.faces) >= tag["theta"]
    assert report["faces_out"] == len(refined.faces) > len(sphere.faces)
    untagged, _ = meshprep.refine(sphere, 0.999)
    assert isinstance(untagged, trimesh.Trimesh) and "meshprep" not in untagged.metadata
    meshprep.save(refined, tmp_path / "sphere.ply")
    assert meshprep.load(tmp_path / "sphere.ply").meshes[0].tags == tag


def test_a_trimesh_scene_holds_its_tag_in_every_node_that_draws_it():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    scene = trimesh.Scene()
    scene.add_geometry(sphere, node_name="plain")
    scene.add_geometry(sphere, node_name="squashed", transform=np.diag([1.0, 2.0, 1.0, 1.0]))
    refined, report = meshprep.prepare(scene, theta=0.99)
    assert isinstance(refined, trimesh.Scene) and report["poses"]["count"] == 3
    for node in refined.graph.nodes_geometry:
        matrix, name = refined.graph[node]
        mesh = refined.geometry[name]
        drawn = mesh.vertex_normals @ np.linalg.inv(matrix[:3, :3])  # normals map by the inverse transpose
        drawn /= np.linalg.norm(drawn, axis=1, keepdims=True)
        assert _min_cos_phi(drawn, mesh.faces) >= mesh.metadata["meshprep"]["theta"] >= 0.99


def test_meshprep_meshes_come_back_as_meshes():
    (mesh,) = meshprep.load(SPOT).meshes
    refined, _ = meshprep.prepare(mesh, theta=0.9)
    assert isinstance(refined, meshprep.Mesh) and refined.tags["theta"] >= 0.9
    assert meshprep.analyze(refined, [0.9])["failing"]["0.9"]["count"] == 0


def test_refine_meshes_takes_trimesh_meshes():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    (refined,), (report,) = refine_meshes([sphere], 0.99)
    assert isinstance(refined, trimesh.Trimesh) and report["faces_out"] == len(refined.faces)
    assert _min_cos_phi(refined.vertex_normals, refined.faces) >= 0.99


def test_fit_and_snippet_agree_with_the_coeffs_command():
    approximation = meshprep.fit(31 / 32, 2)
    result = CliRunner().invoke(main, ["coeffs", "--theta", "31/32", "--degree", "2", "--format", "glsl"])
    assert result.exit_code == 0 and result.output.strip() == meshprep.snippet(approximation).strip()


@pytest.mark.parametrize(("data", "message"), [
    (trimesh.PointCloud(np.eye(3)), "trimesh.PointCloud: contains no triangle mesh"),
    (trimesh.Scene(), "trimesh.Scene: contains no triangle mesh"),
    ("spot.obj", "str: not a mesh; pass a meshprep Scene or Mesh, or a trimesh Trimesh or Scene"),
    (trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], faces=[[0, 1, 2]], process=False),
     "trimesh.Trimesh: 1 vertex positions are NaN or infinite"),
])
def test_bad_input_is_one_line(data, message):
    for call in (lambda: meshprep.analyze(data), lambda: meshprep.prepare(data, theta=0.9)):
        with pytest.raises(meshprep.MeshprepError) as error:
            call()
        assert str(error.value).startswith(message) and "\n" not in str(error.value)


def test_a_nan_theta_is_the_command_lines_message(tmp_path):
    """The CLI states it as a usage error about the text typed ('nan'); the API about the
    number given (nan): the same problem, in the same words."""
    result = CliRunner().invoke(main, ["refine", str(SPOT), str(tmp_path / "out.glb"), "--theta", "nan"])
    problem = result.output.split("'nan' ", 1)[1].split(" (see ")[0]
    assert result.exit_code == 2 and problem == "is not a number in [-1, 1] (Θ must be finite)"
    sphere = trimesh.creation.icosphere(subdivisions=1)
    for call in (lambda: meshprep.refine(sphere, float("nan")),
                 lambda: meshprep.prepare(sphere, theta=float("nan")), lambda: meshprep.fit(float("nan"))):
        with pytest.raises(meshprep.MeshprepError) as error:
            call()
        assert str(error.value) == f"theta nan {problem}"


def test_one_tag_files_refuse_meshes_tagged_one_by_one(tmp_path):
    """A PLY holds one tag: meshes tagged apart (for glTF) would get the first one's, which
    the others need not meet; tagged for PLY, the one tag holds for all of them."""
    sphere = trimesh.creation.icosphere(subdivisions=1)
    scene = trimesh.Scene()
    scene.add_geometry(sphere, node_name="plain")
    scene.add_geometry(sphere, node_name="squashed", transform=np.diag([1.0, 3.0, 1.0, 1.0]))
    apart, _ = meshprep.prepare(scene, theta=0.99)
    with pytest.raises(meshprep.MeshprepError, match="carry different tags; prepare them with"):
        meshprep.save(apart, tmp_path / "apart.ply")
    assert not (tmp_path / "apart.ply").exists()
    together, _ = meshprep.prepare(scene, theta=0.99, target_format="ply")
    meshprep.save(together, tmp_path / "together.ply")
    (mesh,) = meshprep.load(tmp_path / "together.ply").meshes
    assert _min_cos_phi(mesh.normals, mesh.faces) >= mesh.tags["theta"] >= 0.99


def test_check_finds_true_tags_true_and_a_raised_one_false(tmp_path):
    refined, _ = meshprep.prepare(meshprep.load(SPOT), theta=31 / 32)
    assert meshprep.check(refined)["ok"]
    meshprep.save(refined, tmp_path / "spot.glb")
    written = meshprep.check(tmp_path / "spot.glb")
    assert written["ok"] and [e["status"] for e in written["meshes"]] == ["true"]
    sphere, _ = meshprep.prepare(trimesh.creation.icosphere(subdivisions=2), theta=0.99)
    sphere.metadata["meshprep"]["theta"] = 0.9999  # a promise the normals do not keep
    assert not meshprep.check(sphere)["ok"]
