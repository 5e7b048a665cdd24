"""``meshprep refine``: split the triangles that fail Θ until all of them meet it, and tag."""

from __future__ import annotations

import json
from pathlib import Path

import click

from meshprep.api import RefineSettings, refine_file
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import settings_options


@main.command("refine")
@reports_errors
@click.argument("source", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("target", metavar="OUT", type=click.Path(dir_okay=False, path_type=Path))
@settings_options
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
@click.option("--force", is_flag=True, help="Overwrite OUT (and its snippet/sidecar) if they exist.")
def refine_command(source: Path, target: Path, settings: RefineSettings, as_json: bool,
                   force: bool) -> None:
    """Refine IN until every triangle meets cos φ ≥ Θ, tag it, and write it to OUT.

    Only edges whose end normals have a dot product below Θ are split, and each touched
    triangle is re-triangulated so that the result has no cracks or T-junctions; seams
    and hard edges stay closed. OUT's extension names its format; it carries the level
    it meets and the polynomial for fastNormalize with its float32 error bound (glTF
    extras.meshprep, PLY comments, OBJ comments plus OUT.meshprep.json). Nothing is
    written if a limit is reached; IN is never modified.

    \b
    Example:
      meshprep refine spot.obj spot-refined.obj --theta 0.96875
      meshprep refine duck.glb duck-pn.glb --theta 0.875 --position pn --shader glsl --json
      meshprep refine spot.obj spot-d1.obj --theta auto --degree 1 --max-error 0.5/255
      meshprep refine spot.obj spot-shaped.glb --theta 0.99 --triangles well-shaped
      meshprep refine character.glb character-refined.glb --theta 0.875 --poses animation
    """
    report = refine_file(source, target, settings, force=force)
    for warning in report["warnings"]:
        click.echo(f"meshprep: warning: {warning}", err=True)
    if as_json:
        click.echo(json.dumps(report, indent=2, allow_nan=False))
    else:
        click.echo(
            f"{target}: {report['faces_in']:,} -> {report['faces_out']:,} faces, "
            f"{report['vertices_in']:,} -> {report['vertices_out']:,} vertices in "
            f"{report['rounds']} round(s); min cos φ {report['min_cos_phi_in']:.6f} -> "
            f"{report['min_cos_phi_out']:.6f} (Θ = {report['theta']!r}"
            f"{', auto' if report['auto'] else ''}); "
            f"degree {report['degree']} bound {report['max_rel_error_f32']:.3g} (float32); "
            f"{report['seconds']:.3f} s; Θ holds in {report['poses']['count']} pose(s) "
            f"({report['poses']['mode']}){_between(report)}{_angles(report)}")


def _between(report: dict) -> str:
    """The proof between keyframes of ``--poses animation``, as the text report shows it."""
    if report["poses"].get("samples") is None:
        return ""
    from meshprep import motion  # (only for --poses animation)

    return f" and at every time between keyframes ({motion.proof_words(report['poses']['samples'])})"


def _angles(report: dict) -> str:
    """The smallest angles, in and out (none without faces), as the text report shows them."""
    if report["min_angle_in"] is None or report["min_angle_out"] is None:
        return ""
    return (f"; smallest angle {report['min_angle_in']:.1f}° -> {report['min_angle_out']:.1f}°, "
            f"1st percentile {report['p01_min_angle_in']:.1f}° -> "
            f"{report['p01_min_angle_out']:.1f}° ({report['triangles']} triangles)")
