"""``meshprep report``: one self-contained HTML page to look at a mesh's convexity."""

from __future__ import annotations

from pathlib import Path

import click

from meshprep.export import VISUAL_THRESHOLD
from meshprep.report import PREVIEW_FACES, write_report
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import ERROR, THETA, triangles_option


@main.command("report")
@click.argument("source", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("target", metavar="OUT.html", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--theta", "thetas", type=THETA, multiple=True,
              help="Θ to count and highlight failing triangles for (repeatable). "
                   "Default: 0.5, 0.75, 0.875, 0.9375, 0.96875.")
@click.option("--refine", "refine_theta", type=THETA, default=None,
              help="Also refine to this Θ: adds the refined view with its new triangles, "
                   "the refine report, its tags and the plan trade table.")
@click.option("--simplify", "max_distance", default=None,
              help="With --refine Θ: simplify to Θ within this distance (0.002, or 0.1% of the "
                   "diagonal) instead, as `meshprep simplify` writes it: the after view, and per "
                   "mesh faces, the removed area, Hausdorff distance and what stopped it.")
@click.option("--max-error", type=ERROR, default=VISUAL_THRESHOLD, show_default=True,
              help="Error budget of the tags and of the plan table.")
@click.option("--preview-faces", type=click.IntRange(min=1), default=PREVIEW_FACES,
              show_default=True,
              help="Most faces the 3D view draws; past it, every k-th face (numbers stay exact).")
@triangles_option
@click.option("--force", is_flag=True, help="Overwrite OUT.html if it exists.")
@reports_errors
def report_command(source: Path, target: Path, thetas: tuple[float, ...],
                   refine_theta: float | None, max_distance: str | None, max_error: float,
                   preview_faces: int, triangles: str, force: bool) -> None:
    """Write OUT.html: IN in 3D coloured by cos φ, failing triangles, tables and tags.

    The page is one file that works offline (three.js is inside it); open it in any
    browser with WebGL. IN is never modified.

    \b
    Example:
      meshprep report examples/spot.obj spot.html --refine 0.875
      meshprep report examples/spot.obj spot.html --refine 31/32 --simplify 0.1%
    """
    facts = write_report(source, target, thetas, refine_theta, max_error, preview_faces,
                         force=force, triangles=triangles, max_distance=max_distance)
    after = facts["refine"] or facts["simplify"] or {}
    shown = ("" if facts["faces_shown"] >= facts["faces"] + after.get("faces_out", 0)
             else f", preview of {facts['faces_shown']:,} faces")
    click.echo(f"{target}: report of {facts['faces']:,} faces ({facts['bytes'] / 1e6:.1f} MB{shown})")
