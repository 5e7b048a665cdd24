"""``meshprep compare``: JSON rows, the text table, the report folder, one-line errors."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main
from meshprep_cli.compare_cmd import REPORT_FILES
from PIL import Image
from test_render import require_context

from meshprep import measure

#: Small and quick: two Θ, a 96×96 image, two timed frames per run.
FAST = ("--theta", "0.5", "--theta", "0.96875", "--size", "96", "96", "--frames", "2",
        "--repeats", "1")
#: The keys the issue asks every JSON row to have.
REQUIRED = {"theta", "method", "degree", "faces", "max_rel_error", "p99_rel_error",
            "max_error_8bit_levels", "bound", "frame_ms"}


@pytest.fixture(autouse=True)
def gl() -> None:
    require_context()


def run(*args: object) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, ["compare", *map(str, args)])
    return result.exit_code, result.stdout, result.stderr


def test_json_has_one_row_per_theta_and_method(shared_meshes: Path) -> None:
    code, out, err = run(shared_meshes / "spot.obj", *FAST, "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["file"].endswith("spot.obj")
    rows = result["rows"]
    assert len(rows) == 2 * 7
    assert {r["method"] for r in rows} == set(measure.METHODS)
    for row in rows:
        assert REQUIRED <= set(row) and set(row) == set(measure.ROW_KEYS)
        assert row["theta"] in (0.5, 0.96875) and row["frame_ms"] > 0
        if row["method"] == "poly":
            assert row["degree"] in (1, 2, 3) and row["bound_source"] == "tag"
            assert row["max_rel_error"] <= row["bound"] + row["floor"]
        else:
            assert row["degree"] is None
    faces = {r["theta"]: r["faces"] for r in rows}
    assert faces[0.96875] > faces[0.5]
    assert [c["theta"] for c in result["refinement"]] == [0.5, 0.96875]
    assert len(result["reference"]) == 2 and "poly-1" in result["shader_cost"]


def test_text_table_by_default(shared_meshes: Path) -> None:
    code, out, err = run(shared_meshes / "cube.obj", "--theta", "0.5", "--size", "64", "64",
                         "--repeats", "0")
    assert code == 0, err
    assert "max rel" in out and "poly-3" in out and "fast_rsqrt" in out
    assert "frame time / exact" not in out  # no timing asked for


def test_report_writes_tables_and_figures(shared_meshes: Path, tmp_path: Path) -> None:
    folder = tmp_path / "report"
    code, out, err = run(shared_meshes / "block-coin.glb", *FAST, "--report", folder)
    assert code == 0, err
    assert sorted(p.name for p in folder.iterdir()) == sorted(REPORT_FILES)
    with (folder / "rows.csv").open(newline="") as handle:
        table = list(csv.DictReader(handle))
    assert tuple(table[0]) == measure.ROW_KEYS and len(table) == 14
    saved = json.loads((folder / "rows.json").read_text())
    assert len(saved["rows"]) == 14 and saved["refinement"] and saved["settings"]["size"] == [96, 96]
    for name in REPORT_FILES:
        if name.endswith(".png"):
            with Image.open(folder / name) as image:
                assert image.format == "PNG" and image.size[0] > 300
    # existing files are kept unless --force
    before = (folder / "rows.csv").read_bytes()
    code, _, err = run(shared_meshes / "block-coin.glb", *FAST, "--report", folder)
    assert code == 1 and "already exist" in err and "--force" in err and err.count("\n") == 1
    assert (folder / "rows.csv").read_bytes() == before
    code, _, err = run(shared_meshes / "block-coin.glb", *FAST, "--report", folder, "--force")
    assert code == 0, err


def test_theta_out_of_range_is_a_usage_error(shared_meshes: Path) -> None:
    code, out, err = run(str(shared_meshes / "spot.obj"), "--theta", "2")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "--theta" in err


def test_help_has_an_example() -> None:
    result = CliRunner().invoke(main, ["compare", "--help"])
    assert result.exit_code == 0 and "Example:" in result.output and "--report" in result.output


@pytest.mark.parametrize(("args", "message"), [
    (("missing.obj",), "missing.obj"),
    (("{spot}", "--theta", "0.5", "--render-theta", "0.75"), "--render-theta"),
    (("{spot}", "--size", "0", "10"), "size"),
    (("{spot}", "--size", "a", "10"), "--size"),
    (("{spot}", "--report", "{missing}/deeper"), "does not exist"),
    (("{spot}", "--report", "{file}"), "not a folder"),
])
def test_bad_input_is_one_line(shared_meshes: Path, tmp_path: Path, args: tuple, message: str
                               ) -> None:
    (tmp_path / "file").write_text("x")
    names = {"spot": shared_meshes / "spot.obj", "missing": tmp_path / "missing",
             "file": tmp_path / "file"}
    code, out, err = run(*(a.format(**names) for a in args))
    assert code == 1 and out == ""
    assert err.startswith("meshprep: error:") and message in err and err.count("\n") == 1


def test_report_without_matplotlib_is_refused_before_the_work(
        shared_meshes: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code, _, err = run(shared_meshes / "spot.obj", "--report", tmp_path / "report")
    assert code == 1 and "pip install 'meshprep[plot]'" in err and err.count("\n") == 1
    assert not (tmp_path / "report").exists()


def test_every_figure_without_matplotlib_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    """The figures raise the one-line error naming the extra, not an ImportError from a
    matplotlib module imported before it (the render heat maps' colour scale was)."""
    from meshprep import plot
    from meshprep.errors import MeshprepError

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.colors", None)
    with pytest.raises(MeshprepError, match=r"pip install 'meshprep\[plot\]'"):
        plot.renders_png({"labels": {}, "mask": None})
