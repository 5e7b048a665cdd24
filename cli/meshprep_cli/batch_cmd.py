"""``meshprep batch``: refine (or simplify) and tag whole folders, locally or on a Dask cluster."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import click

from meshprep.batch import MANIFEST_NAME, run_batch
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import settings_options


def _scheduler_address(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """A Dask scheduler address: ``[PROTOCOL://]HOST:PORT``, checked before any work."""
    match = re.fullmatch(r"(?:[a-z]+://)?(\[[0-9a-fA-F:]+\]|[^\s:/\[\]]+):(\d{1,5})", value or "")
    if value is not None and not (match and 0 < int(match.group(2)) < 65536):
        raise click.BadParameter(f"{value!r} is not an address like tcp://host:8786", ctx, param)
    return value


@main.command("batch")
@reports_errors
@click.argument("inputs", nargs=-1, required=True)
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder; outputs keep their paths relative to each input folder.")
@settings_options
@click.option("--format", "suffix", type=click.Choice([".obj", ".ply", ".glb", ".gltf"]),
              default=None,
              help="Write every output in this format.  [default: the input's; STL and OFF "
                   "inputs, which store no vertex normals, are written as .ply]")
@click.option("--workers", type=click.IntRange(min=1, max=1024), default=None,
              help="Local worker processes, 1 to 1024.  [default: CPU count]")
@click.option("--scheduler", metavar="ADDRESS", default=None, callback=_scheduler_address,
              help="Run on an existing Dask distributed cluster (tcp://host:port).")
@click.option("--max-distance", default=None,
              help="Simplify every file too (as 'meshprep simplify'): the fewest faces meeting Θ "
                   "within this two-sided distance of its input, a length (0.002) or a share of "
                   "its bounding-box diagonal (0.1%).  [default: refine only]")
@click.option("--resume", is_flag=True,
              help="Skip files already refined from the same content with the same settings; "
                   "replace outputs the manifest records as meshprep's, unchanged since.")
@click.option("--force", is_flag=True, help="Replace existing outputs (never an input).")
@click.option("--json", "as_json", is_flag=True, help="Print the manifest as JSON.")
def batch_command(inputs: tuple[str, ...], out_dir: Path, settings, suffix: str | None,
                  workers: int | None, scheduler: str | None, max_distance: str | None,
                  resume: bool, force: bool, as_json: bool) -> None:
    """Refine every mesh in INPUTS (files, folders, glob patterns) into --out; with
    --max-distance, simplify each one too (as 'meshprep simplify' does).

    One bad file never stops the batch: it is listed with its error, and the exit status
    is 1 when any file failed. The manifest is written to DIR/meshprep-manifest.json after
    every file, so an interrupted batch can be finished with --resume.

    Checked before any work: two inputs that would map to one output (A/m.obj and B/m.obj,
    or m.obj and m.ply with --format .glb) refuse the batch, listing them; no output is
    ever an input; files under --out and outputs recorded in a manifest are never taken
    as inputs. An existing file is replaced only with --force, or with --resume when the
    manifest records meshprep wrote it and it is unchanged; otherwise its input fails
    with "exists; use --force". An output and its companions (sidecar, snippet) appear
    together or not at all; temporary files a killed batch left are removed at start.

    \b
    Example:
      meshprep batch assets/ --out refined/ --theta 0.96875 --workers 2
      meshprep batch 'scans/**/*.ply' --out out/ --theta 0.875 --scheduler tcp://10.0.0.5:8786
      meshprep batch scans/ --out shipped/ --theta 31/32 --max-distance 0.1% --format .glb
    """
    options = dict(suffix=suffix, workers=workers, scheduler=scheduler, resume=resume, force=force,
                   max_distance=max_distance)
    if not as_json and sys.stdout.isatty():
        label = "refining" if max_distance is None else "simplifying"
        with click.progressbar(length=1, label=label, show_pos=True, show_eta=True) as bar:
            def start(total: int) -> None:  # the real total, known before the work
                bar.length = max(total, 1)
                bar.render_progress()

            manifest = run_batch(inputs, out_dir, settings, start=start,
                                 progress=lambda entry: bar.update(1), **options)
    else:
        manifest = run_batch(inputs, out_dir, settings, **options)
    for source in manifest.get("left_out", []):  # never silently: an input not taken
        click.echo(f"meshprep: warning: {source}: left out: a manifest records it as a batch's "
                   "output", err=True)
    for entry in manifest["files"]:  # each failed file, one line on stderr
        if entry["status"] == "failed":
            click.echo(f"meshprep: error: {' '.join(entry['error'].split())}", err=True)
    if as_json:
        click.echo(json.dumps(manifest, indent=2, allow_nan=False))
    else:
        click.echo(format_summary(manifest, out_dir / MANIFEST_NAME))
    if manifest["summary"]["failed"]:
        sys.exit(1)


def format_summary(manifest: dict, manifest_path: Path) -> str:
    """The end-of-batch table: one row per file, then totals."""
    rows = [f"{'file':<40} {'status':>7} {'faces in':>10} {'faces out':>10} {'seconds':>8}"]
    for entry in manifest["files"]:
        status = "skipped" if entry.get("skipped") else entry["status"]
        rows.append(f"{Path(entry['input']).name[:40]:<40} {status:>7} "
                    f"{entry.get('faces_in', 0):>10,} {entry.get('faces_out', 0):>10,} "
                    f"{entry.get('seconds_total', 0.0):>8.2f}")
        if entry["status"] == "failed":
            rows.append(f"    error: {entry['error']}")
    total = manifest["summary"]
    rows.append(f"{total['files']} files: {total['ok']} ok ({total['skipped']} skipped), "
                f"{total['failed']} failed; faces {total['faces_in']:,} -> {total['faces_out']:,}; "
                f"{total['seconds']:.1f} s; manifest {manifest_path}")
    return "\n".join(rows)
