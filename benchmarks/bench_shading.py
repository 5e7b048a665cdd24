"""The cost of one normalization, isolated: ns per normalization and the ratio to normalize().

A fragment shader normalizes K chained vectors per pixel of a full-image quad
(:mod:`meshprep.shader_cost`) with each method: exact (``normalize()``), none (the
baseline), the emitted fastNormalize of degree 0–3, one Newton step and the fast inverse
square root. The cost of one normalization is (frame time − none's frame time) / (K ×
pixels), per interleaved round; the table gives the median over rounds with the lowest and
highest, the ratio to exact, and the SPIR-V instruction counts (glslang, ``spirv-opt -O``).

Rasterizers: ``egl``, the process's EGL context (Mesa's llvmpipe without a GPU), and
``webgl``, headless Chromium's WebGL2 on SwiftShader (Debian ``chromium`` driven by
Playwright). Times are CPU times of software rasterizers unless the renderer is a GPU.

Run:  python benchmarks/bench_shading.py [--rasterizer egl webgl] [--count 256] [--size 256]
      [--frames 10] [--repeats 7] [--json]
      python benchmarks/bench_shading.py --gpu     # on a machine with a GPU: EGL only,
                                                   # 2048² and K = 512, ratios to exact
"""

from __future__ import annotations

import argparse
import json
import sys

from meshprep_cli.compare_cmd import format_cost

from meshprep import shader_cost

#: --gpu's settings: a frame large enough that a GPU's fixed costs are small beside it.
GPU_SETTINGS = {"rasterizer": ["egl"], "size": 2048, "count": 512, "frames": 20, "repeats": 9}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rasterizer", nargs="+", choices=list(shader_cost.RASTERIZERS),
                        default=["egl", "webgl"])
    parser.add_argument("--count", type=int, default=shader_cost.DEFAULT_COUNT,
                        help="normalizations per pixel, K")
    parser.add_argument("--size", type=int, default=256, help="square image side, pixels")
    parser.add_argument("--frames", type=int, default=10, help="frames per timing run (median)")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved rounds")
    parser.add_argument("--gpu", action="store_true",
                        help=f"time on the EGL device present with {GPU_SETTINGS}")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()
    if args.gpu:
        parser.set_defaults(**GPU_SETTINGS)
        args = parser.parse_args()

    cost = shader_cost.measure_cost(args.rasterizer, args.count, (args.size, args.size),
                                    args.frames, args.repeats)
    if args.gpu and "llvmpipe" in cost["timings"]["egl"]["renderer"]:
        print("warning: --gpu found no GPU, the EGL renderer is llvmpipe", file=sys.stderr)
    print(json.dumps(cost, indent=2) if args.json else format_cost(cost))


if __name__ == "__main__":
    main()
