r"""A real rasterizer for judging normalization methods: OpenGL through moderngl, headless.

Meshes are drawn with per-pixel diffuse shading, ``I = max(dot(L, n), 0)``, where ``n``
is the rasterizer's interpolation of the vertex normals passed through a GLSL function
``vec3 fastNormalize(vec3 n)`` pasted into the fragment shader. That function is the
only thing that differs between methods, so comparing images (or frame times) compares
normalization methods in the shader's own float32 arithmetic:

- :data:`NORMALIZE_GLSL` holds ``exact`` (``normalize(n)``), ``none`` (``n`` as
  interpolated), ``newton`` (one Newton step for ``1/sqrt(d)`` from 1) and
  ``fast_rsqrt`` (the 0x5f3759df bit trick plus one Newton step);
- a polynomial ``n * P(dot(n, n))`` comes from :func:`meshprep.shaders.glsl`, or from any
  caller-written source defining ``fastNormalize``.

Camera and interpolation
------------------------
The camera is orthographic, looking along -z with +y up, and frames the bounding box of
the mesh's positions (uniform scale, :data:`MARGIN` of the image left free, the box's
centre in the image centre): see :func:`framing`. Every vertex has clip ``w = 1``, so
perspective-correct interpolation (the default ``smooth`` qualifier used here) and
screen-linear ``noperspective`` interpolation coincide: the interpolated normal at a
pixel is exactly the barycentric combination ``Σ λi ni`` of the pixel centre's
barycentrics in the projected triangle. The light is directional and fixed,
:data:`LIGHT_DIRECTION`. Both faces of a triangle are drawn (no culling); a depth test
keeps the nearest surface. There is no multisampling: each pixel is shaded once, at its
centre.

Render targets are float32 textures read back as float32, so the returned intensities
are the shader's own values, not 8-bit rounded ones.

The context is a standalone EGL context (Mesa's llvmpipe where there is no GPU). Without
EGL every entry point raises one :class:`~meshprep.errors.MeshprepError` naming the Debian
packages to install.
"""

from __future__ import annotations

import functools
import operator
import time
from collections.abc import Mapping, Sequence
from io import BytesIO
from types import TracebackType
from typing import TYPE_CHECKING

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh

if TYPE_CHECKING:
    import moderngl

#: Unit vector towards the light (upper left, in front of the mesh), in world = view space.
LIGHT_DIRECTION: tuple[float, float, float] = tuple(
    float(x) for x in np.array([-1.0, 1.0, 2.0]) / np.sqrt(6.0)
)

#: Fraction of the image's width (or height, whichever binds) left around the mesh.
MARGIN = 0.05

#: Largest accepted image side, in pixels.
MAX_SIZE = 8192

#: Debian packages that provide a headless EGL context with Mesa's software rasterizer.
DEBIAN_PACKAGES = ("libegl1", "libegl-mesa0", "libgl1", "libgl1-mesa-dri")

#: GLSL sources of the built-in normalization methods, each defining
#: ``vec3 fastNormalize(vec3 n)``.
NORMALIZE_GLSL: dict[str, str] = {
    "exact": """\
vec3 fastNormalize(vec3 n) {
    return normalize(n);
}
""",
    "none": """\
vec3 fastNormalize(vec3 n) {
    return n;
}
""",
    "newton": """\
// One Newton-Raphson step for 1/sqrt(d) from the starting value 1.
vec3 fastNormalize(vec3 n) {
    return n * (3.0 - dot(n, n)) * 0.5;
}
""",
    "fast_rsqrt": """\
// The magic-constant estimate of 1/sqrt(d), refined by one Newton-Raphson step.
vec3 fastNormalize(vec3 n) {
    float d = dot(n, n);
    float y = intBitsToFloat(0x5f3759df - (floatBitsToInt(d) >> 1));
    y = y * (1.5 - 0.5 * d * y * y);
    return n * y;
}
""",
}

#: The version line of the render shaders. Their bodies below are also valid GLSL ES 3.00
#: (with ``precision highp float;``), which :mod:`meshprep.shader_cost` runs in WebGL2.
GLSL_VERSION = "#version 330 core\n"

#: The vertex shader's body: positions to NDC by :func:`framing`'s ``center`` and ``scale``.
VERTEX_SHADER_BODY = """\
uniform vec3 u_center;
uniform vec3 u_scale;
in vec3 in_position;
in vec3 in_normal;
out vec3 v_normal;
void main() {
    v_normal = in_normal;
    gl_Position = vec4((in_position - u_center) * u_scale, 1.0);
}
"""

#: The fragment shader's body, a template: ``{normalize_glsl}`` is the method's
#: ``fastNormalize``; it writes ``(intensity, 1)`` (the 1 marks coverage).
FRAGMENT_SHADER_BODY = """\
uniform vec3 u_light;
in vec3 v_normal;
out vec2 f_shade;

{normalize_glsl}

void main() {{
    vec3 n = fastNormalize(v_normal);
    f_shade = vec2(max(dot(u_light, n), 0.0), 1.0);
}}
"""

#: Frames drawn, untimed, before :func:`frame_ms` starts timing.
WARMUP_FRAMES = 3


# ------------------------------------------------------------------------------ context


def create_context() -> moderngl.Context:
    """A new standalone OpenGL 3.3+ context on EGL.

    Raises
    ------
    MeshprepError
        when moderngl is not installed or no EGL context can be made, naming what to
        install.
    """
    try:
        import moderngl
    except ImportError:
        raise MeshprepError("rendering needs moderngl: pip install moderngl") from None
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as error:  # noqa: BLE001 - glcontext raises bare Exception
        raise MeshprepError(
            f"cannot create a headless OpenGL context on EGL ({error}); install the "
            f"Debian packages {' '.join(DEBIAN_PACKAGES)}"
        ) from error


@functools.lru_cache(maxsize=1)
def context() -> moderngl.Context:
    """The process's shared rendering context, created on first use (see :func:`create_context`)."""
    return create_context()


@functools.lru_cache(maxsize=64)
def _program(normalize_glsl: str, fragment_body: str = FRAGMENT_SHADER_BODY) -> moderngl.Program:
    import moderngl

    try:
        return context().program(
            vertex_shader=GLSL_VERSION + VERTEX_SHADER_BODY,
            fragment_shader=GLSL_VERSION + fragment_body.format(normalize_glsl=normalize_glsl),
        )
    except moderngl.Error as error:
        raise MeshprepError(
            f"the normalization GLSL does not compile: {' '.join(str(error).split())}"
        ) from error


# ------------------------------------------------------------------------------ framing


def check_size(size: Sequence[int]) -> tuple[int, int]:
    """``(width, height)`` as ints, or a :class:`MeshprepError` unless both are integers
    from 1 to :data:`MAX_SIZE`."""
    try:
        width, height = (operator.index(s) for s in size)
    except (TypeError, ValueError):
        raise MeshprepError(f"size must be two integers WIDTH HEIGHT, got {size!r}") from None
    if not (1 <= width <= MAX_SIZE and 1 <= height <= MAX_SIZE):
        raise MeshprepError(
            f"size {width}x{height} is out of range: width and height must be 1 to {MAX_SIZE}"
        )
    return width, height


def framing(positions: np.ndarray, size: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The orthographic camera that frames ``positions`` in a ``size`` image.

    Normalized device coordinates are ``ndc = (p - center) * scale``: x right, y up, z
    the depth in [-1, 1] (nearer, i.e. larger world z, is smaller). Pixel ``(row, col)``
    of the returned images (row 0 at the top) has its centre at
    ``ndc_x = 2 (col + 0.5) / W - 1``, ``ndc_y = 1 - 2 (row + 0.5) / H``.

    Parameters
    ----------
    positions : (V, 3) float, the points to frame
    size : (W, H) int, the image size in pixels

    Returns
    -------
    center : (3,) float64, the bounding box's centre
    scale : (3,) float64, world-to-NDC scale per axis (``scale[2] < 0``)
    """
    width, height = check_size(size)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    low, high = positions.min(axis=0), positions.max(axis=0)
    extent = high - low
    # World units per pixel: the binding axis fills all but MARGIN of its side.
    per_pixel = max(extent[0] / width, extent[1] / height) / (1.0 - MARGIN)
    if per_pixel == 0.0:
        per_pixel = 1.0 / min(width, height)
    depth = extent[2] / (1.0 - MARGIN) if extent[2] > 0 else 1.0
    scale = np.array([2.0 / (width * per_pixel), 2.0 / (height * per_pixel), -2.0 / depth])
    return (low + high) / 2.0, scale


# ------------------------------------------------------------------------------ drawing


def _meshes(mesh: Mesh | Sequence[Mesh]) -> list[Mesh]:
    meshes = [mesh] if isinstance(mesh, Mesh) else list(mesh)
    if not meshes:
        raise MeshprepError("nothing to render: no meshes")
    return meshes


class _Target:
    """One mesh (or several) uploaded, with a float32 framebuffer of the image's size."""

    def __init__(self, meshes: list[Mesh], size: tuple[int, int]) -> None:
        ctx = context()
        self.ctx = ctx
        self.size = size
        positions = np.concatenate([m.positions for m in meshes])
        offsets = np.cumsum([0] + [m.vertex_count for m in meshes[:-1]])
        faces = np.concatenate([m.faces + off for m, off in zip(meshes, offsets)])
        vertices = np.concatenate(
            [positions, np.concatenate([m.normals for m in meshes])], axis=1
        ).astype("f4")
        self.center, self.scale = framing(positions, size)
        self.vbo = ctx.buffer(vertices.tobytes())
        self.ibo = ctx.buffer(faces.astype("u4").tobytes())
        self.color = ctx.texture(size, 2, dtype="f4")
        self.depth = ctx.depth_renderbuffer(size)
        self.fbo = ctx.framebuffer(color_attachments=[self.color], depth_attachment=self.depth)
        self.vaos: dict[int, moderngl.VertexArray] = {}

    def __enter__(self) -> _Target:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 trace: TracebackType | None) -> None:
        for vao in self.vaos.values():
            vao.release()
        for obj in (self.fbo, self.depth, self.color, self.ibo, self.vbo):
            obj.release()

    def draw(self, program: moderngl.Program, uniforms: Mapping[str, object] | None = None) -> None:
        """Clear the framebuffer and draw the mesh once with ``program`` and, beyond the
        camera and light, ``uniforms`` (name -> value)."""
        import moderngl

        vao = self.vaos.get(program.glo)
        if vao is None:
            vao = self.ctx.vertex_array(
                program, [(self.vbo, "3f 3f", "in_position", "in_normal")], self.ibo
            )
            self.vaos[program.glo] = vao
        program["u_center"].value = tuple(self.center)
        program["u_scale"].value = tuple(self.scale)
        program["u_light"].value = LIGHT_DIRECTION
        for name, value in (uniforms or {}).items():
            program[name].value = value
        self.fbo.use()
        self.ctx.disable(moderngl.CULL_FACE)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        vao.render(moderngl.TRIANGLES)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """The drawn intensity (H, W) float32 and coverage (H, W) bool, row 0 at the top."""
        width, height = self.size
        data = self.fbo.read(components=2, dtype="f4")
        shade = np.frombuffer(data, dtype=np.float32).reshape(height, width, 2)[::-1]
        return np.ascontiguousarray(shade[..., 0]), shade[..., 1] > 0.5


def render(
    mesh: Mesh | Sequence[Mesh], normalize_glsl: str, size: Sequence[int] = (128, 128), *,
    fragment_body: str = FRAGMENT_SHADER_BODY, uniforms: Mapping[str, object] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rasterize ``mesh`` with diffuse shading through the normalization ``normalize_glsl``.

    Parameters
    ----------
    mesh : a :class:`~meshprep.mesh.Mesh`, or several drawn together in one frame
    normalize_glsl : GLSL source defining ``vec3 fastNormalize(vec3 n)``, e.g. a value of
        :data:`NORMALIZE_GLSL` or :func:`meshprep.shaders.glsl` of an approximation
    size : (W, H) int, the image size in pixels
    fragment_body, uniforms : another fragment shader body (a template like
        :data:`FRAGMENT_SHADER_BODY`, writing ``(intensity, 1)``) and the values of its own
        uniforms; the microbenchmark of :mod:`meshprep.shader_cost` uses them

    Returns
    -------
    image : (H, W) float32, ``max(dot(L, fastNormalize(n)), 0)`` per pixel, 0 where the
        mesh does not cover the pixel; row 0 is the top of the image
    mask : (H, W) bool, True where a triangle covers the pixel's centre

    Raises
    ------
    MeshprepError
        for a bad size, GLSL that does not compile, or no EGL context.
    """
    meshes, size = _meshes(mesh), check_size(size)
    program = _program(normalize_glsl, fragment_body)
    with _Target(meshes, size) as target:
        target.draw(program, uniforms)
        return target.read()


def frame_ms(
    mesh: Mesh | Sequence[Mesh], normalize_glsl: str, size: Sequence[int] = (512, 512),
    frames: int = 50,
) -> float:
    """The median wall time of one frame, drawn and finished (``ctx.finish()``), in ms.

    The mesh is uploaded once; after :data:`WARMUP_FRAMES` untimed frames, each of
    ``frames`` frames is a clear, one draw and ``finish``, timed on its own (see
    :func:`frame_times_ms`). Compare methods by the ratio of their medians on the same
    mesh, size and machine.

    Parameters
    ----------
    mesh, normalize_glsl, size : as for :func:`render`
    frames : int >= 1, timed frames

    Returns
    -------
    float, the median frame time in milliseconds
    """
    return float(np.median(frame_times_ms(mesh, [normalize_glsl], size, frames)))


def frame_times_ms(
    mesh: Mesh | Sequence[Mesh], sources: Sequence[str], size: Sequence[int], frames: int, *,
    fragment_body: str = FRAGMENT_SHADER_BODY, uniforms: Mapping[str, object] | None = None,
) -> np.ndarray:
    """Wall times of frames drawn with each of several sources in turn, in ms.

    The mesh is uploaded once. Every source draws :data:`WARMUP_FRAMES` untimed frames;
    then, ``frames`` times, every source draws one frame (a clear, one draw and
    ``finish``), timed on its own, round ``f`` starting at source ``f mod n``: all sources
    meet the same machine, frame by frame.

    Parameters
    ----------
    mesh, size, fragment_body, uniforms : as for :func:`render`
    sources : the ``normalize_glsl`` of each method
    frames : int >= 1, timed frames per source

    Returns
    -------
    (len(sources), frames) float64, milliseconds
    """
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise MeshprepError(f"frames must be a positive integer, got {frames!r}")
    meshes, size = _meshes(mesh), check_size(size)
    programs = [_program(source, fragment_body) for source in sources]
    times = np.zeros((len(programs), frames))
    with _Target(meshes, size) as target:
        for index in range(WARMUP_FRAMES + frames):
            for offset in range(len(programs)):
                slot = (index + offset) % len(programs)
                start = time.perf_counter()
                target.draw(programs[slot], uniforms)
                target.ctx.finish()
                if index >= WARMUP_FRAMES:
                    times[slot, index - WARMUP_FRAMES] = 1000.0 * (time.perf_counter() - start)
    return times


def to_png(image: np.ndarray) -> bytes:
    """Encode an intensity image as an 8-bit greyscale PNG.

    Parameters
    ----------
    image : (H, W) float, intensities; clipped to [0, 1] and rounded to 0..255

    Returns
    -------
    bytes, the PNG file
    """
    from PIL import Image

    grey = np.rint(np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0) * 255.0)
    buffer = BytesIO()
    Image.fromarray(grey.astype(np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()
