"""Scenes of many nodes, instances, meshes and keyframes: time and memory of ``inspect`` and ``refine``.

For each kind (``scenes.scene``: one triangle drawn by N nodes each with its own
non-uniform scale, by one node with N EXT_mesh_gpu_instancing instances, as N meshes
sharing its accessors, or with an animation of N keyframes) and N = 10, 100, … up to
``--max``, runs ``meshprep inspect`` and ``meshprep refine --theta 0.96875`` as commands
(CPU seconds, wall seconds and peak resident MiB of each process, by ``/usr/bin/time``) and, in this process,
the pose evaluation alone (:func:`meshprep.poses.scene_summary` after loading). Growth is
linear where the CPU µs-per-item columns stay flat.

A command past ``--timeout`` is killed ("timeout") and not run at larger N of its kind;
a row whose peak memory would pass ``--memory`` MiB, growing from the first row's as it
grew to the row before, is skipped ("skip"), so that the benchmark never takes a shared
machine's memory.

Run:  python benchmarks/bench_scene_scale.py [--max 1000000] [--timeout 300] [--memory 3000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import scenes

from meshprep import io, poses

KINDS = ("nodes", "instances", "meshes", "keyframes")


def run_command(args: list[str], timeout: float) -> tuple[float | None, float, float]:
    """Wall seconds (None past ``timeout``: killed), CPU seconds and peak resident MiB of
    ``meshprep ARGS``, as ``/usr/bin/time`` reports them (a child forked from this
    process would report this process's resident memory as its own peak: Linux keeps
    the larger across fork and exec)."""
    with tempfile.NamedTemporaryFile("r") as report:
        done = subprocess.run(["/usr/bin/time", "-o", report.name, "-f", "%e %U %S %M",
                               "timeout", "-s", "KILL", str(timeout), sys.executable, "-m",
                               "meshprep_cli", *args],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall, user, system, kib = report.read().split()[-4:]
    if done.returncode not in (0, 137, -9):
        raise SystemExit(f"meshprep {' '.join(args)} failed (status {done.returncode})")
    return (None if done.returncode else float(wall)), float(user) + float(system), \
        int(kib) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max", type=int, default=1_000_000)
    parser.add_argument("--timeout", type=float, default=300.0)
    parser.add_argument("--memory", type=float, default=3000.0,
                        help="MiB a command may be expected to peak at")
    parser.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    args = parser.parse_args()
    counts = [10 ** k for k in range(1, 7) if 10 ** k <= args.max]
    print(f"{'kind':<10} {'N':>9} | {'inspect CPU s':>13} {'µs/N':>7} {'wall s':>7} {'MiB':>5} | "
          f"{'refine CPU s':>12} {'µs/N':>7} {'wall s':>7} {'MiB':>5} | {'load s':>7} "
          f"{'poses s':>8} {'µs/N':>6}")
    with tempfile.TemporaryDirectory() as folder:
        for kind in args.kinds:
            stopped: set[str] = set()
            peak: dict[str, tuple[int, float]] = {}  # command -> (N, MiB) of the row before
            base: dict[str, float] = {}  # command -> MiB of the first row (its start-up)
            for count in counts:
                path = scenes.scene(Path(folder) / f"{kind}.glb", **{kind: count})
                cells = []
                for name, command in (
                        ("inspect", ["inspect", str(path)]),
                        ("refine", ["refine", str(path), str(Path(folder) / "out.glb"),
                                    "--theta", "0.96875", "--force"])):
                    before = peak.get(name)
                    expected = before and base[name] + (before[1] - base[name]) * count / before[0]
                    if name in stopped or (expected and expected > args.memory):
                        cells.append(f"{'timeout' if name in stopped else 'skip':>13} "
                                     f"{'':>7} {'':>7} {'':>5}")
                        stopped.add(name)
                        continue
                    seconds, cpu, mib = run_command(command, args.timeout)
                    peak[name] = count, mib
                    base.setdefault(name, mib)
                    if seconds is None:
                        stopped.add(name)
                        cells.append(f"{f'> {args.timeout:.0f} s':>13} {'':>7} {'timeout':>7} "
                                     f"{'':>5}")
                        continue
                    cells.append(f"{cpu:>13.2f} {1e6 * cpu / count:>7.0f} {seconds:>7.2f} "
                                 f"{mib:>5.0f}")
                if len(stopped) == 2 and "inspect" in stopped:
                    evaluated = f"{'':>7} {'':>8} {'':>6}"
                else:
                    start = time.perf_counter()
                    scene = io.load(path)
                    loaded = time.perf_counter()
                    poses.scene_summary(scene)
                    done = time.perf_counter()
                    evaluated = (f"{loaded - start:>7.2f} {done - loaded:>8.3f} "
                                 f"{1e6 * (done - loaded) / count:>6.1f}")
                print(f"{kind:<10} {count:>9,} | {cells[0]} | {cells[1]} | {evaluated}",
                      flush=True)


if __name__ == "__main__":
    main()
