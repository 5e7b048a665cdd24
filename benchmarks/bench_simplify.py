"""Θ-aware simplification against pymeshlab's quadric edge collapse, side by side.

Inputs (normals from :func:`meshprep.normals.computed_normals`, angle-weighted): the bunny
scan shipped with pymeshlab (:func:`bench_refine.bunny`), ``bunny-loop`` (that scan
Loop-subdivided once, 225 k faces: smoother and finer than Θ needs), ``spot`` (``../shared/meshes``,
its own normals), a scan-like torus (:func:`bench_refine.scanned_torus`), and any mesh
file named by its path (smooth computed normals where it has none, as the bunny's; a glTF
character keeps its own normals, its primitives joined in mesh space, and is measured
in that pose only: pymeshlab's output has no skin to pose).

For each Θ and E (a share of the bounding-box diagonal), three routes:

- ``meshprep``: :func:`meshprep.refine.refine` to Θ (only where the input fails it), then
  :func:`meshprep.simplify.simplify` within E;
- ``pymeshlab``: ``meshing_decimation_quadric_edge_collapse`` to meshprep's face count
  (normals recomputed from the result, as pymeshlab does): its share of triangles failing Θ;
- ``pml+refine``: the fewest faces pymeshlab reaches within the same E (a bisection over
  its target, each result measured), then refined to Θ (flat: the surface, so the
  distance, is unchanged); its *failing Θ* also gives the share of pymeshlab's own output
  that fails Θ (where that is ≤ 1 %, the geometric budget binds: the issue's 1.1× rows).

Every route's Hausdorff distance to the input is measured the same way
(:func:`meshprep.simplify.hausdorff`, both sides). Time: median over ``--repeat`` runs of the
route (meshprep: refine + simplify; pymeshlab: one decimation at meshprep's face count);
peak memory: meshprep's numpy peak (``tracemalloc``), one run.

``--certify``: instead, per input, Θ and E, how far the simplifier's summed bound (its
``distance_bound``) lies above the distance: against pymeshlab's measurement and the
certified bound of :mod:`meshprep.hausdorff` (both ways; the largest, and per face on
``--certify-faces`` random output faces for the direction output → input), with the time
of each.

Run:  python benchmarks/bench_simplify.py [--inputs bunny spot torus] [--repeat 3]
      [--theta 0.875 0.96875 0.99] [--share 0.0005 0.001 0.005] [--scaling 100000 400000]
      [--scaling-input torus|bunny] [--certify [--certify-faces 300]]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from functools import partial
from pathlib import Path

import numpy as np
from bench_refine import bunny, scanned_torus

from meshprep import hausdorff as certified
from meshprep import io
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, join
from meshprep.normals import computed_normals
from meshprep.refine import refine, smallest_angles
from meshprep.simplify import distance_budget, hausdorff, simplify

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def inputs(names: list[str]) -> dict[str, Mesh]:
    found = {}
    for name in names:
        if name == "bunny" and (scan := bunny()) is not None:
            found[name] = Mesh(scan[0], scan[1], computed_normals(*scan))
        elif name == "bunny-loop" and bunny() is not None:  # smooth and finer than Θ needs
            positions, faces = subdivided_bunny(200_000)
            found[name] = Mesh(positions, faces, computed_normals(positions, faces))
        elif name == "spot":
            found[name] = io.load(SHARED / "spot.obj").meshes[0]
        elif name == "torus":
            positions, faces = scanned_torus(60_000)
            found[name] = Mesh(positions, faces, computed_normals(positions, faces))
        elif Path(name).suffix in (".glb", ".gltf"):  # a character: its own normals, its
            # primitives joined in mesh space (a skin's bind pose), no poses (pymeshlab
            # keeps no skin to pose)
            found[Path(name).stem] = join(io.load(name).meshes)[0]
        elif Path(name).is_file():  # a held-out scan: smooth normals, as the bunny's
            found[Path(name).stem] = io.load(name, normals="smooth").meshes[0]
    return found


def meshprep_route(mesh: Mesh, theta: float, budget: float) -> tuple[Mesh, dict]:
    refined, _ = refine(mesh, theta)
    return simplify(refined, theta, budget)


def decimate(mesh: Mesh, faces: int) -> Mesh:
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=mesh.positions, face_matrix=mesh.faces))
    meshes.meshing_decimation_quadric_edge_collapse(targetfacenum=int(faces), preserveboundary=True,
                                                    preservetopology=True, optimalplacement=True)
    out = meshes.current_mesh()
    positions, triangles = out.vertex_matrix().astype(np.float64), out.face_matrix().astype(np.int64)
    return Mesh(positions, triangles, computed_normals(positions, triangles))


def fewest_within(mesh: Mesh, budget: float) -> tuple[Mesh, float]:
    """pymeshlab's smallest output (bisection over its target face count, 12 steps) whose
    measured distance to ``mesh`` is within ``budget``, and that distance."""
    low, high = 4, mesh.face_count
    best, best_distance = mesh, 0.0
    for _ in range(12):
        if high - low <= max(8, low // 100):
            break
        middle = (low + high) // 2
        out = decimate(mesh, middle)
        distance = hausdorff(mesh, out)
        if distance <= budget:
            best, best_distance, high = out, distance, middle
        else:
            low = middle
    return best, best_distance


def failing_share(mesh: Mesh, theta: float) -> float:
    return float((face_cos_phi(mesh.normals, mesh.faces)[0] < theta).mean())


def angles(mesh: Mesh) -> str:
    a = smallest_angles(mesh.positions, mesh.faces)
    return f"{a.min():.1f}/{np.percentile(a, 1):.1f}/{np.median(a):.1f}"


def timed(run, repeat: int) -> tuple[object, float]:
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    return result, statistics.median(times)


def cases(meshes: dict[str, Mesh], thetas: list[float], shares: list[float], header: str):
    """Print the table's ``header`` and yield each (name, mesh, Θ, share of the diagonal, E)."""
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    for name, mesh in meshes.items():
        for theta in thetas:
            for share in shares:
                yield name, mesh, theta, share, distance_budget(f"{share * 100}%", [mesh])


def compare(meshes: dict[str, Mesh], thetas: list[float], shares: list[float], repeat: int) -> None:
    header = ("| input | Θ | E | route | faces | failing Θ | Hausdorff / E | angles min/p1/median ° "
              "| time s | meshprep ÷ pymeshlab time | peak MB |")
    for name, mesh, theta, share, budget in cases(meshes, thetas, shares, header):
        tracemalloc.start()
        (ours, report), ours_time = timed(partial(meshprep_route, mesh, theta, budget), 1)
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        if repeat > 1:
            _, ours_time = timed(partial(meshprep_route, mesh, theta, budget), repeat)
        theirs, theirs_time = timed(partial(decimate, mesh, ours.face_count), repeat)
        fewest, fewest_distance = fewest_within(mesh, budget)
        try:
            repaired, _ = refine(fewest, theta)
        except MeshprepError as error:  # (pymeshlab's normals can cancel inside a face)
            repaired = None
            print(f"<!-- pml+refine: refine refused pymeshlab's output: {error} -->")
        head = f"| {name} | {theta} | {share * 100:g} % |"
        print(f"{head} meshprep ({report['binds']}) | {ours.face_count:,} | "
              f"{failing_share(ours, theta):.1%} | {hausdorff(mesh, ours) / budget:.2f} | "
              f"{angles(ours)} | {ours_time:.2f} | {ours_time / theirs_time:.1f}× | "
              f"{peak:.0f} |")
        print(f"{head} pymeshlab | {theirs.face_count:,} | {failing_share(theirs, theta):.1%} | "
              f"{hausdorff(mesh, theirs) / budget:.2f} | {angles(theirs)} | "
              f"{theirs_time:.2f} | | |")
        if repaired is None:
            print(f"{head} pml+refine | refused (pml {fewest.face_count:,}) | "
                  f"(pml {failing_share(fewest, theta):.1%}) | {fewest_distance / budget:.2f} | | | | |")
        else:
            print(f"{head} pml+refine | {repaired.face_count:,} (pml {fewest.face_count:,}) | "
                  f"{failing_share(repaired, theta):.1%} (pml {failing_share(fewest, theta):.1%}) | "
                  f"{fewest_distance / budget:.2f} | {angles(repaired)} | | | |")
        sys.stdout.flush()


def certify(meshes: dict[str, Mesh], thetas: list[float], shares: list[float], sample: int) -> None:
    """The summed bound against the measured and the certified distance (module docstring)."""
    header = ("| input | Θ | E | faces | summed bound / E | certified / E | measured / E "
              "| certified s | measured s | per face: summed / E, certified / E, summed ÷ certified "
              "(medians) | s |")
    for name, mesh, theta, share, budget in cases(meshes, thetas, shares, header):
        refined, _ = refine(mesh, theta)
        ours, report = simplify(refined, theta, budget, face_bounds=True)
        tolerance = 0.05 * budget
        proven, proven_time = timed(partial(certified.bound, ours.positions, ours.faces,
                                            mesh.positions, mesh.faces, tolerance), 1)
        found, found_time = timed(partial(hausdorff, mesh, ours), 1)
        faces = np.random.default_rng(0).choice(ours.face_count, min(sample, ours.face_count),
                                                replace=False)
        there, face_time = timed(partial(certified.directed, ours.positions, ours.faces[faces],
                                         mesh.positions, mesh.faces, tolerance), 1)
        summed = report["face_bounds"][faces]
        ratio = np.median(summed / np.maximum(there.face_bound, np.finfo(float).tiny))
        print(f"| {name} | {theta} | {share * 100:g} % | {ours.face_count:,} | "
              f"{report['distance_bound'] / budget:.4f} | {proven / budget:.4f} | "
              f"{found / budget:.4f} | {proven_time:.1f} | {found_time:.1f} | "
              f"{np.median(summed) / budget:.3f}, {np.median(there.face_bound) / budget:.3f}, "
              f"{ratio:.2f}× | {face_time:.1f} ({len(faces)} faces) |")
        sys.stdout.flush()


def subdivided_bunny(faces: int) -> tuple[np.ndarray, np.ndarray]:
    """The bunny scan Loop-subdivided (smooth, so still scan-like) until it has at least
    ``faces`` triangles (56 k · 4ⁿ)."""
    import trimesh

    positions, triangles = bunny()
    while len(triangles) < faces:
        positions, triangles = trimesh.remesh.subdivide_loop(positions, triangles)
    return positions, triangles.astype(np.int64)


def scaling(sizes: list[int], theta: float, share: float, source: str) -> None:
    print("\n| input faces | out faces | meshprep s | s per 100k faces | pymeshlab s "
          "| meshprep ÷ pymeshlab time | peak MB | MB per 100k faces |")
    print("|---|---|---|---|---|---|---|---|")
    for size in sizes:
        positions, faces = scanned_torus(size) if source == "torus" else subdivided_bunny(size)
        mesh = Mesh(positions, faces, computed_normals(positions, faces))
        budget = distance_budget(f"{share * 100}%", [mesh])
        tracemalloc.start()
        start = time.perf_counter()
        out, _ = meshprep_route(mesh, theta, budget)
        seconds = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        _, theirs = timed(partial(decimate, mesh, out.face_count), 1)
        print(f"| {mesh.face_count:,} | {out.face_count:,} | {seconds:.1f} | "
              f"{seconds / mesh.face_count * 1e5:.2f} | {theirs:.1f} | {seconds / theirs:.1f}× | "
              f"{peak:.0f} | {peak / mesh.face_count * 1e5:.0f} |")
        sys.stdout.flush()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--inputs", nargs="*", default=["bunny", "spot", "torus"])
    parser.add_argument("--theta", nargs="+", type=float, default=[0.875, 0.96875, 0.99])
    parser.add_argument("--share", nargs="+", type=float, default=[0.0005, 0.001, 0.005])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--scaling", nargs="*", type=int, default=[])
    parser.add_argument("--scaling-input", choices=["torus", "bunny"], default="torus")
    parser.add_argument("--certify", action="store_true")
    parser.add_argument("--certify-faces", type=int, default=300)
    args = parser.parse_args()
    if args.certify:
        certify(inputs(args.inputs), args.theta, args.share, args.certify_faces)
        return
    compare(inputs(args.inputs), args.theta, args.share, args.repeat)
    if args.scaling:
        scaling(args.scaling, 0.96875, 0.001, args.scaling_input)


if __name__ == "__main__":
    main()
