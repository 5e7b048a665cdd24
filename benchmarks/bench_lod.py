"""A level-of-detail chain against its levels' own ``simplify`` runs, as a ratio in one run.

For one input, Θ and list of budgets: ``meshprep.lod.simplify_chain`` (one ``MSFT_lod``
glTF, or ``.ply`` files) timed against the sum of ``meshprep.simplify.simplify_file`` run
once per budget alone, each writing its file; the two interleaved ``--repeat`` times in one
process (a warm-up of each first), medians quoted. Ratio: chain ÷ sum (a chain that loads
and refines the input once per level costs about 1; one that shares them costs less).
The machine may be shared: the ratio, measured side by side, is what to quote.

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
    chains, alone = [], []
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        for run in range(args.repeat + 1):  # run 0 warms both up
            started = time.perf_counter()
            simplify_chain(args.source, out / f"chain{args.suffix}", settings, budgets, force=True)
            chain = time.perf_counter() - started
            started = time.perf_counter()
            for level, budget in enumerate(budgets):
                simplify_file(args.source, out / f"alone{level}{args.suffix}", settings, budget,
                              force=True)
            levels = time.perf_counter() - started
            if run:
                chains.append(chain)
                alone.append(levels)
            print(f"run {run}: chain {chain:.2f} s, levels alone {levels:.2f} s"
                  f"{' (warm-up)' if not run else ''}", flush=True)
    chain, levels = statistics.median(chains), statistics.median(alone)
    ratios = [c / a for c, a in zip(chains, alone)]
    print(f"{Path(args.source).name}, Θ = {args.theta}, --lod {args.lod}, {args.suffix}: chain "
          f"{chain:.2f} s, the levels alone {levels:.2f} s (medians of {args.repeat}); "
          f"chain ÷ levels = {statistics.median(ratios):.3f} (median of the runs' ratios)")


if __name__ == "__main__":
    main()
