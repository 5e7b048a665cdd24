"""The base install, as a new user gets it: a fresh virtual environment, ``pip install`` of
the checkout without any extra, then ``meshprep inspect`` and ``meshprep refine`` on the
bundled example. And an editable install of a clone in a folder named ``meshprep``,
imported from that folder's parent (where the clone itself once shadowed the package)."""

from __future__ import annotations

import json
import shutil
import subprocess
import venv
from pathlib import Path

import pytest

import meshprep
from meshprep import io

ROOT = Path(__file__).resolve().parents[1]
#: What only an extra brings; none of it may come with the base install.
EXTRAS_ONLY = ("pymeshlab", "matplotlib", "moderngl", "PIL", "distributed", "playwright")


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    """A copy of the checkout in a folder named ``meshprep``, with a fresh venv beside it."""
    top = tmp_path_factory.mktemp("install")
    shutil.copytree(ROOT, top / "meshprep", ignore=shutil.ignore_patterns(
        ".git", "node_modules", "__pycache__", "*.egg-info", ".hypothesis", "build", "out", ".venv*"))
    venv.create(top / "venv", with_pip=True)
    return top / "meshprep"


def _run(args: list, cwd: Path) -> subprocess.CompletedProcess:
    env = {"PATH": "/usr/bin:/bin", "HOME": str(cwd), "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    done = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    return done


def test_base_install_inspects_and_refines(clone, tmp_path):
    bin_dir = clone.parent / "venv" / "bin"
    _run([bin_dir / "python", "-m", "pip", "install", "-q", clone], cwd=tmp_path)
    probe = f"import importlib.util as u; print([m for m in {EXTRAS_ONLY!r} if u.find_spec(m)])"
    assert _run([bin_dir / "python", "-c", probe], cwd=tmp_path).stdout.strip() == "[]"
    spot = clone / "examples" / "spot.obj"
    report = json.loads(_run([bin_dir / "meshprep", "inspect", spot, "--json"], cwd=tmp_path).stdout)
    assert report["faces"] == io.load(spot).meshes[0].face_count
    out = tmp_path / "spot.glb"
    _run([bin_dir / "meshprep", "refine", spot, out, "--theta", "31/32"], cwd=tmp_path)
    assert all(mesh.tags["theta"] >= 31 / 32 for mesh in io.load(out).meshes)


def test_editable_clone_named_meshprep_imports_from_its_parent(clone):
    python = clone.parent / "venv" / "bin" / "python"
    _run([python, "-m", "pip", "install", "-q", "--no-deps", "-e", clone], cwd=clone.parent)
    done = _run([python, "-c", "import meshprep; print(meshprep.__version__, meshprep.__file__)"],
                cwd=clone.parent)
    version, where = done.stdout.split()
    assert Path(where) == clone / "meshprep" / "__init__.py"
    assert version == meshprep.__version__
