"""Every Python code block of README.md and docs/*.md runs as written (in a scratch folder
with the examples beside it), and every mesh file it writes carries a true tag: its Θ is
met by the normals a reader of the file sees."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from meshprep import io
from meshprep.analysis import face_cos_phi

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCKS = [(page, index, code) for page in PAGES
          for index, code in enumerate(re.findall(r"^```python\n(.*?)^```", page.read_text(),
                                                  flags=re.M | re.S))]


def test_the_docs_have_python_examples():
    assert {page.name for page, _, _ in BLOCKS} >= {"README.md", "python.md"}


@pytest.mark.parametrize(("page", "index", "code"), BLOCKS,
                         ids=[f"{page.name}-{index}" for page, index, _ in BLOCKS])
def test_block_runs_and_what_it_writes_is_tagged_truly(page, index, code, tmp_path):
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    script = tmp_path / "block.py"
    script.write_text(code)
    env = {"PYTHONPATH": f"{ROOT}:{ROOT / 'cli'}", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True)  # as a reader runs it: a fresh interpreter in a folder of its own
    assert done.returncode == 0, done.stderr
    written = [p for p in tmp_path.iterdir() if p.suffix.lower() in (".glb", ".gltf", ".ply", ".obj")]
    assert written or "save(" not in code
    for path in written:
        for mesh in io.load(path).meshes:
            assert mesh.tags is not None, f"{path.name} has no tag"
            assert face_cos_phi(mesh.normals, mesh.faces)[0].min() >= mesh.tags["theta"] > -1
            assert np.isfinite(mesh.tags["approximations"][0]["max_rel_error_f32"])
