"""A level-of-detail chain against its levels' own ``simplify`` runs, as a ratio in one run.

For one input, Θ and list of budgets: ``meshprep.lod.simplify_chain`` (one ``MSFT_lod``
glTF, or ``.ply`` files) timed against the sum of ``meshprep.simplify.simplify_file`` run
once per budget alone, each writing its file; the two interleaved ``--repeat`` times in one
process (a warm-up of each first), medians quoted, in wall-clock and in CPU time of the
process (less disturbed by other work on a shared machine). Ratio: chain ÷ sum (a chain
that loads and refines the input once per level costs about 1; one that shares them costs
less). The machine may be shared: the ratios, measured side by side, are what to quote.

Run:  python benchmarks/bench_lod.py [IN] [--theta 0.875] [--lod 0.1%,0.5%,2%] [--repeat 3]
      [--suffix .glb]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from meshprep.lod import simplify_chain
from meshprep.pipeline import RefineSettings
from meshprep.simplify import simplify_file

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default=str(ROOT.parent / "shared/meshes/spot.obj"))
    parser.add_argument("--theta", type=float, default=0.875)
    parser.add_argument("--lod", default="0.1%,0.5%,2%")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--suffix", default=".glb")
    args = parser.parse_args()
    settings = RefineSettings(theta=args.theta)
    budgets = args.lod.split(",")
    runs: list[tuple[float, float, float, float]] = []  # chain, alone: wall, CPU
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)

        def chain() -> None:
            simplify_chain(args.source, out / f"chain{args.suffix}", settings, budgets, force=True)

        def alone() -> None:
            for level, budget in enumerate(budgets):
                simplify_file(args.source, out / f"alone{level}{args.suffix}", settings, budget,
                              force=True)

        for run in range(args.repeat + 1):  # run 0 warms both up
            times = [t for work in (chain, alone) for t in _timed(work)]
            if run:
                runs.append(tuple(times))
            print(f"run {run}: chain {times[0]:.2f} s ({times[1]:.2f} s CPU), levels alone "
                  f"{times[2]:.2f} s ({times[3]:.2f} s CPU){' (warm-up)' if not run else ''}",
                  flush=True)
    wall = statistics.median(r[0] / r[2] for r in runs)
    cpu = statistics.median(r[1] / r[3] for r in runs)
    print(f"{Path(args.source).name}, Θ = {args.theta}, --lod {args.lod}, {args.suffix}: "
          f"chain ÷ the levels alone = {wall:.3f} wall-clock, {cpu:.3f} CPU (medians of "
          f"{args.repeat} interleaved runs' ratios)")


def _timed(work) -> tuple[float, float]:
    """Wall-clock and process CPU seconds of ``work()``."""
    wall, cpu = time.perf_counter(), time.process_time()
    work()
    return time.perf_counter() - wall, time.process_time() - cpu


if __name__ == "__main__":
    main()
