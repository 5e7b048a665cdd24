"""Tests of ``meshprep refine`` through the click command group."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main
from test_refine import MESHES, is_watertight, load

from meshprep.analysis import face_cos_phi
from meshprep.pipeline import combined
from meshprep.refine import angle_report

REPORT_KEYS = {"faces_in", "faces_out", "vertices_in", "vertices_out", "rounds",
               "min_cos_phi_in", "min_cos_phi_out", "seconds", "seconds_total",
               "min_angle_in", "p01_min_angle_in", "min_angle_out", "p01_min_angle_out"}


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, ["refine", *args])
    return result.exit_code, result.stdout, result.stderr


@pytest.mark.parametrize(("name", "suffix"), [("spot.obj", ".ply"), ("duck.glb", ".glb"),
                                              ("block-coin.glb", ".gltf"),
                                              ("cube.obj", ".obj")])
def test_refine_writes_a_mesh_that_meets_theta(tmp_path: Path, name: str, suffix: str) -> None:
    target = tmp_path / f"out{suffix}"
    code, out, err = run(str(MESHES / name), str(target), "--theta", "0.96875", "--json")
    assert code == 0, err
    report = json.loads(out)
    assert REPORT_KEYS <= set(report)
    assert report["min_cos_phi_out"] >= 0.96875
    assert 0 <= report["seconds"] <= report["seconds_total"]
    written = load(target)
    assert sum(m.face_count for m in written) == report["faces_out"]
    assert report["min_angle_in"] == angle_report(load(MESHES / name))["min_angle"]
    assert report["min_angle_out"] == pytest.approx(angle_report(written)["min_angle"], abs=0.01)
    assert 0 <= report["min_angle_out"] <= report["p01_min_angle_out"] <= 60
    for mesh in written:
        assert face_cos_phi(mesh.normals, mesh.faces)[0].min() >= 0.96875 - 1e-6
    if suffix == ".glb":  # float32 in the file: originals kept to float32 precision
        (source,) = load(MESHES / name)
        (refined,) = written
        count = source.vertex_count
        np.testing.assert_allclose(refined.positions[:count], source.positions, rtol=1e-6)
        np.testing.assert_allclose(refined.normals[:count], source.normals, atol=1e-6)
        np.testing.assert_allclose(refined.attributes["uv"][:count], source.attributes["uv"],
                                   atol=1e-6)
        assert is_watertight(refined)


def test_well_shaped_triangles_from_the_command_line(tmp_path: Path) -> None:
    """``--triangles well-shaped`` trades faces for angles, and the report says which."""
    reports = {}
    for mode in ("fewest", "well-shaped"):
        target = tmp_path / f"{mode}.glb"
        code, out, err = run(str(MESHES / "spot.obj"), str(target), "--theta", "0.99",
                             "--triangles", mode, "--json")
        assert code == 0, err
        reports[mode] = json.loads(out)
        assert reports[mode]["triangles"] == mode
        (written,) = load(target)
        assert written.face_count == reports[mode]["faces_out"]
        assert face_cos_phi(written.normals, written.faces)[0].min() >= 0.99
    fewest, well = reports["fewest"], reports["well-shaped"]
    assert well["faces_out"] > fewest["faces_out"]
    assert well["min_angle_out"] >= 0.5 * well["min_angle_in"] > fewest["min_angle_out"]
    assert well["p01_min_angle_out"] >= 0.6 * well["p01_min_angle_in"]
    code, _, err = run(str(MESHES / "spot.obj"), str(tmp_path / "x.glb"), "--theta", "0.99",
                       "--triangles", "pretty")
    assert code == 2 and "'pretty' is not one of 'fewest', 'well-shaped'" in err


def test_text_report_and_positions(tmp_path: Path) -> None:
    for position in ("phong", "pn"):
        target = tmp_path / f"{position}.obj"
        code, out, err = run(str(MESHES / "spot.obj"), str(target), "--theta", "0.875",
                             "--position", position)
        assert code == 0, err
        assert "5,856 ->" in out and "Θ = 0.875" in out
        (mesh,) = load(target)
        assert is_watertight(mesh)
        report = json.loads(run(str(MESHES / "spot.obj"), str(tmp_path / f"{position}.ply"),
                                "--theta", "0.875", "--position", position, "--json")[1])
        assert (f"smallest angle {report['min_angle_in']:.1f}° -> "
                f"{report['min_angle_out']:.1f}°, 1st percentile "
                f"{report['p01_min_angle_in']:.1f}° -> {report['p01_min_angle_out']:.1f}° "
                "(fewest triangles)") in out


def test_existing_output_needs_force(tmp_path: Path) -> None:
    target = tmp_path / "out.obj"
    target.write_text("keep")
    args = (str(MESHES / "spot.obj"), str(target), "--theta", "0.5")
    code, _, err = run(*args)
    assert code == 1 and "already exists" in err and target.read_text() == "keep"
    code, _, err = run(*args, "--force")
    assert code == 0, err
    assert target.read_text() != "keep"


def test_face_limit_fails_and_writes_nothing(tmp_path: Path) -> None:
    target = tmp_path / "out.obj"
    code, out, err = run(str(MESHES / "spot.obj"), str(target), "--theta", "0.99",
                         "--max-faces", "6000", "--normals", "smooth")
    assert code == 1 and out == ""
    assert err.startswith(f"meshprep: error: {MESHES / 'spot.obj'}: refining to Θ = 0.99 needs "
                          "more than the limit of 6,000 faces")
    assert "triangles still fail, worst cos φ = 0.51" in err
    assert not target.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize(("theta", "message"), [
    ("nan", "not a number in [-1, 1]"), ("1.5", "not a number in [-1, 1]"),
    ("-2", "not a number in [-1, 1]"), ("abc", "is not a number"),
])
def test_bad_theta_is_refused(tmp_path: Path, theta: str, message: str) -> None:
    target = tmp_path / "out.obj"
    code, _, err = run(str(MESHES / "spot.obj"), str(target), f"--theta={theta}")
    assert code != 0 and message in err
    assert not target.exists()


def test_bad_files_are_refused(tmp_path: Path) -> None:
    code, _, err = run(str(tmp_path / "missing.obj"), str(tmp_path / "out.obj"), "--theta",
                       "0.5")
    assert code == 1 and "no such file" in err
    code, _, err = run(str(MESHES / "spot.obj"), str(tmp_path / "out.xyz"), "--theta", "0.5")
    assert code == 1 and "unknown format" in err
    assert not list(tmp_path.iterdir())


def test_reports_of_several_meshes_are_combined() -> None:
    one = {"faces_in": 4, "faces_out": 10, "vertices_in": 4, "vertices_out": 8, "rounds": 2,
           "min_cos_phi_in": 0.2, "min_cos_phi_out": 0.99, "seconds": 0.5}
    two = {**one, "rounds": 1, "min_cos_phi_in": 0.5, "min_cos_phi_out": 0.98,
           "seconds": 0.25}
    assert combined([one, two]) == {
        "faces_in": 8, "faces_out": 20, "vertices_in": 8, "vertices_out": 16, "rounds": 2,
        "min_cos_phi_in": 0.2, "min_cos_phi_out": 0.98, "seconds": 0.75}
