"""The moderngl renderer: real images on a headless EGL context, checked against the CPU.

Nothing here is skipped where the EGL packages are installed; without them the tests
skip, except under ``CI=true``, where a missing context fails them.
"""

from __future__ import annotations

import os
import sys
from io import BytesIO

import numpy as np
import pytest
import trimesh
from PIL import Image

from meshprep import approx, io, render, shaders
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh

SIZE = (128, 128)

#: A hand-written polynomial (Lyon's three Taylor terms of 1/sqrt(d) about 1), to check
#: that the caller's GLSL is what the shader runs.
TAYLOR_GLSL = """\
vec3 fastNormalize(vec3 n) {
    float d = dot(n, n);
    return n * (1.875 + d * (-1.25 + d * 0.375));
}
"""


def require_context() -> None:
    """Skip without an EGL context, or fail under CI=true, where it must exist."""
    try:
        render.context()
    except MeshprepError as error:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true but no rendering context: {error}")
        pytest.skip(str(error))


@pytest.fixture(autouse=True)
def gl() -> None:
    require_context()


def sphere(subdivisions: int) -> Mesh:
    """A unit icosphere with exact radial normals."""
    shape = trimesh.creation.icosphere(subdivisions=subdivisions)
    normals = shape.vertices / np.linalg.norm(shape.vertices, axis=1, keepdims=True)
    return Mesh(positions=shape.vertices, faces=shape.faces, normals=normals)


def unit(*v: float) -> np.ndarray:
    v = np.array(v, dtype=np.float64)
    return v / np.linalg.norm(v)


#: One big triangle in the z = 0 plane whose unit normals are 35-45° apart.
TRIANGLE = Mesh(
    positions=[[-1.0, -0.8, 0.0], [1.0, -1.0, 0.0], [0.1, 1.0, 0.0]],
    faces=[[0, 1, 2]],
    normals=[unit(-0.6, -0.3, 1.0), unit(0.5, -0.2, 1.0), unit(0.0, 0.7, 1.0)],
)


def _fast_rsqrt(d: np.ndarray) -> np.ndarray:
    d = d.astype(np.float32)
    y = (np.int32(0x5F3759DF) - (d.view(np.int32) >> 1)).view(np.float32)
    return (y * (np.float32(1.5) - np.float32(0.5) * d * y * y)).astype(np.float64)


#: The CPU (float64, except fast_rsqrt's bit trick in float32) scale factor each method
#: applies to an interpolated normal with squared length d.
CPU_SCALE = {
    "exact": lambda d: 1.0 / np.sqrt(d),
    "none": lambda d: np.ones_like(d),
    "newton": lambda d: (3.0 - d) * 0.5,
    "fast_rsqrt": _fast_rsqrt,
    "taylor": lambda d: 1.875 + d * (-1.25 + d * 0.375),
}
GLSL = {**render.NORMALIZE_GLSL, "taylor": TAYLOR_GLSL}


def cpu_reference(mesh: Mesh, size: tuple[int, int], scale) -> tuple[np.ndarray, np.ndarray]:
    """Shade the single triangle of ``mesh`` at every pixel centre in float64.

    Returns the intensity (H, W) and the smallest barycentric coordinate (H, W) of each
    pixel centre, from the projected (NDC) triangle and :func:`render.framing`.
    """
    width, height = size
    center, ndc_scale = render.framing(mesh.positions, size)
    corners = (mesh.positions.astype(np.float32).astype(np.float64) - center) * ndc_scale
    cols, rows = np.meshgrid(np.arange(width), np.arange(height))
    px = 2.0 * (cols + 0.5) / width - 1.0
    py = 1.0 - 2.0 * (rows + 0.5) / height
    (x0, y0), (x1, y1), (x2, y2) = corners[:, :2]
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    l1 = ((px - x0) * (y2 - y0) - (x2 - x0) * (py - y0)) / area
    l2 = ((x1 - x0) * (py - y0) - (px - x0) * (y1 - y0)) / area
    bary = np.stack([1.0 - l1 - l2, l1, l2], axis=-1)
    normals = mesh.normals.astype(np.float32).astype(np.float64)
    n = bary @ normals
    shaded = n * scale(np.einsum("...i,...i", n, n))[..., None]
    intensity = np.maximum(shaded @ np.array(render.LIGHT_DIRECTION), 0.0)
    return intensity, bary.min(axis=-1)


@pytest.mark.parametrize("method", sorted(GLSL))
def test_triangle_matches_the_cpu_reference(method: str) -> None:
    size = (96, 80)
    image, mask = render.render(TRIANGLE, GLSL[method], size)
    reference, inside = cpu_reference(TRIANGLE, size, CPU_SCALE[method])
    assert image.dtype == np.float32 and image.shape == (80, 96)
    assert mask.dtype == bool and mask.shape == (80, 96)
    assert mask[inside > 1e-4].all() and not mask[inside < -1e-4].any()
    interior = inside > 1e-3
    assert interior.sum() > 1500 and (reference[interior] > 0.2).all()  # all lit
    assert np.abs(image[interior] - reference[interior]).max() < 1e-5
    assert (image[~mask] == 0).all()


def test_methods_differ_on_the_triangle() -> None:
    """The triangle's normals are far apart, so every method changes the image."""
    images = {m: render.render(TRIANGLE, GLSL[m], (64, 64))[0] for m in GLSL}
    for method in set(GLSL) - {"exact"}:
        assert np.abs(images[method] - images["exact"]).max() > 1e-4, method


def test_sphere_covers_a_disc_of_the_framed_size() -> None:
    image, mask = render.render(sphere(3), render.NORMALIZE_GLSL["exact"], SIZE)
    radius = (1.0 - render.MARGIN) * SIZE[0] / 2
    assert abs(mask.sum() / (np.pi * radius**2) - 1.0) < 0.03
    assert mask[64, 64] and not mask[0].any() and not mask[:, 0].any() and not mask[-1].any()
    assert image.min() >= 0.0 and image.max() <= 1.0
    assert (image[~mask] == 0).all()
    # Lit from the upper left: that side is bright, the lower right is in shadow.
    assert image[30, 30] > 0.8 and image[100, 100] == 0.0


def test_spot_is_framed_inside_the_image(shared_meshes) -> None:
    mesh = io.load(shared_meshes / "spot.obj").meshes[0]
    image, mask = render.render(mesh, render.NORMALIZE_GLSL["exact"], (128, 96))
    assert mask.shape == (96, 128)
    assert 0.1 < mask.mean() < 0.9
    rows, cols = np.nonzero(mask)
    spans = (rows.max() - rows.min() + 1, cols.max() - cols.min() + 1)
    # The bounding box fills all but the margin of its binding side.
    assert max(spans[0] / 96, spans[1] / 128) == pytest.approx(1.0 - render.MARGIN, abs=0.03)
    assert image.min() >= 0.0 and image.max() <= 1.0 and image[mask].max() > 0.8


def test_readback_is_float32_not_8_bit() -> None:
    image, mask = render.render(sphere(3), render.NORMALIZE_GLSL["exact"], SIZE)
    lit = image[mask & (image > 0)]
    steps = lit * 255.0
    assert len(np.unique(lit)) > 1000
    assert np.mean(np.abs(steps - np.rint(steps)) > 1e-3) > 0.9


def test_none_is_never_brighter_than_exact() -> None:
    """|n| < 1 inside every triangle, so the unnormalized intensity is lower where lit."""
    mesh = sphere(2)
    exact, mask = render.render(mesh, render.NORMALIZE_GLSL["exact"], SIZE)
    none, same = render.render(mesh, render.NORMALIZE_GLSL["none"], SIZE)
    assert (mask == same).all()
    lit = mask & (exact > 0.05)
    assert (none[lit] <= exact[lit] + 1e-6).all()
    assert np.mean(none[lit] < exact[lit] - 1e-4) > 0.5
    # On this sphere cos φ ≥ 0.947: d ≥ (1 + 2·0.947)/3, an intensity loss under 3.6 %.
    assert (none[lit] >= exact[lit] * (1 - 0.036)).all()


@pytest.mark.parametrize(("method", "tolerance"), [("newton", 1e-5), ("fast_rsqrt", 2e-3)])
def test_cheap_methods_are_close_to_exact_on_a_fine_sphere(method: str, tolerance: float) -> None:
    mesh = sphere(4)
    exact, mask = render.render(mesh, render.NORMALIZE_GLSL["exact"], SIZE)
    image, same = render.render(mesh, render.NORMALIZE_GLSL[method], SIZE)
    assert (mask == same).all()
    error = np.abs(image - exact)[mask]
    assert error.max() < tolerance
    assert error.max() > 0.0  # and it is not normalize() in disguise


def test_fitted_polynomial_stays_within_its_bound() -> None:
    """shaders.glsl of approx.fit for the sphere's Θ errs by at most its float32 bound."""
    mesh = sphere(2)
    theta = float(face_cos_phi(mesh.normals, mesh.faces)[0].min())
    fitted = approx.fit(theta, 2, method="minimax", domain="triangle")
    exact, mask = render.render(mesh, render.NORMALIZE_GLSL["exact"], SIZE)
    poly, _ = render.render(mesh, shaders.glsl(fitted), SIZE)
    none, _ = render.render(mesh, render.NORMALIZE_GLSL["none"], SIZE)
    lit = mask & (exact > 0.05)
    relative = np.abs(poly[lit] / exact[lit] - 1.0)
    # Slack for the float32 shading rounding of both images (as `compare` allows).
    assert (relative <= fitted.max_rel_error_f32 + 16 * 2.0**-24 / exact[lit]).all()
    assert relative.max() < np.abs(none[lit] / exact[lit] - 1.0).max() / 10


def test_frame_ms_times_frames() -> None:
    mesh = sphere(2)
    times = [render.frame_ms(mesh, render.NORMALIZE_GLSL[m], (64, 64), frames=5)
             for m in ("exact", "none")]
    assert all(np.isfinite(t) and t > 0 for t in times)
    with pytest.raises(MeshprepError, match="frames"):
        render.frame_ms(mesh, render.NORMALIZE_GLSL["exact"], (64, 64), frames=0)


def test_to_png_is_8_bit_grey() -> None:
    image = np.array([[0.0, 0.5], [1.0, 2.0]], dtype=np.float32)
    png = render.to_png(image)
    with Image.open(BytesIO(png)) as decoded:
        assert decoded.mode == "L" and decoded.size == (2, 2)
        assert np.array_equal(np.asarray(decoded), [[0, 128], [255, 255]])


@pytest.mark.parametrize("size", [(0, 10), (10, render.MAX_SIZE + 1), (10.5, 10), ("a", 3), (5,)])
def test_bad_size_is_refused(size) -> None:
    with pytest.raises(MeshprepError, match="size"):
        render.render(TRIANGLE, render.NORMALIZE_GLSL["exact"], size)


def test_glsl_that_does_not_compile_is_one_line() -> None:
    with pytest.raises(MeshprepError, match="does not compile") as error:
        render.render(TRIANGLE, "vec3 fastNormalize(vec3 n) { return n * undefined_name; }")
    assert "\n" not in str(error.value)


def test_no_egl_names_the_debian_packages(monkeypatch) -> None:
    import moderngl

    def no_egl(**kwargs):
        raise Exception("libEGL.so.1 not loaded")  # what glcontext raises

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(MeshprepError) as error:
        render.create_context()
    message = str(error.value)
    assert "\n" not in message and "libEGL.so.1 not loaded" in message
    assert all(package in message for package in render.DEBIAN_PACKAGES)


def test_no_moderngl_says_what_to_install(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "moderngl", None)
    with pytest.raises(MeshprepError, match="pip install moderngl"):
        render.create_context()
