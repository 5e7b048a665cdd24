"""Is every tag true? Re-measure each tagged mesh as a reader of its file sees it.

A tag (:mod:`meshprep.export`) promises that every triangle meets cos φ ≥ ``theta`` in
every pose it names, that ``d_min`` is the least ``dot(N, N)`` of an interpolated normal
there, and that each approximation's coefficients stay within their stated float32 error
bound on ``[d_min, 1]``. Tools that come after meshprep (compression, quantization,
simplification, an editor's export) can keep the tag and break the data. :func:`check_scene`
measures the normals as the file stores them (decoded, dequantized: ``normals_decoded``
and ``normals_encoding`` of ``Mesh.info``), in every reader model of
:data:`meshprep.export.READER_MODELS`, mesh space and every pose of the tag's
``poses.mode`` (:mod:`meshprep.poses`), exactly as :func:`meshprep.export.make_tags`
measured them (for ``animation``, every time between keyframes too, by the proof of
:mod:`meshprep.motion`), and recomputes the fit for the tag's Θ.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from meshprep import approx, export, io, poses
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene
from meshprep.normals import UNIT_TOLERANCE

#: Posed normals measured at once (poses of a small mesh side by side): (vertices, 3) float64.
POSED_VERTICES = 1 << 18

#: Statuses of a :func:`check_scene` entry.
STATUSES = ("true", "false", "untagged")


def check_file(path: str | os.PathLike) -> dict:
    """:func:`check_scene` of the file ``path``.

    Returns
    -------
    ``{"file": str, "meshes": [entry, ...], "ok": bool}``; ``ok``: no tag is false
    """
    path = Path(path)
    entries = check_scene(io.load(path))
    return {"file": str(path), "meshes": entries,
            "ok": all(e["status"] != "false" for e in entries)}


def check_scene(scene: Scene, as_written: bool = False) -> list[dict]:
    """Whether each tag of ``scene`` is true for the data a reader of its file sees.

    Primitives of one glTF mesh share its tag and are measured together; each level mesh
    of a glTF ``MSFT_lod`` chain is one such unit, posed as the extension's readers draw
    it (:func:`meshprep.io.gltf_lod.reader_view`: in level 0's place, its parents and
    their animations included). ``as_written``:
    measure the meshes' own normals as a writer stores them (float), not as loaded.

    Returns
    -------
    one entry per tagged unit (a glTF mesh, or a mesh) and per untagged one, in order:
    ``{"mesh": name, "status": "true" | "false" | "untagged", "faces": int}`` (with
    ``lod``: ``{"level", "of"}`` (level 0's mesh name) for a mesh of an ``MSFT_lod`` chain), and for a
    tagged one ``theta`` (the tag's), ``measured`` (the least cos φ over the reader models
    and poses, less the rounding margin: the Θ the tag should state), ``below``
    (triangles with cos φ below the tag's Θ in some model or pose), ``poses``
    (``{"mode", "count"}`` measured) and ``problems`` (one line each; empty when true)
    """
    units: dict[object, list[int]] = {}
    for index, mesh in enumerate(scene.meshes):
        units.setdefault(mesh.info.get("source_mesh", ("alone", index)), []).append(index)
    pose_cache: dict[str, list[list[poses.Pose]]] = {}
    chains, posing = {}, scene
    if scene.format in ("gltf", "glb") and scene.document:
        from meshprep.io import gltf_lod  # (a glTF was read: its module is loaded)

        chains = gltf_lod.level_meshes(scene.document["json"])
        if chains:  # level nodes posed where and as the MSFT_lod readers draw them
            posing = replace(scene, document=gltf_lod.reader_view(scene.document))
    names = {key: scene.meshes[members[0]].name.rsplit("/", 1)[0] if len(members) > 1
             else scene.meshes[members[0]].name for key, members in units.items()}
    between = _between(posing, as_written)
    entries = []
    for key, members in units.items():
        parts = [scene.meshes[i] for i in members]
        tags = parts[0].tags
        entry = {"mesh": names[key], "faces": sum(m.face_count for m in parts)}
        if key in chains:
            entry["lod"] = {"level": chains[key][0], "of": names.get(chains[key][1])}
        if not tags:
            entries.append({**entry, "status": "untagged"})
            continue
        mode = (tags.get("poses") or {}).get("mode")
        if mode is not None and mode not in pose_cache:
            pose_cache[mode] = poses.scene_poses(posing, mode)
        found = [pose_cache[mode][i] if mode else [] for i in members]
        checked = check_tag(tags, parts, found, as_written)
        proven = [between[i] for i in members if between[i] is not None]
        if mode == "animation" and proven and checked["theta"] is not None:
            from meshprep.motion import where_words  # (loaded by _between already)

            worst = min(proven, key=lambda bound: bound["cos_phi"])
            checked["measured"] = min(checked["measured"], worst["cos_phi"])
            if worst["cos_phi"] < checked["theta"]:
                checked["status"] = "false"
                checked["problems"].append(
                    f"tag Θ = {checked['theta']!r} between keyframes: only cos φ ≥ "
                    f"{worst['cos_phi']:.6f} is proven ({where_words(worst)})")
        entries.append({**entry, **checked})
    return entries


def _between(scene: Scene, as_written: bool) -> list[dict | None]:
    """Per mesh: the proof of its tag's Θ at every time between keyframes
    (:func:`meshprep.motion.between_bounds`) where its tag's ``poses.mode`` is
    ``animation``, on the normals a reader sees; None elsewhere."""
    targets = []
    for mesh in scene.meshes:
        tags = mesh.tags or {}
        animated = (tags.get("poses") or {}).get("mode") == "animation"
        targets.append(float(tags["theta"]) if animated and not _tag_problems(tags) else None)
    if all(target is None for target in targets):
        return [None] * len(scene.meshes)
    from meshprep.motion import between_bounds  # (only for tags that cover the motion)

    read = scene.with_meshes([mesh if as_written else replace(mesh, normals=reader_data(mesh)[0])
                              for mesh in scene.meshes])
    found = between_bounds(read, target=[-2.0 if t is None else t for t in targets])
    return [None if t is None else bound for t, bound in zip(targets, found)]


def check_tag(tags: dict, meshes: Sequence[Mesh],
              mesh_poses: Sequence[Sequence[poses.Pose]] | None = None,
              as_written: bool = False) -> dict:
    """Whether ``tags`` is true for ``meshes`` (the primitives it covers) in mesh space and
    in ``mesh_poses`` (per mesh), read as loaded (:func:`reader_data`) or ``as_written``.
    Returns the tagged fields of a :func:`check_scene` entry."""
    problems = _tag_problems(tags)
    theta = tags.get("theta") if not problems else None
    low, margin, below, count = 1.0, export.DOT_ROUNDING, 0, 1
    for index, mesh in enumerate(meshes):
        flat = mesh.info.get("normals_source") == "flat"  # no pose moves a flat face's normals
        found = list(mesh_poses[index]) if mesh_poses and not flat else []
        values, snorm = (mesh.normals, False) if as_written else reader_data(mesh)
        count = max(count, 1 + len(found))
        one_low, one_margin, failing = export.reader_cos_phi(values, mesh.faces, snorm, theta)
        low, margin = min(low, one_low), max(margin, one_margin)
        one_low, one_margin = _posed_cos_phi(replace(mesh, normals=values), found, theta, failing)
        low, margin = min(low, one_low), max(margin, one_margin)
        below += 0 if failing is None else int(np.count_nonzero(failing))
    measured = 1.0 if low >= 1.0 else max(-1.0, low - margin)
    if theta is not None:
        if measured < theta:
            problems.append(f"tag Θ = {_pair(theta, measured)} "
                            f"({below:,} triangle{'s' if below != 1 else ''} below)")
        problems += _fit_problems(tags)
    return {"status": "false" if problems else "true", "theta": tags.get("theta"),
            "measured": measured, "below": below,
            "poses": {"mode": (tags.get("poses") or {}).get("mode", "mesh"), "count": count},
            "problems": problems}


def _posed_cos_phi(mesh: Mesh, found: Sequence[poses.Pose], theta: float | None,
                   failing: np.ndarray | None) -> tuple[float, float]:
    """:func:`meshprep.export.reader_cos_phi` of ``mesh`` over the poses ``found``: the
    least cos φ and its margin; the faces below ``theta`` in some pose are marked in
    ``failing`` (F,). Only the faces that can be a pose's lowest or below Θ in some
    reader are posed, at the vertices they use (the others turn rigidly and stay clear of
    both: :func:`meshprep.poses.faces_that_can_be_low`); the same numbers."""
    chosen = poses.faces_that_can_be_low(mesh, found, theta, export.READER_SPREAD) \
        if found else np.zeros(0, dtype=np.int64)
    low, margin = 1.0, export.DOT_ROUNDING
    if not len(chosen):
        return low, margin
    used, local = np.unique(mesh.faces[chosen], return_inverse=True)
    part, local = poses._posing_part(mesh, used), local.reshape(-1, 3)
    step = max(1, POSED_VERTICES // len(used))
    for start in range(0, len(found), step):  # poses side by side, as one mesh each
        posed = poses.posed_normals(part, found[start:start + step])
        offsets = len(used) * np.arange(len(posed))[:, None, None]
        one_low, one_margin, posed_failing = export.reader_cos_phi(
            posed.reshape(-1, 3), (local[None] + offsets).reshape(-1, 3), False, theta)
        low, margin = min(low, one_low), max(margin, one_margin)
        if failing is not None:
            failing[chosen] |= posed_failing.reshape(len(posed), -1).any(axis=0)
    return low, margin


def reader_data(mesh: Mesh) -> tuple[np.ndarray, bool]:
    """The normals of ``mesh`` as a reader of its file decodes them, and whether they are
    normalized integers.

    That is ``info["normals_decoded"]`` (what :func:`meshprep.io.load` read before making
    them unit length) while the mesh still has those normals, else the normals as they
    are: a mesh edited in memory is measured as it would be written.
    """
    decoded = mesh.info.get("normals_decoded")
    snorm = str(mesh.info.get("normals_encoding", "")).startswith("snorm")
    if decoded is None or decoded.shape != mesh.normals.shape or not _loaded_from(decoded, mesh):
        return mesh.normals, False
    return decoded, snorm


def _loaded_from(decoded: np.ndarray, mesh: Mesh) -> bool:
    """Whether ``mesh.normals`` are still what loading made of ``decoded``: equal where the
    loader kept them, their unit-length scaling where it renormalized them."""
    length = np.linalg.norm(decoded, axis=1)
    kept = np.isfinite(length) & (np.abs(length - 1.0) <= UNIT_TOLERANCE)
    scaled = np.isfinite(length) & (length >= 1e-12) & ~kept
    return (np.array_equal(decoded[kept], mesh.normals[kept])
            and np.array_equal(decoded[scaled] / length[scaled, None], mesh.normals[scaled]))


def _tag_problems(tags: dict) -> list[str]:
    """What makes ``tags`` unusable as a tag at all (missing or malformed fields)."""
    try:
        approx.check_theta(float(tags["theta"]), tags["domain"])
        for entry in tags["approximations"]:
            [float(c) for c in entry["coefficients"]], int(entry["degree"])
            float(entry["max_rel_error_f32"])
        float(tags["d_min"])
    except (KeyError, TypeError, ValueError, MeshprepError) as error:
        return [f"tag is malformed ({type(error).__name__}: {error})"]
    if not tags["approximations"]:
        return ["tag has no approximation"]
    return []


def _fit_problems(tags: dict) -> list[str]:
    """Whether the tag's ``d_min`` is the least ``dot(N, N)`` for its Θ and each stated
    bound holds for its coefficients on ``[d_min(Θ), 1]``."""
    theta, domain = float(tags["theta"]), tags["domain"]
    problems = []
    d_low = approx.d_min(theta, domain)
    if float(tags["d_min"]) > d_low:
        problems.append(f"tag d_min = {_pair(float(tags['d_min']), d_low)} for its Θ")
    for entry in tags["approximations"]:
        coefficients = [float(c) for c in entry["coefficients"]]
        degree = int(entry["degree"])
        fit = approx.fit(theta, degree, entry.get("method", "minimax") if degree else "minimax",
                         domain) if degree <= approx.MAX_DEGREE and len(coefficients) == degree + 1 else None
        if fit is not None and list(fit.coefficients_f32) == coefficients:
            bound = fit.max_rel_error_f32  # the fit itself: its proven bound
        else:
            bound = approx.max_rel_error_f32(coefficients, d_low)
        if float(entry["max_rel_error_f32"]) < bound:
            problems.append(f"degree {degree}: tag bound = {_pair(float(entry['max_rel_error_f32']), bound)}"
                            " for its coefficients")
    return problems


def _pair(claimed: float, true: float) -> str:
    """``"CLAIMED, measured TRUE"`` with just enough digits to tell them apart."""
    for digits in range(7, 18):
        a, b = f"{claimed:.{digits}g}", f"{true:.{digits}g}"
        if a != b:
            break
    return f"{a}, measured {b}"


def format_entry(path: str, entry: dict) -> list[str]:
    """The lines ``meshprep check`` prints for one entry: one per problem of a false tag,
    or ``untagged``."""
    problems = ["untagged"] if entry["status"] == "untagged" else entry.get("problems", [])
    lod = f" (LOD level {entry['lod']['level']})" if "lod" in entry else ""
    return [f"{path}: mesh {entry['mesh']!r}{lod}: {problem}" for problem in problems]


def true_tags_only(scene: Scene) -> Scene:
    """``scene`` with every tag that is not known true for its data dropped.

    A tag sealed by :func:`meshprep.export.seal` was measured on the mesh as it is and is
    kept. Any other (read with an input, set by hand, or sealed before the mesh changed)
    is checked (:func:`check_scene`) both as the file it was loaded from stores the
    normals and as a writer stores the mesh's own: it is kept only where both are true.
    Meshes whose tag is dropped get ``info["tag_dropped"]`` (why); ``scene`` itself is
    not changed.
    """
    unsealed = [m for m in scene.meshes if m.tags is not None and not export.is_sealed(m)]
    if not unsealed:
        return scene
    verdicts = [check_scene(scene), check_scene(scene, as_written=True)]
    units: dict[object, list[int]] = {}
    for index, mesh in enumerate(scene.meshes):
        units.setdefault(mesh.info.get("source_mesh", ("alone", index)), []).append(index)
    meshes = list(scene.meshes)
    for unit, members in enumerate(units.values()):
        problems = [p for verdict in verdicts for p in verdict[unit].get("problems", [])]
        if any(verdict[unit]["status"] == "false" for verdict in verdicts) and \
                not all(export.is_sealed(scene.meshes[i]) for i in members):
            for i in members:
                meshes[i] = scene.meshes[i].copy()
                meshes[i].tags = None
                meshes[i].info["tag_dropped"] = problems[0] if problems else "false"
    return scene.with_meshes(meshes)
