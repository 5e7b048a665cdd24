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
    manifest = json.loads(result.stdout)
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
        if manifest.exists() and any(f["status"] == "ok"
                                     for f in json.loads(manifest.read_text())["files"]):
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


# ---- issue 10: nothing lost, nothing overwritten, nothing half-written ----

TRI = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n"
SETTINGS = RefineSettings(theta=0.5)


def files_under(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_two_roots_with_one_name_are_refused_before_any_work(tmp_path):
    for root in ("A", "B"):
        (tmp_path / root).mkdir()
        (tmp_path / root / "m.obj").write_bytes(TRI)
    with pytest.raises(io.MeshprepError, match=r"out/m.obj <- .*A/m.obj, .*B/m.obj"):
        run_batch([str(tmp_path / "A"), str(tmp_path / "B")], tmp_path / "out", SETTINGS, workers=1)
    assert not (tmp_path / "out").exists()


def test_two_formats_of_one_name_are_refused_with_one_output_format(shared_meshes, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(shared_meshes / "spot.obj", folder)
    shutil.copy(shared_meshes / "spot.ply", folder)
    with pytest.raises(io.MeshprepError, match=r"spot.glb <- .*spot.obj, .*spot.ply"):
        run_batch([str(folder)], tmp_path / "out", SETTINGS, suffix=".glb", workers=1)
    manifest = run_batch([str(folder)], tmp_path / "out", SETTINGS, workers=1)  # kept apart
    assert manifest["summary"]["ok"] == 2


def test_an_input_folder_as_out_is_never_refined_into_itself(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "spot.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                                      b"property float y\nproperty float z\nelement face 1\n"
                                      b"property list uchar int vertex_indices\nend_header\n"
                                      b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    (folder / "spot.obj").write_bytes(TRI)
    before = files_under(folder)
    for extra in ([], ["--resume"], ["--force"]):
        result = CliRunner().invoke(main, ["batch", str(folder), "--out", str(folder), "--format",
                                           ".obj", "--theta", "0.9", *extra])
        assert result.exit_code == 1 and "never taken" in result.output
    assert files_under(folder) == before


def test_an_output_linked_to_an_input_is_refused_even_with_force(tmp_path):
    folder, out = tmp_path / "in", tmp_path / "out"
    folder.mkdir()
    out.mkdir()
    (folder / "m.obj").write_bytes(TRI)
    (out / "m.obj").symlink_to(folder / "m.obj")
    with pytest.raises(io.MeshprepError, match="is the input"):
        run_batch([str(folder)], out, SETTINGS, workers=1, force=True)
    assert (folder / "m.obj").read_bytes() == TRI


def test_out_inside_the_input_folder_is_not_refined_again(tmp_path, monkeypatch):
    assets = tmp_path / "assets"
    (assets / "sub").mkdir(parents=True)
    (assets / "a.obj").write_bytes(TRI)
    (assets / "sub" / "b.obj").write_bytes(TRI.replace(b"v 0 1 0", b"v 0 2 0"))
    monkeypatch.chdir(assets)
    first = run_batch(["."], "refined", SETTINGS, workers=1)
    again = run_batch(["."], "refined", SETTINGS, workers=1, resume=True)
    assert first["summary"]["ok"] == 2 and again["summary"]["skipped"] == 2
    assert not (assets / "refined" / "refined").exists()
    # Outputs moved elsewhere are known by their digest: never taken as inputs either.
    shutil.copytree(assets / "refined", assets / "copied")
    other = run_batch(["."], "other", SETTINGS, workers=1)
    assert sorted(f["input"] for f in other["files"]) == ["a.obj", "sub/b.obj"]


def test_resume_replaces_only_unchanged_outputs_it_recorded(tmp_path):
    folder, out = tmp_path / "in", tmp_path / "out"
    folder.mkdir()
    out.mkdir()
    (folder / "cube.obj").write_bytes(TRI)
    (folder / "mine.obj").write_bytes(TRI)
    (out / "cube.obj").write_bytes(b"an unrelated file")
    manifest = run_batch([str(folder)], out, SETTINGS, workers=1, resume=True)
    status = {Path(f["input"]).name: f for f in manifest["files"]}
    assert status["cube.obj"]["status"] == "failed"
    assert status["cube.obj"]["error"] == f"{out / 'cube.obj'}: exists; use --force"
    assert (out / "cube.obj").read_bytes() == b"an unrelated file"
    recorded = status["mine.obj"]["outputs"]
    assert set(recorded) == {str(out / "mine.obj"), str(out / "mine.obj.meshprep.json")}
    assert all(len(digest) == 64 for digest in recorded.values())
    # Recorded and unchanged: --resume may redo it (new settings) ...
    redone = run_batch([str(folder / "mine.obj")], out, RefineSettings(theta=0.6), workers=1,
                       resume=True)
    assert redone["summary"]["ok"] == 1 and redone["summary"]["skipped"] == 0
    # ... but not once someone edited it.
    (out / "mine.obj").write_bytes(b"edited by hand")
    edited = run_batch([str(folder / "mine.obj")], out, SETTINGS, workers=1, resume=True)
    assert edited["files"][0]["error"].endswith("exists; use --force")
    assert (out / "mine.obj").read_bytes() == b"edited by hand"
    forced = run_batch([str(folder / "mine.obj")], out, SETTINGS, workers=1, force=True)
    assert forced["summary"]["ok"] == 1


def test_a_batch_killed_before_redoing_a_file_leaves_its_record_for_resume(tmp_path,
                                                                          monkeypatch):
    """A resumed batch redoes a file its manifest recorded (here: new settings) and is
    killed before that file is done: its old record stays in the manifest, so the next
    --resume may still replace those files. (It used to drop the record at the start,
    and the next --resume refused the files as "exists; use --force": a CI run of
    test_batch_kill met it.)"""
    from meshprep import batch

    folder, out = tmp_path / "in", tmp_path / "out"
    folder.mkdir()
    (folder / "mine.obj").write_bytes(TRI)
    first = run_batch([str(folder)], out, SETTINGS, workers=1)
    recorded = first["files"][0]["outputs"]

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(batch, "_run_jobs", killed)
    with pytest.raises(KeyboardInterrupt):
        run_batch([str(folder)], out, RefineSettings(theta=0.6), workers=1, resume=True)
    kept = json.loads((out / MANIFEST_NAME).read_text())["files"]
    assert [entry["outputs"] for entry in kept] == [recorded]
    monkeypatch.undo()
    again = run_batch([str(folder)], out, RefineSettings(theta=0.6), workers=1, resume=True)
    assert again["summary"]["ok"] == 1 and again["summary"]["failed"] == 0


def test_a_batch_removes_its_own_stale_temporaries_only(tmp_path):
    folder, out = tmp_path / "in", tmp_path / "out"
    folder.mkdir()
    (out / "sub").mkdir(parents=True)
    (folder / "a.obj").write_bytes(TRI)
    stale = [out / ".a.obj.k0gs2mum.tmp", out / "sub" / ".x.glb.glsl.abcd_123.tmp",
             out / f".{MANIFEST_NAME}.zz9zz9zz.tmp"]
    kept = [out / ".notes.txt.abcdefgh.tmp", out / "mine.tmp"]
    for path in stale + kept:
        path.write_bytes(b"x")
    run_batch([str(folder)], out, SETTINGS, workers=1)
    assert not any(path.exists() for path in stale)
    assert all(path.exists() for path in kept)


def test_progress_knows_the_total_before_the_first_file(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(3):
        (folder / f"m{i}.obj").write_bytes(TRI)
    (folder / "bad.obj").write_bytes(b"garbage")
    events = []
    run_batch([str(folder)], tmp_path / "out", SETTINGS, workers=1,
              start=lambda total: events.append(("start", total)),
              progress=lambda entry: events.append(("file", entry["status"])))
    assert events[0] == ("start", 4) and len(events) == 5


def test_a_folder_in_the_way_of_a_sidecar_fails_that_file_without_a_traceback(tmp_path):
    folder, out = tmp_path / "in", tmp_path / "out"
    folder.mkdir()
    (out / "a.obj.meshprep.json").mkdir(parents=True)
    (folder / "a.obj").write_bytes(TRI)
    (folder / "b.obj").write_bytes(TRI)
    result = subprocess.run([sys.executable, "-m", "meshprep_cli", "batch", str(folder), "--out",
                             str(out), "--theta", "0.5", "--workers", "1", "--force"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert result.stderr.splitlines() == [f"meshprep: error: {out / 'a.obj.meshprep.json'}: is a "
                                          "folder; cannot write a file there"]
    assert not (out / "a.obj").exists() and (out / "b.obj").exists()


def test_a_unit_whose_second_rename_fails_leaves_every_target_as_it_was(tmp_path, monkeypatch):
    old, new = tmp_path / "old.obj", tmp_path / "new.obj.meshprep.json"
    old.write_bytes(b"old content")
    real_replace = os.replace
    calls = []

    def failing_second(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(io.os, "replace", failing_second)
    with pytest.raises(io.MeshprepError, match="new.obj.meshprep.json: cannot write: No space left"):
        io.write_atomic_group({old: b"new content", new: b"{}"}, force=True)
    monkeypatch.setattr(io.os, "replace", real_replace)
    assert old.read_bytes() == b"old content" and not new.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.obj"]


def test_an_unwritable_companion_leaves_no_output(tmp_path):
    (tmp_path / "out.glb.glsl").mkdir()
    source = tmp_path / "in.obj"
    source.write_bytes(TRI)
    from meshprep.pipeline import refine_file

    with pytest.raises(io.MeshprepError, match="out.glb.glsl: is a folder"):
        refine_file(source, tmp_path / "out.glb", RefineSettings(theta=0.5, shader="glsl"), force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.obj", "out.glb.glsl"]


def test_workers_side_by_side_share_the_memory_for_their_face_limits(shared_meshes, tmp_path,
                                                                      monkeypatch):
    """Each of N workers plans its default face limit for 1/N of the available memory:
    a file that fits alone fails, saying why, when two are refined side by side."""
    from meshprep.pipeline import BYTES_PER_FACE
    from meshprep.refine import limits, refine

    (spot,) = io.load(shared_meshes / "spot.obj").meshes
    needed = refine(spot, 0.99)[0].face_count
    columns = sum(values.shape[1] for values in spot.attributes.values())
    per_face = BYTES_PER_FACE["ply"] + limits.BYTES_PER_ATTRIBUTE_COLUMN * columns
    available = int(1.4 * needed * per_face / limits.MEMORY_SHARE)
    monkeypatch.setattr(limits, "available_memory", lambda: available)  # forked along
    inputs = tmp_path / "in"
    inputs.mkdir()
    for index in range(2):
        shutil.copy(shared_meshes / "spot.obj", inputs / f"spot{index}.obj")
    settings = RefineSettings(theta=0.99)
    alone = run_batch([str(inputs)], tmp_path / "alone", settings, suffix=".ply", workers=1)
    assert alone["summary"]["failed"] == 0
    paired = run_batch([str(inputs)], tmp_path / "paired", settings, suffix=".ply", workers=2)
    assert paired["summary"]["failed"] == 2
    assert all("of memory available" in entry["error"] for entry in paired["files"])


def test_dask_workers_get_the_batch_s_permission_for_outside_uris(tmp_path):
    # Dask workers are other processes: the permission travels with each job, not by fork.
    from hostile_files import TRI_BLOB, tri_document

    (tmp_path / "secret.bin").write_bytes(TRI_BLOB)
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "m.gltf").write_text(json.dumps(tri_document("../secret.bin")))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        refused = run_batch([str(folder)], tmp_path / "refused", RefineSettings(theta=0.5),
                            scheduler=cluster.scheduler_address)
        io.allow_outside_uris(True)
        try:
            allowed = run_batch([str(folder)], tmp_path / "allowed", RefineSettings(theta=0.5),
                                scheduler=cluster.scheduler_address)
        finally:
            io.allow_outside_uris(False)
    (failed,) = refused["files"]
    assert failed["status"] == "failed" and "outside the input's folder" in failed["error"]
    assert allowed["summary"]["ok"] == 1, allowed["files"]


def test_a_simplifying_batch_writes_what_simplify_writes(assets, tmp_path):
    """``batch --max-distance``: every good file becomes the very bytes ``meshprep simplify``
    writes for it (tags true, fewer faces than the refining batch's), bad files fail in one
    line each; --resume skips them with the same budget and redoes them with another, and a
    refining batch's records are not taken for a simplifying one's."""
    out = tmp_path / "out"
    arguments = ["batch", str(assets), "--out", str(out), "--theta", "0.875", "--workers", "2"]
    result = CliRunner().invoke(main, [*arguments, "--max-distance", "0.5%", "--json"])
    assert result.exit_code == 1, result.output
    manifest = json.loads(result.stdout)
    assert manifest["settings"]["max_distance"] == "0.5%"
    status = {Path(f["input"]).name: f["status"] for f in manifest["files"]}
    assert status == {"spot.obj": "ok", "cube.obj": "ok", "duck.glb": "ok", "spot.ply": "ok",
                      "corrupt.glb": "failed", "empty.ply": "failed", "unreadable.obj": "failed"}
    done = [f for f in manifest["files"] if f["status"] == "ok"]
    written = {f["output"]: Path(f["output"]).read_bytes() for f in done}
    # (before this process loads any output: a file it loaded is an input, never replaced)
    again = json.loads(CliRunner().invoke(main, [*arguments, "--max-distance", "0.5%", "--resume",
                                                 "--json"]).stdout)
    assert {f.get("skipped", False) for f in again["files"] if f["status"] == "ok"} == {True}
    other = json.loads(CliRunner().invoke(main, [*arguments, "--max-distance", "2%", "--resume",
                                                 "--json"]).stdout)
    assert {f.get("skipped", False) for f in other["files"] if f["status"] == "ok"} == {False}
    as_refine = json.loads(CliRunner().invoke(main, [*arguments, "--resume", "--json"]).stdout)
    assert {f.get("skipped", False) for f in as_refine["files"] if f["status"] == "ok"} == {False}
    refined = tmp_path / "refined"
    CliRunner().invoke(main, ["batch", str(assets), "--out", str(refined), "--theta", "0.875",
                              "--workers", "1"])
    for entry in done:
        alone = tmp_path / "alone" / Path(entry["output"]).relative_to(out)
        alone.parent.mkdir(parents=True, exist_ok=True)
        result = CliRunner().invoke(main, ["simplify", entry["input"], str(alone), "--theta",
                                           "0.875", "--max-distance", "0.5%"])
        assert result.exit_code == 0, result.output
        assert written[entry["output"]] == alone.read_bytes(), entry["output"]
        assert entry["faces_out"] == sum(m.face_count for m in io.load(alone).meshes)
        plain = refined / Path(entry["output"]).relative_to(out)
        assert entry["faces_out"] <= sum(m.face_count for m in io.load(plain).meshes)
        assert entry["hausdorff"] <= entry["max_distance"]
    assert CliRunner().invoke(main, ["check", str(tmp_path / "alone")]).exit_code == 0


@pytest.mark.parametrize("options, message", [
    (["--theta", "0.9", "--max-distance", "0"], "positive finite"),
    (["--theta", "0.9", "--max-distance", "x%"], "not a number or a percentage"),
    (["--theta", "auto", "--max-distance", "1%"], "a number for Θ"),
    (["--theta", "0.9", "--poses", "animation", "--max-distance", "1%"], "keyframes"),
    (["--theta", "0.9", "--compress", "draco", "--max-distance", "1%"], "--compress"),
])
def test_a_simplifying_batch_simplify_would_refuse_is_refused_before_any_work(assets, tmp_path,
                                                                             options, message):
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["batch", str(assets), "--out", str(out), *options])
    assert result.exit_code == 1 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()
