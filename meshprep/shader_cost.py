r"""The cost of one normalization, isolated: an ALU-bound microbenchmark and SPIR-V counts.

A whole frame hides a few instructions per pixel behind rasterization set-up and
read-back. Here a fragment shader normalizes ``K`` vectors per pixel instead of one
(:data:`COST_FRAGMENT_BODY`): the interpolated normal first, then ``K - 1`` more, each
``v_normal + u_step * n.yzx`` built from the last result, so that the compiler can
neither fold them nor share them. With ``u_step = 0`` each of them equals the first
exactly, so the image is the single-normalization render of :mod:`meshprep.render`
whatever ``K`` (the tests check it); the timings use :data:`DEFAULT_STEP`.

The scene is :func:`quad`, a square filling the image (less :data:`meshprep.render.MARGIN`)
whose corner normals keep every interpolated ``d = N·N`` inside the polynomials' domain.
The methods (:func:`methods`) are ``exact`` (``normalize()``), ``none`` (no normalization:
the baseline, which pays for the loop and the dependency like every other method), the
emitted ``fastNormalize`` of degree 0–3 (:func:`meshprep.shaders.glsl`, minimax at
:data:`COST_THETA`; the cost does not depend on Θ, only on the degree), ``newton`` and
``fast_rsqrt`` (:data:`meshprep.render.NORMALIZE_GLSL`).

The cost of one normalization is ``(T_method - T_none) / (K · pixels)``, ``T`` a round's
median frame time and ``pixels`` the covered pixels. In a round the methods take turns
frame by frame (:func:`meshprep.render.frame_times_ms`), so that all meet the same load
of a shared machine; :func:`per_normalization` reports the median over rounds with the
lowest and highest. The chain makes it the cost of a normalization on the critical path
(latency, not throughput), as for a shading normal that everything after it waits for.

Where it runs: :func:`egl_times` on the process's EGL context (Mesa's llvmpipe without a
GPU, else the GPU's driver); :func:`webgl_times` in headless Chromium through WebGL2
(SwiftShader with :data:`CHROMIUM_ARGS`), driven by Playwright with the system's
``chromium``. :func:`spirv_counts` is the static side: the method compiled to SPIR-V by
glslang, optimized by ``spirv-opt -O``, its instructions counted by kind.
"""

from __future__ import annotations

import functools
import re
import shutil
import subprocess
import tempfile
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from meshprep import approx, render, shaders
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh

#: The Θ (and domain) of the polynomials timed; their cost depends on the degree only.
COST_THETA = 0.875
COST_DOMAIN = "triangle"
#: Degrees of the emitted ``fastNormalize`` timed.
DEGREES: tuple[int, ...] = (0, 1, 2, 3)
#: The method every other one is timed against: no normalization at all.
BASELINE = "none"
#: The method ratios are given against.
REFERENCE = "exact"
#: Normalizations per pixel, and the weight of the last result in the next vector.
DEFAULT_COUNT = 256
DEFAULT_STEP = 2.0**-6

#: The microbenchmark's fragment shader body (a :data:`meshprep.render.FRAGMENT_SHADER_BODY`
#: alike): ``u_count`` normalizations per pixel, chained.
COST_FRAGMENT_BODY = """\
uniform vec3 u_light;
uniform int u_count;
uniform float u_step;
in vec3 v_normal;
out vec2 f_shade;

{normalize_glsl}

void main() {{
    vec3 n = fastNormalize(v_normal);
    for (int i = 1; i < u_count; ++i) {{
        n = fastNormalize(v_normal + u_step * n.yzx);
    }}
    f_shade = vec2(max(dot(u_light, n), 0.0), 1.0);
}}
"""

#: Chromium's switches for WebGL2 on SwiftShader in a headless browser.
CHROMIUM_ARGS: tuple[str, ...] = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                                  "--use-gl=angle", "--ignore-gpu-blocklist")

#: Tilt of the quad's corner normals from +z: corners pairwise at cos φ >= 0.91.
_CORNER_TILT = 0.15

#: SPIR-V opcodes that only move data in and out of the tested function.
_SPIRV_PLUMBING = frozenset({"OpFunction", "OpFunctionEnd", "OpLabel", "OpReturn", "OpLoad",
                             "OpStore", "OpCompositeExtract", "OpCompositeConstruct",
                             "OpVariable"})
_SPIRV_ARITHMETIC = re.compile(r"Op(F|I|S|U(?!ndef)|Dot|VectorTimes|MatrixTimes|Shift|Bitwise|"
                               r"Not$|Bitcast|Convert)")


def methods(theta: float = COST_THETA, domain: str = COST_DOMAIN) -> dict[str, str]:
    """Every method timed, label -> GLSL defining ``vec3 fastNormalize(vec3 n)``: exact,
    none, poly-0 … poly-3 (the emitted minimax snippets at Θ), newton, fast_rsqrt."""
    polys = {f"poly-{degree}": shaders.glsl(approx.fit(theta, degree, "minimax", domain))
             for degree in DEGREES}
    builtin = render.NORMALIZE_GLSL
    return {"exact": builtin["exact"], "none": builtin["none"], **polys,
            "newton": builtin["newton"], "fast_rsqrt": builtin["fast_rsqrt"]}


@functools.lru_cache(maxsize=1)
def quad() -> Mesh:
    """The microbenchmark's scene: the square [-1, 1]² at z = 0, two triangles, its corner
    normals tilted by :data:`_CORNER_TILT` towards each corner."""
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
    normals = np.column_stack([_CORNER_TILT * corners, np.ones(4)])
    return Mesh(positions=np.column_stack([corners, np.zeros(4)]),
                faces=np.array([[0, 1, 2], [0, 2, 3]]),
                normals=normals / np.linalg.norm(normals, axis=1, keepdims=True))


def _uniforms(count: int, step: float) -> dict[str, object]:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise MeshprepError(f"the normalizations per pixel must be a positive integer, got {count!r}")
    return {"u_count": int(count), "u_step": float(step)}


def render_cost(normalize_glsl: str, count: int, size: Sequence[int], step: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray]:
    """The microbenchmark's image on the EGL context: :func:`meshprep.render.render`'s
    ``(image, mask)`` of :func:`quad` through :data:`COST_FRAGMENT_BODY`."""
    return render.render(quad(), normalize_glsl, size, fragment_body=COST_FRAGMENT_BODY,
                         uniforms=_uniforms(count, step))


def egl_times(sources: Mapping[str, str], count: int = DEFAULT_COUNT,
              size: Sequence[int] = (256, 256), frames: int = 10, repeats: int = 5,
              step: float = DEFAULT_STEP) -> dict:
    """Time every method on the process's EGL context (:func:`meshprep.render.context`).

    Parameters
    ----------
    sources : label -> GLSL, e.g. :func:`methods`; must hold :data:`BASELINE`
    count : normalizations per pixel, K
    size : (W, H) int, the image
    frames : frames per method in a round (:func:`meshprep.render.frame_times_ms`: the
        methods take turns frame by frame); a round's time is their median
    repeats : rounds

    Returns
    -------
    dict with ``renderer`` (the OpenGL renderer string), ``pixels`` (covered pixels),
    ``count``, ``size``, ``frames``, ``repeats``, ``frame_ms`` (label -> (repeats,) list of
    float, the median frame time of each round) and ``inversesqrt``
    (:func:`inversesqrt_summary` of the renderer's, one d per pixel)
    """
    size = render.check_size(size)
    uniforms = _uniforms(count, step)
    _, mask = render_cost(sources[BASELINE], 1, size)
    rounds = [np.median(render.frame_times_ms(quad(), list(sources.values()), size, frames,
                                              fragment_body=COST_FRAGMENT_BODY,
                                              uniforms=uniforms), axis=1)
              for _ in range(repeats)]
    return {"renderer": render.context().info["GL_RENDERER"], "pixels": int(mask.sum()),
            "count": count, "size": list(size), "frames": frames, "repeats": repeats,
            "frame_ms": {label: [float(r[i]) for r in rounds] for i, label in enumerate(sources)},
            "inversesqrt": egl_inversesqrt(size)}


def per_normalization(timing: dict, reference: str = REFERENCE) -> dict[str, dict]:
    """Nanoseconds per normalization and the ratio to ``reference``, from a timing.

    Parameters
    ----------
    timing : an :func:`egl_times` or :func:`webgl_times` result

    Returns
    -------
    label -> dict with ``frame_ms`` (median over rounds), ``ns`` (median over rounds of
    ``(T - T_baseline) / (K · pixels)``, in ns), ``ns_low``, ``ns_high`` (the rounds'
    extremes), ``ratio``, ``ratio_low``, ``ratio_high`` (the same for ``ns / ns_reference``
    within each round)
    """
    times = {label: np.asarray(t, dtype=np.float64) for label, t in timing["frame_ms"].items()}
    per_ns = 1e6 / (timing["count"] * timing["pixels"])  # ms per frame -> ns per normalization
    ns = {label: (t - times[BASELINE]) * per_ns for label, t in times.items()}
    out = {}
    for label, values in ns.items():
        ratios = values / ns[reference]
        out[label] = {"frame_ms": float(np.median(times[label])), "ns": float(np.median(values)),
                      "ns_low": float(values.min()), "ns_high": float(values.max()),
                      "ratio": float(np.median(ratios)), "ratio_low": float(ratios.min()),
                      "ratio_high": float(ratios.max())}
    return out


# ------------------------------------------------------------------------------ inversesqrt

#: The float32 bit patterns of the probe's d: evenly spaced from 0.25 up to 4.
_PROBE_FIRST, _PROBE_END = 0x3E800000, 0x40800000


def _probe_body(output: str, store: str) -> str:
    """A fragment body template that writes ``r = inversesqrt(d)`` of the pixel's own d."""
    return f"""\
uniform int u_width;
uniform int u_first;
uniform int u_stride;
{output}
{{normalize_glsl}}
void main() {{{{
    int index = int(gl_FragCoord.y) * u_width + int(gl_FragCoord.x);
    float r = inversesqrt(intBitsToFloat(u_first + index * u_stride));
    {store}
}}}}
"""


#: The probe on the EGL context: r into the float32 target (the light and normal, which
#: :func:`meshprep.render.render` sets, kept alive in the coverage channel at no cost).
PROBE_EGL_BODY = _probe_body("uniform vec3 u_light;\nin vec3 v_normal;\nout vec2 f_shade;",
                             "f_shade = vec2(r, 1.0 + 1e-30 * dot(u_light, v_normal));")
#: The probe in WebGL2: the bits of r as four bytes (the canvas is RGBA8), high byte first.
PROBE_WEBGL_BODY = _probe_body(
    "out vec4 f_color;", "uint bits = floatBitsToUint(r);\n    f_color = vec4(uvec4(bits >> 24, "
    "(bits >> 16) & 255u, (bits >> 8) & 255u, bits & 255u)) / 255.0;")


def _probe_uniforms(width: int, height: int) -> dict[str, int]:
    return {"u_width": width, "u_first": _PROBE_FIRST,
            "u_stride": (_PROBE_END - _PROBE_FIRST) // (width * height)}


def _probe_d(width: int, height: int) -> np.ndarray:
    """(H, W) float32: the probe's d of each pixel, row 0 at the bottom (gl_FragCoord's)."""
    stride = _probe_uniforms(width, height)["u_stride"]
    bits = _PROBE_FIRST + stride * np.arange(width * height, dtype=np.int64)
    return bits.astype(np.uint32).view(np.float32).reshape(height, width)


def inversesqrt_summary(d: np.ndarray, r: np.ndarray) -> dict:
    """How a rasterizer's ``inversesqrt`` compares with ``1/sqrt`` computed in float32.

    Parameters
    ----------
    d, r : (n,) float32, the arguments and the rasterizer's results

    Returns
    -------
    dict with ``samples``, ``d_range``, ``sqrt_then_divide`` (the fraction of results
    equal to float32 ``1 / sqrt(d)``, both correctly rounded), ``correctly_rounded`` (the
    fraction equal to ``1/sqrt(d)`` rounded once), ``max_ulp`` (the largest error in units
    of the float32 spacing at the result) and ``reading`` (one line saying what it is)
    """
    d, r = np.asarray(d, dtype=np.float32), np.asarray(r, dtype=np.float32)
    exact = 1.0 / np.sqrt(d.astype(np.float64))
    sqrt_then_divide = float(np.mean(r == np.float32(1.0) / np.sqrt(d)))
    max_ulp = float(np.max(np.abs(r - exact) / np.spacing(exact.astype(np.float32))))
    if sqrt_then_divide == 1.0:
        reading = "a square root and a division (every result equals float32 1/sqrt(d))"
    else:
        reading = (f"not float32 1/sqrt(d) ({100 * sqrt_then_divide:.1f} % of results equal "
                   f"it; error up to {max_ulp:.2f} ulp): an estimate refined, or another sequence")
    return {"samples": int(d.size), "d_range": [float(d.min()), float(d.max())],
            "sqrt_then_divide": sqrt_then_divide,
            "correctly_rounded": float(np.mean(r == exact.astype(np.float32))),
            "max_ulp": max_ulp, "reading": reading}


def egl_inversesqrt(size: Sequence[int] = (256, 256)) -> dict:
    """:func:`inversesqrt_summary` of the EGL context's ``inversesqrt``, one d per pixel."""
    width, height = render.check_size(size)
    image, mask = render.render(quad(), "", (width, height), fragment_body=PROBE_EGL_BODY,
                                uniforms=_probe_uniforms(width, height))
    d = _probe_d(width, height)[::-1]  # rows from the top, like the image
    return inversesqrt_summary(d[mask], image[mask])


# ------------------------------------------------------------------------------ WebGL2

_PAGE = """<!doctype html><canvas id="c"></canvas>"""
#: The label of the inversesqrt probe's program in the page.
_PROBE = "inversesqrt probe"

#: Sets up WebGL2 on the page: compiles every program, uploads the quad; returns the
#: renderer string. Uniforms are passed as {name: [kind, value]}, kind "1i" or "1f".
#: Argument: {width, height, vertex, fragments: {label: source},
#: vertices: [...], indices: [...], center, scale, light}.
_SETUP_JS = """(setup) => {
  const canvas = document.getElementById('c');
  canvas.width = setup.width; canvas.height = setup.height;
  const gl = canvas.getContext('webgl2', {antialias: false, depth: false,
                                          premultipliedAlpha: false});
  if (!gl) return {error: 'no WebGL2 context'};
  const compile = (type, source) => {
    const shader = gl.createShader(type);
    gl.shaderSource(shader, source); gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
    return shader;
  };
  const programs = {};
  try {
    for (const [label, source] of Object.entries(setup.fragments)) {
      const program = gl.createProgram();
      gl.attachShader(program, compile(gl.VERTEX_SHADER, setup.vertex));
      gl.attachShader(program, compile(gl.FRAGMENT_SHADER, source));
      gl.bindAttribLocation(program, 0, 'in_position');
      gl.bindAttribLocation(program, 1, 'in_normal');
      gl.linkProgram(program);
      if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
      programs[label] = program;
    }
  } catch (error) { return {error: String(error)}; }
  const vbo = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, vbo);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(setup.vertices), gl.STATIC_DRAW);
  const ibo = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibo);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, new Uint16Array(setup.indices), gl.STATIC_DRAW);
  gl.enableVertexAttribArray(0); gl.vertexAttribPointer(0, 3, gl.FLOAT, false, 24, 0);
  gl.enableVertexAttribArray(1); gl.vertexAttribPointer(1, 3, gl.FLOAT, false, 24, 12);
  gl.viewport(0, 0, setup.width, setup.height);
  const pixel = new Uint8Array(4);
  const draw = (label, uniforms) => {
    const program = programs[label];
    gl.useProgram(program);
    gl.uniform3fv(gl.getUniformLocation(program, 'u_center'), setup.center);
    gl.uniform3fv(gl.getUniformLocation(program, 'u_scale'), setup.scale);
    gl.uniform3fv(gl.getUniformLocation(program, 'u_light'), setup.light);
    for (const [name, [kind, value]] of Object.entries(uniforms)) {
      gl['uniform' + kind](gl.getUniformLocation(program, name), value);
    }
    gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT);
    gl.drawElements(gl.TRIANGLES, setup.indices.length, gl.UNSIGNED_SHORT, 0);
    // Reading a pixel waits for the frame: WebGL's finish() need not block.
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
  };
  // One round, as meshprep.render.frame_times_ms: the methods take turns frame by frame;
  // returns label -> the median of its `frames` timed frames, in ms.
  const median = (values) => {
    const sorted = [...values].sort((a, b) => a - b), mid = sorted.length >> 1;
    return sorted.length % 2 ? sorted[mid] : (sorted[mid - 1] + sorted[mid]) / 2;
  };
  window.meshprepTimes = (labels, uniforms, frames, warmup) => {
    const times = Object.fromEntries(labels.map((label) => [label, []]));
    for (let i = 0; i < warmup + frames; ++i) {
      for (let k = 0; k < labels.length; ++k) {
        const label = labels[(i + k) % labels.length];
        const start = performance.now();
        draw(label, uniforms);
        if (i >= warmup) times[label].push(performance.now() - start);
      }
    }
    return Object.fromEntries(labels.map((label) => [label, median(times[label])]));
  };
  // The RGBA bytes of one frame, bottom row first.
  window.meshprepRead = (label, uniforms) => {
    draw(label, uniforms);
    const image = new Uint8Array(setup.width * setup.height * 4);
    gl.readPixels(0, 0, setup.width, setup.height, gl.RGBA, gl.UNSIGNED_BYTE, image);
    return Array.from(image);
  };
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  return {renderer: info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER)};
}"""


def glsl_es(body: str) -> str:
    """A render shader body as GLSL ES 3.00 (WebGL2), with highp floats and ints."""
    return "#version 300 es\nprecision highp float;\nprecision highp int;\n" + body


def chromium_path() -> str:
    """The system's Chromium (Debian ``chromium``), or a MeshprepError naming it."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        raise MeshprepError("the WebGL2 timing needs Chromium: install Debian's chromium")
    return path


def webgl_times(sources: Mapping[str, str], count: int = DEFAULT_COUNT,
                size: Sequence[int] = (256, 256), frames: int = 10, repeats: int = 5,
                step: float = DEFAULT_STEP, args: Sequence[str] = CHROMIUM_ARGS) -> dict:
    """Time every method in headless Chromium through WebGL2 (SwiftShader by default).

    The same scene, shaders (as GLSL ES 3.00) and rounds as :func:`egl_times`,
    timed in the page with ``performance.now()``; each frame ends with a one-pixel
    ``readPixels``, which waits for it. Returns the same dict as :func:`egl_times`
    (``renderer`` is WebGL's unmasked renderer string; the probe's results come back as
    the bytes of their bits).
    """
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise MeshprepError("the WebGL2 timing needs Playwright: pip install playwright") from None
    width, height = render.check_size(size)
    uniforms = _uniforms(count, step)
    mesh = quad()
    center, scale = render.framing(mesh.positions, (width, height))
    setup = {"width": width, "height": height, "vertex": glsl_es(render.VERTEX_SHADER_BODY),
             "fragments": {label: glsl_es(COST_FRAGMENT_BODY.format(normalize_glsl=source))
                           for label, source in sources.items()}
             | {_PROBE: glsl_es(PROBE_WEBGL_BODY.format(normalize_glsl=""))},
             "vertices": np.concatenate([mesh.positions, mesh.normals], axis=1).ravel().tolist(),
             "indices": mesh.faces.ravel().tolist(), "center": center.tolist(),
             "scale": scale.tolist(), "light": list(render.LIGHT_DIRECTION)}
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium_path(), headless=True,
                                             args=list(args))
        try:
            page = browser.new_page()
            page.set_content(_PAGE)
            ready = page.evaluate(_SETUP_JS, setup)
            if "error" in ready:
                raise MeshprepError(f"WebGL2 in Chromium: {' '.join(ready['error'].split())}")
            def read(label: str, values: Mapping[str, object]) -> np.ndarray:
                """(H, W, 4) uint8, row 0 at the bottom."""
                data = page.evaluate("([label, u]) => meshprepRead(label, u)",
                                     [label, _typed(values)])
                return np.array(data, dtype=np.uint8).reshape(height, width, 4)

            covered = read(BASELINE, uniforms)[..., 1] > 127
            probe = read(_PROBE, _probe_uniforms(width, height)).astype(np.uint32)
            rounds = [page.evaluate("(a) => meshprepTimes(...a)",
                                    [list(sources), _typed(uniforms), frames,
                                     render.WARMUP_FRAMES])
                      for _ in range(repeats)]
        finally:
            browser.close()
    bits = (probe[..., 0] << 24) | (probe[..., 1] << 16) | (probe[..., 2] << 8) | probe[..., 3]
    return {"renderer": ready["renderer"], "pixels": int(covered.sum()), "count": count,
            "size": [width, height], "frames": frames, "repeats": repeats,
            "frame_ms": {label: [r[label] for r in rounds] for label in sources},
            "inversesqrt": inversesqrt_summary(_probe_d(width, height)[covered],
                                               bits.view(np.float32)[covered])}


def _typed(uniforms: Mapping[str, object]) -> dict[str, list]:
    """Uniform values as the page's draw() takes them: name -> [kind, value]."""
    return {name: ["1i" if isinstance(value, int) else "1f", value]
            for name, value in uniforms.items()}


# ------------------------------------------------------------------------------ SPIR-V

#: The fragment shader each method is compiled in for :func:`spirv_counts`.
_SPIRV_SHADER = """\
#version 450
layout(location = 0) in vec3 v_normal;
layout(location = 0) out vec4 f_color;
{normalize_glsl}
void main() {{
    f_color = vec4(fastNormalize(v_normal), 1.0);
}}
"""

#: The tools :func:`spirv_counts` runs, and the Debian packages that hold them.
SPIRV_TOOLS = {"glslangValidator": "glslang-tools", "spirv-opt": "spirv-tools",
               "spirv-dis": "spirv-tools"}


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise MeshprepError(f"SPIR-V counts need {name}: install Debian's {SPIRV_TOOLS[name]}")
    return path


def _run(command: list[str]) -> str:
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise MeshprepError(f"{Path(command[0]).name} failed: "
                            f"{' '.join((done.stdout + done.stderr).split())}")
    return done.stdout


def spirv_counts(normalize_glsl: str) -> dict:
    """Static instruction counts of one method, compiled to SPIR-V and optimized.

    The method's ``fastNormalize`` is called once in a fragment shader (``f_color =
    vec4(fastNormalize(v_normal), 1)``), compiled by ``glslangValidator -V``, optimized
    by ``spirv-opt -O`` (which inlines it) and disassembled by ``spirv-dis``. Counted are
    the instructions of ``main`` except those that only load the input and store the
    output (so ``none`` counts 0).

    Returns
    -------
    dict with ``arithmetic`` (core float and integer arithmetic, dot products, shifts and
    bit casts), ``extended`` (GLSL.std.450 instruction name -> count, e.g.
    ``InverseSqrt``, ``Normalize``, ``Fma``), ``other`` (opcode -> count) and ``total``
    """
    with tempfile.TemporaryDirectory(prefix="meshprep-spirv-") as folder:
        source, binary, optimized = (Path(folder) / name for name in
                                     ("cost.frag", "cost.spv", "cost.opt.spv"))
        source.write_text(_SPIRV_SHADER.format(normalize_glsl=normalize_glsl))
        _run([_tool("glslangValidator"), "-V", str(source), "-o", str(binary)])
        _run([_tool("spirv-opt"), "-O", str(binary), "-o", str(optimized)])
        text = _run([_tool("spirv-dis"), "--no-header", "--raw-id", str(optimized)])
    body = text[text.index(" OpFunction "):]
    arithmetic, extended, other = 0, Counter(), Counter()
    for line in body.splitlines():
        words = line.split("=")[-1].split()
        if not words or words[0] in _SPIRV_PLUMBING:
            continue
        if words[0] == "OpExtInst":
            extended[words[3]] += 1
        elif _SPIRV_ARITHMETIC.match(words[0]):
            arithmetic += 1
        else:
            other[words[0]] += 1
    return {"arithmetic": arithmetic, "extended": dict(extended), "other": dict(other),
            "total": arithmetic + sum(extended.values()) + sum(other.values())}


def cost_table(sources: Mapping[str, str], timings: Mapping[str, dict]) -> list[dict]:
    """One row per method: its SPIR-V counts and, per rasterizer, ns and ratio.

    Parameters
    ----------
    sources : label -> GLSL
    timings : rasterizer name -> an :func:`egl_times` / :func:`webgl_times` result

    Returns
    -------
    list of dicts with ``label``, ``spirv`` (:func:`spirv_counts`) and, per rasterizer
    name, its :func:`per_normalization` entry
    """
    costs = {name: per_normalization(timing) for name, timing in timings.items()}
    return [{"label": label, "spirv": spirv_counts(source),
             **{name: cost[label] for name, cost in costs.items()}}
            for label, source in sources.items()]


#: The rasterizers :func:`measure_cost` can time: name -> timing function.
RASTERIZERS: dict[str, Callable[..., dict]] = {"egl": egl_times, "webgl": webgl_times}


def measure_cost(rasterizers: Sequence[str] = ("egl",), count: int = DEFAULT_COUNT,
                 size: Sequence[int] = (256, 256), frames: int = 10, repeats: int = 5,
                 step: float = DEFAULT_STEP) -> dict:
    """Every method of :func:`methods` timed on each rasterizer, and its SPIR-V counts.

    Parameters
    ----------
    rasterizers : names of :data:`RASTERIZERS` (``egl``: the EGL context, llvmpipe without
        a GPU; ``webgl``: headless Chromium's WebGL2, SwiftShader)
    count, size, frames, repeats, step : as for :func:`egl_times`

    Returns
    -------
    dict with ``settings`` (``theta``, ``domain``, ``count``, ``step``, ``size``,
    ``frames``, ``repeats``), ``timings`` (name -> the timing function's result) and
    ``methods`` (:func:`cost_table`)
    """
    unknown = [name for name in rasterizers if name not in RASTERIZERS]
    if unknown:
        raise MeshprepError(f"unknown rasterizer {unknown[0]!r}: use one of {', '.join(RASTERIZERS)}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise MeshprepError(f"the cost needs at least one timing round, got repeats={repeats!r}")
    sources = methods()
    timings = {name: RASTERIZERS[name](sources, count, size, frames, repeats, step)
               for name in rasterizers}
    return {"settings": {"theta": COST_THETA, "domain": COST_DOMAIN, "count": count,
                         "step": step, "size": list(render.check_size(size)), "frames": frames,
                         "repeats": repeats},
            "timings": timings, "methods": cost_table(sources, timings)}
