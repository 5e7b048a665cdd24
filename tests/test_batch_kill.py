"""Kill a 40-file batch at random moments (SIGKILL, SIGINT, SIGTERM of its process group),
resume it each time, and compare with an uninterrupted run.

After every kill the next run is ``--resume`` (itself killed again, until the last of a
chain finishes). Asserted: every output byte-identical to the uninterrupted run; no
temporary file of its own left by a SIGINT or SIGTERM, none at all after a finished resume; nothing
refined twice (an output recorded as done keeps its inode: it is never written again).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from meshprep.batch import MANIFEST_NAME

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'cli'}", "PYTHONDONTWRITEBYTECODE": "1"}
FILES = 40
KILLS, KILLS_PER_CHAIN = 20, 5
SIGNALS = (signal.SIGKILL, signal.SIGINT, signal.SIGTERM)


def octahedron(scale: float) -> bytes:
    """A small curved mesh (refined in two rounds at Θ = 0.9); ``scale`` makes each distinct."""
    corners = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
    faces = [(1, 3, 5), (3, 2, 5), (2, 4, 5), (4, 1, 5), (3, 1, 6), (2, 3, 6), (4, 2, 6), (1, 4, 6)]
    lines = [f"v {x * scale} {y * scale} {z * scale}" for x, y, z in corners]
    lines += [f"vn {x} {y} {z}" for x, y, z in corners]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in faces]
    return ("\n".join(lines) + "\n").encode()


def command(folder: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "meshprep_cli", "batch", str(folder), "--out", str(out),
            "--theta", "0.9", "--workers", "2", "--shader", "glsl", "--json", *extra]


def outputs(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in out.rglob("*")
            if p.is_file() and p.name != MANIFEST_NAME}


def temporaries(out: Path) -> list[Path]:
    return [p for p in out.rglob("*.tmp")]


def recorded_done(out: Path) -> dict[str, int]:
    """Inode of every file the manifest records as written by a finished entry."""
    path = out / MANIFEST_NAME
    if not path.exists():
        return {}
    inodes = {}
    for entry in json.loads(path.read_text())["files"]:
        if entry["status"] == "ok":
            for name in entry["outputs"]:
                inodes[name] = os.stat(name).st_ino
    return inodes


def manifest_inode(out: Path) -> int | None:
    try:
        return os.stat(out / MANIFEST_NAME).st_ino
    except OSError:
        return None


def wait_for_new_entries(out: Path, process: subprocess.Popen, before: int | None, count: int) -> None:
    """Until the running batch has written its manifest (so it is past Python's start-up,
    whose own Ctrl-C traceback is not meshprep's) and recorded ``count`` files it worked on."""
    deadline = time.monotonic() + 120
    while process.poll() is None and time.monotonic() < deadline:
        try:
            files = json.loads((out / MANIFEST_NAME).read_text())["files"]
        except (OSError, ValueError):
            files = []
        if (manifest_inode(out) not in (None, before)
                and sum(not entry.get("skipped") for entry in files) >= count):
            return
        time.sleep(0.01)


def test_random_kills_then_resume_match_an_uninterrupted_run(tmp_path):
    folder = tmp_path / "in"
    (folder / "sub").mkdir(parents=True)
    for i in range(FILES):
        (folder / ("sub" if i % 3 == 0 else ".") / f"m{i:02d}.obj").write_bytes(octahedron(1 + i / 8))
    reference_out = tmp_path / "reference"
    reference = subprocess.run(command(folder, reference_out), env=ENV, capture_output=True,
                               timeout=300)
    assert reference.returncode == 0, reference.stderr
    expected = outputs(reference_out)
    assert len(expected) == 3 * FILES  # each output, its sidecar and its snippet
    started = time.monotonic()
    rng = random.Random(10)
    kills = chains = 0
    while kills < KILLS:
        assert chains < 3 * KILLS // KILLS_PER_CHAIN, "kills must land while the batch runs"
        out = tmp_path / f"out{chains}"
        chains += 1
        done: dict[str, int] = {}
        for kill in range(KILLS_PER_CHAIN + 1):  # killed runs, then one that finishes
            stale = set(temporaries(out)) if out.exists() else set()  # a SIGKILL's, if any
            before = manifest_inode(out)
            process = subprocess.Popen(command(folder, out, *(("--resume",) if kill else ())),
                                       env=ENV, start_new_session=True,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            sent = rng.choice(SIGNALS)
            if kill < KILLS_PER_CHAIN:
                # Anywhere from start-up to half of what is left, whatever the machine's speed.
                wait_for_new_entries(out, process, before,
                                     rng.randint(0, (FILES - len(done) // 3) // 2))
                time.sleep(rng.uniform(0.0, 0.1))
                if process.poll() is None:
                    os.killpg(process.pid, sent)
                    kills += 1
            # a worker outliving its batch would hold stderr open: a failure, not a hang
            error = process.communicate(timeout=300)[1].decode()
            code = process.returncode
            assert "Traceback" not in error, error
            if sent != signal.SIGKILL and out.exists():
                new = set(temporaries(out)) - stale
                assert not new, f"{sent!r} left {new} (exit status {code}; {error})"
            now = recorded_done(out)
            for name, inode in done.items():  # done before: never written again
                assert now.get(name) == inode, f"{name} was written twice"
            done = now
            if code == 0:
                break
        assert code == 0, error
        assert outputs(out) == expected
        assert not temporaries(out)
        final = json.loads((out / MANIFEST_NAME).read_text())
        assert final["summary"]["ok"] == FILES and final["summary"]["failed"] == 0
    print(f"{kills} kills in {chains} chains, {time.monotonic() - started:.1f} s")


def test_workers_die_with_a_killed_batch(tmp_path):
    """SIGKILL of the batch alone (not its group): its workers follow it at once rather
    than wait for work for ever, holding its standard streams open."""
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(FILES):
        (folder / f"m{i:02d}.obj").write_bytes(octahedron(1 + i / 8))
    out = tmp_path / "out"
    process = subprocess.Popen(command(folder, out), env=ENV, start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_for_new_entries(out, process, None, 2)
    assert process.poll() is None, "the batch must still run"
    os.kill(process.pid, signal.SIGKILL)
    process.communicate(timeout=60)  # EOF on stderr: no worker holds it any more
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.killpg(process.pid, 0)  # anyone left in the batch's process group?
        except ProcessLookupError:
            return
        time.sleep(0.05)
    raise AssertionError("a worker outlived its batch")


# Registered first, so it runs last: after the batch's pool and every other exit handler.
LATE_SIGNAL = """
import atexit, os, runpy, sys, time
signum = int(sys.argv.pop(1))
def late_signal():
    os.kill(os.getpid(), signum)
    time.sleep(1)
atexit.register(late_signal)
runpy.run_module("meshprep_cli", run_name="__main__")
"""


def test_a_signal_while_python_exits_after_a_batch_prints_no_traceback(tmp_path):
    """CI caught a SIGTERM landing in the pool's exit handler: ``SystemExit: 143`` and a traceback."""
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(4):
        (folder / f"m{i}.obj").write_bytes(octahedron(1 + i / 8))
    for sent in (signal.SIGTERM, signal.SIGINT):
        out = tmp_path / f"out-{sent.name}"
        finished = subprocess.run([sys.executable, "-c", LATE_SIGNAL, str(int(sent)),
                                   *command(folder, out)[3:]],
                                  env=ENV, capture_output=True, timeout=300)
        assert finished.stderr.decode() == ""
        assert finished.returncode == -sent  # ended by the signal's default action
        assert json.loads((out / MANIFEST_NAME).read_text())["summary"]["ok"] == 4
        assert not temporaries(out)
