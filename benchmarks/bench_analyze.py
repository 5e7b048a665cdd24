"""Analyzer throughput against the floor of merely gathering each face's vertex normals.

Generates a smooth mesh of at least 4 million faces (a geodesic sphere with noisy radius,
normals computed) and times, as medians over repeated runs in one process:

- floor: ``normals[faces]``, numpy's gather of the three vertex normals of every face
  (the cheaper of the two obvious gathers; the three-column gather is shown too);
- ``face_cos_phi``: per-face cos φ and worst edge;
- ``summarize``: the whole report (cos φ, percentiles, six thresholds, histogram).

Run:  python benchmarks/bench_analyze.py [--subdivisions 9] [--repeat 7]
"""

from __future__ import annotations

import argparse

import numpy as np
import trimesh
from timing import median_seconds

from meshprep.analysis import face_cos_phi, summarize
from meshprep.mesh import Mesh
from meshprep.normals import computed_normals


def smooth_mesh(subdivisions: int) -> Mesh:
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    rng = np.random.default_rng(1)
    positions = np.asarray(sphere.vertices) * (1 + 0.002 * rng.standard_normal((len(sphere.vertices), 1)))
    faces = np.asarray(sphere.faces, dtype=np.int64)
    return Mesh(positions=positions, faces=faces, normals=computed_normals(positions, faces))




def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subdivisions", type=int, default=9, help="9 gives 5.2M faces")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    mesh = smooth_mesh(args.subdivisions)
    normals, faces = mesh.normals, mesh.faces
    rows = {
        "floor: normals[faces]": lambda: normals[faces],
        "floor: three column gathers": lambda: (normals[faces[:, 0]], normals[faces[:, 1]],
                                                normals[faces[:, 2]]),
        "face_cos_phi": lambda: face_cos_phi(normals, faces),
        "summarize (6 thresholds)": lambda: summarize(mesh),
    }
    seconds = {name: median_seconds(fn, args.repeat) for name, fn in rows.items()}
    floor = seconds["floor: normals[faces]"]
    print(f"{len(faces):,} faces, {len(normals):,} vertices; median of {args.repeat} runs\n")
    print("| step | seconds | Mfaces/s | × floor |")
    print("|---|---:|---:|---:|")
    for name, value in seconds.items():
        print(f"| {name} | {value:.3f} | {len(faces) / value / 1e6:.1f} | {value / floor:.2f} |")


if __name__ == "__main__":
    main()
