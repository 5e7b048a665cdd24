"""Start-up stays light: the command line imports the heavy libraries only on the paths
that use them (trimesh for STL and computed normals, pygltflib for glTF, matplotlib for
plots, moderngl for rendering, Dask for clusters). Not timed: benchmarks/bench_io.py
measures the start-up; this checks what is imported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("trimesh", "scipy", "pygltflib", "matplotlib", "moderngl", "distributed", "dask", "pymeshlab")


def _imported(code: str) -> set[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    env = {"PYTHONPATH": f"{ROOT}:{ROOT / 'cli'}", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                         check=True).stdout
    return {name.split(".")[0] for name in json.loads(out.splitlines()[-1])}


@pytest.mark.parametrize("code", [
    "import meshprep_cli.commands",
    "import meshprep",
    "from meshprep import io, pipeline, analysis, approx, batch",
    # reading and writing OBJ and PLY with normals needs none of them
    "from meshprep import io\nfrom meshprep.mesh import Scene\nimport tempfile, pathlib\n"
    "d = pathlib.Path(tempfile.mkdtemp())\n"
    "(d / 'a.obj').write_text('v 0 0 0\\nv 1 0 0\\nv 0 1 0\\nvn 0 0 1\\nf 1//1 2//1 3//1\\n')\n"
    "s = io.load(d / 'a.obj'); io.save(s, d / 'b.ply'); io.save(io.load(d / 'b.ply'), d / 'c.obj')",
])
def test_heavy_libraries_are_not_imported(code):
    assert not _imported(code) & set(HEAVY)


def test_help_does_not_import_them():
    probe = ("import sys, runpy\nsys.argv = ['meshprep', '--help']\n"
             "try:\n    runpy.run_module('meshprep_cli', run_name='__main__')\nexcept SystemExit:\n    pass")
    assert not _imported(probe) & set(HEAVY)
