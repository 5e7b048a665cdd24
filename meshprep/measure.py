r"""Measured image error and cost of every normalization method, over Θ.

For each Θ the scene's meshes are refined in memory (:func:`meshprep.refine.refine`) and
tagged (:func:`meshprep.export.make_tags`, degrees 1–3); then every method of
:func:`variants` renders the refined meshes through :func:`meshprep.render.render`, and
each image is compared with the ``exact`` image (``normalize()``) of the same meshes.
The methods: ``exact``; ``none``; ``poly`` of degree 1, 2, 3, exactly the snippet
:func:`meshprep.shaders.glsl` emits for the minimax fit at the tag's Θ (the level the
meshes meet, their min cos φ) and domain; ``newton`` (one Newton step from 1);
``fast_rsqrt`` (0x5f3759df and one Newton step).

What is measured
----------------
Over the *covered* pixels (pixel centres that a triangle covers in both images):

- ``max_abs_error``, ``p99_abs_error``: ``|I_method - I_exact|``;
  ``max_error_8bit_levels`` is ``255 × max_abs_error``.

Over the *lit* pixels, the covered ones with ``I_exact >= INTENSITY_FLOOR``:

- ``max_rel_error``, ``p99_rel_error``: ``|I_method / I_exact - 1|``.

Why a floor on the intensity: in exact arithmetic ``I_poly / I_exact = sqrt(d) P(d)``
at every lit pixel, whatever the light, so the polynomial's bound applies pixel by
pixel. The images, though, are float32: the shading's ``dot(L, n)`` errs by up to
``γ3 |n| ≈ 3·2^-24`` *absolutely*, so its relative error grows like ``1 / I`` towards
the terminator, and at ``I_exact = 0`` the ``max(…, 0)`` clamp leaves no ratio at all.
:data:`INTENSITY_FLOOR` = 0.05 (about 13 of 255 levels) keeps the ratio meaningful
(the worst rounding term below is then 2·10⁻⁵) while dropping only the dimmest rim of
the terminator, where the 8-bit absolute error above still counts every pixel.

The float32 measurement floor
-----------------------------
The tagged bound (``max_rel_error_f32``) covers what the polynomial computes in float32
(``dot(N, N)``, Horner, the product ``N * p``), not the rest of the two shaders. Per lit
pixel the rest adds at most about ``(3 + 1) u`` on the method's side (``dot(L, ·)`` and
the direction change of the per-component product ``N * p``) and ``(3 + 1.5 + 2 + 1) u``
on the reference's (``dot(L, ·)``, ``normalize``'s own ``dot(n, n)``, ``inversesqrt`` at
its GLSL 2-ulp limit, the product), ``u = 2^-24``, each relative to ``I_exact``. The
measurement floor of a pixel is therefore taken as

    floor(I_exact) = SHADING_ROUNDING_UNITS · 2^-24 / I_exact,   SHADING_ROUNDING_UNITS = 16,

a margin of about 1.4 over that sum. A row's ``floor`` is its largest value,
``16 · 2^-24 / INTENSITY_FLOOR ≈ 1.9e-5``; ``max_rel_error_net`` is the largest
``|I_method / I_exact - 1| - floor(I_exact)`` over the lit pixels (at least 0), the
error that float32 shading cannot explain; ``within_bound`` says whether it is at most
``bound``. Consequently ``max_rel_error <= bound + floor`` whenever ``within_bound``.

``bound`` is the tag's ``max_rel_error_f32`` for ``poly`` (``bound_source`` ``"tag"``)
and :func:`meshprep.approx.alternatives`' float32 figure at the same Θ and domain for
``none``, ``newton`` and ``fast_rsqrt`` (``"alternatives"``); ``exact`` has none.

The float64 reference
---------------------
:func:`reference_errors` shades the same scene on the CPU in float64: each covered pixel's
triangle comes from a ``gl_PrimitiveID`` render, its barycentric coordinates at the pixel
centre from the float32 vertex positions projected as the vertex shader does, the
normal from the float32 vertex normals. On faces whose three normals are equal the
direction of the interpolated normal cannot depend on the barycentrics, so the
difference there is the accuracy of ``normalize`` and ``dot`` alone; on smooth meshes it
also holds the rasterizer's own float32 interpolation.

Cost
----
Per Θ (``refinement``): triangles and vertices after refinement, the refiner's own
seconds (its report's ``seconds``, measured under :mod:`tracemalloc`) and the peak of
memory traced during refinement, in MiB. Per row: ``frame_ms``, the median over
``repeats`` of :func:`meshprep.render.frame_ms` (itself a median of ``frames`` frames),
every method of one Θ timed in turn within each repeat (interleaved), on the same
refined meshes and image size; ``frame_ratio`` is that over ``exact``'s.
"""

from __future__ import annotations

import statistics
import tracemalloc
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from meshprep import approx, export, render, shaders
from meshprep.analysis import check_theta
from meshprep.errors import MeshprepError
from meshprep.io import concatenate
from meshprep.mesh import Mesh
from meshprep.normals import as_float32
from meshprep.pipeline import refine_meshes

#: The paper's thresholds above 0: 1/2, 3/4, 7/8, 15/16, 31/32.
DEFAULT_THETAS: tuple[float, ...] = (0.5, 0.75, 0.875, 0.9375, 0.96875)
#: Degrees of ``poly`` rendered (and tagged) for every Θ.
DEGREES: tuple[int, ...] = (1, 2, 3)
#: The values of a row's ``method``.
METHODS: tuple[str, ...] = ("exact", "none", "poly", "newton", "fast_rsqrt")
#: Lit pixels: ``I_exact`` at least this (see the module docstring).
INTENSITY_FLOOR = 0.05
#: Units of 2^-24, relative to ``I_exact``, that float32 shading may add to a ratio.
SHADING_ROUNDING_UNITS = 16
#: The largest float32 measurement floor of a lit pixel.
FLOAT32_FLOOR = SHADING_ROUNDING_UNITS * 2.0**-24 / INTENSITY_FLOOR
#: The paper's visual threshold and one 8-bit level, drawn on the error plots.
VISUAL_THRESHOLD = export.VISUAL_THRESHOLD
ONE_LEVEL = 1.0 / 255.0
#: ``gl_PrimitiveID`` is read back as a float32 intensity: exact while below this.
MAX_REFERENCE_FACES = 1 << 21

#: The alternatives of :func:`meshprep.approx.alternatives` behind each built-in method.
_ALTERNATIVE = {"none": "no normalization", "newton": "Newton step (correct)",
                "fast_rsqrt": "fast inverse sqrt + Newton"}

#: The CSV columns of a row, in order (every key of :func:`compare`'s rows).
ROW_KEYS: tuple[str, ...] = (
    "theta", "theta_achieved", "method", "degree", "label", "faces", "vertices",
    "covered_pixels", "lit_pixels", "max_abs_error", "p99_abs_error", "max_error_8bit_levels",
    "max_rel_error", "p99_rel_error", "floor", "max_rel_error_net", "bound", "bound_source",
    "within_bound", "frame_ms", "frame_ratio",
)


@dataclass(frozen=True)
class Variant:
    """One normalization method as a shader: what a row measures.

    Attributes
    ----------
    method : one of :data:`METHODS`
    degree : the degree of P for ``poly``, else None
    glsl : the GLSL source defining ``vec3 fastNormalize(vec3 n)``
    bound : the float32 relative error bound at the tag's Θ, None for ``exact``
    bound_source : ``"tag"``, ``"alternatives"`` or None
    """

    method: str
    degree: int | None
    glsl: str
    bound: float | None
    bound_source: str | None

    @property
    def label(self) -> str:
        """``poly-2`` for a polynomial, else the method's name."""
        return f"{self.method}-{self.degree}" if self.degree is not None else self.method


def variants(tags: dict) -> list[Variant]:
    """Every method for meshes tagged with ``tags``: exact, none, poly 1–3, newton, fast_rsqrt.

    Parameters
    ----------
    tags : a :func:`meshprep.export.make_tags` object holding the degrees of :data:`DEGREES`
    """
    alternatives = {a["name"]: a["max_rel_error_f32"]
                    for a in approx.alternatives(tags["theta"], tags["domain"])}

    def builtin(method: str) -> Variant:
        name = _ALTERNATIVE.get(method)
        return Variant(method, None, render.NORMALIZE_GLSL[method],
                       alternatives[name] if name else None, "alternatives" if name else None)

    polys = [Variant("poly", entry["degree"],
                     shaders.glsl(approx.fit(tags["theta"], entry["degree"], "minimax",
                                             tags["domain"])),
                     entry["max_rel_error_f32"], "tag")
             for entry in tags["approximations"]]
    return [builtin("exact"), builtin("none"), *polys, builtin("newton"), builtin("fast_rsqrt")]


def refine_scene(meshes: Sequence[Mesh], theta: float) -> tuple[list[Mesh], dict, dict]:
    """Refine every mesh to Θ in memory, tag them together, and measure the refinement.

    Returns
    -------
    refined : the refined meshes, in order
    tags : :func:`meshprep.export.make_tags` of them, degrees :data:`DEGREES`
    cost : ``theta``, ``theta_achieved``, ``faces_in``, ``faces``, ``vertices_in``,
        ``vertices``, ``rounds``, ``seconds`` (the refiner's, summed over meshes),
        ``peak_mib`` (peak memory traced by :mod:`tracemalloc` during refinement),
        ``faces_per_second`` (output faces per refinement second)
    """
    theta = check_theta(theta)
    tracing = tracemalloc.is_tracing()
    if not tracing:
        tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        refined, reports = refine_meshes(meshes, theta)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        if not tracing:
            tracemalloc.stop()
    tags = export.make_tags(refined, theta, degrees=DEGREES)
    seconds = sum(report["seconds"] for report in reports)
    faces = sum(mesh.face_count for mesh in refined)
    cost = {
        "theta": theta,
        "theta_achieved": tags["theta"],
        "faces_in": sum(mesh.face_count for mesh in meshes),
        "faces": faces,
        "vertices_in": sum(mesh.vertex_count for mesh in meshes),
        "vertices": sum(mesh.vertex_count for mesh in refined),
        "rounds": max(report["rounds"] for report in reports),
        "seconds": seconds,
        "peak_mib": peak / 2**20,
        "faces_per_second": faces / seconds if seconds > 0 else None,
    }
    return refined, tags, cost


def image_errors(image: np.ndarray, mask: np.ndarray, exact: np.ndarray,
                 exact_mask: np.ndarray) -> dict:
    """The error of ``image`` against ``exact``, as defined in the module docstring.

    Parameters
    ----------
    image, exact : (H, W) float32 intensities of the method and of ``exact``
    mask, exact_mask : (H, W) bool coverage of each

    Returns
    -------
    dict with ``covered_pixels``, ``lit_pixels``, ``max_abs_error``, ``p99_abs_error``,
    ``max_error_8bit_levels``, ``max_rel_error``, ``p99_rel_error`` and
    ``max_rel_error_net`` (floats; the relative ones None without lit pixels)
    """
    covered = mask & exact_mask
    if not covered.any():
        raise MeshprepError("the mesh covers no pixel: nothing to compare")
    method, reference = image[covered].astype(np.float64), exact[covered].astype(np.float64)
    absolute = np.abs(method - reference)
    lit = reference >= INTENSITY_FLOOR
    out = {
        "covered_pixels": int(covered.sum()),
        "lit_pixels": int(lit.sum()),
        "max_abs_error": float(absolute.max()),
        "p99_abs_error": float(np.percentile(absolute, 99)),
        "max_error_8bit_levels": float(255.0 * absolute.max()),
        "max_rel_error": None, "p99_rel_error": None, "max_rel_error_net": None,
    }
    if lit.any():
        relative = np.abs(method[lit] / reference[lit] - 1.0)
        floor = SHADING_ROUNDING_UNITS * 2.0**-24 / reference[lit]
        out.update(max_rel_error=float(relative.max()),
                   p99_rel_error=float(np.percentile(relative, 99)),
                   max_rel_error_net=float(np.maximum(relative - floor, 0.0).max()))
    return out


def _primitive_id_glsl() -> str:
    """A ``fastNormalize`` whose shading ``dot(L, ·)`` is ``gl_PrimitiveID + 1``."""
    light = ", ".join(repr(float(np.float32(x))) for x in render.LIGHT_DIRECTION)
    # n * 1e-30 keeps the normal input alive (it adds nothing at these magnitudes).
    return (f"vec3 fastNormalize(vec3 n) {{\n"
            f"    return vec3({light}) * float(gl_PrimitiveID + 1) + n * 1e-30;\n}}\n")


def reference_image(meshes: Sequence[Mesh], size: Sequence[int]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Diffuse shading with exact normalization in float64 at every covered pixel centre.

    The triangle of each pixel is the one the rasterizer drew there (a ``gl_PrimitiveID``
    render); the normal is the float64 barycentric combination, at the pixel centre in
    the projected float32 vertex positions, of the float32 vertex normals.

    Returns
    -------
    image : (H, W) float64, ``max(L·n/|n|, 0)``, 0 where nothing is covered
    mask : (H, W) bool, as :func:`meshprep.render.render` returns it
    faces : (H, W) int64, the index of each covered pixel's triangle in the meshes' faces
        taken in order (as :func:`meshprep.io.concatenate` joins them), -1 elsewhere
    """
    mesh = concatenate(list(meshes))
    if mesh.face_count >= MAX_REFERENCE_FACES:
        raise MeshprepError(f"the float64 reference reads triangle ids up to "
                            f"{MAX_REFERENCE_FACES:,} faces; this scene has {mesh.face_count:,}")
    width, height = render.check_size(size)
    ids, mask = render.render(meshes, _primitive_id_glsl(), (width, height))
    faces = np.full((height, width), -1, dtype=np.int64)
    faces[mask] = np.rint(ids[mask]).astype(np.int64) - 1
    face = mesh.faces[faces[mask]]
    center, scale = render.framing(mesh.positions, (width, height))
    ndc = ((mesh.positions.astype(np.float32) - center.astype(np.float32))
           * scale.astype(np.float32)).astype(np.float64)
    x = (ndc[:, 0] + 1.0) * (width / 2.0)
    y = (1.0 - ndc[:, 1]) * (height / 2.0)  # rows from the top, like the images
    rows, cols = np.nonzero(mask)
    (x0, x1, x2), (y0, y1, y2) = x[face].T, y[face].T
    px, py = cols + 0.5, rows + 0.5
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    l1 = ((px - x0) * (y2 - y0) - (x2 - x0) * (py - y0)) / area
    l2 = ((x1 - x0) * (py - y0) - (px - x0) * (y1 - y0)) / area
    weights = np.stack([1.0 - l1 - l2, l1, l2], axis=-1)
    normals = as_float32(mesh.normals)[face]
    n = np.einsum("pk,pkj->pj", weights, normals)
    image = np.zeros((height, width))
    image[mask] = np.maximum(n @ np.array(render.LIGHT_DIRECTION) / np.linalg.norm(n, axis=1),
                             0.0)
    return image, mask, faces


def reference_errors(meshes: Sequence[Mesh], exact: np.ndarray, mask: np.ndarray,
                     size: Sequence[int]) -> dict:
    """How far the rendered ``exact`` image is from :func:`reference_image`.

    Parameters
    ----------
    exact : (H, W) float32, the ``exact`` render of ``meshes`` at ``size``
    mask : (H, W) bool, its coverage

    Returns
    -------
    dict with ``max_abs_error`` and ``p99_abs_error`` over the covered pixels, and
    ``max_abs_error_flat`` over those whose triangle has three equal normals (None
    without any)
    """
    reference, covered, faces = reference_image(meshes, size)
    covered &= mask
    difference = np.abs(exact.astype(np.float64) - reference)[covered]
    mesh = concatenate(list(meshes))
    corners = mesh.normals[mesh.faces]
    flat = np.all(corners == corners[:, :1], axis=(1, 2))[faces[covered]]
    return {
        "max_abs_error": float(difference.max()),
        "p99_abs_error": float(np.percentile(difference, 99)),
        "max_abs_error_flat": float(difference[flat].max()) if flat.any() else None,
    }


def frame_times(meshes: Sequence[Mesh], sources: Sequence[str], size: Sequence[int],
                 frames: int, repeats: int) -> list[float]:
    """Median :func:`meshprep.render.frame_ms` of each source, the sources interleaved.

    Repeat ``r`` starts at source ``r mod n``, so that no source is always timed first
    (right after the upload and warm-up of another run).
    """
    times: list[list[float]] = [[] for _ in sources]
    for repeat in range(repeats):
        for index in range(len(sources)):
            slot = (repeat + index) % len(sources)
            times[slot].append(render.frame_ms(meshes, sources[slot], size, frames))
    return [statistics.median(slot) for slot in times]


def compare(meshes: Sequence[Mesh], thetas: Sequence[float] = DEFAULT_THETAS,
            size: Sequence[int] = (256, 256), frames: int = 20, repeats: int = 3,
            images_theta: float | None = None) -> dict:
    """Every method of :func:`variants` at every Θ, against ``exact``: errors and cost.

    Parameters
    ----------
    meshes : the scene's meshes (drawn together in one frame)
    thetas : the levels Θ to refine to
    size : (W, H) int, image size for renders and timing
    frames, repeats : :func:`meshprep.render.frame_ms` frames per timing, and interleaved
        repeats of it (``repeats = 0``: no timing, ``frame_ms`` None)
    images_theta : also return the images of this Θ (one of ``thetas``)

    Returns
    -------
    dict with
        ``rows`` : one dict per (Θ, method), the keys of :data:`ROW_KEYS`, in Θ order
        ``refinement`` : one :func:`refine_scene` cost dict per Θ
        ``reference`` : one dict per Θ, ``theta`` and :func:`reference_errors`
        ``shader_cost`` : label -> the median over Θ of its ``frame_ratio`` (None
        without timing)
        ``settings`` : ``thetas``, ``size``, ``frames``, ``repeats``,
        ``intensity_floor``, ``shading_rounding_units``, ``float32_floor``, ``renderer``
        (the OpenGL renderer string: ``llvmpipe …`` is Mesa's CPU rasterizer)
        ``images`` : only with ``images_theta``: ``{"theta", "mask": (H, W) bool,
        "labels": {label: (H, W) float32}}``
    """
    thetas = [check_theta(t) for t in thetas]
    if not thetas:
        raise MeshprepError("no Θ to compare at")
    if images_theta is not None and images_theta not in thetas:
        raise MeshprepError(f"the images' Θ {images_theta!r} is not one of {thetas!r}")
    size = render.check_size(size)
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 0:
        raise MeshprepError(f"repeats must be a non-negative integer, got {repeats!r}")
    rows, refinement, references = [], [], []
    out: dict = {}
    for theta in thetas:
        refined, tags, cost = refine_scene(meshes, theta)
        refinement.append(cost)
        methods = variants(tags)
        renders = {v.label: render.render(refined, v.glsl, size) for v in methods}
        exact, exact_mask = renders["exact"]
        references.append({"theta": theta, **reference_errors(refined, exact, exact_mask, size)})
        times = (frame_times(refined, [v.glsl for v in methods], size, frames, repeats)
                 if repeats else [None] * len(methods))
        for variant, ms in zip(methods, times):
            errors = image_errors(*renders[variant.label], exact, exact_mask)
            net = errors["max_rel_error_net"]
            rows.append({
                "theta": theta, "theta_achieved": tags["theta"], "method": variant.method,
                "degree": variant.degree, "label": variant.label, "faces": cost["faces"],
                "vertices": cost["vertices"], **errors, "floor": FLOAT32_FLOOR,
                "bound": variant.bound, "bound_source": variant.bound_source,
                "within_bound": None if variant.bound is None or net is None
                else bool(net <= variant.bound),
                "frame_ms": ms, "frame_ratio": None if ms is None else ms / times[0],
            })
        if theta == images_theta:
            out["images"] = {"theta": theta, "mask": exact_mask,
                             "labels": {label: image for label, (image, _) in renders.items()}}
    ratios: dict[str, list[float]] = {}
    for row in rows:
        ratios.setdefault(row["label"], []).append(row["frame_ratio"])
    out.update(rows=[{key: row[key] for key in ROW_KEYS} for row in rows],
               refinement=refinement, reference=references,
               shader_cost={label: statistics.median(r) if repeats else None
                            for label, r in ratios.items()},
               settings={"thetas": thetas, "size": list(size), "frames": frames,
                         "repeats": repeats, "intensity_floor": INTENSITY_FLOOR,
                         "shading_rounding_units": SHADING_ROUNDING_UNITS,
                         "float32_floor": FLOAT32_FLOOR,
                         "renderer": render.context().info["GL_RENDERER"]})
    return out


def pareto_front(costs: Sequence[float], errors: Sequence[float]) -> list[bool]:
    """Which points no other point dominates (no more cost and no more error, one less).

    Parameters
    ----------
    costs, errors : (n,) float, one pair per point

    Returns
    -------
    (n,) list of bool, True for the non-dominated points
    """
    points = list(zip(costs, errors))
    return [not any(c <= cost and e <= error and (c, e) != (cost, error) for c, e in points)
            for cost, error in points]
