"""The cost in faces of each stored normal encoding: refinement to Θ on the normals as
a reader of the output sees them (:mod:`meshprep.quantize`).

For each mesh and Θ (7/8 and 31/32), ``meshprep refine`` to a ``.glb`` with float32
normals (the baseline), per-component normalized integers (``--compress none
--normal-bits 8|10|12|16``) and meshopt's octahedral filter (``--compress meshopt
--normal-bits 8|10|12|16``); prints the faces out, their ratio to float32's, and the
smallest cos φ of the stored normals (decoded, scaled to unit length) against the tag.

Meshes: ``spot`` (../shared/meshes/spot.obj), the bunny scan shipped with pymeshlab (as
bench_refine.py), and Khronos' Suzanne (../shared/meshes/gltf-samples).

Run:  python benchmarks/bench_normal_encodings.py [--out docs/normal-encodings.md]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import pymeshlab

from meshprep import io
from meshprep.analysis import face_cos_phi
from meshprep.io import gltf
from meshprep.normals import unit_length
from meshprep.pipeline import RefineSettings, refine_file

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
MESHES = {"spot": SHARED / "spot.obj",
          "bunny": Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "bunny.obj",
          "Suzanne": SHARED / "gltf-samples" / "Suzanne" / "glTF" / "Suzanne.gltf"}
THETAS = {"7/8": 0.875, "31/32": 0.96875}
ENCODINGS = [("float32", "none", 32)] + [(f"snorm{b}", "none", b) for b in (8, 10, 12, 16)] + \
            [(f"oct{b}", "meshopt", b) for b in (8, 10, 12, 16)]


def stored_min_cos_phi(path: Path) -> float:
    """min cos φ over every primitive of ``path``, normals as stored, unit length."""
    scene = io.load(path)
    document, buffers = scene.document["gltf"], scene.document["buffers"]
    low = 1.0
    for mesh in document.meshes:
        for primitive in mesh.primitives:
            normals = gltf.read_accessor(path, document, buffers, primitive.attributes.NORMAL)
            faces = gltf.read_accessor(path, document, buffers, primitive.indices).reshape(-1, 3)
            low = min(low, float(face_cos_phi(unit_length(normals), faces)[0].min()))
    return low


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="also write the table (Markdown) here")
    args = parser.parse_args()
    rows = ["| mesh | Θ | encoding | faces in | faces out | × float32 | stored min cos φ | tag Θ |",
            "|---|---|---|---:|---:|---:|---:|---:|"]
    with tempfile.TemporaryDirectory(prefix="meshprep-bench-") as folder:
        for name, source in MESHES.items():
            for label, theta in THETAS.items():
                base = None
                for encoding, compress, bits in ENCODINGS:
                    out = Path(folder) / f"{name}-{theta}-{encoding}.glb"
                    report = refine_file(source, out, RefineSettings(
                        theta=theta, compress=compress, normal_bits=bits, poses="rest"), force=True)
                    base = base or report["faces_out"]
                    rows.append(f"| {name} | {label} | {encoding} | {report['faces_in']:,} | "
                                f"{report['faces_out']:,} | {report['faces_out'] / base:.3f} | "
                                f"{stored_min_cos_phi(out):.6f} | {report['theta_achieved']:.6f} |")
                    print(rows[-1], flush=True)
    if args.out:
        args.out.write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
