"""``meshprep batch``: folders, bad files mixed in, the Dask path, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main

from meshprep import io
from meshprep.batch import MANIFEST_NAME, collect_inputs, run_batch
from meshprep.pipeline import RefineSettings

GOOD = ["spot.obj", "cube.obj", "duck.glb", "spot.ply"]


@pytest.fixture()
def assets(shared_meshes, tmp_path) -> Path:
    """A folder tree of real meshes with a corrupted, an unreadable and an empty file."""
    root = tmp_path / "assets"
    (root / "sub").mkdir(parents=True)
    for i, name in enumerate(GOOD):
        shutil.copy(shared_meshes / name, root / ("sub" if i % 2 else ".") / name)
    (root / "corrupt.glb").write_bytes(b"glTF\x02\x00\x00\x00garbage")
    (root / "empty.ply").write_bytes(b"")
    (root / "folder.obj").mkdir()  # a folder with a mesh name: not a mesh, skipped
    # Root reads any file whatever its mode; a link to nowhere is unreadable for everyone.
    (root / "unreadable.obj").symlink_to(root / "gone.obj")
    (root / "notes.txt").write_text("not a mesh")
    return root


def test_collect_inputs_finds_meshes_recursively_and_by_glob(assets):
    found = {str(rel) for _, rel in collect_inputs([str(assets)])}
    assert found == {"spot.obj", "sub/cube.obj", "duck.glb", "sub/spot.ply", "corrupt.glb",
                     "empty.ply", "unreadable.obj"}
    by_glob = {str(rel) for _, rel in collect_inputs([str(assets / "**" / "*.obj")])}
    assert by_glob == {"spot.obj", "sub/cube.obj", "unreadable.obj"}
    with pytest.raises(io.MeshprepError, match="no such file"):
        collect_inputs([str(assets / "missing")])


def test_bad_files_are_reported_and_the_rest_complete(assets, tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["batch", str(assets), "--out", str(out), "--theta", "0.875",
                                       "--workers", "2", "--json"])
    assert result.exit_code == 1, result.output
    manifest = json.loads(result.output)
    status = {Path(f["input"]).name: f["status"] for f in manifest["files"]}
    assert status == {"spot.obj": "ok", "cube.obj": "ok", "duck.glb": "ok", "spot.ply": "ok",
                      "corrupt.glb": "failed", "empty.ply": "failed", "unreadable.obj": "failed"}
    errors = {Path(f["input"]).name: f["error"] for f in manifest["files"] if f["status"] == "failed"}
    assert "corrupt.glb" in errors["corrupt.glb"] and "empty" in errors["empty.ply"]
    assert "cannot read" in errors["unreadable.obj"]
    for rel in ("spot.obj", "sub/cube.obj", "duck.glb", "sub/spot.ply"):
        assert io.load(out / rel).meshes[0].tags["theta"] >= 0.875
    assert json.loads((out / MANIFEST_NAME).read_text())["summary"]["failed"] == 3


def test_batch_runs_on_a_dask_cluster(shared_meshes, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for name in GOOD[:2]:
        shutil.copy(shared_meshes / name, folder / name)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        manifest = run_batch([str(folder)], tmp_path / "out", RefineSettings(theta=0.9),
                             scheduler=cluster.scheduler_address)
    assert manifest["summary"]["ok"] == 2 and manifest["summary"]["failed"] == 0
    assert io.load(tmp_path / "out" / "spot.obj").meshes[0].tags["theta"] >= 0.9


def test_resume_after_sigkill_finishes_the_rest(shared_meshes, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(8):
        shutil.copy(shared_meshes / "spot.obj", folder / f"spot{i}.obj")
    out = tmp_path / "out"
    command = [sys.executable, "-m", "meshprep_cli", "batch", str(folder), "--out", str(out),
               "--theta", "0.99", "--workers", "1", "--json"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    manifest = out / MANIFEST_NAME
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if manifest.exists() and json.loads(manifest.read_text())["files"]:
            break
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    done = [f for f in json.loads(manifest.read_text())["files"] if f["status"] == "ok"]
    assert 1 <= len(done) < 8, "the kill should land mid-batch"
    result = subprocess.run(command[:-1] + ["--resume", "--json"], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    final = json.loads(result.stdout)
    assert final["summary"]["ok"] == 8
    assert final["summary"]["skipped"] >= len(done)
    for i in range(8):
        assert io.load(out / f"spot{i}.obj").meshes[0].tags["theta"] >= 0.99
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_resume_redoes_changed_inputs(shared_meshes, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(shared_meshes / "cube.obj", folder / "a.obj")
    out = tmp_path / "out"
    settings = RefineSettings(theta=0.9)
    run_batch([str(folder)], out, settings, workers=1)
    again = run_batch([str(folder)], out, settings, workers=1, resume=True)
    assert again["summary"]["skipped"] == 1
    shutil.copy(shared_meshes / "spot.obj", folder / "a.obj")  # new content, same name
    changed = run_batch([str(folder)], out, settings, workers=1, resume=True)
    assert changed["summary"]["skipped"] == 0 and changed["summary"]["ok"] == 1
    other = run_batch([str(folder)], out, RefineSettings(theta=0.95), workers=1, resume=True)
    assert other["summary"]["skipped"] == 0
