"""``meshprep compare``: every normalization method rendered at every Θ, against ``exact``."""

from __future__ import annotations

import csv
import io as stringio
import json
from pathlib import Path

import click

from meshprep import io, measure
from meshprep.analysis import check_theta
from meshprep.errors import MeshprepError
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import THETA, parse_size

#: The files ``--report DIR`` writes.
REPORT_FILES = ("rows.csv", "rows.json", "error_vs_theta.png", "faces_vs_theta.png",
                "pareto.png", "renders.png")

#: The polynomial shown in ``renders.png``.
RENDERS_POLY = "poly-1"


@main.command("compare")
@click.argument("source", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--theta", "thetas", type=THETA, multiple=True,
              help="Level Θ to refine to and compare at (repeatable).  [default: 1/2, 3/4, "
                   "7/8, 15/16, 31/32]")
@click.option("--size", type=(str, str), default=("256", "256"), show_default=True,
              metavar="W H", help="Image width and height in pixels (renders and timing).")
@click.option("--frames", type=click.IntRange(min=1), default=20, show_default=True,
              help="Frames per timing run.")
@click.option("--repeats", type=click.IntRange(min=0), default=3, show_default=True,
              help="Timing runs per method, interleaved; their median is frame_ms (0: no "
                   "timing).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--report", type=click.Path(path_type=Path), default=None,
              help="Write rows.csv, rows.json and PNG figures into this folder (made if "
                   "missing).")
@click.option("--render-theta", type=THETA, default=None,
              help="The Θ of renders.png.  [default: the smallest --theta]")
@click.option("--cost", "cost_on", type=click.Choice(["egl", "webgl"]), multiple=True,
              help="Also measure the isolated cost of one normalization (ns, K chained per "
                   "pixel) on the EGL context (llvmpipe without a GPU) and/or headless "
                   "Chromium's WebGL2 (SwiftShader), with SPIR-V counts; pareto.png then uses "
                   "the first one's ns (repeatable).")
@click.option("--force", is_flag=True, help="Overwrite report files that exist.")
@reports_errors
def compare_command(source: Path, thetas: tuple[float, ...], size: tuple[str, str],
                    frames: int, repeats: int, as_json: bool, report: Path | None,
                    render_theta: float | None, cost_on: tuple[str, ...], force: bool) -> None:
    """Render IN refined to each Θ with every normalization method and compare to exact.

    For each Θ, IN is refined in memory until every triangle meets cos φ ≥ Θ and tagged;
    then exact (normalize), none, the tagged polynomials of degree 1-3 (the emitted GLSL),
    one Newton step and the 0x5f3759df fast inverse square root are rendered (diffuse,
    float32, headless EGL). Each row gives, against exact, the max and 99th-percentile
    absolute and relative intensity error, the error in 8-bit levels, the float32 bound
    and whether the error stays within it net of float32 shading rounding, and the
    median frame time (a ratio against exact; on llvmpipe, CPU times, not GPU times).
    --cost adds the cost of one normalization alone (meshprep.shader_cost).

    \b
    Example:
      meshprep compare examples/spot.obj --theta 0.875 --theta 0.96875
      meshprep compare examples/spot.obj --report docs/compare --cost egl --force
    """
    from meshprep import render

    thetas = tuple(check_theta(t) for t in thetas) or measure.DEFAULT_THETAS
    size = render.check_size(parse_size(size))
    render_theta = min(thetas) if render_theta is None else check_theta(render_theta)
    if render_theta not in thetas:
        raise MeshprepError(f"--render-theta {render_theta!r} is not one of the --theta values")
    if cost_on and repeats == 0:
        raise MeshprepError("--cost needs timing: --repeats must be at least 1")
    if report is not None:
        from meshprep.plot import _pyplot

        _check_report_folder(report, force)
        _pyplot()  # refuse a missing matplotlib before the work, not after it
    result = measure.compare(io.load(source).meshes, thetas, size, frames, repeats,
                             images_theta=render_theta if report is not None else None)
    images = result.pop("images", None)
    result = {"file": str(source), **result}
    if cost_on:
        from meshprep import shader_cost

        result["cost"] = shader_cost.measure_cost(cost_on, shader_cost.DEFAULT_COUNT, size,
                                                  frames, repeats)
    if report is not None:
        _write_report(report, result, images, title=source.name)
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        click.echo(format_result(result))
        if report is not None:
            click.echo(f"report: {', '.join(str(report / name) for name in REPORT_FILES)}")


def _check_report_folder(folder: Path, force: bool) -> None:
    """Refuse a report folder that cannot be made, or whose files exist without --force."""
    if folder.exists() and not folder.is_dir():
        raise MeshprepError(f"{folder}: not a folder")
    if not folder.exists() and not folder.parent.is_dir():
        raise MeshprepError(f"{folder}: folder {folder.parent} does not exist")
    existing = [name for name in REPORT_FILES if (folder / name).exists()]
    if existing and not force:
        raise MeshprepError(f"{folder}: {', '.join(existing)} already exist(s) (use --force to "
                            "overwrite)")


def rows_csv(rows: list[dict]) -> str:
    """The rows as CSV text, columns :data:`meshprep.measure.ROW_KEYS`, None as empty."""
    buffer = stringio.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=measure.ROW_KEYS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: "" if row[k] is None else row[k] for k in measure.ROW_KEYS}
                     for row in rows)
    return buffer.getvalue()


def _write_report(folder: Path, result: dict, images: dict, title: str) -> None:
    from meshprep import plot

    figures = {
        "error_vs_theta.png": plot.error_vs_theta_png(result["rows"], title=f"{title}: measured "
                                                      "error (solid), float32 bound (dashed)"),
        "faces_vs_theta.png": plot.faces_vs_theta_png(result["refinement"],
                                                      title=f"{title}: size after refinement"),
        "pareto.png": plot.pareto_png(result["rows"], result.get("cost"),
                                      title=f"{title}: error against cost"),
        "renders.png": plot.renders_png(images, RENDERS_POLY, title=f"{title}, Θ = "
                                        f"{images['theta']:g}"),
    }
    folder.mkdir(exist_ok=True)
    io.write_atomic(folder / "rows.csv", rows_csv(result["rows"]).encode())
    io.write_atomic(folder / "rows.json", (json.dumps(result, indent=2) + "\n").encode())
    for name, payload in figures.items():
        io.write_atomic(folder / name, payload)


def _number(value: float | None, spec: str = ".3g") -> str:
    return "-" if value is None else format(value, spec)


def format_result(result: dict) -> str:
    """The terminal text for a :func:`meshprep.measure.compare` result."""
    settings = result["settings"]
    lines = [f"{result['file']}: {settings['size'][0]}x{settings['size'][1]} px on "
             f"{settings['renderer']}; relative errors over pixels with I_exact ≥ "
             f"{settings['intensity_floor']:g}, float32 floor ≤ {settings['float32_floor']:.2g}",
             f"{'Θ':>8} {'method':<10} {'faces':>8} {'max rel':>9} {'p99 rel':>9} "
             f"{'8-bit':>8} {'bound':>9} {'ok':>3} {'ms':>7} {'ratio':>6}"]
    for row in result["rows"]:
        ok = {None: "", True: "yes", False: "NO"}[row["within_bound"]]
        lines.append(
            f"{row['theta']:>8g} {row['label']:<10} {row['faces']:>8,} "
            f"{_number(row['max_rel_error']):>9} {_number(row['p99_rel_error']):>9} "
            f"{row['max_error_8bit_levels']:>8.3g} {_number(row['bound']):>9} {ok:>3} "
            f"{_number(row['frame_ms'], '.3f'):>7} {_number(row['frame_ratio'], '.2f'):>6}")
    lines.append(f"{'Θ':>8} {'Θ met':>9} {'faces':>8} {'vertices':>9} {'rounds':>6} "
                 f"{'refine s':>9} {'peak MiB':>9} {'exact vs f64':>13}")
    for cost, reference in zip(result["refinement"], result["reference"]):
        lines.append(f"{cost['theta']:>8g} {cost['theta_achieved']:>9.6f} {cost['faces']:>8,} "
                     f"{cost['vertices']:>9,} {cost['rounds']:>6} {cost['seconds']:>9.4f} "
                     f"{cost['peak_mib']:>9.2f} {reference['max_abs_error']:>13.2g}")
    if settings["repeats"]:
        ratios = ", ".join(f"{label} {ratio:.2f}" for label, ratio in
                           result["shader_cost"].items() if label != "exact")
        lines.append(f"frame time / exact (median over Θ): {ratios}; times are this "
                     "machine's rasterizer, not a GPU's unless the renderer above is one")
    if "cost" in result:
        lines.append("cost of one normalization alone (ns, median [lowest, highest] of the "
                     "rounds; × exact) and SPIR-V instructions after spirv-opt -O:")
        lines.append(format_cost(result["cost"]))
    return "\n".join(lines)


def format_cost(cost: dict) -> str:
    """Terminal text of a :func:`meshprep.shader_cost.measure_cost` result: one line per method."""
    names = list(cost["timings"])
    settings = cost["settings"]
    lines = []
    for name, timing in cost["timings"].items():
        lines.append(f"{name}: {timing['renderer']}, {timing['pixels']:,} pixels × K = "
                     f"{settings['count']} normalizations, {settings['frames']} frames × "
                     f"{settings['repeats']} rounds; its inversesqrt is "
                     f"{timing['inversesqrt']['reading']}")
    lines.append(f"{'method':<11}" + "".join(f" {name + ' ns [low, high]':>24} {'× exact':>7}"
                                             for name in names)
                 + f" {'SPIR-V: arith':>14}  extended")
    for row in cost["methods"]:
        cells = "".join(f" {row[n]['ns']:>7.3f} [{row[n]['ns_low']:>6.2f}, {row[n]['ns_high']:>6.2f}]"
                        f" {row[n]['ratio']:>7.2f}" for n in names)
        extended = ", ".join(f"{k} {v}" for k, v in sorted(row["spirv"]["extended"].items()))
        lines.append(f"{row['label']:<11}{cells} {row['spirv']['arithmetic']:>14}  {extended or '-'}")
    return "\n".join(lines)
