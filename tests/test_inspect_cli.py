"""``meshprep inspect``: text, JSON and plot outputs, and one-line errors."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main

JSON_KEYS = {"faces", "vertices", "normals_source", "normals_renormalized", "cos_phi", "failing",
             "histogram", "meshes"}


def run(*args):
    return CliRunner().invoke(main, list(map(str, args)))


def test_json_report_has_the_documented_keys(shared_meshes):
    result = run("inspect", shared_meshes / "spot.obj", "--json", "--theta", "0.875",
                 "--theta", "0.96875")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert JSON_KEYS <= set(report)
    assert set(report["cos_phi"]) == {"min", "mean", "p01", "p05", "p50"}
    assert set(report["failing"]) == {"0.875", "0.96875"}
    assert set(report["failing"]["0.875"]) >= {"count", "fraction"}
    assert report["normals_source"] == "computed (angle:30)"  # the default --normals
    assert report["faces"] == 5856 and len(report["meshes"]) == 1
    assert JSON_KEYS - {"meshes"} <= set(report["meshes"][0])


def test_json_reports_renormalized_normals(shared_meshes):
    report = json.loads(run("inspect", shared_meshes / "duck.glb", "--json").output)
    assert report["normals_source"] == "file"
    assert report["normals_renormalized"] > 0
    assert len(report["failing"]) == 6  # the paper's six thresholds by default


def test_text_report_shows_histogram_and_thresholds(shared_meshes):
    result = run("inspect", shared_meshes / "cube.obj", "--theta", "0.5")
    assert result.exit_code == 0
    assert "faces 48" in result.output and "histogram" in result.output
    assert "#" in result.output and "0.5" in result.output


def test_plot_writes_a_png(shared_meshes, tmp_path):
    plot = tmp_path / "hist.png"
    result = run("inspect", shared_meshes / "duck.glb", "--plot", plot)
    assert result.exit_code == 0, result.output
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 5000
    again = run("inspect", shared_meshes / "duck.glb", "--plot", plot)
    assert again.exit_code == 1 and "already exists" in again.output
    assert run("inspect", shared_meshes / "duck.glb", "--plot", plot, "--force").exit_code == 0


@pytest.mark.parametrize("content, name, message", [
    (None, "missing.obj", "no such file"),
    (b"", "empty.ply", "empty"),
    (b"v 0 0 0\n", "nofaces.obj", "no faces"),
    (b"abc", "mesh.fbx", "unknown format"),
])
def test_bad_input_is_one_line_without_traceback(tmp_path, content, name, message):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    result = run("inspect", path)
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("meshprep: error: ")
    assert str(path) in lines[0] and message in lines[0]
    assert "Traceback" not in result.output


def test_bad_theta_and_plot_name_are_refused(shared_meshes, tmp_path):
    result = run("inspect", shared_meshes / "cube.obj", "--theta", "2")
    assert result.exit_code == 2 and "[-1, 1]" in result.output  # a usage error
    result = run("inspect", shared_meshes / "cube.obj", "--plot", tmp_path / "x.jpg")
    assert result.exit_code == 1 and "PNG" in result.output


def test_debug_shows_the_traceback(tmp_path):
    result = CliRunner().invoke(main, ["--debug", "inspect", str(tmp_path / "missing.obj")])
    assert result.exit_code == 1
    assert "Traceback" in result.output
