"""``meshprep check`` against ``meshprep inspect`` on the same tagged files, as ratios.

Inputs, refined and tagged into a temporary folder by ``meshprep refine``:

- ``spot.glb``: examples/spot.obj at Θ = 0.875 (7k faces);
- ``sphere.glb``: the shared AnimatedMorphSphere at Θ = 0.875 (its tag covers 217 poses);
- ``big.glb``: an icosphere of about ``--faces`` faces (default 1.3M) with unit normals,
  at Θ = 0.875: the worst case of :func:`meshprep.export.reader_cos_phi`, whose faces all
  lie within 2⁻¹⁸ of the least cos φ, so every reader model is measured on every face;
- ``scan.glb``: the same sphere with its vertices moved by noise, normals recomputed (a
  scan: the least cos φ is a few faces'), at Θ = 0.875;
- ``big-meshopt.glb``: that file through ``gltf-transform meshopt`` (8-bit octahedral
  normals): ``check`` on it against ``inspect`` on ``big.glb`` (the issue's target ≤ 1.5).

Rows: each command as a fresh process (``python -m meshprep_cli``), the two interleaved
run by run, medians over ``--repeat``; and the library calls in this process
(:func:`meshprep.check.check_scene` against what ``inspect`` computes:
``analysis.scene_report`` and ``poses.scene_summary``) on a loaded scene. The ratio is
check over inspect (target ≤ 1.0). The machine may be shared: quote the ratios.

Run:  python benchmarks/bench_check.py [--repeat 5] [--faces 1300000]
(needs ``npm ci --prefix tests/js`` for glTF-Transform)
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from meshprep import analysis, io, poses
from meshprep.mesh import Mesh, Scene

check = importlib.import_module("meshprep.check")  # the module, not the API's function

ROOT = Path(__file__).resolve().parents[1]
SPHERE = ROOT.parent / "shared/meshes/gltf-samples/AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb"


def cli(*args: str) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "meshprep_cli", *args], check=False,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def inputs(folder: Path, faces: int) -> dict[str, Path]:
    sphere = trimesh.creation.icosphere(subdivisions=max(1, round(np.log(faces / 20) / np.log(4))))
    big = folder / "big-in.glb"
    io.save(Scene([Mesh(positions=sphere.vertices, faces=sphere.faces,
                        normals=sphere.vertices / np.linalg.norm(sphere.vertices, axis=1)[:, None])]),
            big)
    rng = np.random.default_rng(0)  # a scan's noise: the least cos φ is a few faces'
    noisy = sphere.vertices + 0.02 * np.linalg.norm(sphere.vertices, axis=1).mean() \
        / np.sqrt(len(sphere.faces)) * rng.normal(size=sphere.vertices.shape)
    scan = folder / "scan-in.glb"
    io.save(Scene([Mesh(positions=noisy, faces=sphere.faces,
                        normals=trimesh.Trimesh(noisy, sphere.faces, process=False).vertex_normals)]),
            scan)
    out = {}
    for name, source in (("spot", ROOT / "examples/spot.obj"), ("sphere", SPHERE), ("big", big),
                         ("scan", scan)):
        out[name] = folder / f"{name}.glb"
        subprocess.run([sys.executable, "-m", "meshprep_cli", "refine", str(source),
                        str(out[name]), "--theta", "0.875"], check=True, stdout=subprocess.DEVNULL)
    # the target: check on a meshopt-compressed GLB against inspect on its twin
    out["big-meshopt"] = folder / "big-meshopt.glb"
    subprocess.run([str(ROOT / "tests/js/node_modules/.bin/gltf-transform"), "meshopt",
                    str(out["big"]), str(out["big-meshopt"])], check=True, capture_output=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--faces", type=int, default=1_300_000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        files = inputs(Path(tmp), args.faces)
        print(f"{'file':<8} {'faces':>10} {'inspect s':>10} {'check s':>9} {'ratio':>6}  "
              f"{'lib inspect s':>13} {'lib check s':>11} {'ratio':>6}")
        for name, path in files.items():
            twin = files["big"] if name == "big-meshopt" else path  # inspect the uncompressed twin
            pairs = [(cli("inspect", str(twin)), cli("check", str(path)))
                     for _ in range(args.repeat)]
            scene, twin_scene = io.load(path), io.load(twin)

            def inspect_lib(scene: Scene = twin_scene) -> None:
                analysis.scene_report(scene.meshes, analysis.PAPER_THETAS, 20)
                poses.scene_summary(scene, "keyframes")

            lib = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                inspect_lib()
                t1 = time.perf_counter()
                check.check_scene(scene)
                lib.append((t1 - t0, time.perf_counter() - t1))
            a, b = (statistics.median(x) for x in zip(*pairs))
            c, d = (statistics.median(x) for x in zip(*lib))
            faces = sum(m.face_count for m in scene.meshes)
            print(f"{name:<8} {faces:>10,} {a:>10.3f} {b:>9.3f} {b / a:>6.2f}  "
                  f"{c:>13.3f} {d:>11.3f} {d / c:>6.2f}")


if __name__ == "__main__":
    main()
