"""``meshprep plan [IN]``: per degree, the loosest Θ within an error budget, and with IN what
refining the scene to it costs (the choice ``--theta auto`` makes)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from meshprep import approx, planning
from meshprep.api import RefineSettings, plan_file
from meshprep.errors import MeshprepError
from meshprep.refine import POSITION_MODES
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import ERROR, triangles_option


def echo_scene_plan(source: Path, max_error: float, degrees: str, domain: str, method: str,
                    position: str, triangles: str, max_faces: int | None,
                    as_json: bool, max_distance: str | None = None) -> None:
    """Print :func:`meshprep.api.plan_file` for ``source`` as a table or JSON."""
    settings = RefineSettings(theta="auto", position=position, triangles=triangles,
                              max_faces=max_faces,
                              max_error=max_error, domain=domain, method=method)
    result = plan_file(source, settings, planning.parse_degrees(degrees), max_distance)
    if as_json:
        click.echo(json.dumps(result, indent=2, allow_nan=False))
        return
    click.echo(f"{source}: {result['faces_in']:,} faces; error budget {max_error:.6g}, "
               f"domain {domain}, {position} positions, {triangles} triangles"
               + (f"; distance budget {result['max_distance']:.4g}" if max_distance else ""))
    coarse = f" {'simplified':>11} {'stopped by':>12} {'Hausdorff':>10} {'seconds':>8}" \
        if max_distance else ""
    click.echo(f"{'degree':>6} {'loosest theta':>14} {'max angle':>10} {'faces after':>12} "
               f"{'vertices after':>15} {'added':>8} {'seconds':>8}{coarse}")
    for row in result["degrees"]:
        head = f"{row['degree']:>6} "
        if row["theta"] is not None:
            head += f"{row['theta']:>14.10f} {row['max_angle_deg']:>9.3f}° "
        if "error" in row:  # unreachable, or refining to its Θ failed
            click.echo(head + (f"not refined: {row['error']}" if row["theta"] is not None
                               else row["error"]))
            continue
        mark = "  <- cheapest" if row["cheapest"] else ""
        if max_distance:
            mark = (f" {_simplified(row)}" +
                    ("  <- fewest simplified" if row["degree"] == result["cheapest_simplified"]
                     else "") + ("  <- cheapest refined" if row["cheapest"] else ""))
        click.echo(head + f"{row['faces_out']:>12,} {row['vertices_out']:>15,} "
                   f"{row['added_faces_pct']:>7.1f}% {row['seconds']:>8.3f}{mark}")


def _simplified(row: dict) -> str:
    """A plan row's coarsening columns: faces, what stopped it, Hausdorff, seconds."""
    if "simplify_error" in row:
        return f"not simplified: {row['simplify_error']}"
    binds = ",".join(sorted(set(row["binds"])))
    return (f"{row['simplified_faces']:>11,} {binds:>12} {row['hausdorff']:>10.4g} "
            f"{row['simplify_seconds']:>8.3f}")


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
@click.option("--max-distance", default=None,
              help="With IN: also the coarsening side: each refinement simplified in memory "
                   "within this distance budget (a length or a share of the diagonal, 0.1%), "
                   "as `meshprep simplify` would (one dry-run simplify per degree).")
@click.option("--json", "as_json", is_flag=True, help="Same as --format json.")
@reports_errors
def plan(source: Path | None, max_error: float, domain: str, method: str, max_degree: int,
         fmt: str, degrees: str | None, position: str, triangles: str, max_faces: int | None,
         max_distance: str | None, as_json: bool) -> None:
    """For each degree, the loosest Θ whose float32 error bound stays within the budget.

    With IN, also what the scene pays for each: IN refined in memory to each degree's
    Θ (faces and vertices after, added %, refine time), the cheapest choice marked;
    `refine --theta auto` makes that choice. With --max-distance, also the coarsening
    side: the fewest faces meeting each degree's Θ within that distance of IN (what
    `simplify --theta Θ --max-distance E` reaches, what stopped it, the measured
    Hausdorff distance); this costs one simplify per degree.

    \b
    Example:
      meshprep plan --max-error 4%
      meshprep plan --max-error 0.5/255 --domain edge
      meshprep plan spot.obj --max-error 0.5/255 --degrees 1,2
      meshprep plan spot.obj --max-error 4% --degrees 1-3 --max-distance 0.1%
    """
    fmt = "json" if as_json else fmt
    budget = max_error
    if source is not None:
        echo_scene_plan(source, budget, degrees or f"0-{max_degree}", domain, method, position,
                        triangles, max_faces, fmt == "json", max_distance)
        return
    if max_distance is not None:
        raise MeshprepError("--max-distance needs IN (the mesh to simplify)")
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
