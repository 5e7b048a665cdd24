"""Ctrl-C and SIGTERM end a command in one line, wherever in Python they land."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: ``meshprep refine`` with a finalizer that receives the signal's exception while the
#: input loads: Python calls ``sys.unraisablehook`` there, which by default prints a
#: traceback and drops the interrupt (found by tests/test_batch_kill.py on a loaded machine).
SCRIPT = """
import sys
import meshprep.io
from meshprep_cli.commands import run

raised = {raised}
loading = meshprep.io.load

class Dropped:
    def __del__(self):
        raise raised

def load(*args, **kwargs):
    Dropped()
    return loading(*args, **kwargs)

meshprep.io.load = load
sys.argv = ["meshprep", "refine", sys.argv[1], sys.argv[2], "--theta", "0.9"]
run()
"""


@pytest.mark.parametrize(("raised", "code", "stderr"), [
    ("KeyboardInterrupt()", 130, "meshprep: interrupted\n"),
    (f"SystemExit({128 + signal.SIGTERM})", 128 + signal.SIGTERM, ""),  # (SIGTERM's handler)
])
def test_an_interrupt_in_a_finalizer_ends_the_command_in_one_line(shared_meshes, tmp_path,
                                                                  raised, code, stderr):
    out = tmp_path / "spot.ply"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "cli")])}
    result = subprocess.run([sys.executable, "-c", SCRIPT.format(raised=raised),
                             str(shared_meshes / "spot.obj"), str(out)],
                            capture_output=True, text=True, env=env, timeout=120)
    assert (result.returncode, result.stderr) == (code, stderr)
    assert list(tmp_path.iterdir()) == []  # nothing written: the interrupt was not lost


def test_other_exceptions_in_a_finalizer_are_still_reported(tmp_path):
    """Only interrupts are delivered again: a finalizer's own bug stays visible."""
    script = ("import sys\nfrom meshprep_cli.app import _deliver_again\n"
              "sys.unraisablehook = _deliver_again\n"
              "class Broken:\n    def __del__(self):\n        raise ValueError('in a finalizer')\n"
              "Broken()\nprint('went on')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "cli")])}
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            env=env, timeout=60)
    assert result.returncode == 0 and result.stdout == "went on\n"
    assert "ValueError: in a finalizer" in result.stderr
