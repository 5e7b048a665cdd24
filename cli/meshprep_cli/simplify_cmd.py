"""``meshprep simplify``: the fewest triangles meeting Θ within a distance budget, tagged."""

from __future__ import annotations

import json
from pathlib import Path

import click

from meshprep.api import RefineSettings
from meshprep.errors import MeshprepError
from meshprep.lod import simplify_chain
from meshprep.simplify import simplify_file
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import parse_number, settings_options


@main.command("simplify")
@reports_errors
@click.argument("source", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("target", metavar="OUT", type=click.Path(dir_okay=False, path_type=Path))
@settings_options
@click.option("--lod", default=None,
              help="A chain of levels instead: distance budgets E1,E2,… (like --max-distance), "
                   "each level meeting Θ with its own tag; a .gltf/.glb OUT holds them all as "
                   "MSFT_lod nodes (budgets increasing), other formats get OUT.lod0.ext, "
                   "OUT.lod1.ext, ….")
@click.option("--lod-theta", default=None,
              help="With --lod: one Θ per level T1,T2,… (like --theta, which it replaces), each "
                   "level tagged with its own; a coarser level may need a looser Θ to get coarser.")
@click.option("--lod-files", is_flag=True,
              help="With --lod and a glTF OUT: separate files OUT.lod0.glb, … instead of MSFT_lod.")
@click.option("--max-distance", default=None,
              help="Two-sided distance budget E: a length (0.002) or a share of the bounding-box "
                   "diagonal (0.1%); positive.")
@click.option("--target-faces", type=click.IntRange(min=1), default=None,
              help="Stop at this many faces (a cap: Θ and E may stop it earlier).")
@click.option("--ratio", type=click.FloatRange(0.0, 1.0, min_open=True), default=None,
              help="Stop at this share of the input's faces (a cap, like --target-faces).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
@click.option("--force", is_flag=True, help="Overwrite OUT (and its sidecar) if they exist.")
def simplify_command(source: Path, target: Path, settings: RefineSettings, lod: str | None,
                     lod_theta: str | None, lod_files: bool, max_distance: str | None,
                     target_faces: int | None, ratio: float | None, as_json: bool,
                     force: bool) -> None:
    """Remove triangles from IN while every one keeps cos φ ≥ Θ (as stored, in every pose)
    and the surface stays within --max-distance of IN; tag it and write it to OUT.

    Faces failing Θ are refined first. Vertices on seams, hard edges, borders, material
    boundaries and non-manifold spots are never removed, and kept vertices keep every
    attribute (UVs, colours, skin weights, morph targets) exactly; a watertight input
    stays watertight. The two-sided Hausdorff distance is proven (distance bound) and
    measured; the report says per mesh whether Θ or the distance stopped it. Nothing is
    written on failure; IN is never modified.

    \b
    Example:
      meshprep simplify spot.ply spot-s.ply --theta 31/32 --max-distance 0.1%
      meshprep simplify spot.obj spot-s.glb --theta 0.875 --max-distance 0.5% --ratio 0.25
      meshprep simplify spot.obj spot.glb --theta 31/32 --lod 0.1%,0.5%,2%
      meshprep simplify spot.obj spot.ply --theta 31/32 --lod 0.1%,1%   # spot.lod0.ply, …
      meshprep simplify spot.obj spot.glb --theta 31/32 --lod 0.1%,2% --lod-theta 31/32,7/8
    """
    if (lod is None) == (max_distance is None):
        raise MeshprepError("give one of --max-distance E and --lod E1,E2,…")
    for flag, given in (("--lod-files", lod_files), ("--lod-theta", lod_theta is not None)):
        if given and lod is None:
            raise MeshprepError(f"{flag} needs --lod E1,E2,…")
    if lod is not None:
        chain = simplify_chain(source, target, settings, [b for b in lod.split(",") if b.strip()],
                               target_faces, ratio, force=force, separate=lod_files,
                               thetas=None if lod_theta is None else _thetas(lod_theta))
        if as_json:
            click.echo(json.dumps(chain, indent=2, allow_nan=False))
        for report in [] if as_json else chain["levels"]:
            level = f"LOD{report['level']}" if chain["layout"] == "MSFT_lod" else ""
            click.echo(_line(report, level))
        return
    report = simplify_file(source, target, settings, max_distance, target_faces, ratio,
                           force=force)
    click.echo(json.dumps(report, indent=2, allow_nan=False) if as_json else _line(report))


def _thetas(text: str) -> list[float]:
    """The Θ list of ``--lod-theta``: numbers or fractions, one per level."""
    try:
        return [parse_number(item) for item in text.split(",") if item.strip()]
    except (ValueError, ZeroDivisionError):
        raise MeshprepError(f"--lod-theta {text!r} is not a list of numbers like "
                            "31/32,0.875") from None


def _line(report: dict, level: str = "") -> str:
    """The one-line text report of a simplified file (or of its ``level``)."""
    binds = ", ".join(f"{m['name'] or 'mesh'}: {m['binds']}" for m in report["meshes"])
    if report["faces_out"] == report["refined"]:
        binds += " (no triangle could be removed: the output is IN refined to Θ)"
    where = f"{report['output']} {level}".rstrip()
    return (
        f"{where}: {report['faces_in']:,} -> {report['faces_out']:,} faces "
        f"({report['refined']:,} after refining to Θ), {report['vertices_in']:,} -> "
        f"{report['vertices_out']:,} vertices; Θ = {report['theta']!r} holds "
        f"(min cos φ ≥ {report['theta_achieved']:.6f}); distance {report['hausdorff']:.4g} "
        f"measured (± {report['hausdorff_rounding']:.2g} rounding), ≤ "
        f"{report['distance_bound']:.4g} proven, budget {report['max_distance']:.4g}; "
        f"stopped by {binds}; {report['seconds']:.2f} s")
