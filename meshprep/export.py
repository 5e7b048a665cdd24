"""Tags that tell a shader what a mesh guarantees: Θ, the polynomial, and its bounds.

A tag is a JSON object (schema: ``meshprep/data/extras.schema.json``, version
:data:`SCHEMA_VERSION`) stored with the mesh: ``extras.meshprep`` of each glTF mesh, or
``comment meshprep …`` header lines in PLY, or ``# meshprep …`` comment lines in OBJ and
OFF; OBJ, OFF and STL outputs also get a sidecar ``OUT.meshprep.json``. The values
are what :mod:`meshprep.approx` proves for the level the mesh actually meets, its min
cos φ, computed from the normals as they are stored (float32 where the format says so).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator, Sequence
from importlib import resources

import numpy as np

from meshprep import __version__, approx
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.normals import as_float32, unit_length

SCHEMA_VERSION = 1
#: The paper's visual threshold: images look identical under 4 % intensity error.
VISUAL_THRESHOLD = 0.04


def schema() -> dict:
    """The JSON Schema of a tag object."""
    text = resources.files("meshprep").joinpath("data/extras.schema.json").read_text()
    return json.loads(text)


#: How far below the measured min cos φ a tag's Θ is put: a bound on the rounding of the
#: measurement itself (see :func:`reader_cos_phi`).
DOT_ROUNDING = 4 * 2.0**-53

#: The reader models a tag covers (:func:`reader_normals`): how the vertex normals reach a
#: shader. ``stored``: the values as given; ``stored-f32``: rounded to float32, not
#: normalized; ``unit``: scaled to unit length in exact arithmetic (float64); the rest
#: normalize the float32 values in float32, ``div``: ``n / sqrt(s)``, ``rsqrt``:
#: ``n * (1 / sqrt(s))``, with ``s = dot(n, n)`` summed ``xyz`` (``(x² + y²) + z²``) or
#: ``zyx`` (``(z² + y²) + x²``), each without FMA or with both additions fused
#: (``fma(z, z, fma(y, y, x²))``, and the same from z).
READER_MODELS = ("stored", "stored-f32", "unit", "unit-f32",
                 *(f"f32-{step}-{order}-{fused}" for step in ("div", "rsqrt")
                   for order in ("xyz", "zyx") for fused in ("plain", "fma")))

#: ``Mesh.info`` key of a view whose normals are dequantized integers (:func:`achieved_theta`).
SNORM_VIEW = "reader_snorm"
#: ``Mesh.info`` key: the quantized normal encoding whose posed normals a tag's poses
#: were measured on (:func:`meshprep.pipeline.tag_scene`); a writer keeps that encoding.
POSED_ENCODING = "tag_posed_encoding"

#: How far below the ``unit`` model's cos φ a float32 normalization model's can be: δ =
#: 21·2⁻²⁴ (proof in :func:`reader_cos_phi`). Normal sets measured in the stored and unit
#: models only (posed normals, :func:`meshprep.poses.pose_minima`) bound every model less this.
READER_SPREAD = 21 * 2.0**-24
#: Each float32 normalization model moves a dot of two unit normals by less than this
#: (> :data:`READER_SPREAD`), so only faces within twice it of the least unit cos φ
#: can hold a model's minimum.
_MODEL_SPREAD = 2.0**-19


def _float32_normalized(values: np.ndarray, step: str, order: str, fused: str) -> np.ndarray:
    """(V, 3) float32 ``values`` normalized in float32 as reader model
    ``f32-{step}-{order}-{fused}`` does (:data:`READER_MODELS`); returned as float64."""
    x, y, z = (values[:, k] for k in ((0, 1, 2) if order == "xyz" else (2, 1, 0)))
    if fused == "fma":
        s = approx.fma32(z, z, approx.fma32(y, y, x * x))
    else:
        s = (x * x + y * y) + z * z
    root = np.sqrt(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = (values / root[:, None] if step == "div"
                  else values * (np.float32(1) / root)[:, None])
    return scaled.astype(np.float64)


def reader_normals(values: np.ndarray, snorm: bool = False) -> Iterator[tuple[str, np.ndarray]]:
    """The vertex normals as each reader model of :data:`READER_MODELS` holds them.

    Parameters
    ----------
    values : (V, 3) float64, the normals as a file stores them (float32 or float64
        values), or as decoded from normalized integers, ``max(c / (2^(b-1) - 1), -1)``
        (glTF 2.0, 3.11), when ``snorm``: rounding that to float32 gives the float32
        conversion of the spec exactly (53 ≥ 2·24 + 2: the double rounding is innocuous)
    snorm : integer normals, which a reader only uses normalized: the ``stored`` models
        are left out

    Yields
    ------
    (model name, (V, 3) float64)
    """
    single = as_float32(values)
    if not snorm:
        yield "stored", values
        yield "stored-f32", single
    yield "unit", unit_length(values)
    yield "unit-f32", unit_length(single)
    single32 = single.astype(np.float32)
    for name in READER_MODELS[4:]:
        yield name, _float32_normalized(single32, *name.split("-")[1:])


def reader_cos_phi(values: np.ndarray, faces: np.ndarray, snorm: bool = False,
                   theta: float | None = None) -> tuple[float, float, np.ndarray | None]:
    """The least cos φ of ``faces`` over every reader model (:func:`reader_normals`), the
    margin that bounds its rounding, and which faces fall below ``theta`` in some model.

    Each model's cos φ is the exact dot product of the vectors that model holds, rounded
    here: a product of float32 values is exact in float64 and two roundings of the sum
    err by at most ``γ₂ Σ|aᵢbᵢ| ≤ 2.0001·2⁻⁵³ |a||b|``; for float64 vectors three
    roundings, ``γ₃ |a||b| < 3.0001·2⁻⁵³ |a||b|``. So ``margin`` =
    :data:`DOT_ROUNDING` ``= 4·2⁻⁵³`` where ``|n|² ≤ 1.25`` (unit normals, rounded or not),
    else ``4·2⁻⁵³ |n|²_max`` bounds it: every model's true least cos φ is ≥ ``low - margin``.

    Only faces whose float64 unit cos φ is within ``2·``:data:`_MODEL_SPREAD` of the least
    (or of ``theta``) are measured in the float32 models. Proof that no other face holds a model's minimum:
    a float32 value is ``v = fl(x)``, ``|v − x| ≤ u|x|`` (u = 2⁻²⁴), so ``|v/|v| − x/|x||
    ≤ 2u``. Normalizing ``v`` in float32: ``s = fl(v·v)`` is within ``γ₃`` relative of
    ``|v|²`` (fused or not, any order), ``fl(√s)`` within ``1.5γ₃ + u``, the division (or
    the reciprocal and the product) adds ``u`` (``2u``), so each component of the result is
    ``(v/|v|)ᵢ (1 + θᵢ)``, ``|θᵢ| < 8u``, a vector within ``8u`` of ``v/|v|``, so within
    ``η = 10u`` of ``x/|x|``. For such vectors ``a', b'``: ``a'·b' ≥ a·b − 2η − η²``, so
    every float32 model's cos φ of a face is within ``δ = 21u < 2⁻¹⁹`` of the unit
    one (and ``unit-f32``'s within ``4u``). A face with unit cos φ ``c ≥ low₆₄ + 2δ`` has
    model cos φ ``≥ c − δ ≥ low₆₄ + δ``, above that model's cos φ of the least face; the
    filter uses ``2·2⁻¹⁹ > 2δ``. Likewise a face with unit cos φ ``≥ theta + δ`` is at or
    above ``theta`` in every model. The ``stored`` models join the filter when every
    length is within ``e`` of 1, ``2e + e² < 2⁻²⁰``: then ``a·b = |a||b| (â·b̂)`` is
    within ``2⁻²⁰`` of the unit dot, ``2⁻²⁰ + 4u < 2⁻¹⁹`` for their float32 rounding;
    otherwise they are measured on every face.

    Returns
    -------
    low : float, the least cos φ; margin : float; below : (F,) bool, or None without ``theta``
    """
    if not len(faces):
        return 1.0, DOT_ROUNDING, None if theta is None else np.zeros(0, dtype=bool)
    unit_cos = _cos_phi(unit_length(values), faces)
    per_face = unit_cos.copy()
    squares = np.einsum("ij,ij->i", values, values)
    # How far a stored (not normalized) model can be from the unit one: a·b = |a||b| (â·b̂)
    off_unit = max(float(np.sqrt(squares.max(initial=1.0))) - 1.0,
                   1.0 - float(np.sqrt(squares.min(initial=1.0))))
    stored_near = not snorm and 2 * off_unit + off_unit**2 < _MODEL_SPREAD / 2
    if not snorm and not stored_near:  # far from unit: the stored models on every face
        for stored in (values, as_float32(values)):
            np.minimum(per_face, _cos_phi(stored, faces), out=per_face)
    near = np.flatnonzero(unit_cos <= max(float(unit_cos.min()), -2.0 if theta is None else theta)
                          + 2 * _MODEL_SPREAD)
    mark = np.zeros(len(values), dtype=bool)
    mark[faces[near]] = True
    used = np.flatnonzero(mark)
    local = (np.cumsum(mark) - 1)[faces[near]]
    models = [n for name, n in reader_normals(values[used], snorm)  # "unit" is unit_cos
              if name != "unit" and (stored_near or not name.startswith("stored"))]
    per_face[near] = np.minimum(per_face[near], _models_cos_phi(models, local))
    below = None if theta is None else per_face < theta
    longest = 1.0 if snorm else float(squares.max(initial=1.0))
    margin = DOT_ROUNDING if longest <= 1.25 else DOT_ROUNDING * longest * (1 + 2.0**-22)
    return float(per_face.min()), margin, below


def _models_cos_phi(models: list[np.ndarray], faces: np.ndarray) -> np.ndarray:
    """(F,) the least cos φ of each face over the normal sets ``models`` (each (V, 3)).

    The models agree on most vertices: one model (the first float32 normalization) is
    measured on every face, each other only on the faces with a vertex where it differs
    from that one (the others' dots are its dots).
    """
    first = models[-len(READER_MODELS) + 4]  # f32-div-xyz-plain
    low = _cos_phi(first, faces)
    for normals in models:
        if normals is first:
            continue
        differs = normals != first
        differs = differs[:, 0] | differs[:, 1] | differs[:, 2]
        at = differs[faces]
        touched = np.flatnonzero(at[:, 0] | at[:, 1] | at[:, 2])
        if len(touched):
            low[touched] = np.minimum(low[touched], _cos_phi(normals, faces[touched]))
    return low


def _cos_phi(normals: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """:func:`~meshprep.analysis.face_cos_phi`, with -1 (the worst) where a normal is zero
    or not finite: a reader normalizing it gets NaN."""
    return np.nan_to_num(face_cos_phi(normals, faces)[0], nan=-1.0)


def achieved_theta(meshes: Sequence[Mesh], lowest: float = 1.0) -> float:
    """A safe lower bound of the convexity level ``meshes`` meet for every reader model
    (:data:`READER_MODELS`): their least cos φ over the models, less the margin of
    :func:`reader_cos_phi` (except 1, which only faces of equal normals, or of normals
    closer than float64 resolves near 1, reach, and which stays 1).

    The normals are taken as a file stores them from memory: float64 (PLY double, OBJ
    text) and float32 (glTF, float32 PLY, a shader), each as given and normalized by a
    reader, in float64 or in float32 with or without FMA. A mesh whose
    ``info[SNORM_VIEW]`` is set holds dequantized integer normals (the glTF output's, as
    :func:`meshprep.pipeline.stored_normals` gives them): those are measured normalized only.
    ``lowest``: a lower bound of every reader model's cos φ measured elsewhere (posed
    normals: :func:`meshprep.poses.pose_minima` with ``as_read``, less :data:`READER_SPREAD`).
    """
    low, margin = lowest, DOT_ROUNDING
    for mesh in meshes:
        mesh_low, mesh_margin, _ = reader_cos_phi(mesh.normals, mesh.faces,
                                                  snorm=bool(mesh.info.get(SNORM_VIEW)))
        low, margin = min(low, mesh_low), max(margin, mesh_margin)
    if low >= 1.0:  # equal normals, or within float64's last place of 1: Θ = 1 (no P needed)
        return 1.0
    return max(-1.0, low - margin)


class BelowTheta(MeshprepError):
    """The meshes to tag meet only ``theta``, below the requested ``requested``."""

    def __init__(self, theta: float, requested: float) -> None:
        super().__init__(f"the mesh meets only Θ = {theta!r}, below the requested "
                         f"{requested!r}: refine it first")
        self.theta, self.requested = theta, requested


def make_tags(
    meshes: Sequence[Mesh],
    theta_requested: float,
    degrees: Sequence[int] | str = "auto",
    max_error: float = VISUAL_THRESHOLD,
    method: str = "minimax",
    domain: str = "triangle",
    poses: dict | None = None,
    lowest: float = 1.0,
) -> dict:
    """The tag object for ``meshes`` (refined to ``theta_requested``).

    Parameters
    ----------
    degrees : the polynomial degrees to write, or ``"auto"``: the lowest degree whose
        float32 bound meets ``max_error`` (refused when no degree up to
        :data:`meshprep.approx.MAX_DEGREE` does)
    max_error : relative error budget that ``recommended_degree`` meets
    poses : which poses ``meshes`` stand for (:func:`meshprep.poses.describe`); the tag's
        ``poses``. The caller passes every posed copy of the meshes too, or their lowest
        cos φ as ``lowest`` (:func:`achieved_theta`), so Θ covers them

    Returns
    -------
    dict following :func:`schema`
    """
    theta = achieved_theta(meshes, lowest)
    # Refinement reaches Θ in float64 and float32 as stored; a float32 normalization can
    # land up to 21·2⁻²⁴ < 2⁻¹⁹ lower (reader_cos_phi). The tag then states that lower Θ, and its fit.
    if theta + _MODEL_SPREAD < theta_requested:  # the measurement itself falls short
        raise BelowTheta(theta, theta_requested)
    if degrees == "auto":
        chosen = next((f for f in (approx.fit(theta, n, method, domain)
                                   for n in range(approx.MAX_DEGREE + 1))
                       if f.max_rel_error_f32 <= max_error), None)
        if chosen is None:
            raise MeshprepError(f"no polynomial up to degree {approx.MAX_DEGREE} meets the error "
                                f"budget {max_error!r} at Θ = {theta!r}; refine to a higher Θ")
        fits = [chosen]
    else:
        fits = [approx.fit(theta, n, method, domain) for n in sorted(set(degrees))]
    meeting = [f.degree for f in fits if f.max_rel_error_f32 <= max_error]
    return {
        "version": SCHEMA_VERSION,
        "theta_requested": float(theta_requested),
        "theta": theta,
        "domain": domain,
        "d_min": fits[0].d_min,
        "max_error": float(max_error),
        "approximations": [
            {
                "degree": f.degree,
                "method": f.method,
                "coefficients": list(f.coefficients_f32),
                "max_rel_error": f.max_rel_error,
                "max_rel_error_f32": f.max_rel_error_f32,
            }
            for f in fits
        ],
        "recommended_degree": min(meeting) if meeting else None,
        "generator": {"name": "meshprep", "version": __version__},
        **({} if poses is None else {"poses": poses}),
    }


def seal(mesh: Mesh) -> Mesh:
    """Record, in ``mesh.info["tag_measured"]``, that ``mesh.tags`` was measured on
    ``mesh``'s data as it is now (:func:`make_tags`); returns ``mesh``. Saving keeps a
    sealed tag as it is, and measures any other first (:func:`meshprep.check.true_tags_only`)."""
    mesh.info["tag_measured"] = fingerprint(mesh)
    return mesh


def is_sealed(mesh: Mesh) -> bool:
    """Whether ``mesh``'s tag was measured on its data as it is now (:func:`seal`)."""
    return mesh.tags is not None and mesh.info.get("tag_measured") == fingerprint(mesh)


def fingerprint(mesh: Mesh) -> str:
    """A digest of what a tag is about: ``mesh``'s normals, faces, per-vertex attributes
    (morph normals and skin weights pose the normals) and the tag itself."""
    digest = hashlib.blake2b(digest_size=16)
    for array in (mesh.normals, mesh.faces, *(mesh.attributes[k] for k in sorted(mesh.attributes))):
        digest.update(str(array.shape).encode())
        digest.update(np.ascontiguousarray(array).data)
    digest.update(json.dumps(mesh.tags, sort_keys=True, default=str).encode())
    return digest.hexdigest()


def recommended(tags: dict) -> approx.Approximation:
    """The :class:`~meshprep.approx.Approximation` behind a tag's recommended degree.

    Falls back to the tag's first approximation when none met the budget.
    """
    degree = tags["recommended_degree"]
    entry = next((a for a in tags["approximations"] if a["degree"] == degree),
                 tags["approximations"][0])
    method = entry["method"] if entry["degree"] else "minimax"  # degree 0 is "none": P = 1
    return approx.fit(tags["theta"], entry["degree"], method, tags["domain"])
