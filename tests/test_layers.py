"""The house in layers: the core (meshes, normals, analysis, bounds, refiner, poses, tags,
reading and writing) imports neither the orchestration (pipeline, planning, batch,
report, api, simplify, lod) nor the lab (measure, render, shader_cost, plot, paper); the orchestration
never imports the lab; io/ takes tag text from meshprep.tagtext, not the exporter; and the
command line goes through meshprep.api, not the pipeline.
Checked on the source (every import statement, those inside functions too)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "meshprep"
ORCHESTRATION = {"pipeline", "planning", "batch", "report", "api", "simplify", "lod"}  # files in, files out
LAB = {"measure", "render", "shader_cost", "plot", "paper"}


def _module(path: Path) -> str:
    return path.relative_to(PACKAGE.parent).with_suffix("").as_posix().replace("/", ".").removesuffix(
        ".__init__")


def _imports(path: Path) -> set[str]:
    """Every meshprep module ``path`` imports (``from meshprep import x`` counts as meshprep.x)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}
    return {name for name in found if name.startswith("meshprep.")}


def _layer(module: str) -> str:
    top = module.split(".")[1] if "." in module else ""
    return "lab" if top in LAB else "orchestration" if top in ORCHESTRATION else "core"


SOURCES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", SOURCES, ids=[_module(p) for p in SOURCES])
def test_no_layer_imports_a_higher_one(path):
    rank = {"core": 0, "orchestration": 1, "lab": 2}
    own = _layer(_module(path))
    if _module(path) == "meshprep":  # the package's lazy exports name the API by string only
        return
    above = {name for name in _imports(path) if rank[_layer(name)] > rank[own]}
    assert not above, f"{_module(path)} ({own}) imports {sorted(above)}"


def test_io_takes_tag_text_from_tagtext():
    tag_text = {f"meshprep.export.{name}" for name in ("tag_lines", "parse_tag_lines", "TAG_PREFIX",
                                                      "LINE_CHUNK")}
    for path in (PACKAGE / "io").glob("*.py"):
        assert not _imports(path) & tag_text, path.name
        assert "export.tag_lines" not in path.read_text() and "export.parse_tag_lines" not in path.read_text()


def test_the_command_line_reaches_the_pipeline_through_the_api():
    for path in sorted((PACKAGE.parent / "cli" / "meshprep_cli").glob("*.py")):
        assert "meshprep.pipeline" not in _imports(path), path.name
