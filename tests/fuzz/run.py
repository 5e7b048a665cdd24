"""Run mutants (:mod:`.mutate`) through meshprep and check the invariant for each.

The invariant (docs/robustness.md): every command on every mutant either exits 0 with an
output that re-reads and carries a true tag, or exits 1 with exactly one stderr line
``meshprep: error: ...`` naming the input; never a signal, a traceback or an internal
error, a hang over 60 s, more than 1 GB, a file read outside the input's folder tree, a
changed input or a file left behind.

Most mutants run in this process through the click command group (the CLI's own error
handling, without a Python start-up each); ``--subprocess K`` also runs K of them through
the real ``python -m meshprep_cli``, which sees signals, real stderr and exit codes.

    python -m tests.fuzz.run --mutants 20000 --seed 7 [--subprocess 200] [--json out.json]
"""

from __future__ import annotations

import argparse
import builtins
import contextlib
import hashlib
import io
import json
import os
import random
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import mutate

ROOT = Path(__file__).resolve().parents[2]
HANG_SECONDS = 60
MEMORY_BYTES = 1 << 30
#: What each mutant is put through: (name, extra arguments after IN, output name or None).
COMMANDS = [
    ("inspect", ["inspect", "{in}", "--theta", "0.9"], None),
    ("refine-glb", ["refine", "{in}", "{out}", "--theta", "0.9"], "o.glb"),
    ("refine-gltf", ["refine", "{in}", "{out}", "--theta", "0.9", "--shader", "glsl"], "o.gltf"),
    ("refine-ply", ["refine", "{in}", "{out}", "--theta", "0.9"], "o.ply"),
    ("refine-obj", ["refine", "{in}", "{out}", "--theta", "0.9"], "o.obj"),
    # simplify, its Hausdorff measurement (pymeshlab) and the MSFT_lod merge
    ("simplify-lod", ["simplify", "{in}", "{out}", "--theta", "0.9", "--lod", "0.1%,1%"], "o.glb"),
    # the proof between keyframes (its rigid bounds read the node tree and the skins)
    ("inspect-animation", ["inspect", "{in}", "--poses", "animation"], None),
    ("refine-animation", ["refine", "{in}", "{out}", "--theta", "0.9", "--poses", "animation"],
     "o.glb"),
]


class Hang(BaseException):
    """A command ran past :data:`HANG_SECONDS` (not an Exception: the CLI must not catch it)."""


def mutants(count: int, seed: int) -> list[dict]:
    """``count`` mutant descriptions, each from its own generator (``seed``:index)."""
    return [mutate.random_mutation(random.Random(f"{seed}:{i}")) for i in range(count)]


def command_for(mutation: dict) -> int:
    """Which of :data:`COMMANDS` a mutant goes through (fixed by its description)."""
    digest = hashlib.sha256(json.dumps(mutation, sort_keys=True).encode()).digest()
    return digest[0] % len(COMMANDS)


def check(mutation: dict, command: int | None = None, via_subprocess: bool = False) -> list[str]:
    """The invariant's violations for one mutant (empty: it holds)."""
    command = command_for(mutation) if command is None else command
    name, template, output = COMMANDS[command]
    with tempfile.TemporaryDirectory(prefix="meshprep-fuzz-") as folder:
        folder = Path(folder)
        source = mutate.apply(mutation, folder)
        (folder / "out").mkdir()
        target = folder / "out" / output if output else None
        args = [a.format(**{"in": source, "out": target}) for a in template]
        before = _snapshot(folder / "in")
        if via_subprocess:
            code, err, opened, seconds = _run_subprocess(args)
        else:
            code, err, opened, seconds = _run_in_process(args, folder)
        problems = _judge(code, err, source, target, folder, opened, seconds)
        if _snapshot(folder / "in") != before:
            problems.append("an input file changed")
        return [f"{name}: {p}" for p in problems]


def _judge(code: int | None, err: str, source: Path, target: Path | None, folder: Path,
           opened: set[Path], seconds: float) -> list[str]:
    problems = []
    lines = err.strip().splitlines()
    outside = sorted(str(p) for p in opened
                     if not (p.is_relative_to(folder / "in") or p.is_relative_to(folder / "out")))
    if outside:
        problems.append(f"read outside the input's tree: {outside}")
    if seconds > HANG_SECONDS:
        problems.append(f"ran {seconds:.0f} s")
    left = sorted(p.name for p in (folder / "out").rglob("*"))
    if code == 0:
        noise = [line for line in lines if not line.startswith("meshprep: warning: ")]
        if noise:
            problems.append(f"exit 0 with stderr: {noise[:3]}")
        if target is not None:
            problems += _reread(target)
            expected = {target.name, target.name + ".meshprep.json", target.stem + ".bin",
                        target.name + ".glsl"}
            if set(left) - expected:
                problems.append(f"files left besides the output: {sorted(set(left) - expected)}")
    elif code == 1:
        if len(lines) != 1 or not lines[0].startswith("meshprep: error: "):
            problems.append(f"exit 1 with {len(lines)} stderr lines: {lines[:4]}")
        elif source.name not in lines[0]:
            problems.append(f"the line does not name the file: {lines[0]}")
        elif "internal error" in lines[0] or "Traceback" in err:
            problems.append(lines[0])
        if left:
            problems.append(f"files left behind: {left}")
    else:
        problems.append(f"exit {code}: {lines[-3:]}")
    return problems


def _reread(target: Path) -> list[str]:
    """An output must load, and its tag must hold for its normals as they load."""
    from meshprep import io
    from meshprep.analysis import face_cos_phi
    from meshprep.export import DOT_ROUNDING

    try:
        scene = io.load(target)
    except Exception as error:  # noqa: BLE001 - any failure to re-read is the finding
        return [f"the output does not re-read: {type(error).__name__}: {error}"]
    problems = []
    for mesh in scene.meshes:
        if mesh.tags is None:
            if target.suffix.lower() in (".obj", ".ply", ".glb", ".gltf"):
                problems.append(f"mesh {mesh.name!r} of the output has no tag")
            continue
        low = float(face_cos_phi(mesh.normals, mesh.faces)[0].min(initial=1.0))
        if low < mesh.tags["theta"] - DOT_ROUNDING:
            problems.append(f"mesh {mesh.name!r}: tag Θ {mesh.tags['theta']} but min cos φ {low}")
    return problems


def _run_in_process(args: list[str], folder: Path) -> tuple[int | None, str, set[Path], float]:
    from click.testing import CliRunner
    from meshprep_cli.commands import main

    from meshprep.io import common

    common._INPUTS.clear()  # as a fresh process: this mutant's files only
    opened: set[Path] = set()
    real_open = builtins.open

    def watching_open(file, *rest, **kwargs):
        if isinstance(file, str | os.PathLike):
            path = Path(os.path.abspath(file))
            if path.is_relative_to(folder):
                opened.add(Path(os.path.realpath(path)))
        return real_open(file, *rest, **kwargs)

    def hang(signum, frame):
        raise Hang()

    previous = signal.signal(signal.SIGALRM, hang)
    signal.alarm(HANG_SECONDS)
    started = time.perf_counter()
    builtins.open = io.open = watching_open  # pathlib opens through io.open
    try:
        result = CliRunner().invoke(main, args)
        code, err = result.exit_code, result.stderr
        if result.exception is not None and not isinstance(result.exception, SystemExit):
            code, err = None, f"uncaught {type(result.exception).__name__}: {result.exception}"
    except Hang:
        code, err = None, f"hung over {HANG_SECONDS} s"
    finally:
        builtins.open = io.open = real_open
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return code, err, opened, time.perf_counter() - started


def _run_subprocess(args: list[str]) -> tuple[int | None, str, set[Path], float]:
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'cli'}"}
    started = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, "-m", "meshprep_cli", *args], env=env,
                              capture_output=True, text=True, timeout=HANG_SECONDS,
                              preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        return None, f"hung over {HANG_SECONDS} s", set(), time.perf_counter() - started
    code = done.returncode if done.returncode >= 0 else None
    err = done.stderr if done.returncode >= 0 else f"killed by signal {-done.returncode}"
    return code, err, set(), time.perf_counter() - started


def _limit_memory() -> None:
    """In a mutant's process: past 1 GB of heap an allocation fails (an internal error)."""
    resource.setrlimit(resource.RLIMIT_DATA, (MEMORY_BYTES, MEMORY_BYTES))


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run(count: int, seed: int, in_subprocess: int = 0,
        progress: bool = False) -> dict:
    """Check ``count`` mutants in this process and ``in_subprocess`` more through the real
    CLI; a summary with every failure's mutation and problems."""
    started = time.perf_counter()
    failures = []
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    for i, mutation in enumerate(mutants(count + in_subprocess, seed)):
        sub = i >= count
        problems = check(mutation, via_subprocess=sub)
        now = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        if now > MEMORY_BYTES >= peak:
            problems.append(f"the process grew past 1 GB ({now / 2**30:.2f} GiB)")
        peak = now
        if problems:
            failures.append({"mutation": mutation, "subprocess": sub, "problems": problems})
            if progress:
                print(json.dumps(failures[-1]), file=sys.stderr, flush=True)
        if progress and i % 200 == 199:
            print(f"{i + 1} mutants, {len(failures)} failures, "
                  f"{time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
    return {"mutants": count + in_subprocess, "subprocess": in_subprocess, "seed": seed,
            "seconds": time.perf_counter() - started, "failures": failures}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mutants", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--subprocess", type=int, default=0,
                        help="also run this many mutants through the real CLI")
    parser.add_argument("--json", type=Path, help="write the summary here")
    options = parser.parse_args()
    # A safety net for the machine: the in-process checks measure 1 GB themselves.
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_DATA, (4 << 30, 4 << 30))
    summary = run(options.mutants, options.seed, options.subprocess, progress=True)
    text = json.dumps(summary, indent=1)
    if options.json:
        options.json.write_text(text)
    print(f"{summary['mutants']} mutants in {summary['seconds']:.0f} s: "
          f"{len(summary['failures'])} failures")
    sys.exit(1 if summary["failures"] else 0)


if __name__ == "__main__":
    main()
