"""Shader snippets for an :class:`~meshprep.approx.Approximation`: GLSL, HLSL and WGSL.

Each emitter returns one self-contained function, ``fastNormalize(n)`` by default, that
computes ``n * P(dot(n, n))`` with the float32 coefficients of the approximation, by
Horner's rule from the highest power down, exactly the evaluation that
``max_rel_error_f32`` bounds (with or without fused multiply-add). The literals are the
shortest decimal strings that read back to those float32 values exactly.

The bound assumes IEEE binary32 arithmetic: in GLSL ES declare ``precision highp
float;``; ``mediump`` voids it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from meshprep.approx import Approximation

#: The languages :func:`snippet` knows.
LANGUAGES: tuple[str, ...] = ("glsl", "hlsl", "wgsl")


def float32_literal(value: float) -> str:
    """The shortest decimal string that reads back to ``float32(value)`` exactly.

    Raises ValueError for a value that is not exactly a float32 (round it first).
    """
    single = np.float32(value)
    if float(single) != float(value):
        raise ValueError(f"{value!r} is not exactly representable in float32")
    return np.format_float_positional(single, unique=True, trim="0")


def _header(approx: Approximation, comment: str) -> str:
    lines = [
        f"meshprep fastNormalize: n * P(d), d = dot(n, n), P(d) ~ 1/sqrt(d), degree {approx.degree}"
        f" ({approx.method})",
        f"theta = {approx.theta!r}, domain = {approx.domain} (d in [{approx.d_min:.9g}, 1])",
        f"max relative error (float32 coefficients, float32 Horner, FMA or not) <= "
        f"{approx.max_rel_error_f32:.3e}",
    ]
    return "".join(f"{comment} {line}\n" for line in lines)


def _horner(approx: Approximation, literal: Callable[[str], str], assign: str) -> list[str]:
    """Horner statements for p, highest power first."""
    coefficients = [literal(float32_literal(c)) for c in approx.coefficients_f32]
    body = [assign + coefficients[-1] + ";"]
    body += [f"p = p * d + {c};" if not c.startswith("-") else f"p = p * d + ({c});"
             for c in coefficients[-2::-1]]
    return body


def _function(head: str, d_line: str, assign: str, approx: Approximation,
              literal: Callable[[str], str], comment: str) -> str:
    """The whole function: header comment, signature, Horner body."""
    if approx.degree == 0:
        body = ["return n;"]
    else:
        body = [d_line, *_horner(approx, literal, assign), "return n * p;"]
    inner = "".join(f"    {line}\n" for line in body)
    return f"{_header(approx, comment)}{head}\n{{\n{inner}}}\n"


def glsl(approx: Approximation, name: str = "fastNormalize") -> str:
    """A GLSL function ``vec3 <name>(vec3 n)`` (GLSL 1.30+ and GLSL ES 3.00+)."""
    return _function(f"vec3 {name}(vec3 n)", "float d = dot(n, n);", "float p = ",
                     approx, lambda s: s, "//")


def hlsl(approx: Approximation, name: str = "fastNormalize") -> str:
    """An HLSL function ``float3 <name>(float3 n)``."""
    return _function(f"float3 {name}(float3 n)", "float d = dot(n, n);", "float p = ",
                     approx, lambda s: s + "f", "//")


def wgsl(approx: Approximation, name: str = "fastNormalize") -> str:
    """A WGSL function ``fn <name>(n: vec3<f32>) -> vec3<f32>``."""
    return _function(f"fn {name}(n: vec3<f32>) -> vec3<f32>", "let d = dot(n, n);",
                     "var p: f32 = ", approx, lambda s: s + "f", "//")


def snippet(approx: Approximation, language: str, name: str = "fastNormalize") -> str:
    """The function in ``language`` (one of :data:`LANGUAGES`)."""
    emitters = {"glsl": glsl, "hlsl": hlsl, "wgsl": wgsl}
    if language not in emitters:
        raise ValueError(f"unknown shader language {language!r}")
    return emitters[language](approx, name)
