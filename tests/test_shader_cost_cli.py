"""``meshprep compare --cost``: the isolated cost in the JSON, the text and the report."""

from __future__ import annotations

import json
from pathlib import Path

from PIL import Image
from test_compare_cli import FAST, gl, run  # noqa: F401 - gl: the EGL fixture

from meshprep import plot, shader_cost


def test_cost_in_report_json_text_and_pareto(shared_meshes: Path, tmp_path: Path) -> None:
    folder = tmp_path / "report"
    code, out, err = run(shared_meshes / "spot.obj", *FAST, "--cost", "egl", "--report", folder)
    assert code == 0, err
    assert "cost of one normalization alone" in out and "Normalize 1" in out
    cost = json.loads((folder / "rows.json").read_text())["cost"]
    assert [row["label"] for row in cost["methods"]] == list(shader_cost.methods())
    assert cost["settings"]["size"] == [96, 96] and cost["settings"]["repeats"] == 1
    assert cost["timings"]["egl"]["pixels"] > 0
    for row in cost["methods"]:
        assert row["egl"]["ns_low"] <= row["egl"]["ns"] <= row["egl"]["ns_high"]
    with Image.open(folder / "pareto.png") as image:
        assert image.format == "PNG"


def test_pareto_uses_the_isolated_cost() -> None:
    """With a cost, a row's frame time no longer matters: rows without one still plot."""
    rows = [{"label": label, "theta": 0.5, "max_rel_error": error, "frame_ms": None}
            for label, error in (("exact", 0.0), ("poly-1", 1e-3), ("none", 0.1))]
    cost = {"settings": {"count": 4}, "timings": {"egl": {"renderer": "llvmpipe (LLVM)"}},
            "methods": [{"label": label, "egl": {"ns": ns}}
                        for label, ns in (("exact", 1.0), ("poly-1", 0.5), ("none", 0.0))]}
    with_cost = plot.pareto_png(rows, cost)
    assert with_cost[:8] == b"\x89PNG\r\n\x1a\n" and with_cost != plot.pareto_png(rows)


def test_cost_needs_timing(shared_meshes: Path) -> None:
    code, out, err = run(shared_meshes / "cube.obj", "--theta", "0.5", "--repeats", "0",
                         "--cost", "egl")
    assert code == 1 and err.strip().endswith("--repeats must be at least 1")
    assert len(err.strip().splitlines()) == 1
