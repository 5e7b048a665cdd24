"""``meshprep inspect``: the convexity report of a mesh file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

import meshprep
from meshprep import io, poses
from meshprep.analysis import PAPER_THETAS, check_theta
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import THETA, normals_option, poses_option

BAR_WIDTH = 40


@main.command("inspect")
@click.argument("path", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--theta", "thetas", type=THETA, multiple=True,
              help="Threshold Θ to count failing triangles for (repeatable). "
                   "Default: the paper's 0, 1/2, 3/4, 7/8, 15/16, 31/32.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path),
              help="Also write a PNG histogram with the thresholds drawn.")
@click.option("--bins", type=click.IntRange(1, 1000), default=20, show_default=True,
              help="Histogram bins over [-1, 1].")
@click.option("--force", is_flag=True, help="Overwrite an existing --plot file.")
@poses_option
@click.option("--between", type=click.IntRange(0, 1024), default=0, show_default=True,
              help="Also measure this many evenly spaced times inside each interval between "
                   "keyframes, as a player interpolates them (a sample, not a bound; "
                   "with --poses keyframes).")
@normals_option
@reports_errors
def inspect_command(path: Path, thetas: tuple[float, ...], as_json: bool, plot: Path | None,
                    bins: int, force: bool, pose_mode: str, between: int, normals: str) -> None:
    """Report the convexity cos φ of every triangle of PATH.

    cos φ is the smallest pairwise dot product of a triangle's unit vertex normals; a
    triangle meets the level Θ when cos φ ≥ Θ. The report gives counts, normals source,
    cos φ statistics, failing triangles and edge halvings per Θ, and a histogram, for
    the whole file and for each mesh in it. The statistics are in mesh space; "worst
    pose" names the node, GPU instance and animation time (--poses) where the normals
    that reach the rasterizer have the lowest cos φ, and that cos φ. A meshprep tag
    that is false for the data (see 'meshprep check') gets a warning line.

    --poses animation also proves a lower bound on cos φ at every time between
    keyframes, as a player interpolates; --between N samples N times inside each
    interval (a measurement, not a bound). Either warns of a tagged mesh whose motion
    between keyframes goes below its Θ (a tag of 'refine --poses animation' covers that
    motion; one of --poses keyframes, the keyframes only).

    \b
    Example:
      meshprep inspect examples/spot.obj --theta 0.875 --theta 0.96875
      meshprep inspect scene.glb --json --plot convexity.png
      meshprep inspect character.glb --poses animation
    """
    thetas = tuple(check_theta(t) for t in thetas) or PAPER_THETAS
    if between and pose_mode == "rest":
        raise click.UsageError("--between samples the motion between keyframes: use it with "
                               "--poses keyframes")
    if plot is not None:
        from meshprep.plot import check_png_path

        check_png_path(plot)
        io.check_targets([plot], force=force)  # before the work
    scene = io.load(path, normals=normals)
    report = {"file": str(path), **meshprep.analyze(scene, thetas, bins, pose_mode, between)}
    if any(mesh.tags for mesh in scene.meshes):
        from meshprep.check import check_scene, format_entry

        report["checks"] = [e for e in check_scene(scene) if e["status"] != "untagged"]
        report["warnings"] += [line.split(": ", 1)[1] + " (the tag is false)"
                               for e in report["checks"] for line in format_entry(str(path), e)]
    if plot is not None:
        from meshprep.plot import histogram_png

        io.write_atomic(plot, histogram_png(report, thetas, title=path.name))
    if as_json:
        click.echo(json.dumps(report, indent=2, allow_nan=False))
    else:
        click.echo(format_report(report))


def format_report(report: dict) -> str:
    """The terminal text for a :func:`~meshprep.analysis.scene_report` dict."""
    lines = [f"{report['file']}: {len(report['meshes'])} mesh(es)"]
    lines += [f"  warning: {warning}" for warning in report["warnings"]]
    lines += _format_one(report, indent="  ")
    covered, worst = report["poses"], report["poses"]["worst"]
    if worst is not None:
        sampled = f" and {covered['between']} between each" if covered.get("between") else ""
        mode = "keyframes" if covered["mode"] == "animation" else covered["mode"]
        lines.append(f"  worst pose ({covered['count']} measured, {mode}{sampled}): mesh "
                     f"{worst['mesh']!r}, {poses.format_pose(worst)}: cos φ {worst['cos_phi']:.6f}")
    proven = covered.get("between_proven")
    if proven is not None:
        from meshprep import motion  # (only for --poses animation)

        lines.append(f"  between keyframes ({motion.proof_words(proven['samples'])}): cos φ ≥ "
                     f"{proven['cos_phi']:.6f}, mesh {proven['mesh']!r}, "
                     f"{motion.where_words(proven)}")
    elif covered["mode"] == "animation":
        lines.append("  between keyframes (proven): nothing animated changes cos φ")
    for mesh in report["meshes"]:
        if len(report["meshes"]) > 1:
            lines.append(f"  mesh {mesh['name']!r}:")
            lines += _format_one(mesh, indent="    ")
        if mesh.get("tags"):
            lines += _format_tags(mesh["tags"], indent="    " if len(report["meshes"]) > 1 else "  ")
    return "\n".join(lines)


def _format_tags(tags: dict, indent: str) -> list[str]:
    """The meshprep tag stored with a mesh, one line per approximation."""
    lines = [f"{indent}meshprep tag v{tags.get('version')}: Θ = {tags.get('theta')!r} "
             f"(requested {tags.get('theta_requested')!r}), domain {tags.get('domain')}, "
             f"recommended degree {tags.get('recommended_degree')}"]
    for entry in tags.get("approximations", []):
        coefficients = ", ".join(f"{c:.9g}" for c in entry["coefficients"])
        lines.append(f"{indent}  degree {entry['degree']} ({entry['method']}): [{coefficients}]"
                     f"  bound {entry['max_rel_error_f32']:.3g} (float32)")
    return lines


def _format_one(report: dict, indent: str) -> list[str]:
    cos = report["cos_phi"]
    lines = [
        f"{indent}faces {report['faces']:,}, vertices {report['vertices']:,}",
        f"{indent}normals: {report['normals_source']}"
        f" ({report['normals_computed']} computed,"
        f" {report['normals_renormalized']} renormalized, {report['normals_repaired']} repaired;"
        f" {report['polygons_triangulated']} polygons triangulated)",
        f"{indent}cos φ: min {cos['min']:.6f}  mean {cos['mean']:.6f}  p01 {cos['p01']:.6f}"
        f"  p05 {cos['p05']:.6f}  p50 {cos['p50']:.6f}",
        f"{indent}{'Θ':>10} {'failing':>10} {'fraction':>9} {'halvings':>9}",
    ]
    for key, fail in report["failing"].items():
        halvings = "never" if fail["halvings"] < 0 else str(fail["halvings"])
        lines.append(f"{indent}{key:>10} {fail['count']:>10,} {100 * fail['fraction']:>8.2f}%"
                     f" {halvings:>9}")
    hist = report["histogram"]
    peak = max(hist["counts"]) or 1
    lines.append(f"{indent}histogram of cos φ:")
    for low, high, count in zip(hist["edges"], hist["edges"][1:], hist["counts"]):
        if count or low >= 0:
            bar = "#" * math.ceil(BAR_WIDTH * count / peak)
            lines.append(f"{indent}  [{low:+.2f}, {high:+.2f}) {count:>9,} {bar}")
    return lines
