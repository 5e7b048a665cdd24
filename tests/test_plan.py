"""Θ from the error budget: ``meshprep plan IN``, ``--theta auto`` and meshprep.planning."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main
from test_refine import MESHES, load

from meshprep import approx, planning
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.pipeline import RefineSettings, plan_file
from meshprep.refine import refine

SPOT = MESHES / "spot.obj"
HALF_LEVEL = 0.5 / 255


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


@pytest.mark.parametrize(("text", "degrees"), [("2", (2,)), ("1,2", (1, 2)), ("0-4", (0, 1, 2, 3, 4)),
                                               ("3,0-1", (0, 1, 3)), (" 2 , 2", (2,))])
def test_parse_degrees(text: str, degrees: tuple[int, ...]) -> None:
    assert planning.parse_degrees(text) == degrees


@pytest.mark.parametrize("text", ["", "a", "1-", "9", "-1", "0-9", "1.5"])
def test_parse_degrees_refuses(text: str) -> None:
    with pytest.raises(MeshprepError, match="degrees"):
        planning.parse_degrees(text)


def test_plan_measures_each_degree_by_refining() -> None:
    (mesh,) = load(SPOT)
    result = plan_file(SPOT, RefineSettings(theta="auto", max_error=HALF_LEVEL), (0, 1, 2))
    assert result["faces_in"] == mesh.face_count
    for row in result["degrees"]:
        theta = approx.loosest_theta(HALF_LEVEL, row["degree"])
        assert row["theta"] == theta
        out, report = refine(mesh, theta)
        assert (row["faces_out"], row["vertices_out"]) == (out.face_count, out.vertex_count)
        added = 100 * (out.face_count - mesh.face_count) / mesh.face_count
        assert row["added_faces_pct"] == pytest.approx(added)
        assert row["seconds"] > 0
        assert row["max_rel_error_f32"] <= HALF_LEVEL
    faces = [row["faces_out"] for row in result["degrees"]]
    assert faces[0] > faces[1] > faces[2] == mesh.face_count  # degree 0 needs far more
    assert result["cheapest"] == 2
    assert [row["cheapest"] for row in result["degrees"]] == [False, False, True]


def test_plan_reports_degrees_that_cannot_be_refined() -> None:
    result = plan_file(SPOT, RefineSettings(theta="auto", max_error=1e-4, max_faces=20_000),
                       (0, 2))
    zero, two = result["degrees"]
    assert zero["theta"] > 0.9997 and "limit of 20,000 faces" in zero["error"]
    assert "faces_out" not in zero and not zero["cheapest"]
    assert "faces_out" in two and result["cheapest"] == 2
    unreachable = plan_file(SPOT, RefineSettings(theta="auto", max_error=1e-9), (0, 4))
    assert [row["theta"] for row in unreachable["degrees"]] == [None, None]
    assert unreachable["cheapest"] is None and unreachable["faces_in"] == 5856


def test_plan_cli_table_and_json() -> None:
    code, out, err = run("plan", str(SPOT), "--max-error", "0.5/255", "--degrees", "1-2")
    assert code == 0, err
    lines = out.splitlines()
    assert "5,856 faces" in lines[0] and len(lines) == 4
    assert lines[3].endswith("<- cheapest") and lines[3].split()[0] == "2"
    code, out, err = run("plan", str(SPOT), "--max-error", "0.04", "--degrees", "0,1", "--json")
    assert code == 0, err
    result = json.loads(out, parse_constant=lambda name: pytest.fail(f"bare {name} in JSON"))
    assert [row["degree"] for row in result["degrees"]] == [0, 1]
    assert result["cheapest"] == 1


def test_plan_cli_errors_are_one_line(tmp_path: Path) -> None:
    code, _, err = run("plan", str(tmp_path / "missing.obj"), "--max-error", "0.04")
    assert code == 1 and len(err.strip().splitlines()) == 1 and "missing.obj" in err
    code, _, err = run("plan", str(SPOT), "--max-error", "0.04", "--degrees", "9")
    assert code == 1 and "degrees go from 0 to 8" in err


def refine_auto(target: Path, *options: str) -> dict:
    """The ``--json`` report of ``refine SPOT target --theta auto *options``."""
    code, out, err = run("refine", str(SPOT), str(target), "--theta", "auto", *options, "--json")
    assert code == 0, err
    return json.loads(out)


def test_refine_theta_auto_with_one_degree(tmp_path: Path) -> None:
    target = tmp_path / "out.glb"
    report = refine_auto(target, "--degree", "1", "--max-error", "0.00196")
    theta = approx.loosest_theta(0.00196, 1)
    assert report["theta"] == theta and report["degree"] == 1
    assert report["auto"]["degree"] == 1 and report["auto"]["theta"] == theta
    (written,) = load(target)
    assert written.tags["theta_requested"] == pytest.approx(theta, abs=1e-15)
    assert written.tags["max_error"] == 0.00196 and written.tags["recommended_degree"] == 1
    assert face_cos_phi(written.normals, written.faces)[0].min() >= theta
    assert written.tags["approximations"][0]["max_rel_error_f32"] <= 0.00196


def test_refine_theta_auto_picks_the_degree_adding_fewest_faces(tmp_path: Path) -> None:
    report = refine_auto(tmp_path / "out.ply", "--degree", "0,1", "--max-error", "0.04")
    planned = plan_file(SPOT, RefineSettings(theta="auto", max_error=0.04), (0, 1))
    assert report["degree"] == planned["cheapest"] == 1
    chosen = planned["degrees"][1]
    assert report["faces_out"] == chosen["faces_out"] and report["theta"] == chosen["theta"]
    code, out, err = run("refine", str(SPOT), str(tmp_path / "text.ply"), "--theta", "auto",
                         "--degree", "0,1")
    assert code == 0 and "auto" in out and "degree 1" in out


def test_refine_theta_auto_fails_when_no_degree_can(tmp_path: Path) -> None:
    code, _, err = run("refine", str(SPOT), str(tmp_path / "out.ply"), "--theta", "auto",
                       "--degree", "0", "--max-error", "1e-7")
    assert code == 1 and "no allowed degree meets the error budget" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "out.ply").exists()


def test_batch_theta_auto(tmp_path: Path) -> None:
    code, out, err = run("batch", str(SPOT), "--out", str(tmp_path / "out"), "--theta", "auto",
                         "--degree", "1", "--max-error", "0.00196", "--json")
    assert code == 0, err
    (entry,) = json.loads(out)["files"]
    assert entry["status"] == "ok"
    (written,) = load(tmp_path / "out" / "spot.obj")
    assert written.tags["recommended_degree"] == 1
    assert written.tags["theta_requested"] == pytest.approx(approx.loosest_theta(0.00196, 1))


def test_theta_option_still_refuses_bad_numbers(tmp_path: Path) -> None:
    code, _, err = run("refine", str(SPOT), str(tmp_path / "o.ply"), "--theta", "autox")
    assert code == 2 and "autox" in err
