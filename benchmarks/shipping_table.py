"""The table of docs/shipping.md: what each shipping step does to a meshprep tag.

spot (examples/spot.obj) is refined to each Θ; every glTF-Transform and gltfpack step of
``tests/test_shipping.py`` runs on the output; ``meshprep check`` reports the tag (kept and
true, kept and false, or lost) and the min cos φ over its reader models; then ``meshprep
refine`` of the step's output at the same Θ and ``meshprep check`` of that, with the
compression extensions the refined output keeps.

Run:  python benchmarks/shipping_table.py [--theta 0.875 --theta 0.96875]
(needs ``npm ci --prefix tests/js``)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_shipping import STEPS, extensions, shipped  # noqa: E402


def meshprep(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "meshprep_cli", *args], capture_output=True,
                          text=True)


def verdict(path: Path) -> str:
    result = meshprep("check", str(path), "--json")
    if not result.stdout:
        return f"error: {result.stderr.strip()}"
    (entry,) = json.loads(result.stdout)["files"][0]["meshes"]
    if entry["status"] == "untagged":
        return "lost"
    return f"kept, {entry['status']}: {entry['measured']:.6g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--theta", type=float, action="append")
    thetas = parser.parse_args().theta or [0.875, 0.96875]
    rows: dict[str, list[str]] = {step: [] for step in STEPS}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for theta in thetas:
            source = work / f"spot-{theta}.glb"
            meshprep("refine", str(ROOT / "examples/spot.obj"), str(source), "--theta", str(theta))
            for step in STEPS:
                out = shipped(step, source, work / f"{step}-{theta}.glb")
                again = work / f"{step}-{theta}.refined.glb"
                refined = meshprep("refine", str(out), str(again), "--theta", str(theta))
                if refined.returncode:
                    rows[step] += [verdict(out), f"refine failed: {refined.stderr.strip()}"]
                    continue
                kept = sorted(extensions(again) & extensions(out)) or ["none"]
                rows[step] += [verdict(out), f"{verdict(again).split(':')[0].split(', ')[-1]}"
                                             f" ({', '.join(kept)})"]
    print("| step | " + " | ".join(f"tag after the step, min cos φ (Θ = {t}) | then refine: "
                                    f"tag, extensions kept" for t in thetas) + " |")
    print("|---" * (2 * len(thetas) + 1) + "|")
    for step, cells in rows.items():
        print(f"| {step} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
