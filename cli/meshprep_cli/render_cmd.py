"""``meshprep render``: draw a mesh with one normalization method and write a grey PNG."""

from __future__ import annotations

import math
from pathlib import Path

import click
import numpy as np

from meshprep import io
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep_cli.app import main, reports_errors
from meshprep_cli.options import parse_size

#: ``--method`` choices: the built-in GLSL sources of :mod:`meshprep.render`, and ``poly``.
METHODS = ("exact", "none", "newton", "fast_rsqrt", "poly")

#: ``--degree`` of ``poly`` when none is given.
DEFAULT_DEGREE = 2

#: The fitted Θ stays this far above the triangle domain's limit Θ = -1/2, where d_min
#: reaches 0 and 1/sqrt(d) is unbounded.
THETA_MARGIN = 1.0 / 64.0


@main.command("render")
@click.argument("source", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("target", metavar="OUT.png", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--method", type=click.Choice(METHODS), default="exact", show_default=True,
              help="How the shader normalizes the interpolated normal: normalize(), not at "
                   "all, one Newton step, the 0x5f3759df trick, or n·P(n·n).")
@click.option("--degree", type=int, default=None,
              help=f"Degree of P for --method poly.  [default: {DEFAULT_DEGREE}]")
@click.option("--size", type=(str, str), default=("512", "512"), show_default=True,
              metavar="W H", help="Image width and height in pixels.")
@click.option("--force", is_flag=True, help="Overwrite OUT.png if it exists.")
@reports_errors
def render_command(source: Path, target: Path, method: str, degree: int | None,
                   size: tuple[str, str], force: bool) -> None:
    """Render IN with per-pixel diffuse shading and write OUT.png (8-bit grey).

    The mesh is drawn by OpenGL on a headless EGL context, seen along -z through an
    orthographic camera that frames its bounding box, lit by a fixed directional light.
    With --method poly, P is the minimax polynomial of the given degree fitted for Θ =
    the mesh's smallest cos φ (over the whole triangle), so the image shows what that
    polynomial does on this mesh as it is.

    \b
    Example:
      meshprep render spot.obj spot.png --size 256 256
      meshprep render spot.obj spot-poly.png --method poly --degree 1
    """
    from meshprep import render

    if degree is not None and method != "poly":
        raise MeshprepError("--degree applies only to --method poly")
    size = render.check_size(parse_size(size))
    if target.suffix.lower() != ".png":
        raise MeshprepError(f"{target}: the output must be a .png file")
    io.check_targets([target], force=force)  # before the work
    meshes = io.load(source).meshes
    note = ""
    if method == "poly":
        normalize_glsl, note = _poly_glsl(meshes, DEFAULT_DEGREE if degree is None else degree)
    else:
        normalize_glsl = render.NORMALIZE_GLSL[method]
    image, mask = render.render(meshes, normalize_glsl, size)
    io.write_atomic(target, render.to_png(image))
    click.echo(f"{target}: {size[0]}x{size[1]}, method {method}{note}, "
               f"{int(mask.sum()):,} pixels covered")


def _poly_glsl(meshes: list[Mesh], degree: int) -> tuple[str, str]:
    """The GLSL of the minimax P fitted for the meshes' smallest cos φ, and a note on it."""
    from meshprep import approx, shaders

    tags = [m.tags for m in meshes if m.tags]
    if tags and all(math.isfinite(t.get("theta", math.nan)) for t in tags):  # Θ it is known to meet
        worst = min(tags, key=lambda t: t["theta"])
        theta, domain = worst["theta"], worst["domain"]
        source = "from the mesh's meshprep tag"
    else:
        # A NaN cos φ bounds nothing: count it as the worst, -1.
        cos_phi = min(float(np.nan_to_num(face_cos_phi(m.normals, m.faces)[0], nan=-1.0).min())
                      for m in meshes)
        theta = min(1.0, max(cos_phi, approx.THETA_LIMIT["triangle"] + THETA_MARGIN))
        domain = "triangle"
        source = "its min cos φ" + ("" if theta == cos_phi else f" {cos_phi:.6f}, clamped")
    fitted = approx.fit(theta, degree, method="minimax", domain=domain)
    note = (f" degree {fitted.degree} fitted for Θ = {theta:.6f} ({source};"
            f" max relative error {fitted.max_rel_error_f32:.3g} where cos φ ≥ Θ)")
    return shaders.glsl(fitted), note
