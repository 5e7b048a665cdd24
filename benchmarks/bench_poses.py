"""What measuring every pose costs the refiner: ``--poses keyframes`` against ``rest``.

For the animated Khronos samples in ``../shared/meshes/gltf-samples`` (a skin, a morph, a
skinned character), refines the meshes the way ``meshprep refine`` does (poses sampled,
then :func:`meshprep.pipeline.refine_meshes`) with ``rest`` and ``keyframes`` poses, and
prints medians over repeated runs in one process, faces out and the time ratio.

Run:  python benchmarks/bench_poses.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

from timing import median_seconds

from meshprep import io, poses
from meshprep.pipeline import refine_meshes

SAMPLES = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "gltf-samples"
CASES = (("RiggedSimple/glTF-Binary/RiggedSimple.glb", 0.96875),
         ("AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb", 0.999),
         ("Fox/glTF-Binary/Fox.glb", 0.875))


def refined_faces(scene, theta: float, mode: str) -> int:
    """Faces after refining ``scene`` to ``theta`` over the poses of ``mode``."""
    meshes, _ = refine_meshes(scene.meshes, theta, mesh_poses=poses.scene_poses(scene, mode))
    return sum(m.face_count for m in meshes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"{'file':<22} {'Θ':>8} {'faces in':>9} {'rest out':>9} {'keyf. out':>9} "
          f"{'poses':>6} {'rest s':>8} {'keyf. s':>8} {'ratio':>6}")
    for name, theta in CASES:
        scene = io.load(SAMPLES / name)
        faces, seconds, count = {}, {}, 0
        for mode in poses.POSE_MODES:
            faces[mode] = refined_faces(scene, theta, mode)
            seconds[mode] = median_seconds(
                functools.partial(refined_faces, scene, theta, mode), args.repeat)
            count = max(count, max(len(p) for p in poses.scene_poses(scene, mode)) + 1)
        print(f"{Path(name).stem:<22} {theta:>8} {sum(m.face_count for m in scene.meshes):>9,} "
              f"{faces['rest']:>9,} {faces['keyframes']:>9,} {count:>6} {seconds['rest']:>8.4f} "
              f"{seconds['keyframes']:>8.4f} {seconds['keyframes'] / seconds['rest']:>6.1f}")


if __name__ == "__main__":
    main()
