"""What measuring every pose costs: ``--poses keyframes`` against ``rest`` and against plain numpy.

1. For the animated Khronos samples in ``../shared/meshes/gltf-samples`` (a skin, a morph, a
   skinned character), refines the meshes the way ``meshprep refine`` does (poses sampled,
   then :func:`meshprep.pipeline.refine_meshes`) with ``rest`` and ``keyframes`` poses:
   medians over repeated runs in one process, faces out and the time ratio; and the cost of
   measuring every pose (:func:`meshprep.poses.pose_minima`) in ns per (face × pose).
2. A synthetic character of a production character's shape (``scenes.character``: 59
   primitives, 18 joints, one animation of 1,309 keyframes, 62,304 faces): ``inspect`` and
   ``refine --theta 0.9`` as commands (wall time and peak resident memory of each process),
   meshprep's pose evaluation against a plain batched-numpy reference written here (the
   same joint matrices, skinning and cos φ in a few array expressions, interleaved,
   medians), and ns per (face × pose) as keyframes and primitives grow (linear growth: a
   flat column).
3. Many animated nodes rather than a skin (``scenes.animated_nodes``: issue 22's 8,383-face
   file took 47 s to ``inspect``): 100 nodes, each drawing its own 84-face mesh, 300
   keyframes of rotation and non-uniform scale under a squashed root: ``inspect`` and
   ``refine --theta 0.9`` as commands, and ns per (face × pose) as nodes and keyframes grow.

Commands report wall and CPU seconds (user + system: what the process itself cost on a
loaded machine) and peak resident memory.

4. ``--files``: instead, characters from other tools (the Khronos BrainStem, exported by
   three.js, 59 primitives and 1,309 keyframes, is the issue's character): the three
   commands (``refine --theta`` from ``--theta``) and ns per (face × pose).

Run:  python benchmarks/bench_poses.py [--repeat 5] [--quick] [--files F.glb ... [--theta 0.875]]
"""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scenes
from timing import median_seconds

from meshprep import io, poses
from meshprep.pipeline import refine_meshes

SAMPLES = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "gltf-samples"
CASES = (("RiggedSimple/glTF-Binary/RiggedSimple.glb", 0.96875),
         ("AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb", 0.999),
         ("Fox/glTF-Binary/Fox.glb", 0.875))
MEASURED = ("RiggedSimple/glTF-Binary/RiggedSimple.glb", "SimpleSkin/glTF/SimpleSkin.gltf",
            "AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb",
            "SimpleInstancing/glTF-Binary/SimpleInstancing.glb")


def refined_faces(scene, theta: float, mode: str) -> int:
    """Faces after refining ``scene`` to ``theta`` over the poses of ``mode``."""
    meshes, _ = refine_meshes(scene.meshes, theta, mesh_poses=poses.scene_poses(scene, mode))
    return sum(m.face_count for m in meshes)


def measure_all(scene) -> None:
    """Every pose of every mesh measured, as ``inspect`` does."""
    poses.scene_summary(scene, "keyframes")


def face_poses(scene) -> int:
    """(face × pose) pairs :func:`measure_all` evaluates."""
    found = poses.scene_poses(scene, "keyframes")
    return sum(m.face_count * len(f) for m, f in zip(scene.meshes, found))


def reference_minimum(path: Path) -> float:
    """The lowest cos φ of ``path`` (a :func:`scenes.character`) over its keyframes, in
    plain batched numpy: its chain's joint matrices at every keyframe (the sampled
    rotations are the keyframes' own), ``Σ w J⁻ᵀ`` as one weights × matrices product,
    cos φ of every face in every pose."""
    import pygltflib
    from scipy.spatial.transform import Rotation

    document = pygltflib.GLTF2().load(str(path))
    blob = document.binary_blob()

    def read(index: int) -> np.ndarray:
        accessor = document.accessors[index]
        view = document.bufferViews[accessor.bufferView]
        dtype = {5126: np.float32, 5125: np.uint32, 5121: np.uint8}[accessor.componentType]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[accessor.type]
        return np.frombuffer(blob, dtype, accessor.count * width, view.byteOffset).reshape(
            accessor.count, width).astype(np.float64)

    joints = document.skins[0].joints
    animation = document.animations[0]
    rotations = [read(animation.samplers[c.sampler].output) for c in animation.channels]
    local = np.array([Rotation.from_quat(r).as_matrix() for r in rotations])  # (J, T, 3, 3)
    world = np.empty_like(local)
    world[0] = local[0]
    for j in range(1, len(joints)):  # a chain: each joint's parent is the one before
        world[j] = world[j - 1] @ local[j]
    normal_matrices = np.linalg.inv(world).transpose(0, 1, 3, 2)  # binds only translate
    low = 1.0
    for primitive in document.meshes[0].primitives:
        normals = read(primitive.attributes.NORMAL)
        faces = read(primitive.indices).astype(np.int64).reshape(-1, 3)
        weights = np.zeros((len(normals), len(joints)))
        np.add.at(weights, (np.arange(len(normals))[:, None],
                            read(primitive.attributes.JOINTS_0).astype(np.int64)),
                  read(primitive.attributes.WEIGHTS_0))
        blended = (weights @ normal_matrices.reshape(len(joints), -1)).reshape(
            len(normals), -1, 3, 3)  # (V, T, 3, 3)
        posed = np.einsum("vtab,vb->vta", blended, normals)
        posed /= np.linalg.norm(posed, axis=2, keepdims=True)
        a, b, c = (posed[faces[:, k]] for k in range(3))
        for x, y in ((a, b), (b, c), (c, a)):
            low = min(low, float(np.einsum("fti,fti->ft", x, y).min()))
    return low


#: Runs the command line and writes its process's own peak resident memory (VmHWM, KiB) to
#: the file named by MESHPREP_BENCH_PEAK: a child's ru_maxrss starts at its parent's size.
_PEAK = """import atexit, os, runpy, sys
def peak():
    with open("/proc/self/status") as status, open(os.environ["MESHPREP_BENCH_PEAK"], "w") as out:
        out.write(next(line.split()[1] for line in status if line.startswith("VmHWM")))
atexit.register(peak)
sys.argv[0] = "meshprep"
runpy.run_module("meshprep_cli", run_name="__main__")
"""


def run_command(*args: str) -> tuple[float, float, float, str]:
    """Wall seconds, CPU seconds and peak resident MiB of ``python -m meshprep_cli ARGS``,
    and its output."""
    with tempfile.NamedTemporaryFile() as peak:
        start = time.perf_counter()
        process = subprocess.Popen([sys.executable, "-c", _PEAK, *args], stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True,
                                   env={**os.environ, "MESHPREP_BENCH_PEAK": peak.name})
        output = process.stdout.read()
        _, status, usage = os.wait4(process.pid, 0)
        if status:
            raise SystemExit(f"meshprep {' '.join(args)} failed:\n{output}")
        return (time.perf_counter() - start, usage.ru_utime + usage.ru_stime,
                int(Path(peak.name).read_text()) / 1024, output)


def commands(path: Path, folder: Path, count: int, theta: str = "0.9") -> None:
    """``inspect --poses rest``, ``inspect`` and ``refine --theta THETA`` of ``path`` (the
    first ``count``), one line each."""
    for args in (["inspect", str(path), "--poses", "rest"], ["inspect", str(path)],
                 ["refine", str(path), str(folder / "out.glb"), "--theta", theta,
                  "--force"])[:count]:
        seconds, cpu, mib, _ = run_command(*args)
        print(f"  meshprep {' '.join(a if '/' not in a else Path(a).name for a in args):<44} "
              f"{seconds:>7.2f} s wall {cpu:>7.2f} s CPU {mib:>7.0f} MiB peak")


def samples(repeat: int) -> None:
    print(f"{'file':<22} {'Θ':>8} {'faces in':>9} {'rest out':>9} {'keyf. out':>9} "
          f"{'poses':>6} {'rest s':>8} {'keyf. s':>8} {'ratio':>6}")
    for name, theta in CASES:
        scene = io.load(SAMPLES / name)
        faces, seconds, count = {}, {}, 0
        for mode in poses.POSE_MODES:
            faces[mode] = refined_faces(scene, theta, mode)
            seconds[mode] = median_seconds(
                functools.partial(refined_faces, scene, theta, mode), repeat)
            count = max(count, max(len(p) for p in poses.scene_poses(scene, mode)) + 1)
        print(f"{Path(name).stem:<22} {theta:>8} {sum(m.face_count for m in scene.meshes):>9,} "
              f"{faces['rest']:>9,} {faces['keyframes']:>9,} {count:>6} {seconds['rest']:>8.4f} "
              f"{seconds['keyframes']:>8.4f} {seconds['keyframes'] / seconds['rest']:>6.1f}")
    print(f"\n{'file':<22} {'faces × poses':>14} {'measure s':>10} {'ns/(face×pose)':>15}")
    for name in MEASURED:
        scene = io.load(SAMPLES / name)
        pairs = face_poses(scene)
        seconds = median_seconds(functools.partial(measure_all, scene), repeat)
        print(f"{Path(name).stem:<22} {pairs:>14,} {seconds:>10.4f} {1e9 * seconds / pairs:>15.1f}")


def character(repeat: int, quick: bool) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = scenes.character(Path(folder) / "character.glb")
        scene = io.load(path)
        print(f"\nsynthetic character: {len(scene.meshes)} primitives, "
              f"{sum(m.face_count for m in scene.meshes):,} faces, 18 joints, 1,309 keyframes")
        commands(path, Path(folder), 2 if quick else 3)
        ours, theirs = [], []
        for _ in range(repeat):  # interleaved: the same load on both
            start = time.perf_counter()
            measure_all(scene)
            ours.append(time.perf_counter() - start)
            start = time.perf_counter()
            reference = reference_minimum(path)
            theirs.append(time.perf_counter() - start)
        ours_s, theirs_s = float(np.median(ours)), float(np.median(theirs))
        worst = poses.scene_summary(scene)[1]["worst"]["cos_phi"]
        print(f"  every pose measured: meshprep {ours_s:.3f} s, numpy reference {theirs_s:.3f} s, "
              f"ratio {ours_s / theirs_s:.2f} (min cos φ {worst:.9f} vs {reference:.9f})")
        growth("primitives", lambda primitives, keyframes: scenes.character(
            Path(folder) / "grown.glb", primitives=primitives, keyframes=keyframes),
            ((15, 1309), (30, 1309), (59, 1309), (59, 327), (59, 654)), max(1, repeat // 2))


def characters(paths: list[str], theta: str, repeat: int) -> None:
    """Characters written by other tools (e.g. the Khronos BrainStem as three.js exports
    it): the three commands, and every pose measured in ns per (face × pose)."""
    for path in map(Path, paths):
        scene = io.load(path)
        pairs = face_poses(scene)
        print(f"\n{path.name}: {len(scene.meshes)} meshes, "
              f"{sum(m.face_count for m in scene.meshes):,} faces, {pairs:,} (face × pose) pairs")
        with tempfile.TemporaryDirectory() as folder:
            commands(path, Path(folder), 3, theta)
        seconds = median_seconds(functools.partial(measure_all, scene), repeat)
        print(f"  every pose measured: {seconds:.3f} s, {1e9 * seconds / pairs:.1f} ns/(face×pose)")


def growth(what: str, make, sizes, repeat: int) -> None:
    """ns per (face × pose) of measuring every pose of ``make(count, keyframes)`` for each
    ``(count, keyframes)`` of ``sizes``: a flat column is growth linear in both."""
    print(f"\n  {what:>10} {'keyframes':>9} {'faces × poses':>14} {'s':>8} {'ns/(face×pose)':>15}")
    for count, keyframes in sizes:
        grown = io.load(make(count, keyframes))
        pairs = face_poses(grown)
        seconds = median_seconds(functools.partial(measure_all, grown), repeat)
        print(f"  {count:>10} {keyframes:>9} {pairs:>14,} {seconds:>8.3f} {1e9 * seconds / pairs:>15.1f}")


def animated_nodes(repeat: int, quick: bool) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = scenes.animated_nodes(Path(folder) / "nodes.glb")
        scene = io.load(path)
        print(f"\nmany animated nodes: {len(scene.meshes)} meshes, "
              f"{sum(m.face_count for m in scene.meshes):,} faces, 300 keyframes, no skin")
        commands(path, Path(folder), 2 if quick else 3)
        growth("nodes", lambda nodes, keyframes: scenes.animated_nodes(
            Path(folder) / "grown.glb", nodes=nodes, keyframes=keyframes),
            ((25, 300), (50, 300), (100, 300), (100, 75), (100, 150)), repeat)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="no refine of the character")
    parser.add_argument("--files", nargs="*", default=[],
                        help="characters from other tools: measure only these")
    parser.add_argument("--theta", default="0.875", help="refine --theta for --files")
    args = parser.parse_args()
    if args.files:
        characters(args.files, args.theta, args.repeat)
        return
    samples(args.repeat)
    character(args.repeat, args.quick)
    animated_nodes(args.repeat, args.quick)


if __name__ == "__main__":
    main()
