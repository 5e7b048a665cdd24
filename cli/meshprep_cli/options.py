"""Options shared by ``refine`` and ``batch``: everything that decides a refined output."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import click

from meshprep import approx
from meshprep.errors import MeshprepError
from meshprep.export import VISUAL_THRESHOLD
from meshprep.pipeline import SHADER_LANGUAGES, RefineSettings
from meshprep.refine import POSITION_MODES
from meshprep_cli.plan_cmd import AutoOr


def parse_degrees(text: str) -> tuple[int, ...] | str:
    """``"auto"`` or a comma-separated list of degrees (``"1,2"``)."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        degrees = tuple(sorted({int(part) for part in text.split(",")}))
    except ValueError:
        raise click.BadParameter(f"{text!r}: use 'auto' or degrees like 1 or 1,2") from None
    if not all(0 <= d <= approx.MAX_DEGREE for d in degrees):
        raise click.BadParameter(f"degrees go from 0 to {approx.MAX_DEGREE}")
    return degrees


def parse_size(size: tuple[str, str]) -> tuple[int, int]:
    """``--size W H`` as two ints, or a one-line :class:`MeshprepError`."""
    try:
        return int(size[0]), int(size[1])
    except ValueError:
        raise MeshprepError(f"--size {size[0]} {size[1]}: width and height must be "
                            "integers") from None


def settings_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add the refine/tag options to ``command`` and pass them as one ``settings``."""
    options = [
        click.option("--theta", type=AutoOr(float), required=True,
                     help="Convexity level Θ: every triangle ends with cos φ ≥ Θ; 'auto': the "
                          "Θ that --degree needs for --max-error (of several degrees, the one "
                          "adding the fewest triangles)."),
        click.option("--position", type=click.Choice(POSITION_MODES), default="flat",
                     show_default=True,
                     help="Where new vertices go: on the straight edge, by Phong tessellation, "
                          "or on the PN-triangle edge curve (hard edges stay straight)."),
        click.option("--shape-factor", type=click.FloatRange(0.0, 1.0), default=0.75,
                     show_default=True, help="Phong tessellation's α (with --position phong)."),
        click.option("--max-faces", type=click.IntRange(min=1), default=None,
                     help="Most faces any one mesh may end with.  [default: 16 × its input "
                          "faces, at least 100,000, but no more than half the available "
                          "memory holds]"),
        click.option("--degree", "degrees", default="auto", show_default=True,
                     help="Polynomial degrees to tag: 'auto' (the lowest whose float32 bound "
                          "meets --max-error) or a list like 1,2; with --theta auto, the "
                          "degrees to choose from ('auto': 0-4)."),
        click.option("--max-error", type=click.FloatRange(min=0.0, min_open=True),
                     default=VISUAL_THRESHOLD, show_default=True,
                     help="Relative intensity error budget (0.04 is the paper's visual "
                          "threshold; 0.5/255 ≈ 0.00196 is half an 8-bit level)."),
        click.option("--domain", type=click.Choice(approx.DOMAINS), default="triangle",
                     show_default=True,
                     help="Where the bound holds: every point of every triangle, or edges only "
                          "(the paper's range)."),
        click.option("--shader", type=click.Choice(SHADER_LANGUAGES), default=None,
                     help="Also write the ready fastNormalize snippet as OUT.<language>."),
    ]

    @functools.wraps(command)
    def wrapper(*args: Any, theta: float | str, position: str, shape_factor: float,
                max_faces: int | None, degrees: str, max_error: float, domain: str,
                shader: str | None, **kwargs: Any) -> Any:
        settings = RefineSettings(theta=theta, position=position, shape_factor=shape_factor,
                                  max_faces=max_faces, degrees=parse_degrees(degrees),
                                  max_error=max_error, domain=domain, shader=shader)
        return command(*args, settings=settings, **kwargs)

    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper
