"""Blender (bpy, headless): the round trip of examples/blender/meshprep_blender.py.

Blender 5.0's bpy pins numpy < 2, so it lives in its own virtual environment
(``.venv-blender``, made by .ci/run; or ``MESHPREP_BLENDER_PYTHON``), which these tests run
as a separate process with this checkout on its path. What is asserted: the exporter keeps
the tag when asked for extras; ``meshprep check`` of Blender's output is false exactly where
Blender's rewritten normals break Θ (measured independently by :mod:`gltf_reference`);
``meshprep refine`` makes it true again; the add-on's operators report the same.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner
from gltf_reference import Gltf
from meshprep_cli.commands import main
from test_corpus import gltf_meshes, pose_cos_phi

from meshprep import io
from meshprep.pipeline import RefineSettings, refine_file

ROOT = Path(__file__).resolve().parents[1]
ADDON = ROOT / "examples" / "blender" / "meshprep_blender.py"
SPHERE = Path("gltf-samples/AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb")


def blender_python() -> str:
    path = Path(os.environ.get("MESHPREP_BLENDER_PYTHON", ROOT / ".venv-blender" / "bin" / "python"))
    assert path.exists(), (f"{path} is missing: .ci/run makes it "
                           "(python -m venv .venv-blender; pip install bpy)")
    return str(path)


def in_blender(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([blender_python(), *args], capture_output=True, text=True,
                          timeout=600, env=env)


def truth(path: Path) -> tuple[dict, float]:
    (mesh,) = gltf_meshes(Gltf(path))
    return mesh["tag"], min(low for _, low in pose_cos_phi(mesh))


@pytest.fixture(scope="module")
def outputs(shared_meshes, tmp_path_factory) -> dict[str, Path]:
    work = tmp_path_factory.mktemp("blender")
    sources = {"spot-7-8": (shared_meshes / "spot.obj", 0.875),
               "spot-31-32": (shared_meshes / "spot.obj", 0.96875),
               "sphere": (shared_meshes / SPHERE, 0.875)}
    out = {}
    for name, (source, theta) in sources.items():
        out[name] = work / f"{name}.glb"
        refine_file(source, out[name], RefineSettings(theta=theta))
    return out


@pytest.mark.parametrize("name", ["spot-7-8", "spot-31-32", "sphere"])
def test_the_round_trip_keeps_the_tag_and_check_tells_whether_it_is_true(outputs, name, tmp_path):
    exported = tmp_path / f"{name}.blender.glb"
    result = in_blender(str(ADDON), str(outputs[name]), str(exported))
    assert exported.exists(), result.stderr[-2000:]
    tag, low = truth(exported)
    assert tag == io.load(outputs[name]).meshes[0].tags  # kept, with export_extras
    false = low < tag["theta"]
    assert result.returncode == (1 if false else 0), result.stdout + result.stderr[-2000:]
    check = CliRunner().invoke(main, ["check", str(exported)])
    assert check.exit_code == result.returncode
    if false:
        assert "tag Θ = " in check.output and "triangles below" in check.output
        again = tmp_path / f"{name}.again.glb"
        assert CliRunner().invoke(main, ["refine", str(exported), str(again),
                                         "--theta", str(tag["theta_requested"])]).exit_code == 0
        assert CliRunner().invoke(main, ["check", str(again)]).exit_code == 0


def test_blender_breaks_some_tag(outputs, tmp_path):
    """Not a vacuous round trip: Blender's normals break a tag here (AnimatedMorphSphere's
    morph normal deltas; spot's, computed at a 30° crease, survive), which check reports."""
    broken = []
    for name, path in outputs.items():
        exported = tmp_path / f"{name}.glb"
        in_blender(str(ADDON), str(path), str(exported))
        tag, low = truth(exported)
        broken += [name] if low < tag["theta"] else []
    assert broken


ADDON_SCRIPT = """
import json, sys, bpy
sys.path.insert(0, sys.argv[1])
import meshprep_blender as addon
bpy.ops.wm.read_factory_settings(use_empty=True)
addon.register()
bpy.ops.import_scene.gltf(filepath=sys.argv[2])
for obj in bpy.context.scene.objects:
    obj.select_set(obj.type == "MESH")
out = {}
bpy.ops.meshprep.check_selected()
out["check"] = list(addon.LAST_REPORT)
bpy.ops.meshprep.export_checked(filepath=sys.argv[3])
out["export"] = list(addon.LAST_REPORT)
bpy.ops.meshprep.refine_selected(theta=float(sys.argv[4]))
out["refine"] = list(addon.LAST_REPORT)
print("RESULT " + json.dumps(out))
"""


@pytest.mark.parametrize(("name", "theta"), [("spot-31-32", "0.96875"), ("sphere", "0.875")])
def test_the_addon_checks_exports_and_refines(outputs, tmp_path, name, theta):
    # the sphere's export is false (its morph normals rewritten), spot's true: both branches
    exported = tmp_path / "exported.glb"
    result = in_blender("-c", ADDON_SCRIPT, str(ADDON.parent), str(outputs[name]),
                        str(exported), theta)
    line = [x for x in result.stdout.splitlines() if x.startswith("RESULT ")]
    assert line, result.stdout[-2000:] + result.stderr[-2000:]
    reports = json.loads(line[0][len("RESULT "):])
    tag, low = truth(exported)
    false = [x for x in reports["export"] if "tag Θ" in x]
    assert bool(false) == (low < tag["theta"])  # the export hook warns exactly when false
    assert [x.split(": ", 1)[1] for x in reports["check"]] == [x.split(": ", 1)[1] for x in false]
    assert not [x for x in reports["refine"] if "tag Θ" in x or "untagged" in x]
