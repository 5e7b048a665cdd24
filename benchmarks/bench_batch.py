"""Batch scaling: 1 worker against 2, and the per-file overhead beyond a single refine.

Copies real meshes into a folder of at least 40 files, refines it with ``run_batch`` on
1 and then 2 local workers (alternating, median of ``--repeat`` runs each), and compares
the per-file time with ``refine_file`` run directly in this process on the same files.

Run:  python benchmarks/bench_batch.py [--files 40] [--repeat 3] [--theta 0.96875]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from meshprep.batch import run_batch
from meshprep.pipeline import RefineSettings, refine_file

SHARED = Path(__file__).resolve().parents[2] / "shared" / "meshes"
SOURCES = ["spot.obj", "duck.glb", "spot.ply", "block-coin.glb", "fish_low_resolution.obj"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--theta", type=float, default=0.96875)
    args = parser.parse_args()
    settings = RefineSettings(theta=args.theta)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "in"
        folder.mkdir()
        for i in range(args.files):
            name = SOURCES[i % len(SOURCES)]
            shutil.copy(SHARED / name, folder / f"{i:03d}-{name}")
        files = sorted(folder.iterdir())
        direct = []
        for file in files:
            start = time.perf_counter()
            refine_file(file, Path(tmp) / f"direct{file.suffix}", settings, force=True)
            direct.append(time.perf_counter() - start)
        walls: dict[int, list[float]] = {1: [], 2: []}
        for run in range(args.repeat):
            for workers in (1, 2):
                out = Path(tmp) / f"out-{workers}-{run}"
                start = time.perf_counter()
                manifest = run_batch([str(folder)], out, settings, workers=workers)
                walls[workers].append(time.perf_counter() - start)
                assert manifest["summary"]["failed"] == 0
        one, two = statistics.median(walls[1]), statistics.median(walls[2])
        per_file_direct = sum(direct) / len(files)
        per_file_batch = one / len(files)
        print(f"{len(files)} files, Θ = {args.theta}; medians of {args.repeat} runs\n")
        print("| run | wall s | per file ms |")
        print("|---|---:|---:|")
        print(f"| refine_file in-process, one by one | {sum(direct):.2f} | {1e3 * per_file_direct:.1f} |")
        print(f"| batch, 1 worker | {one:.2f} | {1e3 * per_file_batch:.1f} |")
        print(f"| batch, 2 workers | {two:.2f} | {1e3 * two / len(files):.1f} |")
        print(f"\n2 workers / 1 worker: {two / one:.2f}×; batch overhead per file (1 worker): "
              f"{1e3 * (per_file_batch - per_file_direct):.1f} ms")


if __name__ == "__main__":
    main()
