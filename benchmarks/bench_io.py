"""Mesh I/O and start-up against pymeshlab, trimesh and tinyobjloader, as ratios in one run.

Inputs, written into a temporary folder: an icosphere subdivided to ``--faces`` (default
about 1.3M faces) with spherical UVs and unit normals, as float32 values written in their
shortest decimal (as exporters do), saved as

- ``big-vtn.obj``: ``v``/``vt``/``vn``, ``f a/b/c`` (146 MB at 1.3M faces);
- ``big-vn.obj``: ``v``/``vn``, ``f a//c`` (107 MB);
- ``small.obj``: a UV sphere of about 50k faces, ``f a/b/c``;
- at each of ``--obj-faces`` (default 200,000 and 1,000,000 faces: the first faces of the
  next finer icosphere), one OBJ per other writer's layout (``OBJ_LAYOUTS``: pymeshlab's own
  writer with and without ``vt``, trimesh's, Blender's, a ``g``/``usemtl``/``s`` switch
  every 40 faces, vertex colours, ``v/vt/vn``), e.g. ``meshlab-200k.obj``;
- ``big.ply`` (binary), ``big-ascii.ply``, ``big.glb``, ``big.gltf`` written by meshprep.

Rows (each a median over ``--repeat`` runs, every run in a fresh process, the two tools'
runs interleaved):

- read: ``meshprep.io.load`` against pymeshlab's ``load_new_mesh`` (OBJ) and trimesh's
  ``load`` (PLY, GLB, glTF); tinyobjloader's ``ParseFromFile`` is shown where installed;
- write: ``meshprep.io.save`` against pymeshlab's ``save_current_mesh`` (OBJ, PLY) and
  trimesh's ``export`` (GLB, glTF); for pymeshlab also its write followed by an ``fsync``
  of the file, as meshprep's atomic unit does before the rename (the cost of an output
  that survives a power cut, which a plain write leaves to the kernel's later writeback);
- peak memory of a meshprep read: the rise of the peak resident set (``VmHWM``, reset just
  before) over the resident set before, against the target 2 × the file's size plus the
  arrays the read produces;
- start-up: ``meshprep --help`` and ``meshprep coeffs --theta 0.875`` against
  ``python -c "import numpy"``;
- refine: ``meshprep refine big-vn.obj OUT.obj --theta 0.875`` as a command against a fresh
  pymeshlab script that loads the file, selects the faces with a normal pair below Θ,
  runs one selected midpoint subdivision and saves the result.

The ratio is meshprep's time over the other's (target ≤ 1.0; start-up ≤ 1.5 and ≤ 2.5).
The machine may be shared: the ratios, measured side by side, are what to quote.

Run:  python benchmarks/bench_io.py [--quick] [--repeat 3] [--faces 1300000] [--only .obj]
      [--obj-faces 200000,1000000] [--no-startup] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": f"{ROOT}:{ROOT / 'cli'}"}
THETA = 0.875


# -- inputs -------------------------------------------------------------------------------

def sphere(faces: int, uv_sphere: bool = False, exact: bool = False) -> dict[str, np.ndarray]:
    """Positions, UVs, normals (float32 values) and faces of a sphere of about ``faces``
    (``exact``: the first ``faces`` faces of the next finer icosphere, an open cap)."""
    import trimesh

    if uv_sphere:
        side = int(np.sqrt(faces / 2))
        mesh = trimesh.creation.uv_sphere(count=[side, side])
    else:
        level = max(1, int((np.ceil if exact else np.round)(np.log(faces / 20) / np.log(4))))
        mesh = trimesh.creation.icosphere(subdivisions=level)
        if exact:
            mesh.update_faces(np.arange(faces))
            mesh.remove_unreferenced_vertices()
    v = np.asarray(mesh.vertices, dtype=np.float32)
    n = (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)
    uv = np.c_[np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi) + 0.5,
               np.arccos(np.clip(v[:, 2], -1, 1)) / np.pi].astype(np.float32)
    return {"v": v, "vt": uv, "vn": n, "f": np.asarray(mesh.faces, dtype=np.int64) + 1}


def write_obj(path: Path, data: dict[str, np.ndarray], kinds: tuple[str, ...]) -> None:
    """An OBJ with one ``v``/``vt``/``vn`` line per vertex (shortest float32 decimals)."""
    import orjson

    with path.open("wb") as out:
        for kind in kinds:
            text = orjson.dumps(data[kind], option=orjson.OPT_SERIALIZE_NUMPY)[2:-2]
            out.write(f"{kind} ".encode() + text.replace(b"],[", f"\n{kind} ".encode())
                      .replace(b",", b" ") + b"\n")
        f = data["f"]
        layout = "/".join("{}" if k in kinds else "" for k in ("v", "vt", "vn")).rstrip("/")
        refs = np.repeat(f[:, :, None], layout.count("{}"), axis=2)
        from meshprep.io.common import int_lines

        out.write(int_lines("f " + " ".join([layout] * 3), refs.reshape(len(f), -1)))


def write_pymeshlab_obj(path: Path, data: dict[str, np.ndarray], texture: bool) -> None:
    """An OBJ as MeshLab writes it (pymeshlab's own writer): a ``vn`` (and ``vt``) line
    before each ``v`` line, 16 decimals, a colour on every ``v`` line."""
    import pymeshlab

    extra = {"v_tex_coords_matrix": data["vt"].astype(np.float64)} if texture else {}
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(data["v"].astype(np.float64), data["f"] - 1,
                                   v_normals_matrix=data["vn"].astype(np.float64), **extra))
    meshes.save_current_mesh(str(path), save_vertex_coord=texture, save_wedge_texcoord=False)


def write_trimesh_obj(path: Path, data: dict[str, np.ndarray]) -> None:
    """An OBJ as trimesh exports it (``v``, ``vt``, ``vn`` blocks, ``f a/a/a``)."""
    import trimesh

    mesh = trimesh.Trimesh(data["v"], data["f"] - 1, vertex_normals=data["vn"], process=False,
                           visual=trimesh.visual.TextureVisuals(uv=data["vt"]))
    path.write_bytes(trimesh.exchange.obj.export_obj(mesh, include_texture=False).encode())


def write_blender_obj(path: Path, data: dict[str, np.ndarray]) -> None:
    """An OBJ laid out as Blender's exporter writes one: ``o``, ``v`` with 6 decimals,
    ``vn`` with 4 (one per distinct normal), ``vt`` with 6, ``s``, ``usemtl``, then
    ``f v/vt/vn`` corners whose three indices differ."""
    def block(kind: str, rows: np.ndarray, decimals: int) -> str:
        line = f"{kind} " + " ".join([f"%.{decimals}f"] * rows.shape[1]) + "\n"
        return (line * len(rows)) % tuple(rows.ravel().tolist())

    normals, normal_ids = np.unique(np.round(data["vn"], 4), axis=0, return_inverse=True)
    uv, uv_ids = np.unique(np.round(data["vt"], 6), axis=0, return_inverse=True)
    f = data["f"] - 1
    refs = np.stack([f + 1, uv_ids.ravel()[f] + 1, normal_ids.ravel()[f] + 1], axis=2)
    from meshprep.io.common import int_lines

    with path.open("wb") as out:
        out.write(b"# Blender 4.2.0\n# www.blender.org\nmtllib blender.mtl\no Sphere\n")
        out.write(block("v", data["v"], 6).encode() + block("vn", normals, 4).encode()
                  + block("vt", uv, 6).encode() + b"s 1\nusemtl Material\n")
        out.write(int_lines("f " + " ".join(["{}/{}/{}"] * 3), refs.reshape(len(f), -1)))


def write_switching_obj(path: Path, data: dict[str, np.ndarray], every: int = 40) -> None:
    """An OBJ as 3ds Max or Maya write many-part files: ``v``/``vt``/``vn`` blocks, then a
    ``g``, ``usemtl`` and ``s`` line before every ``every`` faces (20 materials in turn)."""
    write_obj(path, data, ("v", "vt", "vn"))
    text = path.read_bytes()
    head = text.index(b"\nf ") + 1
    lines = text[head:].splitlines(keepends=True)
    parts = [text[:head]]
    for start in range(0, len(lines), every):
        part = start // every
        parts.append(f"g part{part}\nusemtl material{part % 20}\ns {part % 2 + 1}\n".encode())
        parts.append(b"".join(lines[start:start + every]))
    path.write_bytes(b"".join(parts))


def write_colored_obj(path: Path, data: dict[str, np.ndarray]) -> None:
    """An OBJ with a colour on each ``v`` line and ``f a b c`` faces (no normals: the
    reader computes them)."""
    colored = {"v": np.c_[data["v"], (data["v"] + 1) / 2].astype(np.float32), "f": data["f"]}
    write_obj(path, colored, ("v",))


#: The OBJ layouts of other writers (one read and one write row each, at each of
#: ``--obj-faces``), and what writes each.
OBJ_LAYOUTS = {
    "meshlab": lambda path, data: write_pymeshlab_obj(path, data, texture=False),
    "meshlab-vt": lambda path, data: write_pymeshlab_obj(path, data, texture=True),
    "trimesh": write_trimesh_obj,
    "blender": write_blender_obj,
    "switches": write_switching_obj,
    "colors": write_colored_obj,
    "vtn": lambda path, data: write_obj(path, data, ("v", "vt", "vn")),
}


def layout_files(sizes: list[int]) -> list[str]:
    """The file names of the OBJ layout rows, e.g. ``meshlab-200k.obj``."""
    return [f"{name}-{size // 1000}k.obj" for size in sizes for name in OBJ_LAYOUTS]


def make_inputs(folder: Path, faces: int, layout_sizes: list[int], only: str = "",
                refine: bool = True) -> dict[str, Path]:
    """The input files, by name; only those whose name has ``only`` are written (and the
    files they are made from), ``big-vn.obj`` also for the ``refine`` row."""
    from meshprep import io

    paths = {name: folder / name for name in
             ("big-vtn.obj", "big-vn.obj", "small.obj", "colors.obj", *layout_files(layout_sizes), "big.ply",
              "big-ascii.ply", "big-positions.ply", "big-colors.ply", "big.glb", "big.gltf")}
    wanted = {name for name in paths if only in name} | ({"big-vn.obj"} if refine else set())
    # what each file is made from (the big sphere's OBJs are read and written again)
    sources = {"big.ply": "big-vtn.obj", "big.glb": "big-vtn.obj", "big.gltf": "big-vtn.obj",
               "big-ascii.ply": "big.ply", "big-positions.ply": "big.ply",
               "big-colors.ply": "colors.obj"}
    for name in list(wanted):
        while name in sources:
            name = sources[name]
            wanted.add(name)
    big = sphere(faces) if wanted & {"big-vtn.obj", "big-vn.obj", "colors.obj"} else None
    for name, kinds in (("big-vtn.obj", ("v", "vt", "vn")), ("big-vn.obj", ("v", "vn"))):
        if name in wanted:
            write_obj(paths[name], big, kinds)
    if "small.obj" in wanted:
        write_obj(paths["small.obj"], sphere(50_000, uv_sphere=True), ("v", "vt", "vn"))
    for size in layout_sizes:
        layouts = {name: writer for name, writer in OBJ_LAYOUTS.items()
                   if f"{name}-{size // 1000}k.obj" in wanted}
        data = sphere(size, exact=True) if layouts else None
        for name, writer in layouts.items():
            writer(paths[f"{name}-{size // 1000}k.obj"], data)
    if "colors.obj" in wanted:
        write_colored_obj(paths["colors.obj"], big)
    if wanted & {"big.ply", "big.glb", "big.gltf"}:
        scene = io.load(paths["big-vtn.obj"])
        for name in wanted & {"big.ply", "big.glb", "big.gltf"}:
            io.save(scene, paths[name])
    import pymeshlab

    meshes = pymeshlab.MeshSet()
    if wanted & {"big-ascii.ply", "big-positions.ply"}:
        meshes.load_new_mesh(str(paths["big.ply"]))
        if "big-ascii.ply" in wanted:
            meshes.save_current_mesh(str(paths["big-ascii.ply"]), binary=False)
        if "big-positions.ply" in wanted:
            meshes.save_current_mesh(str(paths["big-positions.ply"]), save_vertex_normal=False,
                                     save_wedge_texcoord=False, save_vertex_color=False)
    if "big-colors.ply" in wanted:
        meshes.load_new_mesh(str(paths["colors.obj"]))
        meshes.save_current_mesh(str(paths["big-colors.ply"]), save_vertex_normal=False)
    return {name: path for name, path in paths.items() if name in wanted}


# -- one measurement in a fresh process ---------------------------------------------------

#: Python run by a worker process: ``ACTION`` is a statement on ``PATH`` / ``OUT``;
#: ``SETUP`` prepares what it needs (outside the timing).
WORKER = """
import gc, json, sys, time
from pathlib import Path
PATH, OUT = Path(sys.argv[1]), Path(sys.argv[2])
{setup}
def kib(key):
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
gc.collect()
Path("/proc/self/clear_refs").write_text("5")
before = kib("VmRSS")
start = time.perf_counter()
{action}
seconds = time.perf_counter() - start
print(json.dumps({{"seconds": seconds, "peak": (kib("VmHWM") - before) * 1024,
                   "produced": int(globals().get("produced", 0))}}))
"""

def _file_bytes(path: Path) -> int:
    """The bytes a read of ``path`` takes in: the file, and a ``.gltf``'s ``.bin`` beside it."""
    companion = path.with_suffix(".bin")
    extra = companion.stat().st_size if path.suffix == ".gltf" and companion.exists() else 0
    return path.stat().st_size + extra


ACTIONS = {
    # The format's module is imported beforehand, as trimesh and pymeshlab are.
    ("meshprep", "read"): ("from meshprep import io\nio._module(io.format_of(PATH))",
                           "scene = io.load(PATH)\n"
                           "m = scene.meshes[0]\n"
                           "produced = sum(a.nbytes for a in (m.positions, m.faces, m.normals,"
                           " m.face_groups, *m.attributes.values()))"),
    ("meshprep", "write"): ("from meshprep import io\nscene = io.load(PATH)\nio._module(io.format_of(OUT))",
                            "io.save(scene, OUT, force=True)"),
    ("pymeshlab", "read"): ("import pymeshlab\nmeshes = pymeshlab.MeshSet()",
                            "meshes.load_new_mesh(str(PATH))"),
    ("pymeshlab", "write"): ("import pymeshlab\nmeshes = pymeshlab.MeshSet()\n"
                             "meshes.load_new_mesh(str(PATH))",
                             "meshes.save_current_mesh(str(OUT))"),
    # The same, then on disk as meshprep's outputs are (its atomic unit fsyncs each file):
    # the reference for what durability costs.
    ("pymeshlab", "write+fsync"): ("import os, pymeshlab\nmeshes = pymeshlab.MeshSet()\n"
                                   "meshes.load_new_mesh(str(PATH))",
                                   "meshes.save_current_mesh(str(OUT))\n"
                                   "fd = os.open(OUT, os.O_RDONLY)\nos.fsync(fd)\nos.close(fd)"),
    ("trimesh", "read"): ("import trimesh", "trimesh.load(PATH)"),
    ("trimesh", "write"): ("import trimesh\nscene = trimesh.load(PATH)",
                           "scene.export(OUT)"),
    ("tinyobjloader", "read"): ("import tinyobjloader\nreader = tinyobjloader.ObjReader()",
                                "assert reader.ParseFromFile(str(PATH))\n"
                                "reader.GetAttrib().numpy_vertices()\n"
                                "[s.mesh.numpy_indices() for s in reader.GetShapes()]"),
}


def run_worker(tool: str, op: str, path: Path, out: Path, repeat: int) -> dict | None:
    setup, action = ACTIONS[(tool, op)]
    code = WORKER.format(setup=setup, action=action)
    runs = []
    for _ in range(repeat):
        done = subprocess.run([sys.executable, "-c", code, str(path), str(out)], env=ENV,
                              capture_output=True, text=True)
        if done.returncode != 0:
            print(f"  {tool} {op} {path.name}: failed: {done.stderr.strip().splitlines()[-1:]}")
            return None
        runs.append(json.loads(done.stdout.splitlines()[-1]))
    return {"seconds": statistics.median(r["seconds"] for r in runs),
            "peak": max(r["peak"] for r in runs), "produced": runs[0]["produced"]}


def run_interleaved(tools: tuple[str, ...], op: str, path: Path, outs: tuple[Path, ...],
                    repeat: int, ops: tuple[str, ...] | None = None) -> tuple[dict | None, ...]:
    """:func:`run_worker` for several tools in turn (``ops``: each one's step, ``op`` for
    all where None), one run each at a time (a load that comes and goes then falls on all
    alike), summarized as it does."""
    runs: list[list[dict | None]] = [[] for _ in tools]
    for _ in range(repeat):
        for index, (tool, step, out) in enumerate(zip(tools, ops or (op,) * len(tools), outs)):
            runs[index].append(run_worker(tool, step, path, out, 1))
    return tuple(None if None in found else
                 {"seconds": statistics.median(r["seconds"] for r in found),
                  "peak": max(r["peak"] for r in found), "produced": found[0]["produced"]}
                 for found in runs)


def command_seconds(argv: list[str], repeat: int) -> float:
    """Median wall time of ``argv`` as a fresh process."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(argv, env=ENV, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


PYMESHLAB_REFINE = """
import sys, pymeshlab
theta = float(sys.argv[3])
def dot(i, j):
    length = f"sqrt((nx{i}^2+ny{i}^2+nz{i}^2)*(nx{j}^2+ny{j}^2+nz{j}^2))"
    return f"(nx{i}*nx{j}+ny{i}*ny{j}+nz{i}*nz{j} < {theta!r}*{length})"
meshes = pymeshlab.MeshSet()
meshes.load_new_mesh(sys.argv[1])
meshes.compute_selection_by_condition_per_face(
    condselect=" || ".join(dot(i, j) for i, j in ((0, 1), (1, 2), (2, 0))))
meshes.meshing_surface_subdivision_midpoint(
    iterations=1, threshold=pymeshlab.PercentageValue(0.0), selected=True)
meshes.save_current_mesh(sys.argv[2])
"""


# -- driver -------------------------------------------------------------------------------

def io_rows(paths: dict[str, Path], folder: Path, repeat: int, only: str,
            layout_sizes: list[int]) -> list[dict]:
    rows = []
    plan = [
        ("big-vtn.obj", "read", "pymeshlab"), ("big-vtn.obj", "write", "pymeshlab"),
        ("big-vn.obj", "read", "pymeshlab"), ("big-vn.obj", "write", "pymeshlab"),
        ("small.obj", "read", "pymeshlab"), ("small.obj", "write", "pymeshlab"),
        *((name, op, "pymeshlab") for name in layout_files(layout_sizes) for op in ("read", "write")),
        ("big-positions.ply", "read", "pymeshlab"), ("big-colors.ply", "read", "pymeshlab"),
        ("big-colors.ply", "write", "pymeshlab"),
        ("big.ply", "read", "trimesh"), ("big.ply", "write", "pymeshlab"),
        ("big-ascii.ply", "read", "trimesh"),
        ("big.glb", "read", "trimesh"), ("big.glb", "write", "trimesh"),
        ("big.gltf", "read", "trimesh"), ("big.gltf", "write", "trimesh"),
    ]
    for name, op, other in plan:
        if only not in name or name not in paths:
            continue
        path = paths[name]
        out = folder / f"out-{name}"
        synced = op == "write" and other == "pymeshlab"
        ours, theirs, *durable = run_interleaved(
            ("meshprep", other) + (other,) * synced, op, path,
            (out, folder / f"out-{other}-{name}", folder / f"out-{other}-synced-{name}"),
            repeat, ("write", "write", "write+fsync") if synced else None)
        row = {"file": name, "op": op, "other": other, "meshprep_s": ours and ours["seconds"],
               "other_s": theirs and theirs["seconds"]}
        if ours and theirs:
            row["ratio"] = ours["seconds"] / theirs["seconds"]
        if ours and durable and durable[0]:
            row["other_fsync_s"] = durable[0]["seconds"]
            row["ratio_to_fsynced"] = ours["seconds"] / durable[0]["seconds"]
        if op == "read" and ours:
            budget = 2 * _file_bytes(path) + ours["produced"]
            row["peak_over_budget"] = ours["peak"] / budget
        if op == "read" and name.endswith(".obj"):
            tiny = run_worker("tinyobjloader", "read", path, out, repeat) \
                if _installed("tinyobjloader") else None
            row["tinyobjloader_s"] = tiny and tiny["seconds"]
        rows.append(row)
        print(_format(row), flush=True)
    return rows


def _installed(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def _format(row: dict) -> str:
    def seconds(value: float | None) -> str:
        return "–" if value is None else f"{value:.3f} s"

    text = (f"{row['file']:<20} {row['op']:<6} meshprep {seconds(row['meshprep_s'])}  "
            f"{row['other']} {seconds(row['other_s'])}  ratio {row.get('ratio', float('nan')):.2f}")
    if "ratio_to_fsynced" in row:
        text += (f"  ({row['other']} + fsync {seconds(row['other_fsync_s'])}: "
                 f"ratio {row['ratio_to_fsynced']:.2f})")
    if "peak_over_budget" in row:
        text += f"  peak/(2×file+arrays) {row['peak_over_budget']:.2f}"
    if row.get("tinyobjloader_s"):
        text += f"  tinyobjloader {row['tinyobjloader_s']:.3f} s"
    return text


def startup_rows(repeat: int) -> list[dict]:
    cli = [sys.executable, "-m", "meshprep_cli"]
    numpy = command_seconds([sys.executable, "-c", "import numpy"], repeat)
    rows = []
    for label, argv, target in (("meshprep --help", cli + ["--help"], 1.5),
                                ("meshprep coeffs --theta 0.875", cli + ["coeffs", "--theta", "0.875"],
                                 2.5)):
        seconds = command_seconds(argv, repeat)
        rows.append({"command": label, "seconds": seconds, "numpy_s": numpy,
                     "ratio": seconds / numpy, "target": target})
        print(f"{label:<32} {seconds:.3f} s  import numpy {numpy:.3f} s  ratio {seconds / numpy:.2f}"
              f"  (target ≤ {target})", flush=True)
    return rows


def refine_row(paths: dict[str, Path], folder: Path, repeat: int) -> dict:
    source = paths["big-vn.obj"]
    ours = folder / "refined.obj"
    meshprep = command_seconds([sys.executable, "-m", "meshprep_cli", "refine", str(source), str(ours),
                                "--theta", str(THETA), "--force"], repeat)
    other = command_seconds([sys.executable, "-c", PYMESHLAB_REFINE, str(source),
                             str(folder / "pml-refined.obj"), str(THETA)], repeat)
    print(f"refine {source.name} --theta {THETA}: meshprep {meshprep:.3f} s  pymeshlab script "
          f"{other:.3f} s  ratio {meshprep / other:.2f}", flush=True)
    return {"file": source.name, "meshprep_s": meshprep, "pymeshlab_s": other, "ratio": meshprep / other}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="about 80k faces, one repeat")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--faces", type=int, default=1_300_000)
    parser.add_argument("--obj-faces", default="200000,1000000",
                        help="face counts of the OBJ writer-layout rows, comma-separated")
    parser.add_argument("--json", type=Path, help="also write the rows to this file")
    parser.add_argument("--only", default="", help="only the I/O rows of files whose name has this")
    parser.add_argument("--no-startup", action="store_true", help="leave out start-up and refine")
    args = parser.parse_args()
    faces, repeat = (80_000, 1) if args.quick else (args.faces, args.repeat)
    layout_sizes = [20_000] if args.quick else [int(size) for size in args.obj_faces.split(",")]
    with tempfile.TemporaryDirectory(prefix="bench_io_") as tmp:
        folder = Path(tmp)
        paths = make_inputs(folder, faces, layout_sizes, args.only, not args.no_startup)
        sizes = ", ".join(f"{p.name} {_file_bytes(p) / 1e6:.0f} MB" for p in paths.values() if p.exists())
        print(f"inputs: {sizes}", flush=True)
        result = {"io": io_rows(paths, folder, repeat, args.only, layout_sizes)}
        if not args.no_startup:
            result.update(startup=startup_rows(max(repeat, 5)), refine=refine_row(paths, folder, repeat))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
