"""``meshprep coeffs`` and ``meshprep tables``: the approximation core."""

from __future__ import annotations

import json

import click

from meshprep import approx, paper, shaders
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import THETA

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
        click.echo(format_tables(result), nl=False)


def format_tables(result: dict) -> str:
    """The :func:`meshprep.paper.compare` result as plain text tables (errors in %)."""
    lines = [f"Source: {result['source']}", "Errors are max relative errors in %; "
             "'ok' = reproduced to the printed precision, '--' = not.", ""]
    for degree, key, name in ((1, "linear", "Table 1: linear P = k d + p"),
                              (2, "quadratic", "Table 2: quadratic P = a d^2 + b d + c")):
        lines.append(f"{name}; paper's method: {paper.PAPER_METHODS[degree][1]} on the printed range")
        lines.append(
            f"{'theta':>6} {'printed (desc. powers)':>26} {'err':>9} | {'recomputed':>26} "
            f"{'err':>9} | printed coeffs, true err: {'edge':>9} {'triangle':>9} | "
            f"paper method: {'edge':>9} {'triangle':>9} | minimax: {'edge':>9} {'triangle':>9}"
        )
        for r in result["rows"]:
            x = r[key]
            printed = " ".join(f"{v:.3f}" for v in x["printed"][::-1])
            recomputed = " ".join(f"{v:.4f}" for v in x["recomputed"][::-1])
            ok_c = "ok" if x["coefficients_reproduced"] else "--"
            ok_e = "ok" if x["error_reproduced"] else "--"
            lines.append(
                f"{r['label']:>6} {printed:>26} {x['printed_error_pct']:>9.6g} | "
                f"{recomputed:>23} {ok_c} {x['paper_error_pct']:>6.4g} {ok_e} | "
                f"{'':>26}{x['edge']['printed_error_pct']:>9.4g} "
                f"{x['triangle']['printed_error_pct']:>9.4g} | "
                f"{'':>14}{x['edge']['paper_method_error_pct']:>9.4g} "
                f"{x['triangle']['paper_method_error_pct']:>9.4g} | "
                f"{'':>9}{x['edge']['minimax_error_pct']:>9.4g} "
                f"{x['triangle']['minimax_error_pct']:>9.4g}"
            )
        lines.append("")
    lines.append("Table 3 / Table 4: no normalization, 1 - sqrt((1+theta)/2)")
    for r in result["rows"]:
        ok = "ok" if r["no_norm_reproduced"] else "--"
        lines.append(f"{r['label']:>6} {r['no_norm_pct']:>9.4g} {ok}")
    lines.append("")
    lines.append("Table 4: printed coefficients on the printed range "
                 "(|e| at d_1/2 / max over [d_1/2, 1) / max over [d_1/2, 1])")
    for r in result["rows"]:
        cells = []
        for key in ("linear", "quadratic"):
            t4 = r[key]["table4"]
            c = t4["candidates_pct"]
            cells.append(
                f"{key} printed {t4['printed_pct']:<7g} -> {c['at d_1/2']:.4g} / "
                f"{c['max over [d_1/2, 1)']:.4g} / {c['with d = 1']:.4g} "
                f"[{', '.join(t4['rules']) or 'not reproduced'}]"
            )
        lines.append(f"{r['label']:>6}  " + "   ".join(cells))
    lines.append("")
    lines.append("Findings:")
    lines.extend(f"- {f}" for f in result["findings"])
    return "\n".join(lines) + "\n"
