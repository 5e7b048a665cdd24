"""Digests of refine outputs, to check that a speed change leaves them byte-identical.

Refines the bunny (if pymeshlab ships it), a scan-like torus and every mesh of
``../shared/meshes`` (glTF samples included) at each Θ, in both ``--triangles`` modes,
and prints one SHA-256 per (input, Θ, mode) over every output array (positions, faces,
normals, attributes, face groups) and the report's face count and cos φ. The shared
meshes are refined through :func:`meshprep.api.refine` (mesh space and every pose that
draws them, as the CLI does); the bunny and the torus through
:func:`meshprep.refine.refine`.

Not a test: the digests depend on the numpy build and the shared meshes. Record them
before a change and compare after it:

    python benchmarks/refine_digests.py > before.txt
    ... change ...
    python benchmarks/refine_digests.py | diff before.txt -
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_refine import bunny, scanned_torus  # noqa: E402

from meshprep import api  # noqa: E402
from meshprep.mesh import Mesh  # noqa: E402
from meshprep.normals import computed_normals  # noqa: E402
from meshprep.refine import refine  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
THETAS = (0.96875, 0.99)
MODES = ("fewest", "well-shaped")


def digest(meshes: list[Mesh], report: dict) -> str:
    """SHA-256 over every array of ``meshes`` and the report's result figures."""
    sha = hashlib.sha256()
    for mesh in meshes:
        arrays = [mesh.positions, mesh.faces, mesh.normals, mesh.face_groups,
                  *(mesh.attributes[key] for key in sorted(mesh.attributes))]
        for array in arrays:
            array = np.ascontiguousarray(array)
            sha.update(f"{array.dtype}{array.shape}".encode())
            sha.update(array.tobytes())
    sha.update(repr((report["faces_out"], report["min_cos_phi_out"])).encode())
    return sha.hexdigest()[:16]


def shared_files() -> list[Path]:
    found = [p for p in sorted(SHARED.glob("*.*")) if p.suffix in (".obj", ".ply", ".glb")]
    found += sorted(SHARED.glob("gltf-samples/*/*/*.gl[bt]*"))
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="input names to run")
    args = parser.parse_args()
    inputs: list[tuple[str, object]] = []
    scan = bunny()
    if scan is not None:
        inputs.append(("bunny", scan))
    inputs.append(("torus-20000", scanned_torus(20_000)))
    inputs += [(path.name, path) for path in shared_files()]
    for name, source in inputs:
        if args.only and name not in args.only:
            continue
        for theta in THETAS:
            for mode in MODES:
                start = time.perf_counter()
                if isinstance(source, Path):
                    scene, report = api.refine(api.load(source), theta, triangles=mode)
                    meshes = list(scene.meshes)
                else:
                    positions, faces = source
                    mesh = Mesh(positions, faces, computed_normals(positions, faces))
                    out, report = refine(mesh, theta, triangles=mode)
                    meshes = [out]
                print(f"{name} {theta!r} {mode} faces={report['faces_out']} "
                      f"{digest(meshes, report)}", flush=True)
                print(f"  {name} {theta} {mode}: {time.perf_counter() - start:.2f} s",
                      file=sys.stderr)


if __name__ == "__main__":
    main()
