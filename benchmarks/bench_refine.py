"""The refiner against uniform subdivision and pymeshlab's selected midpoint subdivision.

Inputs (normals from :func:`meshprep.normals.computed_normals`, angle-weighted):

- ``bunny``: the Stanford bunny scan shipped with pymeshlab (56,172 faces), if found;
- ``torus-N``: a scan-like torus, N faces: a smooth bumpy tube plus per-vertex radial
  noise proportional to the edge length, so the share of failing triangles does not
  depend on N.

Contenders, each to Θ (default 31/32):

- ``refine``: :func:`meshprep.refine.refine`, flat positions (odd cuts, re-triangulation
  of refined input faces, edge flips);
- ``refine-noflips``: the same with ``flips=False`` (the flips' share of time and shape);
- ``refine-halving``: ``flips=False, odd_cuts=False, retriangulate=False``, the refiner
  before all three (every split edge halved, the split patterns kept);
- ``refine-well-shaped``: ``triangles="well-shaped"`` (longest-edge closure: the shape
  end of the trade against faces);
- ``uniform``: ``trimesh.remesh.subdivide`` on all faces, normals interpolated and
  renormalized, repeated until Θ holds;
- ``pymeshlab``: ``compute_selection_by_condition_per_face`` (any vertex-normal dot
  below Θ) and ``meshing_surface_subdivision_midpoint(selected=True, threshold=0)``,
  repeated until nothing is selected. PyMeshLab recomputes its own angle-weighted
  vertex normals from the geometry (it ignores normals handed to it and updates them
  after every filter), so this route measures Θ on those normals;
- ``pymeshlab-1pass``: the midpoint filter call of one such pass alone (selection done
  beforehand), the time target for ``refine``.

Every measurement runs in a fresh subprocess that loads its input from an ``.npz``. It
reports the median wall time over the repeats (and the median CPU time of the process:
on a loaded machine it moves less than the wall time), and the peak memory of one run as the
rise of the process's peak resident set (``VmHWM``, reset through
``/proc/self/clear_refs`` just before the run) over the resident set before it: that
counts everything the run allocates, the output included, and nothing of the input.

With ``pymeshlab-1pass`` among the contenders, the comparison also shows each one's time
as a ratio to it: the median over the interleaved rounds of the ratio within a round,
of wall and of CPU time.

Run:  python benchmarks/bench_refine.py [--quick] [--large] [--scaling-only] [--no-scaling]
      [--repeat 5] [--rounds 3] [--contenders refine ...] [--theta 0.96875 0.99]
      [--plot angles.png]
      (--quick: small inputs, one repeat; --large: the scaling run also at 4M faces)
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from meshprep.analysis import face_cos_phi
from meshprep.normals import computed_normals

#: A repeated route stops before a pass could take it past this many times the input's
#: faces (a pass at most quadruples the mesh), and after this many passes.
FACE_CAP = 64
PASS_CAP = 12


# -- inputs -------------------------------------------------------------------------------

def bunny() -> tuple[np.ndarray, np.ndarray] | None:
    """The bunny scan of pymeshlab's sample meshes, as (positions, faces), if installed."""
    import pymeshlab
    import trimesh

    path = Path(pymeshlab.__file__).parent / "tests" / "sample_meshes" / "bunny.obj"
    if not path.is_file():
        return None
    mesh = trimesh.load(path, process=False, force="mesh")
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def scanned_torus(faces: int, noise: float = 0.12, seed: int = 1) -> tuple[np.ndarray,
                                                                         np.ndarray]:
    """A closed torus of about ``faces`` triangles with bumps and scanner-like noise.

    Returns
    -------
    positions : (V, 3) float64
    faces : (F, 3) int64, F = 2 · major · minor sections
    """
    major_radius, minor_radius = 1.0, 0.4
    minor = max(3, round((faces / (2 * major_radius / minor_radius)) ** 0.5))
    major = max(3, round(faces / (2 * minor)))
    u = np.repeat(np.arange(major) * (2 * np.pi / major), minor)
    v = np.tile(np.arange(minor) * (2 * np.pi / minor), major)
    edge = 2 * np.pi * minor_radius / minor
    rng = np.random.default_rng(seed)
    radius = (minor_radius * (1 + 0.15 * np.sin(5 * u) * np.sin(3 * v))
              + noise * edge * rng.standard_normal(len(u)))
    ring = major_radius + radius * np.cos(v)
    positions = np.stack([ring * np.cos(u), ring * np.sin(u), radius * np.sin(v)], axis=1)
    i, j = np.divmod(np.arange(major * minor), minor)
    right, up = ((i + 1) % major) * minor + j, i * minor + (j + 1) % minor
    diagonal = ((i + 1) % major) * minor + (j + 1) % minor
    corner = i * minor + j
    triangles = np.concatenate([np.stack([corner, right, diagonal], axis=1),
                                np.stack([corner, diagonal, up], axis=1)])
    return positions, triangles.astype(np.int64)


# -- contenders (run inside a worker) -----------------------------------------------------

#: What one timed run returns: faces out, whether Θ was reached, and a function giving
#: the output's (positions, faces) for the shape statistics (called after the timing).
Result = tuple[int, bool, Callable[[], tuple[np.ndarray, np.ndarray]]]


def run_refine(positions: np.ndarray, faces: np.ndarray, normals: np.ndarray,
               theta: float, triangles: str = "fewest", **knobs: bool) -> Callable[[], Result]:
    """The refiner in ``triangles`` mode, with ``knobs`` (:class:`meshprep.refine.Knobs`)."""
    from meshprep.mesh import Mesh
    from meshprep.refine import Knobs, refine

    mesh = Mesh(positions, faces, normals)

    def run() -> Result:
        out, report = refine(mesh, theta, triangles=triangles, knobs=Knobs(**knobs))
        return (report["faces_out"], report["min_cos_phi_out"] >= theta,
                lambda: (out.positions, out.faces))

    return run




def run_uniform(positions: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                theta: float) -> Callable[[], Result]:
    from trimesh.remesh import subdivide

    def run() -> Result:
        v, f, n = positions, faces, normals
        for _ in range(PASS_CAP):
            if face_cos_phi(n, f)[0].min() >= theta or len(f) * 4 > FACE_CAP * len(faces):
                break
            v, f, attributes = subdivide(v, f, vertex_attributes={"normals": n})
            n = attributes["normals"]
            n = n / np.linalg.norm(n, axis=1, keepdims=True)
        return len(f), bool(face_cos_phi(n, f)[0].min() >= theta), lambda: (v, f)

    return run


def _meshlab(positions: np.ndarray, faces: np.ndarray, theta: float):
    import pymeshlab

    def dot(i: int, j: int) -> str:
        length = (f"sqrt((nx{i}^2+ny{i}^2+nz{i}^2)*(nx{j}^2+ny{j}^2+nz{j}^2))")
        return f"(nx{i}*nx{j}+ny{i}*ny{j}+nz{i}*nz{j} < {theta!r}*{length})"

    condition = " || ".join(dot(i, j) for i, j in ((0, 1), (1, 2), (2, 0)))
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=positions, face_matrix=faces))

    def select() -> int:
        meshes.compute_selection_by_condition_per_face(condselect=condition)
        return meshes.current_mesh().selected_face_number()

    def subdivide() -> None:
        meshes.meshing_surface_subdivision_midpoint(
            iterations=1, threshold=pymeshlab.PercentageValue(0.0), selected=True)

    return meshes, select, subdivide


def run_pymeshlab(positions: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                  theta: float) -> Callable[[], Result]:
    def run() -> Result:
        meshes, select, subdivide = _meshlab(positions, faces, theta)
        for _ in range(PASS_CAP):
            if not select() or 4 * meshes.current_mesh().face_number() > FACE_CAP * len(faces):
                break
            subdivide()
        mesh = meshes.current_mesh()
        n = mesh.vertex_normal_matrix()
        cos_phi = face_cos_phi(n / np.linalg.norm(n, axis=1, keepdims=True),
                               mesh.face_matrix())[0]
        # the MeshSet must stay alive for the mesh's data
        return (mesh.face_number(), bool(cos_phi.min() >= theta),
                lambda: _matrices(meshes.current_mesh()))

    return run


def _matrices(mesh) -> tuple[np.ndarray, np.ndarray]:
    """A pymeshlab mesh's (positions, faces), after dropping its deleted elements."""
    mesh.compact()
    return mesh.vertex_matrix(), mesh.face_matrix()


CONTENDERS = {
    "refine": run_refine,
    "refine-noflips": functools.partial(run_refine, flips=False),
    "refine-halving": functools.partial(run_refine, flips=False, odd_cuts=False,
                                        retriangulate=False),
    "refine-well-shaped": functools.partial(run_refine, triangles="well-shaped"),
    "uniform": run_uniform,
    "pymeshlab": run_pymeshlab,
}

#: Bins (degrees) of the smallest-angle histograms.
ANGLE_BINS = np.arange(0.0, 61.0, 1.0)


def shape(positions: np.ndarray, faces: np.ndarray) -> dict:
    """Smallest-angle statistics of a mesh: min, 1st percentile, histogram (1° bins)."""
    from meshprep.refine import smallest_angles

    angles = smallest_angles(np.asarray(positions, dtype=np.float64), np.asarray(faces))
    return {"min_angle": float(angles.min()), "p01_min_angle": float(np.percentile(angles, 1)),
            "angle_histogram": np.histogram(angles, ANGLE_BINS)[0].tolist()}


def worker(contender: str, path: str, theta: float, repeat: int) -> dict:
    """One contender on one input, in this (fresh) process."""
    data = np.load(path)
    positions, faces, normals = data["positions"], data["faces"], data["normals"]
    if contender == "pymeshlab-1pass":
        def prepare() -> Callable[[], Result]:
            meshes, select, subdivide = _meshlab(positions, faces, theta)
            select()

            def one_pass() -> Result:
                subdivide()
                mesh = meshes.current_mesh()
                return mesh.face_number(), False, lambda: _matrices(meshes.current_mesh())
            return one_pass
    else:
        def prepare() -> Callable[[], Result]:
            return CONTENDERS[contender](positions, faces, normals, theta)
    seconds, cpu, peak = [], [], 0
    for _ in range(repeat):
        run = prepare()
        before = _reset_peak()
        start, start_cpu = time.perf_counter(), time.process_time()
        faces_out, reached, output = run()
        seconds.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
        peak = max(peak, _kib("VmHWM") * 1024 - before)
        shape_out = shape(*output())  # while the run's objects are alive
        del run, output
    return {"contender": contender, "faces_in": len(faces), "faces_out": int(faces_out),
            "seconds": statistics.median(seconds), "best_seconds": min(seconds),
            "cpu_seconds": statistics.median(cpu),
            "peak_bytes": int(peak), "reached": reached, "shape": shape_out,
            "shape_in": shape(positions, faces)}


def _kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def _reset_peak() -> int:
    """Reset the peak resident set to the current one; returns the current, in bytes."""
    import gc

    gc.collect()
    Path("/proc/self/clear_refs").write_text("5")
    return _kib("VmRSS") * 1024


# -- driver -------------------------------------------------------------------------------

def measure(folder: Path, name: str, mesh: tuple[np.ndarray, np.ndarray], contender: str,
            theta: float, repeat: int) -> dict:
    path = folder / f"{name}.npz"
    if not path.exists():
        positions, faces = mesh
        np.savez(path, positions=positions, faces=faces,
                 normals=computed_normals(positions, faces))
    command = [sys.executable, __file__, "--worker", contender, str(path), repr(theta),
               str(repeat)]
    result = subprocess.run(command, capture_output=True, text=True, check=True)
    return {"input": name, **json.loads(result.stdout)}


COMPARED = ("refine", "refine-noflips", "refine-halving", "refine-well-shaped",
            "pymeshlab-1pass", "pymeshlab", "uniform")


def interleaved(folder: Path, name: str, mesh: tuple[np.ndarray, np.ndarray], theta: float,
                repeat: int, rounds: int, contenders: Sequence[str]) -> dict[str, dict]:
    """Each contender measured ``rounds`` times in turn (A B C A B C ...), so that a change
    of the machine's load hits all alike; ``seconds`` is the median over the rounds, and
    with ``pymeshlab-1pass`` measured, ``ratio`` and ``cpu_ratio`` the medians over the
    rounds of each round's ratio to it (wall and CPU time)."""
    runs: dict[str, list[dict]] = {contender: [] for contender in contenders}
    for _ in range(rounds):
        for contender in contenders:
            runs[contender].append(measure(folder, name, mesh, contender, theta, repeat))
    base = runs.get("pymeshlab-1pass")

    def ratio(rows: list[dict], key: str) -> float | None:
        if base is None:
            return None
        return statistics.median(row[key] / other[key] for row, other in zip(rows, base))

    return {contender: {**rows[0], "seconds": statistics.median(r["seconds"] for r in rows),
                        "ratio": ratio(rows, "seconds"), "cpu_ratio": ratio(rows, "cpu_seconds")}
            for contender, rows in runs.items()}


def comparison(folder: Path, inputs: dict, theta: float, repeat: int, rounds: int,
               contenders: Sequence[str] = COMPARED) -> list[dict]:
    """The contenders on every input at Θ: prints a table, returns the rows."""
    print(f"\n### Θ = {theta!r}: contenders on the same inputs (median of {rounds} "
          f"interleaved rounds of {repeat} runs)\n")
    print("| input | faces in | fail Θ | contender | faces out | × in | seconds | "
          "× 1 pass (CPU) | peak MiB | Θ reached | min angle ° (× in) | "
          "p01 min angle ° (× in) |")
    print("|---|---:|---:|---|---:|---:|---:|---:|---:|---|---:|---:|")
    rows = []
    for name, mesh in inputs.items():
        measured = interleaved(folder, name, mesh, theta, repeat, rounds, contenders)
        for contender in contenders:
            row = measured[contender]
            data = np.load(folder / f"{name}.npz")
            failing = int(np.count_nonzero(face_cos_phi(data["normals"], data["faces"])[0]
                                           < theta))
            reached = "–" if contender == "pymeshlab-1pass" else (
                "yes" if row["reached"] else "no")
            out, before = row["shape"], row["shape_in"]
            ratio = "–" if row["ratio"] is None else (
                f"{row['ratio']:.2f} ({row['cpu_ratio']:.2f})")
            print(f"| {name} | {row['faces_in']:,} | {failing:,} | {contender} | "
                  f"{row['faces_out']:,} | {row['faces_out'] / row['faces_in']:.3f} | "
                  f"{row['seconds']:.4f} | {ratio} | {row['peak_bytes'] / 2**20:.1f} | "
                  f"{reached} | "
                  f"{out['min_angle']:.1f} ({out['min_angle'] / before['min_angle']:.2f}) | "
                  f"{out['p01_min_angle']:.1f} "
                  f"({out['p01_min_angle'] / before['p01_min_angle']:.2f}) |", flush=True)
            rows.append({**row, "theta": theta})
    return rows


def plot_angles(rows: list[dict], path: Path) -> None:
    """Smallest-angle distributions (share of faces per 1° bin), one panel per input and Θ."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(row["input"], row["theta"]) for row in rows})
    figure, axes = plt.subplots(len(panels), 1, figsize=(7, 2.6 * len(panels)), squeeze=False)
    centres = (ANGLE_BINS[:-1] + ANGLE_BINS[1:]) / 2
    for axis, (name, theta) in zip(axes[:, 0], panels):
        chosen = [row for row in rows if (row["input"], row["theta"]) == (name, theta)]
        counts = np.asarray(chosen[0]["shape_in"]["angle_histogram"], dtype=float)
        axis.plot(centres, counts / counts.sum(), "k--", label="input")
        for row in chosen:
            counts = np.asarray(row["shape"]["angle_histogram"], dtype=float)
            axis.plot(centres, counts / counts.sum(), label=row["contender"])
        axis.set_title(f"{name}, Θ = {theta:g}")
        axis.set_ylabel("share of faces")
        axis.legend(fontsize=7)
    axes[-1, 0].set_xlabel("smallest angle of a triangle (degrees)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    print(f"\nangle distributions: {path}")


def scaling(folder: Path, sizes: list[int], theta: float, repeat: int) -> None:
    print(f"\n### Scaling of refine, Θ = {theta!r} (median and best of {repeat} runs)\n")
    print("| faces in | faces out | × in | seconds | ns / face out | best ns / face out | "
          "peak MiB | bytes / face out |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for size in sizes:
        row = measure(folder, f"torus-{size}", scanned_torus(size), "refine", theta, repeat)
        out = row["faces_out"]
        print(f"| {row['faces_in']:,} | {out:,} | {out / row['faces_in']:.3f} | "
              f"{row['seconds']:.3f} | {1e9 * row['seconds'] / out:.0f} | "
              f"{1e9 * row['best_seconds'] / out:.0f} | {row['peak_bytes'] / 2**20:.0f} | "
              f"{row['peak_bytes'] / out:.0f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--theta", type=float, nargs="+", default=[0.96875, 0.99],
                        help="Θ values of the comparison (the scaling run uses the first)")
    parser.add_argument("--contenders", nargs="+", choices=COMPARED, default=list(COMPARED))
    parser.add_argument("--rounds", type=int, default=3,
                        help="interleaved rounds of the comparison (the median is shown)")
    parser.add_argument("--plot", type=Path, default=None,
                        help="write the smallest-angle distributions to this PNG")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="small inputs, one repeat")
    parser.add_argument("--large", action="store_true", help="scaling up to 4M faces")
    parser.add_argument("--scaling-only", action="store_true", help="skip the comparison")
    parser.add_argument("--no-scaling", action="store_true", help="skip the scaling run")
    parser.add_argument("--worker", nargs=4, metavar=("CONTENDER", "NPZ", "THETA", "REPEAT"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        contender, path, theta, repeat = args.worker
        print(json.dumps(worker(contender, path, float(theta), int(repeat))))
        return
    repeat = 1 if args.quick else args.repeat
    size = 5_000 if args.quick else 50_000
    inputs = {f"torus-{size}": scanned_torus(size)}
    scan = bunny()
    if scan is not None and not args.quick:
        inputs = {"bunny": scan, **inputs}
    sizes = [20_000, 80_000] if args.quick else [100_000, 400_000, 1_000_000]
    if args.large:
        sizes.append(4_000_000)
    with tempfile.TemporaryDirectory() as folder:
        if not args.scaling_only:
            rows = [row for theta in args.theta
                    for row in comparison(Path(folder), inputs, theta, repeat,
                                          1 if args.quick else args.rounds, args.contenders)]
            if args.plot is not None:
                plot_angles(rows, args.plot)
        if not args.no_scaling:
            scaling(Path(folder), sizes, args.theta[0], repeat)


if __name__ == "__main__":
    main()
