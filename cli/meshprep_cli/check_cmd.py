"""``meshprep check``: is every tag true for the data a reader of the file sees?"""

from __future__ import annotations

import json
import sys

import click

from meshprep_cli.app import main, reports_errors


@main.command("check")
@reports_errors
@click.argument("inputs", nargs=-1, required=True)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--require-tag", is_flag=True, help="An untagged mesh is a failure too.")
def check_command(inputs: tuple[str, ...], as_json: bool, require_tag: bool) -> None:
    """Check every meshprep tag in INPUTS (files, folders, glob patterns, as for batch).

    Each tagged mesh is measured as a reader of its file sees it: normals decoded and
    dequantized, as given and normalized in float64 and in float32 (with and without
    FMA), in mesh space and in every pose the tag covers. A tag is true when every
    triangle meets its Θ, its d_min is the least dot(N, N) for that Θ, and each
    approximation's float32 error bound holds for its coefficients. The exit status is
    0 when every tag is true, 1 with one line per false tag (or unreadable file, or with
    --require-tag untagged mesh).

    \b
    Example:
      meshprep check shipped/ --require-tag
      meshprep check 'dist/**/*.glb' --json
    """
    from meshprep.batch import collect_inputs  # here: --help imports no numpy
    from meshprep.check import check_file, format_entry
    from meshprep.errors import MeshprepError

    results, failed = [], False
    for path, _ in collect_inputs(inputs):
        try:
            result = check_file(path)
        except MeshprepError as error:
            result = {"file": str(path), "meshes": [], "ok": False, "error": str(error)}
            click.echo(f"meshprep: error: {' '.join(str(error).split())}", err=True)
        if require_tag and any(e["status"] == "untagged" for e in result["meshes"]):
            result["ok"] = False
        failed |= not result["ok"]
        results.append(result)
        if not as_json:
            for entry in result["meshes"]:
                for line in format_entry(result["file"], entry):
                    click.echo(line)
    summary = {"files": len(results), "ok": sum(r["ok"] for r in results),
               "false_tags": sum(e["status"] == "false" for r in results for e in r["meshes"]),
               "true_tags": sum(e["status"] == "true" for r in results for e in r["meshes"]),
               "untagged": sum(e["status"] == "untagged" for r in results for e in r["meshes"])}
    if as_json:
        click.echo(json.dumps({"files": results, "summary": summary}, indent=2, allow_nan=False))
    else:
        click.echo(f"{summary['files']} file(s): {summary['true_tags']} tag(s) true, "
                   f"{summary['false_tags']} false, {summary['untagged']} untagged mesh(es)")
    if failed:
        sys.exit(1)
