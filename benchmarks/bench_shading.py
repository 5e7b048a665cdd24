"""Shader cost of each normalization method: frame time against ``exact``, one run.

The bundled Spot is refined to Θ (default 31/32) and drawn with every method of
:func:`meshprep.measure.variants` (exact, none, poly 1–3, newton, fast_rsqrt) at each
image size, the methods interleaved within every repeat (:func:`meshprep.measure.frame_times`,
medians of medians). Larger images put more weight on the fragment shader, where the
methods differ; the ratio against ``exact`` is the result. On Mesa's llvmpipe the times
are CPU times of a software rasterizer, not GPU times.

Run:  python benchmarks/bench_shading.py [--theta 0.96875] [--size 256 1024] [--frames 30]
      [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from meshprep import io, measure, render

SPOT = Path(__file__).resolve().parents[1] / "examples" / "spot.obj"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--theta", type=float, default=0.96875)
    parser.add_argument("--size", type=int, nargs="+", default=[256, 1024],
                        help="square image sides to time at")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()

    refined, tags, cost = measure.refine_scene(io.load(SPOT).meshes, args.theta)
    methods = measure.variants(tags)
    result = {"renderer": render.context().info["GL_RENDERER"], "theta": args.theta,
              "faces": cost["faces"], "frames": args.frames, "repeats": args.repeats,
              "sizes": []}
    for side in args.size:
        times = measure.frame_times(refined, [v.glsl for v in methods], (side, side),
                                    args.frames, args.repeats)
        result["sizes"].append({"size": side, "frame_ms": {v.label: t for v, t in
                                                          zip(methods, times)},
                                "ratio": {v.label: t / times[0] for v, t in zip(methods, times)}})
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"{result['renderer']}, Spot refined to Θ = {args.theta} ({cost['faces']:,} faces), "
          f"{args.frames} frames × {args.repeats} interleaved repeats")
    print(f"{'size':>6} " + " ".join(f"{v.label:>10}" for v in methods))
    for entry in result["sizes"]:
        print(f"{entry['size']:>6} " + " ".join(f"{entry['frame_ms'][v.label]:>8.3f}ms"
                                                for v in methods))
        print(f"{'':>6} " + " ".join(f"{entry['ratio'][v.label]:>9.3f}x" for v in methods))


if __name__ == "__main__":
    main()
