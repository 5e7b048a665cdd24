"""Refine whole folders: a local process pool, or an existing Dask distributed cluster.

Every file is one :func:`meshprep.pipeline.refine_file` job. A file that fails is
recorded with its error and the others go on. The manifest ``DIR/meshprep-manifest.json``
is rewritten atomically after every finished file, so a batch killed at any moment
(even by SIGKILL) keeps what it finished; ``resume`` skips files whose output exists and
whose manifest entry was made from the same input content (SHA-256) and settings.
"""

from __future__ import annotations

import glob
import hashlib
import itertools
import json
import os
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from meshprep import __version__, io
from meshprep.errors import MeshprepError
from meshprep.pipeline import RefineSettings, output_suffix, refine_file

MANIFEST_NAME = "meshprep-manifest.json"


def collect_inputs(inputs: Sequence[str]) -> list[tuple[Path, Path]]:
    """Expand files, folders (recursively) and glob patterns into mesh files.

    Returns
    -------
    list of ``(path, relative)`` pairs, sorted by relative path; ``relative`` is the path
    the output keeps under the output folder (relative to the folder or the pattern's
    fixed prefix it was found under, or just the file name for a file given directly)
    """
    found: dict[Path, Path] = {}
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            for file in sorted(path.rglob("*")):
                # Anything with a mesh suffix but a folder: a broken link or an unreadable
                # file is then reported as a failed file, not silently skipped.
                if not file.is_dir() and file.suffix.lower() in io.FORMATS:
                    found.setdefault(file.relative_to(path), file)
        elif path.is_file():
            found.setdefault(Path(path.name), path)
        elif glob.has_magic(item):
            root = _fixed_prefix(item)
            for name in sorted(glob.glob(item, recursive=True)):
                file = Path(name)
                if not file.is_dir():
                    found.setdefault(file.relative_to(root) if root else Path(file.name), file)
        else:
            raise MeshprepError(f"{item}: no such file, folder or matching pattern")
    return sorted(((file, rel) for rel, file in found.items()), key=lambda pair: str(pair[1]))


def _fixed_prefix(pattern: str) -> Path | None:
    """The folders before the first wildcard of a glob pattern."""
    fixed = list(itertools.takewhile(lambda part: not glob.has_magic(part), Path(pattern).parts))
    return Path(*fixed) if fixed else None


def file_digest(path: Path) -> str:
    """SHA-256 of a file's content, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def settings_key(settings: RefineSettings, suffix: str) -> str:
    """A stable digest of everything that decides an output."""
    text = json.dumps({"settings": settings.to_dict(), "suffix": suffix, "version": __version__},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_job(source: str, target: str, settings: RefineSettings, force: bool) -> dict:
    """One file; never raises: failures come back as ``{"status": "failed", "error": ...}``."""
    started = time.perf_counter()
    try:
        report = refine_file(source, target, settings, force=force)
        return {"status": "ok", **report}
    except MeshprepError as error:
        message = str(error)
    except Exception as error:  # noqa: BLE001 - one bad file must not stop the batch
        message = f"internal error: {type(error).__name__}: {error}"
        traceback.print_exc()
    return {"status": "failed", "file": source, "output": target, "error": message,
            "seconds_total": time.perf_counter() - started}


def run_batch(
    inputs: Sequence[str],
    out_dir: str | Path,
    settings: RefineSettings,
    suffix: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Refine every input into ``out_dir``; returns the manifest (also written there).

    Parameters
    ----------
    suffix : output format for every file (e.g. ``".glb"``); None keeps each input's,
        except STL and OFF (they store no normals), which become ``.ply``
    workers : local processes (default: CPU count); ignored with ``scheduler``
    scheduler : address of a Dask distributed scheduler (``tcp://host:port``)
    resume : skip files already done with the same input content and settings
    force : replace outputs that exist but are not in the manifest as done
    progress : called with each finished entry
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = collect_inputs(inputs)
    if not files:
        raise MeshprepError(f"no mesh files found in {', '.join(inputs)}")
    manifest_path = out_dir / MANIFEST_NAME
    previous = _read_manifest(manifest_path) if resume else {}
    entries: dict[str, dict] = {}
    jobs = []
    for source, relative in files:
        target = out_dir / relative.with_suffix(output_suffix(relative, suffix))
        try:
            digest = file_digest(source)
        except OSError as error:
            entries[str(target)] = {"input": str(source), "output": str(target),
                                    "status": "failed", "seconds_total": 0.0,
                                    "error": f"{source}: cannot read: {error.strerror or error}"}
            continue
        key = settings_key(settings, target.suffix)
        entry = {"input": str(source), "output": str(target), "input_sha256": digest,
                 "settings_key": key}
        done = previous.get(str(target))
        if (done and done.get("status") == "ok" and done.get("input_sha256") == digest
                and done.get("settings_key") == key and target.exists()):
            entries[str(target)] = {**done, "skipped": True}
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        # With resume, an output not recorded as done is a leftover of an earlier run.
        jobs.append((entry, str(source), str(target), force or resume))
    started = time.perf_counter()
    manifest = {"generator": {"name": "meshprep", "version": __version__},
                "settings": settings.to_dict(), "files": []}

    def finished(entry: dict, result: dict) -> None:
        entries[entry["output"]] = {**entry, **result}
        manifest["files"] = [entries[k] for k in sorted(entries)]
        io.write_atomic(manifest_path, json.dumps(manifest, indent=2).encode())
        if progress is not None:
            progress(entries[entry["output"]])

    for entry, result in _execute(jobs, settings, workers, scheduler):
        finished(entry, result)
    manifest["files"] = [entries[k] for k in sorted(entries)]
    manifest["summary"] = summarize_manifest(manifest["files"], time.perf_counter() - started)
    io.write_atomic(manifest_path, json.dumps(manifest, indent=2).encode())
    return manifest


def _execute(jobs: list, settings: RefineSettings, workers: int | None,
             scheduler: str | None) -> Iterator[tuple[dict, dict]]:
    if not jobs:
        return
    if scheduler:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError as error:
            raise MeshprepError("--scheduler needs dask.distributed: "
                                "pip install 'meshprep[cluster]'") from error
        try:
            client = Client(scheduler, timeout=10)
        except OSError as error:
            raise MeshprepError(f"cannot reach the Dask scheduler at {scheduler} ({error})") from error
        with client:
            futures = {client.submit(run_job, source, target, settings, force, pure=False): entry
                       for entry, source, target, force in jobs}
            for future in dask_completed(futures):
                yield futures[future], future.result()
        return
    # Imported here: multiprocessing costs every command's start-up ~40 ms otherwise.
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        futures = {pool.submit(run_job, source, target, settings, force): entry
                   for entry, source, target, force in jobs}
        for future in as_completed(futures):
            yield futures[future], future.result()


def _read_manifest(path: Path) -> dict[str, dict]:
    if not path.is_file():
        return {}
    try:
        return {entry["output"]: entry for entry in json.loads(path.read_text())["files"]}
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise MeshprepError(f"{path}: unreadable manifest ({error}); remove it to start over") \
            from error


def summarize_manifest(files: list[dict], seconds: float) -> dict:
    """Totals over a manifest's entries."""
    ok = [f for f in files if f.get("status") == "ok"]
    return {
        "files": len(files),
        "ok": len(ok),
        "failed": sum(f.get("status") == "failed" for f in files),
        "skipped": sum(bool(f.get("skipped")) for f in files),
        "faces_in": sum(f.get("faces_in", 0) for f in ok),
        "faces_out": sum(f.get("faces_out", 0) for f in ok),
        "seconds": seconds,
        "seconds_per_file": sum(f.get("seconds_total", 0.0) for f in ok) / len(ok) if ok else 0.0,
    }
