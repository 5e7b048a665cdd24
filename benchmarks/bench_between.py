"""How much lower cos φ gets between keyframes than at them.

A player interpolates every channel (LINEAR, STEP, CUBICSPLINE; slerp for rotations) and
draws every time in between; ``--poses keyframes`` measures the keyframe times only. For
the animated Khronos samples in ``../shared/meshes/gltf-samples`` and the synthetic
character of ``bench_poses.py``, prints per file the lowest cos φ over all meshes at the
keyframes and with ``--between`` evenly spaced times inside every interval too, and the
difference (the keyframes' lowest minus the dense lowest: 0 where sampling between adds
nothing lower).

Run:  python benchmarks/bench_between.py [--between 16]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import scenes

from meshprep import io, poses

SAMPLES = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "gltf-samples"
FILES = ("RiggedSimple/glTF-Binary/RiggedSimple.glb", "SimpleSkin/glTF/SimpleSkin.gltf",
         "AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb", "Fox/glTF-Binary/Fox.glb")


def lowest(scene, between: int) -> tuple[float, int, dict]:
    """The lowest cos φ of ``scene`` over its keyframes (and ``between`` times inside each
    interval), the poses measured, and where it is reached."""
    found = poses.scene_poses(scene, "keyframes", between)
    worst = [poses.worst_pose(mesh, f) | {"mesh": mesh.name}
             for mesh, f in zip(scene.meshes, found) if mesh.face_count]
    pick = min(worst, key=lambda w: w["cos_phi"])
    return pick["cos_phi"], sum(len(f) for f in {id(f): f for f in found}.values()), pick


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--between", type=int, default=16)
    args = parser.parse_args()
    print(f"{'file':<22} {'keyframes':>10} {'poses':>6} {'dense':>10} {'poses':>7} "
          f"{'lower by':>10}  where (dense)")
    with tempfile.TemporaryDirectory() as folder:
        paths = [SAMPLES / name for name in FILES]
        paths.append(scenes.character(Path(folder) / "character.glb"))
        for path in paths:
            scene = io.load(path)
            at_keys, count, _ = lowest(scene, 0)
            dense, dense_count, where = lowest(scene, args.between)
            time = where["time"]
            print(f"{path.stem:<22} {at_keys:>10.6f} {count:>6} {dense:>10.6f} {dense_count:>7} "
                  f"{at_keys - dense:>10.2e}  {poses.format_pose(where)}"
                  + ("" if time is None else f" (keyframe interval {np.floor(time * 30):.0f})"
                     if path.stem == "character" else ""))


if __name__ == "__main__":
    main()
