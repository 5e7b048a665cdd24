"""The fuzz suite in CI: a few thousand mutants of the shared meshes must each keep the
invariant (tests/fuzz/run.py, docs/robustness.md), and every mutant a run ever found
failing stays a regression test (``regressions.json``, replayed through every command)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fuzz import mutate, run

REGRESSIONS = json.loads((Path(__file__).parent / "regressions.json").read_text())
#: In-process mutants per chunk and chunks (seed 0): 2,000 mutants in all.
CHUNK, CHUNKS = 250, 8
#: Mutants (seed 1) through the real CLI: signals, real stderr, exit codes.
SUBPROCESS = 12


@pytest.mark.parametrize("case", range(len(REGRESSIONS)))
@pytest.mark.parametrize("command", range(len(run.COMMANDS)))
def test_every_mutant_found_so_far_keeps_the_invariant(case: int, command: int) -> None:
    assert run.check(REGRESSIONS[case], command) == []


@pytest.mark.parametrize("case", range(len(REGRESSIONS)))
def test_every_mutant_found_so_far_keeps_it_through_the_real_command(case: int) -> None:
    """In a real process: trimesh's logger and warnings write to the real stderr."""
    assert run.check(REGRESSIONS[case], command=1, via_subprocess=True) == []


@pytest.mark.parametrize("chunk", range(CHUNKS))
def test_mutants_keep_the_invariant(chunk: int) -> None:
    mutants = run.mutants(CHUNK * (chunk + 1), seed=0)[CHUNK * chunk:]
    failures = [(m, p) for m in mutants if (p := run.check(m))]
    assert failures == []


def test_mutants_through_the_real_command_keep_the_invariant() -> None:
    failures = [(m, p) for m in run.mutants(SUBPROCESS, seed=1)
                if (p := run.check(m, via_subprocess=True))]
    assert failures == []


def test_the_mutator_makes_every_kind_from_every_seed() -> None:
    mutants = run.mutants(CHUNK * CHUNKS, seed=0)
    assert {m["seed"] for m in mutants} == set(mutate.SEEDS)
    assert {m["kind"] for m in mutants} == {"json", "delete", "flip", "int32", "truncate",
                                            "token", "line", "draco"}
    assert any(m.get("value") in mutate.OUTSIDE for m in mutants)


def test_the_checker_sees_a_broken_invariant(monkeypatch) -> None:
    """The checks can fail: a second stderr line, and a read outside the input's tree."""
    import sys

    from meshprep.io import gltf

    mutation = {"seed": "boxtextured.glb", "kind": "flip", "target": "boxtextured.glb",
                "offset": 4000, "bit": 0}

    def noisy(path, data):
        print("a library's warning", file=sys.stderr)
        raise gltf.MeshprepError(f"{path}: refused")

    def read_canary(path, data):
        (path.parent.parent / "outside" / "canary.bin").read_bytes()
        raise gltf.MeshprepError(f"{path}: refused")

    monkeypatch.setattr(gltf, "read", noisy)
    assert any("2 stderr lines" in p for p in run.check(mutation, command=0))
    monkeypatch.setattr(gltf, "read", read_canary)
    assert any("outside the input's tree" in p for p in run.check(mutation, command=0))
