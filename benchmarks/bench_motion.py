"""What covering the motion between keyframes costs (``--poses animation``).

Per file: the lowest cos φ at the keyframes and their CPU time; the proven lower bound
between them (``inspect --poses animation``: :func:`meshprep.motion.between_bounds`), its
samples and CPU time; and, per Θ, ``refine`` (:func:`meshprep.pipeline.prepare`, in
memory, loading not counted) with ``--poses keyframes`` and ``--poses animation``: faces out and CPU time of
each, and their ratio. Files: RiggedSimple and AnimatedMorphSphere from
``../shared/meshes/gltf-samples``, the swinging morph of ``tests/test_poses.py`` (parallel
at its keyframes, lower between them), the nodes scene and a 15-primitive character of
``scenes.py``; ``--full`` adds the 59-primitive, 1,309-keyframe character; ``--files``
adds files from other tools (the Khronos BrainStem and three.js's RobotExpressive, not in
this repository: see docs/poses.md for where to get them).

Run:  python benchmarks/bench_motion.py [--theta 0.875 --theta 0.9] [--full] [--files F.glb ...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import scenes

from meshprep import io, motion, pipeline, poses

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT.parent / "shared" / "meshes" / "gltf-samples"


def cpu(call, *args):
    """``call(*args)`` and the CPU seconds it took."""
    started = time.process_time()
    result = call(*args)
    return result, time.process_time() - started


def files(folder: Path, full: bool) -> dict[str, Path]:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_poses import swinging_morph_file  # (a test fixture, built the same way)

    out = {"RiggedSimple": SAMPLES / "RiggedSimple/glTF-Binary/RiggedSimple.glb",
           "AnimatedMorphSphere": SAMPLES / "AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb",
           "swinging morph": swinging_morph_file(folder / "swing.glb"),
           "nodes scene": scenes.animated_nodes(folder / "nodes.glb"),
           "character, 15 primitives, 100 keyframes":
               scenes.character(folder / "small.glb", primitives=15, keyframes=100)}
    if full:
        out["character, 59 primitives, 1,309 keyframes"] = scenes.character(folder / "full.glb")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--theta", type=float, action="append")
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--files", nargs="*", default=[], type=Path,
                        help="animated glTF files written by other tools, added to the table")
    args = parser.parse_args()
    thetas = args.theta or [0.875, 0.9]
    print("| file | keyframes: lowest (CPU s) | proven between: cos φ ≥ (samples, CPU s) | "
          + " | ".join(f"Θ = {t}: faces keyframes → animation, CPU s (ratio)" for t in thetas) + " |")
    print("|---|---|---|" + "---|" * len(thetas))
    with tempfile.TemporaryDirectory() as folder:
        chosen = files(Path(folder), args.full) | {path.name: path for path in args.files}
        for name, path in chosen.items():
            scene = io.load(path)
            (_, summary, _), keyframes = cpu(poses.scene_summary, scene, "keyframes")
            bounds, between = cpu(motion.between_bounds, scene)
            bound = min((b for b in bounds if b), key=lambda b: b["cos_phi"])
            cells = []
            for theta in thetas:
                runs = {}
                for mode in ("keyframes", "animation"):
                    settings = pipeline.RefineSettings(theta=theta, poses=mode)
                    (_, report), seconds = cpu(pipeline.prepare, io.load(path), settings)
                    runs[mode] = report["faces_out"], seconds
                (faces_k, seconds_k), (faces_a, seconds_a) = runs["keyframes"], runs["animation"]
                cells.append(f"{faces_k:,} → {faces_a:,}, {seconds_k:.2f} → {seconds_a:.2f} "
                             f"({seconds_a / seconds_k:.1f}×)")
            print(f"| {name} | {summary['worst']['cos_phi']:.6f} ({keyframes:.2f}) | "
                  f"{bound['cos_phi']:.6f} ({bound['samples']:,}, {between:.2f}) | "
                  + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
