"""Decoding compressed glTF: meshprep's reader against glTF-Transform's ``copy``.

Makes EXT_meshopt_compression (``gltfpack -cc``, ``gltf-transform meshopt``) and
KHR_draco_mesh_compression (``gltf-transform draco``) copies of a mesh, then times,
interleaved, as medians of ``--repeat`` runs: ``gltf-transform copy IN OUT`` (decodes
and writes the plain file) and ``python -c 'meshprep.io.load(IN)'`` (decodes and builds
the meshes), both as whole processes; and, in this process, ``meshprep.io.load`` alone.
The target: meshprep ≤ 2× ``gltf-transform copy``.

Needs ``gltf-transform`` and ``gltfpack`` on PATH (npm: @gltf-transform/cli, gltfpack).

Run:  python benchmarks/bench_decode.py [--mesh PATH] [--repeat 5]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from meshprep import io
from meshprep.pipeline import RefineSettings, refine_file

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def seconds(command: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=SHARED / "spot.obj")
    parser.add_argument("--theta", type=float, default=0.99, help="refined first, for size")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    for tool in ("gltf-transform", "gltfpack"):
        if shutil.which(tool) is None:
            sys.exit(f"{tool} is not on PATH (npm install @gltf-transform/cli gltfpack)")
    with tempfile.TemporaryDirectory(prefix="meshprep-bench-") as folder:
        plain = Path(folder) / "plain.glb"
        report = refine_file(args.mesh, plain, RefineSettings(theta=args.theta, poses="rest",
                                                                max_faces=10**7))
        files = {"gltfpack -cc": Path(folder) / "gltfpack.glb",
                 "gltf-transform meshopt": Path(folder) / "meshopt.glb",
                 "gltf-transform draco": Path(folder) / "draco.glb"}
        subprocess.run(["gltfpack", "-i", plain, "-o", files["gltfpack -cc"], "-cc"], check=True,
                       capture_output=True)
        subprocess.run(["gltf-transform", "meshopt", plain, files["gltf-transform meshopt"]],
                       check=True, capture_output=True)
        subprocess.run(["gltf-transform", "draco", plain, files["gltf-transform draco"]],
                       check=True, capture_output=True)
        print(f"{args.mesh.name} refined to {report['faces_out']:,} faces; medians of "
              f"{args.repeat} interleaved runs (seconds)")
        print("| file | bytes | gltf-transform copy | meshprep load (process) | ratio | "
              "io.load in process |")
        print("|---|---:|---:|---:|---:|---:|")
        for label, path in files.items():
            copy, load, inner = [], [], []
            for _ in range(args.repeat):
                copy.append(seconds(["gltf-transform", "copy", path, Path(folder) / "out.glb"]))
                load.append(seconds([sys.executable, "-c",
                                     f"from meshprep import io; io.load({str(path)!r})"]))
                start = time.perf_counter()
                io.load(path)
                inner.append(time.perf_counter() - start)
            med = [sorted(v)[len(v) // 2] for v in (copy, load, inner)]
            print(f"| {label} | {path.stat().st_size:,} | {med[0]:.3f} | {med[1]:.3f} | "
                  f"{med[1] / med[0]:.2f} | {med[2]:.4f} |", flush=True)


if __name__ == "__main__":
    main()
