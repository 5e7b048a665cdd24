"""meshprep's Python API: what the commands do, in memory (exported by :mod:`meshprep`).

Every function that takes a mesh takes meshprep's :class:`~meshprep.mesh.Scene` or
:class:`~meshprep.mesh.Mesh`, or a :class:`trimesh.Trimesh` or :class:`trimesh.Scene`,
and gives back the kind it was given (:mod:`meshprep.interop`); a tag is ``Mesh.tags``,
or ``metadata["meshprep"]`` of a trimesh mesh. Bad input raises
:class:`~meshprep.errors.MeshprepError` with the one-line message the command line prints.

The file-level jobs the commands run are here too: :func:`refine_file` (load,
:func:`prepare`, write, atomically: ``meshprep refine`` and every file of ``meshprep
batch``), :func:`simplify_file` (``meshprep simplify``; :func:`simplify` in memory) and
:func:`plan_file` (``meshprep plan IN``).

Example::

    import meshprep

    scene = meshprep.load("examples/spot.obj")
    refined, report = meshprep.prepare(scene, meshprep.RefineSettings(theta=31 / 32))
    meshprep.save(refined, "spot-refined.glb", force=True)
    print(report["faces_in"], "->", report["faces_out"], "faces; degree", report["degree"])
    print(meshprep.snippet(refined.meshes[0].tags, "glsl"))
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

from meshprep import approx, export, interop, io, pipeline, shaders
from meshprep.analysis import PAPER_THETAS, check_theta, scene_report
from meshprep.approx import Approximation
from meshprep.errors import MeshprepError
from meshprep.mesh import Scene
from meshprep.pipeline import SHADER_LANGUAGES, RefineSettings, plan_file, refine_file
from meshprep.simplify import simplify_file, simplify_scene

#: A meshprep Scene or Mesh, or a trimesh Trimesh or Scene; results come back as the same.
MeshLike = TypeVar("MeshLike")

#: The formats a tag can be made for (those that store vertex normals and are written).
TARGET_FORMATS = ("glb", "gltf", "ply", "obj")

__all__ = ["load", "save", "analyze", "refine", "prepare", "simplify", "check", "fit", "snippet",
           "RefineSettings", "refine_file", "simplify_file", "plan_file", "SHADER_LANGUAGES"]


def load(path: str | os.PathLike) -> Scene:
    """The meshes of the file at ``path`` (any format :data:`meshprep.io.FORMATS` names),
    read faithfully: :func:`meshprep.io.load`."""
    return io.load(path)


def save(data: Any, path: str | os.PathLike, force: bool = False) -> dict[Path, str]:
    """Write ``data`` (meshprep or trimesh, with its tags) to ``path``, whose suffix names the
    format, atomically with its companions (sidecar, buffers); an existing file only with
    ``force``. Returns the SHA-256 of every file written, by path.

    PLY and OBJ hold one mesh and one tag: a scene whose meshes were tagged one by one
    (``prepare(..., target_format="glb")``) is refused there rather than given a tag that
    holds for its first mesh only. A trimesh scene is written as its meshes, each with its
    tag; its node graph is not (trimesh's own exporters write that, without the tags).
    """
    scene, _ = interop.as_scene(data)
    fmt = io.format_of(path)
    tags = {json.dumps(mesh.tags, sort_keys=True) for mesh in scene.meshes}
    if fmt not in ("gltf", "glb") and len(tags) > 1:  # one tag would speak for all the meshes
        raise MeshprepError(f"{path}: {fmt.upper()} holds one mesh with one tag, but these "
                            f"{len(scene.meshes)} meshes carry different tags; prepare them with "
                            f"target_format={fmt!r} (one tag for all) or write .glb")
    return io.save(scene, path, force=force)


def analyze(data: Any, thetas: Sequence[float] = PAPER_THETAS, bins: int = 20,
            poses: str = "keyframes", between: int = 0) -> dict:
    """The convexity report ``meshprep inspect --json`` prints, for ``data``.

    ``between``: also measure this many times sampled inside each interval between
    keyframes (``inspect --between``; a measurement, not a bound). ``poses="animation"``:
    the keyframes, and a proven lower bound on cos φ at every time between them
    (:func:`meshprep.motion.between_bounds`; ``inspect --poses animation``), as
    ``between_proven`` per mesh and for the scene.

    Returns
    -------
    dict: :func:`meshprep.analysis.scene_report` (counts, cos φ statistics, failing
    triangles and halvings per Θ, histogram, per mesh in ``meshes``), with each mesh's
    ``tags`` and ``worst_pose``, and ``poses`` (what was measured and the worst pose).
    """
    from meshprep import poses as posing

    thetas = tuple(check_theta(t) for t in thetas)
    scene, _ = interop.as_scene(data)
    report = scene_report(scene.meshes, thetas, bins)
    if not isinstance(between, int) or between < 0:
        raise MeshprepError(f"between {between!r}: expected a count of times, 0 or more")
    proven = poses == "animation"
    if between and poses not in ("keyframes", "animation"):
        raise MeshprepError("between: sampling between keyframes needs poses 'keyframes'")
    per_mesh, report["poses"], drawn = posing.scene_summary(
        scene, "keyframes" if proven else _pose_mode(poses), between)
    report["warnings"] += drawn
    for entry, mesh, worst in zip(report["meshes"], scene.meshes, per_mesh):
        entry["tags"] = mesh.tags
        entry["worst_pose"] = worst
    if proven:
        from meshprep.motion import between_bounds, where_words

        bounds = between_bounds(scene)
        named = [b | {"mesh": m.name} for b, m in zip(bounds, scene.meshes) if b is not None]
        for entry, bound in zip(report["meshes"], bounds):
            entry["between_proven"] = bound
        report["poses"]["mode"] = "animation"
        report["poses"]["between_proven"] = min(named, key=lambda b: b["cos_phi"]) if named else None
        # a bound within its tolerance of the lowest can sit below a tag's Θ that a proof
        # of Θ itself still reaches: only a failed proof of the tag's Θ is worth a warning
        targets = [mesh.tags["theta"] if b and mesh.tags and isinstance(mesh.tags.get("theta"), float)
                   and b["cos_phi"] < mesh.tags["theta"] else None
                   for mesh, b in zip(scene.meshes, bounds)]
        proofs = (between_bounds(scene, target=[-2.0 if t is None else t for t in targets])
                  if any(t is not None for t in targets) else bounds)
        failed = [t is not None and p["cos_phi"] < t for p, t in zip(proofs, targets)]
        report["warnings"] += posing.between_warnings(
            scene.meshes, [b["cos_phi"] if fails else None for b, fails in zip(bounds, failed)],
            [b and f"only cos φ ≥ {b['cos_phi']:.6f} is proven ({where_words(b)})"
             for b in bounds])
    return report


def refine(data: MeshLike, theta: float, *, position: str = "flat", shape_factor: float = 0.75,
           triangles: str = "fewest", max_faces: int | None = None,
           poses: str = "keyframes") -> tuple[MeshLike, dict]:
    """``data`` refined until every triangle meets cos φ ≥ ``theta`` in mesh space and in
    every pose that draws it, untagged (:func:`prepare` tags too).

    Options as ``meshprep refine``'s (``--position``, ``--shape-factor``, ``--triangles``,
    ``--max-faces``, ``--poses``). Returns the refined meshes, of ``data``'s kind (any old
    tag removed: it said nothing of the new triangles), and the report: ``faces_in``,
    ``faces_out``, ``vertices_in``, ``vertices_out``, ``rounds``, ``min_cos_phi_in``,
    ``min_cos_phi_out``, ``seconds``, and ``meshes`` (one refine report per unit).
    """
    from meshprep import poses as posing

    settings = RefineSettings(theta=check_theta(theta), position=position,
                              shape_factor=shape_factor, triangles=triangles,
                              max_faces=max_faces, poses=_pose_mode(poses))
    scene, restore = interop.as_scene(data)
    meshes, reports = pipeline.scene_refiner(
        scene, settings, posing.scene_poses(scene, settings.poses))(settings.theta)
    untagged = [replace(mesh, tags=None) for mesh in meshes]
    return restore(scene.with_meshes(untagged)), {**pipeline.combined(reports), "meshes": reports}


def prepare(data: MeshLike, settings: RefineSettings | None = None, target_format: str = "glb",
            **options: Any) -> tuple[MeshLike, dict]:
    """Exactly what ``meshprep refine`` writes, in memory: ``data`` refined to
    ``settings.theta`` in every pose, and tagged for ``target_format`` (``"glb"``,
    ``"gltf"``, ``"ply"``, ``"obj"``).

    ``settings`` (:class:`RefineSettings`) or its fields as keywords
    (``prepare(scene, theta=31/32, position="pn")``). Returns the tagged meshes, of
    ``data``'s kind, and the report ``meshprep refine --json`` prints without its file keys;
    :func:`save` writes them, and :func:`snippet` of a tag gives its shader code.
    """
    settings = _settings(settings, options, target_format)
    scene, restore = interop.as_scene(data)
    refined, report = pipeline.prepare(scene, settings, target_format)
    report.pop("approximation")
    return restore(refined), report


def simplify(data: MeshLike, max_distance: float | str, settings: RefineSettings | None = None,
             target_format: str = "glb", *, target_faces: int | None = None,
             ratio: float | None = None, **options: Any) -> tuple[MeshLike, dict]:
    """Exactly what ``meshprep simplify`` writes, in memory: ``data`` refined to
    ``settings.theta`` where it fails it, then the fewest faces kept that meet it in every
    pose within ``max_distance`` of the input (a length, or a share of the bounding-box
    diagonal as ``"0.1%"``; capped at ``target_faces`` or ``ratio`` × its faces), tagged
    for ``target_format``.

    ``settings`` (:class:`RefineSettings`) or its fields as keywords
    (``simplify(scene, "0.1%", theta=31/32)``). Returns the tagged meshes, of ``data``'s
    kind, and the report ``meshprep simplify --json`` prints without its file keys:
    ``faces_in``, ``refined``, ``faces_out``, ``hausdorff`` (measured, both ways),
    ``distance_bound`` (proven), ``theta_achieved``, and per mesh what stopped it
    (``binds``: ``theta``, ``distance``, ``faces`` or ``topology``).
    """
    settings = _settings(settings, options, target_format)
    scene, restore = interop.as_scene(data)
    simplified, report = simplify_scene(scene, settings, max_distance, target_faces, ratio,
                                        target_format)
    return restore(simplified), report


def _settings(settings: RefineSettings | None, options: dict, target_format: str) -> RefineSettings:
    """``settings``, or one made of ``options``, with ``options`` over it; ``target_format``
    checked."""
    if settings is None:
        settings = RefineSettings(**options)
    elif options:
        settings = replace(settings, **options)
    if not isinstance(settings, RefineSettings):
        raise MeshprepError(f"{interop.kind(settings)}: not settings; pass meshprep.RefineSettings")
    if target_format not in TARGET_FORMATS:
        raise MeshprepError(f"target_format {target_format!r} is not one of {', '.join(TARGET_FORMATS)}")
    return settings


def check(data: Any) -> dict:
    """Whether every tag is true, as ``meshprep check --json`` says: for a file (a path), for
    the data a reader of it sees (decoded, dequantized, in every reader model and pose the
    tag names: :func:`meshprep.check.check_file`); for meshes in memory, for the data
    :func:`save` would write (:func:`meshprep.check.check_scene` ``as_written``).

    Returns
    -------
    ``{"ok": bool, "meshes": [entry, ...]}`` (and ``file`` for a path); ``ok``: no tag is
    false; each entry has ``mesh``, ``status`` (``"true"``, ``"false"``, ``"untagged"``),
    and for a tagged one ``theta``, ``measured``, ``below`` and ``problems``.
    """
    checking = importlib.import_module("meshprep.check")  # `meshprep.check` is this function

    if isinstance(data, str | os.PathLike):
        return checking.check_file(data)
    scene, _ = interop.as_scene(data)
    entries = checking.check_scene(scene, as_written=True)
    return {"meshes": entries, "ok": all(e["status"] != "false" for e in entries)}


def fit(theta: float, degree: int = 2, method: str = "minimax",
        domain: str = "triangle") -> Approximation:
    """The polynomial ``P(d) ≈ 1/sqrt(d)`` for triangles meeting Θ and its proven float32
    bound, as ``meshprep coeffs`` prints it: :func:`meshprep.approx.fit`."""
    return approx.fit(check_theta(theta), degree, method, domain)


def snippet(source: dict | Approximation, language: str = "glsl",
            name: str = "fastNormalize") -> str:
    """The shader function (``glsl``, ``hlsl``, ``wgsl``) for a tag (its recommended
    polynomial, as ``meshprep refine --shader`` writes it) or for a :func:`fit` result."""
    if language not in shaders.LANGUAGES:
        raise MeshprepError(f"language {language!r} is not one of {', '.join(shaders.LANGUAGES)}")
    if isinstance(source, dict):
        source = export.recommended(source)
    if not isinstance(source, Approximation):
        raise MeshprepError(f"{interop.kind(source)}: not a tag or a fit; pass a mesh's tags or "
                            "meshprep.fit(...)")
    return shaders.snippet(source, language, name)


def _pose_mode(mode: str) -> str:
    from meshprep.poses import POSE_MODES

    if mode not in POSE_MODES:
        raise MeshprepError(f"poses {mode!r} is not one of {', '.join(POSE_MODES)}")
    return mode
