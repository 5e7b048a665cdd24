"""Tags that tell a shader what a mesh guarantees: Θ, the polynomial, and its bounds.

A tag is a JSON object (schema: ``meshprep/data/extras.schema.json``, version
:data:`SCHEMA_VERSION`) stored with the mesh: ``extras.meshprep`` of each glTF mesh, or
``comment meshprep …`` header lines in PLY, or ``# meshprep …`` comment lines in OBJ and
OFF; OBJ, OFF and STL outputs also get a sidecar ``OUT.meshprep.json``. The values
are what :mod:`meshprep.approx` proves for the level the mesh actually meets, its min
cos φ, computed from the normals as they are stored (float32 where the format says so).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from importlib import resources

from meshprep import __version__, approx
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.normals import as_float32, unit_length

SCHEMA_VERSION = 1
#: The paper's visual threshold: images look identical under 4 % intensity error.
VISUAL_THRESHOLD = 0.04
#: Characters of JSON per header/comment line (PLY and OBJ readers keep lines short).
LINE_CHUNK = 200
TAG_PREFIX = "meshprep "


def schema() -> dict:
    """The JSON Schema of a tag object."""
    text = resources.files("meshprep").joinpath("data/extras.schema.json").read_text()
    return json.loads(text)


#: How far below the measured min cos φ a tag's Θ is put. The measurement is a float64
#: dot product; summed in another order, by another reader, it can come out a few units in
#: the last place lower (seen: 1 ulp on spot.obj at 31/32), so the tag states a bound 4 ulps
#: (of numbers near 1) lower, which any such recomputation meets.
DOT_ROUNDING = 4 * 2.0**-53


def achieved_theta(meshes: Sequence[Mesh], lowest: float = 1.0) -> float:
    """A safe lower bound of the convexity level ``meshes`` meet: their min cos φ, less
    :data:`DOT_ROUNDING` (except 1, which only faces of equal normals, or of normals
    closer than float64 resolves near 1, reach, and which stays 1).

    cos φ is taken over the float64 normals and their float32 rounding (shaders receive
    float32), each as given and scaled to unit length (a stored normal is unit only to
    rounding or the loader's tolerance, and a reader may normalize it first), so the tag
    holds for the data as stored in either precision, read either way. ``lowest``: the
    lowest cos φ of normal sets measured that way elsewhere (posed normals,
    :func:`meshprep.poses.pose_minima` with ``as_read``).
    """
    low = lowest
    for mesh in meshes:
        single = as_float32(mesh.normals)
        for normals in (mesh.normals, single, unit_length(mesh.normals), unit_length(single)):
            low = min(low, float(face_cos_phi(normals, mesh.faces)[0].min(initial=1.0)))
    if low >= 1.0:  # equal normals, or within float64's last place of 1: Θ = 1 (no P needed)
        return 1.0
    return max(-1.0, low - DOT_ROUNDING)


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
    if theta + DOT_ROUNDING < theta_requested:  # the measurement itself falls short
        raise MeshprepError(f"the mesh meets only Θ = {theta!r}, below the requested "
                            f"{theta_requested!r}: refine it first")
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


def recommended(tags: dict) -> approx.Approximation:
    """The :class:`~meshprep.approx.Approximation` behind a tag's recommended degree.

    Falls back to the tag's first approximation when none met the budget.
    """
    degree = tags["recommended_degree"]
    entry = next((a for a in tags["approximations"] if a["degree"] == degree),
                 tags["approximations"][0])
    method = entry["method"] if entry["degree"] else "minimax"  # degree 0 is "none": P = 1
    return approx.fit(tags["theta"], entry["degree"], method, tags["domain"])


def tag_lines(tags: dict) -> list[str]:
    """The tag as ``meshprep <chunk>`` lines (compact JSON cut into short pieces)."""
    text = json.dumps(tags, separators=(",", ":"))
    return [TAG_PREFIX + text[i:i + LINE_CHUNK] for i in range(0, len(text), LINE_CHUNK)]


def parse_tag_lines(lines: Sequence[str]) -> dict | None:
    """Read back the tag from comment lines (those starting ``meshprep ``), or None."""
    chunks = [line[len(TAG_PREFIX):] for line in lines if line.startswith(TAG_PREFIX)]
    if not chunks:
        return None
    try:
        return json.loads("".join(chunks))
    except json.JSONDecodeError as error:
        raise MeshprepError(f"meshprep tag comments are not valid JSON ({error})") from error
