"""``meshprep coeffs``, ``meshprep tables`` and ``meshprep plan``: the approximation core."""

from __future__ import annotations

import json
from pathlib import Path

import click

from meshprep import approx, paper, planning, shaders
from meshprep.refine import POSITION_MODES
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import ERROR, THETA, triangles_option
from meshprep_cli.plan_cmd import echo_scene_plan

_COEFF_FORMATS = ("table", "json", *shaders.LANGUAGES)


def _pct(x: float) -> str:
    return f"{100 * x:.4g} %"


@main.command("coeffs")
@click.option("--theta", type=THETA, required=True, help="Convexity threshold Θ, e.g. 0.96875 or 31/32.")
@click.option("--degree", type=click.IntRange(0, approx.MAX_DEGREE), default=2, show_default=True,
              help="Degree of P (0: no normalization).")
@click.option("--method", type=click.Choice(approx.METHODS), default="minimax", show_default=True,
              help="How P is fitted.")
@click.option("--domain", type=click.Choice(approx.DOMAINS), default="triangle", show_default=True,
              help="Where the bounds hold: every point of every triangle, or edges only.")
@click.option("--format", "fmt", type=click.Choice(_COEFF_FORMATS), default="table",
              show_default=True, help="A table, JSON, or a ready shader snippet.")
@reports_errors
def coeffs(theta: float, degree: int, method: str, domain: str, fmt: str) -> None:
    """Coefficients of P(d) ~ 1/sqrt(d) for Θ, with float64 and float32 error bounds.

    Coefficients are in ascending powers of d = dot(N, N). The triangle domain (default)
    covers every point of every triangle whose vertex normals pairwise meet Θ; the
    edge domain is the paper's range. The alternatives (no normalization, Newton step,
    Lyon's series, fast inverse square root) are listed for comparison.

    \b
    Example:
      meshprep coeffs --theta 31/32 --degree 2
      meshprep coeffs --theta 0.875 --degree 1 --format glsl > fastNormalize.glsl
    """
    result = approx.fit(theta, degree, method, domain)
    if fmt in shaders.LANGUAGES:
        click.echo(shaders.snippet(result, fmt), nl=False)
        return
    others = approx.alternatives(result.theta, result.domain)
    if fmt == "json":
        click.echo(json.dumps({**result.to_dict(), "alternatives": others}, indent=2))
        return
    click.echo(f"theta               {result.theta!r}")
    click.echo(f"domain              {result.domain}  (d in [{result.d_min:.12g}, 1])")
    click.echo(f"degree, method      {result.degree}, {result.method}")
    for i, (c, c32) in enumerate(zip(result.coefficients, result.coefficients_f32)):
        click.echo(f"  d^{i}  {c:+.17g}   float32 {shaders.float32_literal(c32)}")
    click.echo(f"max_rel_error       {result.max_rel_error:.6g}  ({_pct(result.max_rel_error)})")
    click.echo(
        f"max_rel_error_f32   {result.max_rel_error_f32:.6g}  ({_pct(result.max_rel_error_f32)}; "
        f"float32 arithmetic accounts for {result.f32_rounding_bound:.3g})"
    )
    click.echo("\nalternatives over the same domain:")
    for row in others:
        click.echo(
            f"  {row['name']:<28} {row['formula']:<48} "
            f"{_pct(row['max_rel_error']):>12} {_pct(row['max_rel_error_f32']):>12} (f32)"
        )


@main.command("tables")
@click.option("--format", "fmt", type=click.Choice(("text", "json")), default="text",
              show_default=True, help="Output format.")
@reports_errors
def tables(fmt: str) -> None:
    """The paper's Tables 1-4 beside this module's numbers, and what is reproduced.

    \b
    Example:
      meshprep tables
    """
    result = paper.compare()
    if fmt == "json":
        click.echo(json.dumps(result, indent=2))
    else:
        click.echo(paper.format_text(result), nl=False)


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
    click.echo(f"error budget {budget:.6g} ({_pct(budget)}), domain {domain}, method {method}")
    click.echo(f"{'degree':>6} {'loosest theta':>16} {'max angle':>10} {'f32 bound':>12}")
    for row in rows:
        if row["theta"] is None:
            click.echo(f"{row['degree']:>6} {'unreachable':>16}  (float32 rounding alone exceeds it)")
        else:
            click.echo(
                f"{row['degree']:>6} {row['theta']:>16.10f} {row['max_angle_deg']:>9.3f}° "
                f"{row['max_rel_error_f32']:>12.4g}"
            )
