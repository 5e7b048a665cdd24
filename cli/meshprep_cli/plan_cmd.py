"""``meshprep plan [IN]``: per degree, the loosest Θ within an error budget, and with IN what
refining the scene to it costs (the choice ``--theta auto`` makes)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from meshprep import approx, planning
from meshprep.api import RefineSettings, plan_file
from meshprep.refine import POSITION_MODES
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import ERROR, triangles_option


def echo_scene_plan(source: Path, max_error: float, degrees: str, domain: str, method: str,
                    position: str, triangles: str, max_faces: int | None,
                    as_json: bool) -> None:
    """Print :func:`meshprep.api.plan_file` for ``source`` as a table or JSON."""
    settings = RefineSettings(theta="auto", position=position, triangles=triangles,
                              max_faces=max_faces,
                              max_error=max_error, domain=domain, method=method)
    result = plan_file(source, settings, planning.parse_degrees(degrees))
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    click.echo(f"{source}: {result['faces_in']:,} faces; error budget {max_error:.6g}, "
               f"domain {domain}, {position} positions, {triangles} triangles")
    click.echo(f"{'degree':>6} {'loosest theta':>14} {'max angle':>10} {'faces after':>12} "
               f"{'vertices after':>15} {'added':>8} {'seconds':>8}")
    for row in result["degrees"]:
        head = f"{row['degree']:>6} "
        if row["theta"] is not None:
            head += f"{row['theta']:>14.10f} {row['max_angle_deg']:>9.3f}° "
        if "error" in row:  # unreachable, or refining to its Θ failed
            click.echo(head + (f"not refined: {row['error']}" if row["theta"] is not None
                               else row["error"]))
            continue
        mark = "  <- cheapest" if row["cheapest"] else ""
        click.echo(head + f"{row['faces_out']:>12,} {row['vertices_out']:>15,} "
                   f"{row['added_faces_pct']:>7.1f}% {row['seconds']:>8.3f}{mark}")


@main.command("plan")
@click.argument("source", metavar="[IN]", required=False,
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--max-error", "max_error", type=ERROR, required=True,
              help="Relative error budget: 0.04, 4%, or 0.5/255 (half an 8-bit level).")
@click.option("--domain", type=click.Choice(approx.DOMAINS), default="triangle", show_default=True,
              help="Where the bound holds: every point of every triangle, or edges only.")
@click.option("--method", type=click.Choice(approx.METHODS), default="minimax", show_default=True,
              help="How P is fitted.")
@click.option("--max-degree", "max_degree", type=click.IntRange(0, approx.MAX_DEGREE), default=4,
              show_default=True, help="List degrees 0 to this.")
@click.option("--format", "fmt", type=click.Choice(("table", "json")), default="table",
              show_default=True, help="Output format.")
@click.option("--degrees", default=None,
              help="With IN: the degrees to measure, like 0-4 or 1,2.  [default: 0 to --max-degree]")
@click.option("--position", type=click.Choice(POSITION_MODES), default="flat", show_default=True,
              help="With IN: where new vertices go while measuring.")
@triangles_option
@click.option("--max-faces", type=click.IntRange(min=1), default=None,
              help="With IN: most faces a measuring refinement may reach.  [default: as refine]")
@click.option("--json", "as_json", is_flag=True, help="Same as --format json.")
@reports_errors
def plan(source: Path | None, max_error: float, domain: str, method: str, max_degree: int,
         fmt: str, degrees: str | None, position: str, triangles: str, max_faces: int | None,
         as_json: bool) -> None:
    """For each degree, the loosest Θ whose float32 error bound stays within the budget.

    With IN, also what the scene pays for each: IN refined in memory to each degree's
    Θ (faces and vertices after, added %, refine time), the cheapest choice marked;
    `refine --theta auto` makes that choice.

    \b
    Example:
      meshprep plan --max-error 4%
      meshprep plan --max-error 0.5/255 --domain edge
      meshprep plan spot.obj --max-error 0.5/255 --degrees 1,2
    """
    fmt = "json" if as_json else fmt
    budget = max_error
    if source is not None:
        echo_scene_plan(source, budget, degrees or f"0-{max_degree}", domain, method, position,
                        triangles, max_faces, fmt == "json")
        return
    rows = [planning.degree_plan(budget, degree, domain, method) for degree in range(max_degree + 1)]
    if fmt == "json":
        click.echo(json.dumps({"max_error": budget, "domain": domain, "method": method,
                               "degrees": rows}, indent=2))
        return
    click.echo(f"error budget {budget:.6g} ({100 * budget:.4g} %), domain {domain}, method {method}")
    click.echo(f"{'degree':>6} {'loosest theta':>16} {'max angle':>10} {'f32 bound':>12}")
    for row in rows:
        if row["theta"] is None:
            click.echo(f"{row['degree']:>6} {'unreachable':>16}  (float32 rounding alone exceeds it)")
        else:
            click.echo(
                f"{row['degree']:>6} {row['theta']:>16.10f} {row['max_angle_deg']:>9.3f}° "
                f"{row['max_rel_error_f32']:>12.4g}"
            )
