"""The Blender table of docs/shipping.md: what a Blender import → export does to a tag.

Each source is refined to its Θ; ``examples/blender/meshprep_blender.py`` imports the
output into Blender (bpy, headless), exports it with extras and checks it; the tag kept
and its truth are measured by ``meshprep check`` (its reader models) and by the
independent reader of ``tests/gltf_reference.py``; then ``meshprep refine`` of Blender's
output at the same Θ, and ``check`` of that.

Run:  python benchmarks/blender_table.py
(needs ``.venv-blender`` as .ci/run makes it, or ``MESHPREP_BLENDER_PYTHON``, and ../shared)
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from click.testing import CliRunner  # noqa: E402
from meshprep_cli.commands import main  # noqa: E402
from test_blender import ADDON, SPHERE, in_blender, truth  # noqa: E402

from meshprep.pipeline import RefineSettings, refine_file  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"
SOURCES = [("spot", SHARED / "spot.obj", 0.875), ("spot", SHARED / "spot.obj", 0.96875),
           ("AnimatedMorphSphere", SHARED / SPHERE, 0.875),
           ("Fox", SHARED / "gltf-samples/Fox/glTF-Binary/Fox.glb", 0.875)]


def checked(path: Path) -> dict:
    """``meshprep check --json`` of ``path``: its mesh's verdict."""
    result = CliRunner().invoke(main, ["check", str(path), "--json"])
    (mesh,) = json.loads(result.output)["files"][0]["meshes"]
    return mesh


def row(name: str, source: Path, theta: float, work: Path) -> str:
    out = work / f"{name}-{theta}.glb"
    refine_file(source, out, RefineSettings(theta=theta))
    tag, _ = truth(out)
    exported = work / f"{name}-{theta}.blender.glb"
    in_blender(str(ADDON), str(out), str(exported))
    kept, low = truth(exported)
    report = checked(exported)
    again = work / f"{name}-{theta}.again.glb"
    CliRunner().invoke(main, ["refine", str(exported), str(again), "--theta", str(theta)])
    final = checked(again)
    false = low < kept["theta"]
    verdict = (f"**false**: {low:.7f} ({report['below']:,} triangles below)" if false
               else f"true ({low:.7f})")
    assert false == (report["status"] == "false"), (report, low)  # check agrees with the reference
    return (f"| {name} at Θ = {theta} (tag {tag['theta']:.7f}) | "
            f"{'kept' if kept == tag else 'changed'}, {verdict} | {final['status']} |")


def main_() -> None:
    print("| meshprep output | after Blender import → export with extras | then `meshprep refine` |")
    print("|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for name, source, theta in SOURCES:
            print(row(name, source, theta, Path(folder)), flush=True)


if __name__ == "__main__":
    main_()
