"""Options shared by the commands: the one way to write a number (Θ, error budgets), and
everything that decides a refined output (``refine`` and ``batch``)."""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable
from fractions import Fraction
from typing import Any

import click

from meshprep import approx, planning
from meshprep.api import SHADER_LANGUAGES, RefineSettings
from meshprep.errors import MeshprepError
from meshprep.export import VISUAL_THRESHOLD
from meshprep.io.gltf_codecs import COMPRESSIONS
from meshprep.normals import DEFAULT_NORMALS, crease_angle
from meshprep.poses import POSE_MODES
from meshprep.quantize import NORMAL_BITS
from meshprep.refine import POSITION_MODES, TRIANGLE_MODES


def parse_number(text: str, percent: bool = False) -> float:
    """A float from a decimal (``0.96875``, ``1e-3``, ``nan``), a fraction (``31/32``,
    ``0.5/255``) or, with ``percent``, a percentage of either (``4%`` = 0.04).

    Raises ValueError (or ZeroDivisionError) when ``text`` is none of these.
    """
    raw = text.strip()
    scale = 1
    if percent and raw.endswith("%"):
        raw, scale = raw[:-1].strip(), 100
    if "/" in raw:
        numerator, denominator = raw.split("/")
        if _HUGE_EXPONENT.search(raw):  # Fraction would build 10**999999999 exactly (hangs)
            return float(numerator) / float(denominator) / scale
        return float(Fraction(numerator.strip()) / Fraction(denominator.strip()) / scale)
    return float(raw) / scale


#: An exponent beyond any float's (e.g. ``1e999999999``): no exact fraction is worth it.
_HUGE_EXPONENT = re.compile(r"[eE][+-]?0*\d{4,}")


class Number(click.ParamType):
    """A click type for every Θ and error option: :func:`parse_number`, and for error
    budgets (``budget=True``) percentages too, and only positive finite values."""

    def __init__(self, budget: bool = False) -> None:
        self.budget = budget
        self.name = "error" if budget else "theta"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        if isinstance(value, float):
            return value
        examples = "0.04, 4%, 0.5/255" if self.budget else "0.96875, 31/32"
        try:
            number = parse_number(str(value), percent=self.budget)
        except (ValueError, ZeroDivisionError):
            self.fail(f"{value!r} is not a number (write it like {examples})", param, ctx)
        if self.budget and not (math.isfinite(number) and number > 0):
            self.fail(f"{value!r}: an error budget must be a positive number", param, ctx)
        if not self.budget and not (math.isfinite(number) and -1 <= number <= 1):
            self.fail(f"{value!r} is not a number in [-1, 1] (Θ must be finite)", param, ctx)
        return number


class AutoOr(click.ParamType):
    """The word ``auto``, or what the wrapped type makes of the text."""

    def __init__(self, inner: Any) -> None:
        self.inner = click.types.convert_type(inner)
        self.name = f"auto|{self.inner.name}"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value.strip().lower() == "auto":
            return "auto"
        return self.inner.convert(value, param, ctx)


#: Θ options: a decimal or a fraction (the library checks the range).
THETA = Number()
#: Error-budget options: a decimal, a fraction or a percentage, positive.
ERROR = Number(budget=True)


def parse_degrees(text: str) -> tuple[int, ...] | str:
    """``"auto"`` or degrees as :func:`meshprep.planning.parse_degrees` reads them (``1,2``)."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return planning.parse_degrees(text)
    except MeshprepError as error:
        raise click.BadParameter(f"{error}; or 'auto'") from None


def parse_size(size: tuple[str, str]) -> tuple[int, int]:
    """``--size W H`` as two ints, or a one-line :class:`MeshprepError`."""
    try:
        return int(size[0]), int(size[1])
    except ValueError:
        raise MeshprepError(f"--size {size[0]} {size[1]}: width and height must be "
                            "integers") from None


#: ``--poses``, shared by ``refine``, ``batch`` and ``inspect``.
poses_option = click.option(
    "--poses", "pose_mode", type=click.Choice(POSE_MODES), default="keyframes", show_default=True,
    help="Where cos φ is measured besides mesh space: every node and GPU instance that draws "
         "the mesh ('rest'), and also every keyframe of every glTF animation (skins, morph "
         "weights, node motion; 'keyframes', the same as 'rest' without animations), and "
         "also every time between keyframes as a player interpolates them, proven "
         "('animation'; slower: LINEAR and STEP motion only).")


def _normals_mode(value: str) -> str:
    """``--normals`` checked as it is parsed (a usage error naming the choices)."""
    try:
        crease_angle(value)
    except MeshprepError as error:
        raise click.BadParameter(str(error).partition(": ")[2]) from None
    return value


#: ``--normals``, shared by ``refine``, ``batch``, ``plan`` and ``inspect``.
normals_option = click.option(
    "--normals", default=DEFAULT_NORMALS, show_default=True, metavar="smooth|flat|angle:DEG",
    callback=lambda context, option, value: _normals_mode(value),
    help="How normals are computed for an input without them (STL, OFF, a PLY or OBJ "
         "without normals): 'smooth' over every edge, 'flat' per face, or 'angle:DEG' smooth "
         "across edges whose faces meet within DEG degrees and split at sharper ones (as "
         "Blender's auto smooth). The default keeps every computed normal within 30° of its "
         "face's, so a cube stays 12 flat faces and no edge gets opposite end normals.")


triangles_option = click.option(
    "--triangles", type=click.Choice(TRIANGLE_MODES), default="fewest", show_default=True,
    help="'fewest': split only the edges failing Θ, fewest faces (but thinner triangles: "
         "on a scan the smallest angle falls to about 0.4× the input's); 'well-shaped': "
         "split every refined triangle through its longest edge too (smallest angles stay "
         "at least 0.5× the input's, on a scan 0.98×, at 1.2-1.9× the faces of 'fewest'). "
         "See docs/figures.md (Refiner).")


def settings_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Add the refine/tag options to ``command`` and pass them as one ``settings``."""
    options = [
        click.option("--theta", type=AutoOr(THETA), required=True,
                     help="Convexity level Θ (0.96875 or 31/32): every triangle ends with cos φ ≥ Θ; "
                          "'auto': the Θ that --degree needs for --max-error (of several "
                          "degrees, the one adding the fewest triangles)."),
        click.option("--position", type=click.Choice(POSITION_MODES), default="flat",
                     show_default=True,
                     help="Where new vertices go: on the straight edge, by Phong tessellation, "
                          "or on the PN-triangle edge curve (hard edges stay straight)."),
        click.option("--shape-factor", type=click.FloatRange(0.0, 1.0), default=0.75,
                     show_default=True, help="Phong tessellation's α (with --position phong)."),
        triangles_option,
        click.option("--max-faces", type=click.IntRange(min=1), default=None,
                     help="Most faces any one mesh may end with.  [default: 16 × its input "
                          "faces, at least 100,000, but no more than half the available "
                          "memory holds]"),
        click.option("--degree", "degrees", default="auto", show_default=True,
                     help="Polynomial degrees to tag: 'auto' (the lowest whose float32 bound "
                          "meets --max-error) or a list like 1,2; with --theta auto, the "
                          "degrees to choose from ('auto': 0-4)."),
        click.option("--max-error", type=ERROR, default=VISUAL_THRESHOLD, show_default=True,
                     help="Relative intensity error budget: 0.04 or 4% (the paper's visual "
                          "threshold), 0.5/255 (half an 8-bit level)."),
        click.option("--domain", type=click.Choice(approx.DOMAINS), default="triangle",
                     show_default=True,
                     help="Where the bound holds: every point of every triangle, or edges only "
                          "(the paper's range)."),
        click.option("--shader", type=click.Choice(SHADER_LANGUAGES), default=None,
                     help="Also write the ready fastNormalize snippet as OUT.<language>."),
        poses_option,
        click.option("--compress", type=click.Choice(COMPRESSIONS), default=None,
                     help="glTF outputs: EXT_meshopt_compression, KHR_draco_mesh_compression "
                          "or none.  [default: the input's own]"),
        click.option("--normal-bits", type=click.Choice([str(b) for b in NORMAL_BITS]),
                     default=None,
                     help="glTF outputs: bits per stored normal component (32: float; with "
                          "meshopt, octahedral). Θ holds for the normals as stored.  "
                          "[default: the input's own encoding]"),
        normals_option,
    ]

    @functools.wraps(command)
    def wrapper(*args: Any, theta: float | str, position: str, shape_factor: float,
                triangles: str, max_faces: int | None, degrees: str, max_error: float, domain: str,
                shader: str | None, pose_mode: str, compress: str | None, normal_bits: str | None,
                normals: str, **kwargs: Any) -> Any:
        settings = RefineSettings(theta=theta, position=position, shape_factor=shape_factor,
                                  triangles=triangles, max_faces=max_faces, degrees=parse_degrees(degrees),
                                  max_error=max_error, domain=domain, shader=shader,
                                  poses=pose_mode, compress=compress,
                                  normal_bits=int(normal_bits) if normal_bits else None,
                                  normals=normals)
        return command(*args, settings=settings, **kwargs)

    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper
