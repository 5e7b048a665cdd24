"""Scenes of many nodes, instances, meshes and keyframes: time and memory of ``inspect`` and ``refine``.

For each kind (``scenes.scene``: one triangle drawn by N nodes each with its own
non-uniform scale, by one node with N EXT_mesh_gpu_instancing instances, as N meshes
sharing its accessors, or with an animation of N keyframes) and N from 10 up to
``--max``, runs ``meshprep inspect`` and ``meshprep refine --theta 0.96875`` as commands
(wall seconds and peak resident MiB of each process, ``timeout`` past ``--timeout``)
and, in this process, the pose evaluation alone (:func:`meshprep.poses.scene_summary`
after loading). Growth is linear where the µs-per-item columns stay flat.

Run:  python benchmarks/bench_scene_scale.py [--max 100000] [--timeout 300]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import scenes

from meshprep import io, poses

KINDS = ("nodes", "instances", "meshes", "keyframes")


def run_command(args: list[str], timeout: float) -> tuple[float | None, float]:
    """Wall seconds (None past ``timeout``: killed) and peak resident MiB of ``meshprep ARGS``."""
    start = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-m", "meshprep_cli", *args],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while True:
        pid, status, usage = os.wait4(process.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() - start > timeout:
            process.kill()
            _, status, usage = os.wait4(process.pid, 0)
            return None, usage.ru_maxrss / 1024
        time.sleep(0.05)
    if status:
        raise SystemExit(f"meshprep {' '.join(args)} failed (status {status})")
    return time.perf_counter() - start, usage.ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max", type=int, default=100_000)
    parser.add_argument("--timeout", type=float, default=300.0)
    args = parser.parse_args()
    counts = [10 ** k for k in range(1, 7) if 10 ** k <= args.max]
    print(f"{'kind':<10} {'N':>9} {'inspect s':>10} {'MiB':>6} {'refine s':>9} {'MiB':>6} "
          f"{'load s':>7} {'poses s':>8} {'poses µs/N':>11}")
    with tempfile.TemporaryDirectory() as folder:
        for kind in KINDS:
            for count in counts:
                path = scenes.scene(Path(folder) / f"{kind}.glb", **{kind: count})
                cells = []
                for command in (["inspect", str(path)],
                                ["refine", str(path), str(Path(folder) / "out.glb"), "--theta",
                                 "0.96875", "--force"]):
                    seconds, mib = run_command(command, args.timeout)
                    cells.append("timeout" if seconds is None else f"{seconds:.2f}")
                    cells.append(f"{mib:.0f}")
                start = time.perf_counter()
                scene = io.load(path)
                loaded = time.perf_counter()
                poses.scene_summary(scene)
                done = time.perf_counter()
                print(f"{kind:<10} {count:>9,} {cells[0]:>10} {cells[1]:>6} {cells[2]:>9} "
                      f"{cells[3]:>6} {loaded - start:>7.2f} {done - loaded:>8.3f} "
                      f"{1e6 * (done - loaded) / count:>11.1f}", flush=True)


if __name__ == "__main__":
    main()
