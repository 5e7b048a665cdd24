"""The failure contract of every command, as a table of bad inputs and failure paths.

Each case runs ``python -m meshprep_cli`` in a subprocess, in a folder of its own, and
asserts: the exit status; exactly one stderr line, naming the file; no traceback; every
file that was there before has the same bytes; nothing new is left (a batch that ran
keeps only its manifest). The cases run concurrently (a few at a time) once per session.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest
from conftest import SHARED_MESHES

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'cli'}", "PYTHONDONTWRITEBYTECODE": "1"}

TRI = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n"
#: An octahedron with its vertices' directions as normals: cos φ = 0, refines in 2 rounds.
OCTA = (b"v 1 0 0\nv -1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nv 0 0 -1\n"
        b"vn 1 0 0\nvn -1 0 0\nvn 0 1 0\nvn 0 -1 0\nvn 0 0 1\nvn 0 0 -1\n"
        + b"".join(f"f {a}//{a} {b}//{b} {c}//{c}\n".encode() for a, b, c in [
            (1, 3, 5), (3, 2, 5), (2, 4, 5), (4, 1, 5), (3, 1, 6), (2, 3, 6), (4, 2, 6), (1, 4, 6)]))
PLY_HEAD = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n")
PLY_BIN_HEAD = PLY_HEAD.replace(b"ascii", b"binary_little_endian")
OFF = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
STL_BIN_TRUNCATED = b"\0" * 80 + (10).to_bytes(4, "little") + b"\0" * 50
GARBAGE = bytes(range(256)) * 4
MANIFEST = "out/meshprep-manifest.json"


@dataclass
class Case:
    """One command line that must fail cleanly (run in its own folder, paths relative)."""

    name: str
    argv: list[str]
    files: dict[str, bytes] = field(default_factory=dict)
    code: int = 1
    names: str = "in.obj"             #: the path the one stderr line must name
    match: str = ""                   #: and a phrase it must contain
    setup: Callable[[Path], None] | None = None
    fsize: int | None = None          #: RLIMIT_FSIZE of the command (a full disk)
    allowed: tuple[str, ...] = ()     #: files the command may leave (a batch's manifest)


def refine(name: str, data: bytes, match: str, *extra: str, theta: str = "0.5") -> Case:
    """``refine IN out.obj`` of a bad input ``IN``."""
    return Case(f"refine-{name}-theta-{theta}", ["refine", name, "out.obj", "--theta", theta, *extra],
                {name: data}, names=name, match=match)


def inspect(name: str, data: bytes | None, match: str, code: int = 1) -> Case:
    return Case(f"inspect-{name}", ["inspect", name], {name: data} if data is not None else {},
                names=name, match=match, code=code)


def glb_truncated() -> bytes:
    data = (SHARED_MESHES / "boxtextured.glb").read_bytes()
    return data[: len(data) // 2]


def mkdirs(*paths: str) -> Callable[[Path], None]:
    return lambda folder: [(folder / p).mkdir(parents=True) for p in paths]


def symlink(link: str, to: str) -> Callable[[Path], None]:
    return lambda folder: (folder / link).symlink_to(folder / to)


def hardlink(link: str, to: str) -> Callable[[Path], None]:
    return lambda folder: os.link(folder / to, folder / link)


BAD_INPUTS = [
    # what the file holds (each read by inspect, which loads it as refine and batch do)
    inspect("empty.obj", b"", "empty"),
    inspect("blank.ply", b"  \n\n", "empty"),
    inspect("garbage.obj", GARBAGE, "garbage.obj"),
    inspect("garbage.ply", GARBAGE, "PLY"),
    inspect("garbage.stl", GARBAGE, "not a readable STL file (malformed or truncated data)"),
    inspect("text.stl", b"solid x\nthis is not an stl\nendsolid\n", "STL file (malformed"),
    inspect("garbage.glb", GARBAGE, "GLB"),
    inspect("garbage.gltf", GARBAGE, "GLTF"),
    inspect("notgltf.gltf", b"{}", "gltf"),
    inspect("garbage.off", GARBAGE, "OFF"),
    inspect("truncated.ply", PLY_BIN_HEAD + b"\0" * 10, "PLY"),
    inspect("truncated.glb", glb_truncated(), "truncated.glb"),
    inspect("truncated.stl", STL_BIN_TRUNCATED, "STL"),
    inspect("truncated.off", OFF[:20], "truncated"),
    inspect("obj-named.ply", TRI, "PLY"),
    inspect("ply-named.glb", PLY_HEAD + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "GLB"),
    inspect("glb-named.stl", (SHARED_MESHES / "duck.glb").read_bytes()[:4000], "STL"),
    inspect("mesh.xyz", TRI, "unknown format"),
    inspect("noextension", TRI, "unknown format"),
    inspect("missing.obj", None, "no such file"),
    inspect("range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "range.obj"),
    inspect("negative.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -9 1 2\n", "negative.obj"),
    inspect("zero.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "zero.obj"),
    inspect("range.ply", PLY_HEAD + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "range"),
    inspect("negative.ply", PLY_HEAD + b"0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "negative.ply"),
    inspect("range.off", OFF.replace(b"3 0 1 2", b"3 0 1 5"), "range"),
    inspect("nan.obj", TRI.replace(b"v 1 0 0", b"v nan 0 0"), "NaN"),
    inspect("inf.obj", TRI.replace(b"v 1 0 0", b"v inf 0 0"), "NaN or infinite"),
    inspect("nan.ply", PLY_HEAD + b"0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", "NaN"),
    inspect("inf.off", OFF.replace(b"1 0 0", b"1 inf 0"), "NaN or infinite"),
    inspect("twocorners.obj", b"v 0 0 0\nv 1 0 0\nf 1 2\n", "fewer than 3 corners"),
    inspect("nofaces.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no"),
    inspect("nofaces.ply", PLY_HEAD.replace(b"face 1", b"face 0") + b"0 0 0\n1 0 0\n0 1 0\n",
            "no"),
    inspect("words.obj", b"v a b c\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "words.obj"),
    inspect("missingbuffer.gltf", json.dumps({
        "asset": {"version": "2.0"}, "buffers": [{"uri": "gone.bin", "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}).encode(), "gone.bin"),
    Case("inspect-folder", ["inspect", "folder.obj"], setup=mkdirs("folder.obj"), code=2,
         names="folder.obj", match="directory"),
    Case("inspect-broken-link", ["inspect", "link.obj"], setup=symlink("link.obj", "gone.obj"),
         names="link.obj", match="broken"),
    Case("inspect-plot-exists", ["inspect", "in.obj", "--plot", "p.png"],
         {"in.obj": TRI, "p.png": b"mine"}, names="p.png", match="already exists"),
]

REFINE_FAILURES = [
    refine("opposite.obj", TRI.replace(b"f 1//1 2//1 3//1", b"vn 0 0 -1\nf 1//1 2//2 3//1"),
           "opposite end normals"),
    refine("limit.obj", OCTA, "limit of 9 faces", "--max-faces", "9", theta="0.9"),
    Case("refine-exists", ["refine", "in.obj", "out.obj", "--theta", "0.5"],
         {"in.obj": TRI, "out.obj": b"mine"}, names="out.obj", match="already exists"),
    Case("refine-sidecar-exists", ["refine", "in.obj", "out.obj", "--theta", "0.5"],
         {"in.obj": TRI, "out.obj.meshprep.json": b"{}"}, names="out.obj.meshprep.json",
         match="already exists"),
    Case("refine-snippet-exists", ["refine", "in.obj", "out.glb", "--theta", "0.5", "--shader", "glsl"],
         {"in.obj": TRI, "out.glb.glsl": b"mine"}, names="out.glb.glsl", match="already exists"),
    Case("refine-onto-input", ["refine", "in.obj", "in.obj", "--theta", "0.5", "--force"],
         {"in.obj": TRI}, match="is an input"),
    Case("refine-onto-symlink-of-input", ["refine", "in.obj", "out.obj", "--theta", "0.5", "--force"],
         {"in.obj": TRI}, setup=symlink("out.obj", "in.obj"), names="out.obj", match="is an input"),
    Case("refine-onto-hardlink-of-input", ["refine", "in.obj", "out.obj", "--theta", "0.5", "--force"],
         {"in.obj": TRI}, setup=hardlink("out.obj", "in.obj"), names="out.obj", match="is an input"),
    Case("refine-onto-folder", ["refine", "in.obj", "out.obj", "--theta", "0.5", "--force"],
         {"in.obj": TRI}, setup=mkdirs("out.obj"), code=2, names="out.obj", match="directory"),
    Case("refine-missing-folder", ["refine", "in.obj", "nowhere/out.obj", "--theta", "0.5"],
         {"in.obj": TRI}, names="nowhere/out.obj", match="does not exist"),
    Case("refine-parent-is-file", ["refine", "in.obj", "file/out.obj", "--theta", "0.5"],
         {"in.obj": TRI, "file": b"x"}, names="file/out.obj", match="not a folder"),
    Case("refine-folder-in-way-of-sidecar", ["refine", "in.obj", "out.obj", "--theta", "0.5", "--force"],
         {"in.obj": TRI}, setup=mkdirs("out.obj.meshprep.json"), names="out.obj.meshprep.json",
         match="is a folder"),
    Case("refine-folder-in-way-of-snippet",
         ["refine", "in.obj", "out.glb", "--theta", "0.5", "--shader", "glsl", "--force"],
         {"in.obj": TRI}, setup=mkdirs("out.glb.glsl"), names="out.glb.glsl", match="is a folder"),
    Case("refine-unknown-format", ["refine", "in.obj", "out.xyz", "--theta", "0.5"],
         {"in.obj": TRI}, names="out.xyz", match="unknown format"),
    Case("refine-no-suffix", ["refine", "in.obj", "out", "--theta", "0.5"],
         {"in.obj": TRI}, names="out", match="unknown format"),
    Case("refine-read-only-folder", ["refine", "in.obj", "ro/out.obj", "--theta", "0.5"],
         {"in.obj": TRI}, names="ro/out.obj", match="not writable"),
    Case("refine-full-disk", ["refine", "in.obj", "out.obj", "--theta", "0.5"], {"in.obj": TRI},
         fsize=100, names="out.obj", match="File too large"),
    Case("refine-full-disk-glb", ["refine", "in.obj", "out.glb", "--theta", "0.5", "--shader", "hlsl"],
         {"in.obj": OCTA}, fsize=400, names="out.glb", match="File too large"),
    Case("refine-missing-input", ["refine", "gone.obj", "out.obj", "--theta", "0.5"],
         names="gone.obj", match="no such file"),
    Case("refine-garbage-stl", ["refine", "in.stl", "out.obj", "--theta", "0.5"],
         {"in.stl": GARBAGE}, names="in.stl", match="not a readable STL"),
    Case("refine-truncated-ply", ["refine", "in.ply", "out.ply", "--theta", "0.5"],
         {"in.ply": PLY_BIN_HEAD + b"\0" * 10}, names="in.ply", match="PLY"),
]

USAGE_ERRORS = [  # click's convention: exit 2, and here one line
    Case("usage-missing-out", ["refine", "in.obj", "--theta", "0.5"], {"in.obj": TRI}, code=2,
         names="OUT", match="Missing argument"),
    Case("usage-unknown-option", ["inspect", "in.obj", "--bogus"], {"in.obj": TRI}, code=2,
         names="--bogus", match="No such option"),
    Case("usage-theta-2", ["refine", "in.obj", "o.obj", "--theta", "2"], {"in.obj": TRI}, code=2,
         names="--theta", match="[-1, 1]"),
    Case("usage-theta-nan", ["refine", "in.obj", "o.obj", "--theta", "nan"], {"in.obj": TRI},
         code=2, names="--theta", match="finite"),
    Case("usage-theta-not-a-number", ["refine", "in.obj", "o.obj", "--theta", "abc"],
         {"in.obj": TRI}, code=2, names="--theta", match="abc"),
    Case("usage-workers-zero", ["batch", "in", "--out", "out", "--theta", "0.5", "--workers", "0"],
         {"in/a.obj": TRI}, code=2, names="--workers", match="0"),
    Case("usage-bins-zero", ["inspect", "in.obj", "--bins", "0"], {"in.obj": TRI}, code=2,
         names="--bins", match="0"),
    Case("usage-unknown-command", ["nocommand"], code=2, names="nocommand", match="No such command"),
    Case("usage-batch-format", ["batch", "in", "--out", "out", "--theta", "0.5", "--format", ".xyz"],
         {"in/a.obj": TRI}, code=2, names="--format", match=".xyz"),
    Case("usage-batch-out-is-file", ["batch", "in", "--out", "out", "--theta", "0.5"],
         {"in/a.obj": TRI, "out": b"x"}, code=2, names="out", match="file"),
    Case("usage-render-size", ["render", "in.obj", "o.png", "--size", "0", "10"], {"in.obj": TRI},
         names="0", match="size"),
]


def batch(name: str, files: dict[str, bytes], names: str, match: str, *extra: str,
          setup: Callable[[Path], None] | None = None, ran: bool = True, fsize: int | None = None,
          inputs: tuple[str, ...] = ("in",)) -> Case:
    """``batch INPUTS --out out``; a batch that ran may leave its manifest."""
    return Case(f"batch-{name}", ["batch", *inputs, "--out", "out", "--theta", "0.5", "--workers", "1",
                                  *extra], files, names=names, match=match, setup=setup,
                allowed=(MANIFEST,) if ran else (), fsize=fsize)


BATCH_FAILURES = [
    batch("collision-roots", {"A/m.obj": TRI, "B/m.obj": TRI}, "A/m.obj", "B/m.obj",
          inputs=("A", "B"), ran=False),
    batch("collision-format", {"in/spot.obj": TRI, "in/spot.ply": PLY_HEAD
                               + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"}, "in/spot.ply", "out/spot.glb",
          "--format", ".glb", ran=False),
    replace(batch("out-is-input-folder", {"in/a.obj": TRI}, "in", "never taken", ran=False),
            argv=["batch", "in", "--out", "in", "--theta", "0.5"]),
    batch("output-is-link-to-input", {"in/a.obj": TRI}, "out/a.obj", "is the input", "--force",
          setup=lambda d: (d / "out").mkdir() or (d / "out/a.obj").symlink_to(d / "in/a.obj"),
          ran=False),
    batch("unrelated-existing-output", {"in/cube.obj": TRI, "out/cube.obj": b"mine"}, "out/cube.obj",
          "exists; use --force", "--resume"),
    batch("existing-output-no-resume", {"in/cube.obj": TRI, "out/cube.obj": b"mine"}, "out/cube.obj",
          "exists; use --force"),
    batch("folder-in-way-of-sidecar", {"in/a.obj": TRI}, "out/a.obj.meshprep.json", "is a folder",
          "--force", setup=mkdirs("out/a.obj.meshprep.json")),
    batch("file-in-way-of-subfolder", {"in/sub/a.obj": TRI, "out/sub": b"x"}, "out/sub/a.obj",
          "cannot create folder"),
    batch("snippet-exists", {"in/a.obj": TRI, "out/a.obj.glsl": b"mine"}, "out/a.obj.glsl",
          "exists; use --force", "--shader", "glsl"),
    batch("garbage-file", {"in/bad.obj": GARBAGE}, "in/bad.obj", "bad.obj"),
    batch("empty-file", {"in/empty.ply": b""}, "in/empty.ply", "empty"),
    batch("opposite-normals", {"in/opp.obj": REFINE_FAILURES[0].files["opposite.obj"]}, "in/opp.obj",
          "opposite"),
    batch("broken-link", {}, "in/link.obj", "cannot read",
          setup=lambda d: (d / "in").mkdir() or (d / "in/link.obj").symlink_to(d / "gone.obj")),
    batch("missing-input", {}, "gone", "no such file", inputs=("gone",), ran=False),
    batch("no-meshes", {"in/notes.txt": b"hello"}, "in", "no mesh files", ran=False),
    batch("corrupt-manifest", {"in/a.obj": TRI, MANIFEST: b"{not json"}, MANIFEST,
          "unreadable manifest", ran=False),
    replace(batch("read-only-out", {"in/a.obj": TRI}, "ro", "not writable", ran=False),
            argv=["batch", "in", "--out", "ro", "--theta", "0.5"]),
    batch("full-disk", {"in/a.obj": OCTA}, "out", "File too large", fsize=300, ran=False),
]


CASES = BAD_INPUTS + REFINE_FAILURES + USAGE_ERRORS + BATCH_FAILURES


def snapshot(folder: Path) -> dict[str, bytes | str]:
    """Every file (and link) under ``folder``: relative path -> bytes (a link: its target)."""
    found: dict[str, bytes | str] = {}
    for path in folder.rglob("*"):
        key = str(path.relative_to(folder))
        if path.is_symlink():
            found[key] = os.readlink(path)
        elif path.is_file():
            found[key] = path.read_bytes()
    return found


@contextlib.contextmanager
def read_only_folder(path: Path):
    """A folder no one can write in: a read-only tmpfs as root (root ignores modes), else 0555."""
    path.mkdir()
    if os.geteuid() == 0:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(path)], check=True)
        try:
            yield
        finally:
            subprocess.run(["umount", str(path)], check=True)
    else:
        path.chmod(0o555)
        try:
            yield
        finally:
            path.chmod(0o755)


def _limit(fsize: int | None) -> Callable[[], None] | None:
    if fsize is None:
        return None
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))


def run_case(case: Case, folder: Path) -> tuple[subprocess.CompletedProcess, dict, dict]:
    folder.mkdir(parents=True)
    for name, data in case.files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    if case.setup is not None:
        case.setup(folder)
    with contextlib.ExitStack() as stack:
        if "ro" in case.argv or "ro/out.obj" in case.argv:
            stack.enter_context(read_only_folder(folder / "ro"))
        before = snapshot(folder)
        result = subprocess.run([sys.executable, "-m", "meshprep_cli", *case.argv], cwd=folder,
                                env=ENV, capture_output=True, text=True, timeout=120,
                                preexec_fn=_limit(case.fsize))
        after = snapshot(folder)
    return result, before, after


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, tuple]:
    """Every case run once, three at a time."""
    root = tmp_path_factory.mktemp("contract")
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {case.name: pool.submit(run_case, case, root / case.name) for case in CASES}
    return {name: future.result() for name, future in futures.items()}


def test_the_table_has_at_least_80_distinct_cases():
    assert len({case.name for case in CASES}) == len(CASES) >= 80


@pytest.mark.parametrize("case", CASES, ids=lambda case: case.name)
def test_failure_is_one_line_naming_the_file_and_changes_nothing(case, results):
    result, before, after = results[case.name]
    lines = result.stderr.splitlines()
    assert result.returncode == case.code, result.stderr
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("meshprep: error: "), lines[0]
    assert case.names in lines[0] and case.match in lines[0], lines[0]
    for name, data in before.items():
        assert after.get(name) == data, f"{name} changed"
    left = set(after) - set(before) - set(case.allowed)
    assert not left, f"left behind: {left}"


VALID_ODDITIES = {  # meshes that are odd but valid: refined, tagged, input untouched
    "degenerate.obj": b"v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nvn 0 0 1\n"
                      b"f 1//1 2//1 3//1\nf 1//1 2//1 4//1\n",
    "sliver-zero-normals.obj": b"v 0 0 0\nv 1 0 0\nv 2 0 0\nvn 0 0 0\nf 1//1 2//1 3//1\n",
    "duplicate.obj": TRI + b"f 1//1 2//1 3//1\n",
    "nonmanifold.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nvn 0 0 1\n"
                       b"f 1//1 2//1 3//1\nf 2//1 1//1 4//1\nf 1//1 2//1 5//1\n",
    "nan-normals.obj": TRI.replace(b"vn 0 0 1", b"vn nan 0 1"),
    "long-normals.obj": TRI.replace(b"vn 0 0 1", b"vn 0 0 7"),
    "octahedron.obj": OCTA,
}


@pytest.fixture(scope="module")
def oddities(tmp_path_factory) -> tuple[Path, dict[str, subprocess.CompletedProcess]]:
    folder = tmp_path_factory.mktemp("oddities")
    for name, data in VALID_ODDITIES.items():
        (folder / name).write_bytes(data)

    def one(name: str) -> tuple[subprocess.CompletedProcess, subprocess.CompletedProcess]:
        refine_run = subprocess.run([sys.executable, "-m", "meshprep_cli", "refine", name,
                                     f"out-{name}", "--theta", "0.9", "--json"], cwd=folder,
                                    env=ENV, capture_output=True, text=True, timeout=120)
        inspect_run = subprocess.run([sys.executable, "-m", "meshprep_cli", "inspect", name, "--json"],
                                     cwd=folder, env=ENV, capture_output=True, text=True, timeout=120)
        return refine_run, inspect_run

    with ThreadPoolExecutor(max_workers=3) as pool:
        runs = dict(zip(VALID_ODDITIES, pool.map(one, VALID_ODDITIES)))
    return folder, runs


def strict_json(text: str) -> dict:
    def refuse(constant: str) -> None:
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("name", VALID_ODDITIES)
def test_odd_but_valid_meshes_refine_with_finite_strict_json(name, oddities):
    folder, runs = oddities
    refined, inspected = runs[name]
    assert refined.returncode == 0 and inspected.returncode == 0, refined.stderr + inspected.stderr
    assert "Traceback" not in refined.stderr + inspected.stderr
    assert (folder / name).read_bytes() == VALID_ODDITIES[name]
    report, stats = strict_json(refined.stdout), strict_json(inspected.stdout)
    assert report["theta_achieved"] >= 0.9 and report["max_rel_error_f32"] > 0
    assert -1.0 <= stats["cos_phi"]["min"] <= stats["cos_phi"]["p50"] <= 1.0
    tags = strict_json((folder / f"out-{name}.meshprep.json").read_text())
    assert tags["theta"] >= 0.9
    repaired = report["normals_repaired"]
    assert repaired == (3 if name in ("sliver-zero-normals.obj", "nan-normals.obj") else 0)
    assert (f"{repaired} vertex normal(s)" in refined.stderr) == bool(repaired)


def test_a_nan_tag_is_ignored_and_render_poly_fits_the_measured_cos_phi(tmp_path):
    """A tag whose Θ is NaN claimed Θ = 1 and a bound ~57,000 times too small; a NaN
    normal must count as the worst cos φ, not vanish from the minimum."""
    from meshprep_cli.render_cmd import _poly_glsl

    from meshprep import io

    path = tmp_path / "octa.obj"
    path.write_bytes(OCTA)
    io.save(io.load(path), tmp_path / "tagged.glb")  # untagged: no sidecar needed
    (tmp_path / "octa.obj.meshprep.json").write_text(json.dumps({"version": 1, "theta": float("nan")}))
    scene = io.load(path)
    assert scene.meshes[0].tags is None
    assert any("tag is ignored" in w for w in __import__("meshprep.analysis").analysis.warnings(
        scene.meshes))
    _, note = _poly_glsl(scene.meshes, 2)
    assert "Θ = 0.000000 (its min cos φ;" in note  # the octahedron's measured cos φ is 0
    broken = scene.meshes[0].copy()
    broken.normals[0] = float("nan")
    _, note = _poly_glsl([broken], 2)
    assert "Θ = -0.484375" in note  # the domain limit: nothing is known about that triangle
