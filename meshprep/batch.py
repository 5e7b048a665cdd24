"""Refine (or simplify) whole folders: a local process pool, or an existing Dask
distributed cluster.

Every file is one :func:`meshprep.pipeline.refine_file` job (with a distance budget, one
:func:`meshprep.simplify.simplify_file` job). A file that fails is
recorded with its error and the others go on. The manifest ``DIR/meshprep-manifest.json``
is rewritten atomically after every finished file and records the SHA-256 of every file
each job wrote, so a batch killed at any moment (even by SIGKILL) keeps what it finished.

What a batch guarantees, checked before any work:

- two inputs never map to one output (the batch is refused, listing them);
- no output is an input, and no file under ``--out`` or recorded as an output by a
  manifest (``--out``'s, or one found in an input folder) is ever taken as an input;
- an existing file is replaced only with ``force``, or with ``resume`` when the manifest
  recorded it as written by meshprep and its content is unchanged since; any other
  existing file is left alone and its input reported as failed;
- an output and its companions appear together or not at all: a worker leaves them as
  temporary files, this process records their digests, then renames them; temporary
  files of a killed batch are removed when the next batch into ``--out`` starts.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import itertools
import json
import os
import signal
import stat
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from functools import partial
from pathlib import Path

from meshprep import __version__, io
from meshprep.errors import MeshprepError, out_of_memory
from meshprep.pipeline import RefineSettings, output_files, output_suffix, refine_file

MANIFEST_NAME = "meshprep-manifest.json"

#: prctl(2) option: the signal a process gets when its parent dies (Linux).
PR_SET_PDEATHSIG = 1

#: The signals that stop a batch: the batch handles them, its workers ignore them.
INTERRUPTS = {signal.SIGINT, signal.SIGTERM}

#: Manifest entries with these statuses have outputs meshprep wrote (``committing``: the
#: digests were recorded just before the renames; the files say whether they happened).
WRITTEN = ("ok", "committing")


def collect_inputs(inputs: Sequence[str], exclude: Path | None = None) -> list[tuple[Path, Path]]:
    """Expand files, folders (recursively) and glob patterns into mesh files.

    Files under ``exclude`` (a batch's ``--out``) are never taken.

    Returns
    -------
    list of ``(path, relative)`` pairs, sorted by relative path; ``relative`` is the path
    the output keeps under the output folder (relative to the folder or the pattern's
    fixed prefix it was found under, or just the file name for a file given directly).
    Several inputs may share a ``relative``: :func:`plan_batch` refuses them.
    """
    found: list[tuple[Path, Path]] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            for file in sorted(path.rglob("*")):
                # Anything with a mesh suffix but a folder: a broken link or an unreadable
                # file is then reported as a failed file, not silently skipped.
                if not file.is_dir() and file.suffix.lower() in io.FORMATS:
                    found.append((file, file.relative_to(path)))
        elif path.is_file():
            found.append((path, Path(path.name)))
        elif glob.has_magic(item):
            root = _fixed_prefix(item)
            for name in sorted(glob.glob(item, recursive=True)):
                file = Path(name)
                if not file.is_dir():
                    found.append((file, file.relative_to(root) if root else Path(file.name)))
        else:
            raise MeshprepError(f"{item}: no such file, folder or matching pattern")
    unique: dict[Path, tuple[Path, Path]] = {}
    for file, relative in found:  # one file reached twice (a folder and a pattern) counts once
        if exclude is None or not _is_under(file, exclude):
            unique.setdefault(Path(os.path.abspath(file)), (file, relative))
    return sorted(unique.values(), key=lambda pair: (str(pair[1]), str(pair[0])))


def _is_under(path: Path, folder: Path) -> bool:
    return Path(os.path.realpath(path)).is_relative_to(os.path.realpath(folder))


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


def settings_key(settings: RefineSettings, suffix: str,
                 max_distance: float | str | None = None) -> str:
    """A stable digest of everything that decides an output."""
    text = json.dumps({"settings": _recorded(settings, max_distance), "suffix": suffix,
                       "version": __version__}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _recorded(settings: RefineSettings, max_distance: float | str | None) -> dict:
    """The settings as a manifest records them (the distance budget of a simplifying
    batch too; a refining batch's keys stay what they were)."""
    return {**settings.to_dict(), **({"max_distance": max_distance} if max_distance is not None
                                     else {})}


def run_job(source: str, target: str, settings: RefineSettings, force: bool,
            memory_share: float = 1.0, outside_uris: bool | None = None,
            max_distance: float | str | None = None) -> dict:
    """One file, its outputs left staged; never raises for a file's problem.

    ``memory_share``: this job's part of the machine's memory (:func:`refine_file`).
    ``outside_uris``: the batch's :func:`~meshprep.io.allow_outside_uris`, for a worker
    that does not share its memory (Dask's); None leaves the worker's own.
    ``max_distance``: simplify within it (:func:`meshprep.simplify.simplify_file`)
    instead of refining only.

    Failures come back as ``{"status": "failed", "error": ...}``; an interruption
    (KeyboardInterrupt, SystemExit) propagates.
    """
    started = time.perf_counter()
    if outside_uris is not None:
        io.allow_outside_uris(outside_uris)
    try:
        if max_distance is None:
            report = refine_file(source, target, settings, force=force, keep_staged=True,
                                 memory_share=memory_share)
        else:
            from meshprep.simplify import simplify_file

            report = simplify_file(source, target, settings, max_distance, force=force,
                                   keep_staged=True)
            report["seconds_total"] = time.perf_counter() - started
        return {"status": "ok", **report}
    except MeshprepError as error:
        message = str(error)
    except OSError as error:
        message = f"{error.filename or source}: {error.strerror or error}"
    except MemoryError:
        message = str(out_of_memory(source))
    except Exception as error:  # noqa: BLE001 - one bad file must not stop the batch
        message = f"{source}: internal error: {type(error).__name__}: {error}"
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
    start: Callable[[int], None] | None = None,
    max_distance: float | str | None = None,
) -> dict:
    """Refine every input into ``out_dir``; returns the manifest (also written there).

    Parameters
    ----------
    suffix : output format for every file (e.g. ``".glb"``); None keeps each input's,
        except STL and OFF (they store no normals), which become ``.ply``
    workers : local processes (default: CPU count); ignored with ``scheduler``
    scheduler : address of a Dask distributed scheduler (``tcp://host:port``)
    resume : skip files already done with the same input content and settings, and
        replace outputs the manifest recorded as meshprep's own, unchanged since
    force : replace any existing output (never an input)
    progress : called with each finished entry
    start : called once, before the work, with the number of entries (files) in total
    max_distance : simplify every file within this distance (a length, or a share of each
        file's bounding-box diagonal as ``"0.1%"``) after refining it where it fails Θ
        (:func:`meshprep.simplify.simplify_file`); None: refine only
    """
    out_dir = Path(out_dir)
    if max_distance is not None:  # a budget or settings simplify refuses: before any work
        from meshprep.simplify import check_settings, distance_budget

        distance_budget(max_distance, [])
        check_settings(settings, [settings.theta], None)
    manifest_path = out_dir / MANIFEST_NAME
    previous = _read_manifest(manifest_path)
    entries, jobs, left_out = plan_batch(inputs, out_dir, settings, suffix, previous, resume,
                                         force, max_distance)
    _prepare_folder(out_dir)
    with _only_batch(out_dir):
        manifest = _run_planned(out_dir, manifest_path, previous, entries, jobs, settings,
                                workers, scheduler, progress, start, max_distance)
    if left_out:
        manifest["left_out"] = left_out
        _write_json(manifest_path, manifest)
    return manifest


@contextlib.contextmanager
def _only_batch(out_dir: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out_dir`` (flock(2) on the folder itself: nothing is
    left behind): a second batch into it at once is refused, not interleaved."""
    import fcntl

    handle = os.open(out_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            raise MeshprepError(f"{out_dir}: another batch is writing into this folder; "
                                "wait for it to finish") from error
        yield
    finally:
        os.close(handle)


def _run_planned(out_dir: Path, manifest_path: Path, previous: dict, entries: dict, jobs: list,
                 settings: RefineSettings, workers: int | None, scheduler: str | None,
                 progress: Callable[[dict], None] | None,
                 start: Callable[[int], None] | None,
                 max_distance: float | str | None) -> dict:
    """:func:`run_batch` once it is planned and holds ``out_dir``."""
    io.check_targets([manifest_path], force=True)
    remove_stale_temps(out_dir)
    for job in list(jobs):  # an output folder that cannot be made fails its file only
        entry, target = job[0], Path(job[2])
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            jobs.remove(job)
            entries[str(target)] = {**entry, "status": "failed", "seconds_total": 0.0,
                                    "error": f"{target}: cannot create folder {target.parent}: "
                                             f"{error.strerror or error}"}
    if start is not None:
        start(len(entries) + len(jobs))
    started = time.perf_counter()
    # Outputs of earlier batches into this folder that this one does not touch stay known;
    # so do the records of files this one redoes, until their new records replace them
    # (a batch killed before redoing one leaves its files known to the next --resume).
    redone = {job[0]["output"] for job in jobs}
    earlier = [entry for output, entry in sorted(previous.items())
               if output not in entries and output not in redone]
    until_redone = {output: previous[output] for output in redone
                    if previous.get(output, {}).get("status") in WRITTEN}
    manifest = {"generator": {"name": "meshprep", "version": __version__},
                "settings": _recorded(settings, max_distance), "files": [], "earlier": earlier}

    def record(entry: dict | None = None) -> None:
        if entry is not None:
            entries[entry["output"]] = entry
        known = {**until_redone, **entries}
        manifest["files"] = [known[k] for k in sorted(known)]
        _write_json(manifest_path, manifest)

    record()
    for entry in list(entries.values()) if progress is not None else []:
        progress(entry)
    try:
        _run_jobs(jobs, partial(run_job, settings=settings, max_distance=max_distance),
                  workers, scheduler, entries, record, progress)
    except BaseException:
        # Interrupted: the workers have stopped; what they staged and nobody committed,
        # or left half-written, goes (the manifest keeps what was finished).
        remove_stale_temps(out_dir)
        raise
    manifest["files"] = [entries[k] for k in sorted(entries)]
    manifest["summary"] = summarize_manifest(manifest["files"], time.perf_counter() - started)
    _write_json(manifest_path, manifest)
    return manifest


def _run_jobs(jobs: list, work: Callable[..., dict], workers: int | None, scheduler: str | None,
              entries: dict[str, dict], record: Callable[[dict], None],
              progress: Callable[[dict], None] | None) -> None:
    """Run the jobs (each file through ``work``: :func:`run_job` with the batch's settings),
    committing each one's staged outputs once its digests are recorded."""
    with contextlib.closing(_execute(jobs, work, workers, scheduler)) as results:
        for entry, result in results:
            staged = result.pop("staged", None)
            done = {**entry, **result}
            if staged is not None:
                # One manifest write per file: this one's digests before its files appear
                # (with every entry finished before it); the next write records it done.
                record({**done, "status": "committing"})
                try:
                    io.commit(staged)
                except MeshprepError as error:
                    done = {**done, "status": "failed", "error": str(error)}
                    done.pop("outputs", None)
            entries[done["output"]] = done
            if progress is not None:
                progress(done)


def plan_batch(inputs: Sequence[str], out_dir: Path, settings: RefineSettings, suffix: str | None,
               previous: dict[str, dict], resume: bool, force: bool,
               max_distance: float | str | None = None) -> tuple[dict[str, dict], list]:
    """Decide, before any work, what every input becomes.

    Returns
    -------
    entries : manifest entries decided now (skipped, or failed before the work), by output
    jobs : ``(entry, source, target, force)`` for :func:`run_job`
    left_out : inputs not taken because a manifest records them (by path or content) as
        a batch's output; the manifest lists them under ``left_out``

    Raises :class:`MeshprepError` for a batch that must not start: no inputs, two inputs
    mapping to one output, an output that is an input.
    """
    known = [previous] + [_found_manifest(path) for item in inputs if Path(item).is_dir()
                          for path in Path(item).rglob(MANIFEST_NAME)]
    outputs = [entry.get("outputs", {}) for manifest in known for entry in manifest.values()]
    recorded = {sha for written in outputs for sha in written.values()}
    recorded_paths = {os.path.abspath(path) for written in outputs for path in written}
    found = collect_inputs(inputs, exclude=out_dir)
    files = [(source, relative) for source, relative in found
             if os.path.abspath(source) not in recorded_paths]
    left_out = [str(source) for source, _ in found if os.path.abspath(source) in recorded_paths]
    targets: dict[Path, list[Path]] = {}
    for source, relative in files:
        targets.setdefault(out_dir / relative.with_suffix(output_suffix(relative, suffix)),
                           []).append(source)
    _refuse_clashes(targets, settings)
    _refuse_inputs_as_targets(targets, settings)
    entries: dict[str, dict] = {}
    jobs = []
    for target, (source,) in sorted(targets.items()):
        entry = {"input": str(source), "output": str(target)}
        try:
            if not stat.S_ISREG(os.stat(source).st_mode):  # a FIFO would block the digest
                entries[str(target)] = {**entry, "status": "failed", "seconds_total": 0.0,
                                        "error": f"{source}: not a regular file"}
                continue
            entry["input_sha256"] = digest = file_digest(source)
        except OSError as error:
            entries[str(target)] = {**entry, "status": "failed", "seconds_total": 0.0,
                                    "error": f"{source}: cannot read: {error.strerror or error}"}
            continue
        if digest in recorded:  # a manifest's output found again: never refined again
            left_out.append(str(source))
            continue
        entry["settings_key"] = key = settings_key(settings, target.suffix, max_distance)
        done = previous.get(str(target), {})
        owned = done.get("outputs", {})
        planned = output_files(target, settings)
        existing = [path for path in planned if os.path.lexists(path)]
        unchanged = all(path.is_file() and owned.get(str(path)) == file_digest(path)
                        for path in existing)
        if (resume and done.get("status") in WRITTEN and owned and unchanged
                and done.get("input_sha256") == digest
                and done.get("settings_key") == key and all(map(os.path.lexists, owned))):
            entries[str(target)] = {**done, "status": "ok", "skipped": True}
            continue
        if existing and not (force or (resume and unchanged)):
            hint = "--resume or --force" if owned and unchanged else "--force"
            entries[str(target)] = {**entry, "status": "failed", "seconds_total": 0.0,
                                    "error": f"{existing[0]}: exists; use {hint}",
                                    **({"outputs": owned} if owned and unchanged else {})}
            continue
        jobs.append((entry, str(source), str(target), bool(existing)))
    if not entries and not jobs:
        raise MeshprepError(f"no mesh files found in {', '.join(inputs)} (files under {out_dir} "
                            "and outputs recorded in its manifest are never taken)")
    return entries, jobs, sorted(left_out)


def _refuse_clashes(targets: dict[Path, list[Path]], settings: RefineSettings) -> None:
    """No file may be written from two inputs: not one output, and not two outputs or
    companions whose names differ only in case (``m.gltf`` and ``m.GLTF`` both write
    ``m.bin``; on a case-insensitive file system ``M.obj`` is ``m.obj``)."""
    writers: dict[str, set[Path]] = {}
    for target, sources in targets.items():
        for path in output_files(target, settings):
            writers.setdefault(str(path).casefold(), set()).update(sources)
    clashes = {name: sources for name, sources in writers.items() if len(sources) > 1}
    if clashes:
        listed = "; ".join(f"{name} <- {', '.join(sorted(map(str, sources)))}"
                           for name, sources in sorted(clashes.items()))
        raise MeshprepError(f"{len(clashes)} output file(s) would each be written from several "
                            f"inputs ({listed}); rename them or batch them separately")


def _refuse_inputs_as_targets(targets: dict[Path, list[Path]], settings: RefineSettings) -> None:
    """No output (or companion) may be an input, by path or by link."""
    inodes = {}
    for sources in targets.values():
        for source in sources:
            with contextlib.suppress(OSError):
                info = os.stat(source)
                inodes[(info.st_dev, info.st_ino)] = source
    for target in targets:
        for path in output_files(target, settings):
            with contextlib.suppress(OSError):
                info = os.stat(path)
                if (info.st_dev, info.st_ino) in inodes:
                    raise MeshprepError(f"{path}: is the input {inodes[info.st_dev, info.st_ino]}; "
                                        "write the outputs to another --out")


def _prepare_folder(out_dir: Path) -> None:
    """Create ``out_dir`` and make sure files can be written in it."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise MeshprepError(f"{out_dir}: cannot create the output folder: "
                            f"{error.strerror or error}") from error
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise MeshprepError(f"{out_dir}: the output folder is not writable")


def remove_stale_temps(out_dir: Path) -> list[Path]:
    """Remove what killed batches left in ``out_dir``: temporary files of outputs and manifests.

    Only names :func:`meshprep.io.write_atomic_group` makes for a mesh output, its
    companions or the manifest (``.NAME.XXXXXXXX.tmp``) are touched.
    """
    removed = []
    for path in out_dir.rglob(".*.tmp"):
        name = path.name[1:].rsplit(".", 2)[0]
        if io.TEMP_PATTERN.match(path.name) and _is_output_name(name) and path.is_file():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _is_output_name(name: str) -> bool:
    if name == MANIFEST_NAME:
        return True
    mesh_name = name
    for companion in (".meshprep.json", ".glsl", ".hlsl", ".wgsl", ".bin"):
        mesh_name = mesh_name.removesuffix(companion)
    return Path(mesh_name).suffix.lower() in io.FORMATS


def _write_json(path: Path, document: dict) -> None:
    io.write_atomic(path, json.dumps(document, indent=2, allow_nan=False).encode())


def _execute(jobs: list, work: Callable[..., dict], workers: int | None,
             scheduler: str | None) -> Iterator[tuple[dict, dict]]:
    """Run the jobs; yields ``(entry, result)`` as they finish.

    Closed early (an interruption), it lets the files in progress finish, then removes
    the temporary files of results nobody committed.
    """
    if not jobs:
        return
    if scheduler:
        yield from _execute_on_dask(jobs, work, scheduler)
        return
    workers = workers or os.cpu_count() or 1
    share = 1 / min(workers, len(jobs))  # of the memory, for each file refined side by side
    # Imported here: multiprocessing costs every command's start-up ~40 ms otherwise.
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=workers, initializer=_leave_signals_to_the_batch,
                               initargs=(os.getpid(),))
    waiting = iter(jobs)
    running: dict = {}

    def submit_next() -> None:  # one job per free worker: nothing queued to outlive a Ctrl-C
        for entry, source, target, force in itertools.islice(waiting, 1):
            running[pool.submit(work, source, target, force=force, memory_share=share)] = entry

    try:
        # The workers are forked now: a signal there must wait until they ignore it (and
        # here until the fork is done, not land in a fork hook that swallows it).
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS)
        try:
            for _ in range(workers):
                submit_next()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                entry = running.pop(future)
                submit_next()
                try:
                    result = future.result()
                except BrokenProcessPool as error:
                    raise MeshprepError(f"a worker process died while refining {entry['input']} "
                                        "(out of memory?); the finished files are kept, "
                                        "--resume does the rest") from error
                yield entry, result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        _discard_staged(f.result() for f in running if not f.cancelled() and f.exception() is None)


def _leave_signals_to_the_batch(batch: int) -> None:
    """In a worker: Ctrl-C and SIGTERM (sent to the whole process group) are the batch's to
    handle; a worker signalled mid-job could leave the pool's queues locked. And it dies
    with the batch (process ``batch``): orphaned, it would wait for work for ever, holding
    the batch's standard streams open (what it staged is removed by the next batch)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, INTERRUPTS)
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != batch:  # the batch was gone before that took effect
        os._exit(1)


def _execute_on_dask(jobs: list, work: Callable[..., dict], scheduler: str
                     ) -> Iterator[tuple[dict, dict]]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as error:
        raise MeshprepError("--scheduler needs dask.distributed: "
                            "pip install 'meshprep[cluster]'") from error
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, ValueError, TypeError) as error:  # unreachable, or not an address
        raise MeshprepError(f"cannot reach the Dask scheduler at {scheduler} ({error})") from error
    with client:
        futures = {client.submit(work, source, target, force=force,
                                 outside_uris=io.outside_uris_allowed(), pure=False): entry
                   for entry, source, target, force in jobs}
        try:
            for future in dask_completed(futures):
                yield futures[future], future.result()
        finally:
            _discard_staged(f.result() for f in futures if f.status == "finished")


def _discard_staged(results: Iterable[dict]) -> None:
    """Remove the temporary files of results (those already committed are gone)."""
    for result in results:
        io.discard(result.get("staged") or {})


def _found_manifest(path: Path) -> dict[str, dict]:
    """Another batch's manifest in an input folder: what it records, if it can be read."""
    try:
        return _read_manifest(path)
    except MeshprepError:
        return {}


def _read_manifest(path: Path) -> dict[str, dict]:
    if not path.is_file():
        return {}
    try:
        document = json.loads(path.read_text())
        entries = document.get("earlier", []) + document["files"]
        if not all(isinstance(entry, dict) and isinstance(entry.get("output"), str)
                   and isinstance(entry.get("outputs", {}), dict) for entry in entries):
            raise TypeError("an entry is not an object with an output")
        return {entry["output"]: entry for entry in entries}
    except (ValueError, KeyError, TypeError, AttributeError) as error:
        raise MeshprepError(f"{path}: unreadable manifest ({error}); remove it to start over") \
            from error
    except OSError as error:
        raise MeshprepError(f"{path}: cannot read the manifest: {error.strerror or error}") from error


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
