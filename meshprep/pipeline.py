"""One file through the whole pipeline: load, refine to Θ, tag, save, emit a shader snippet.

:func:`refine_file` is the job that ``meshprep refine`` runs once and ``meshprep batch``
runs for every file, locally or on a Dask worker (it only takes and returns plain
picklable values).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from meshprep import approx, export, io, planning, shaders
from meshprep.analysis import check_theta, warnings
from meshprep.mesh import Mesh, Scene, join, split
from meshprep.refine import angle_report, refine

SHADER_LANGUAGES = ("glsl", "hlsl", "wgsl")

#: Peak bytes per output face of a whole :func:`refine_file` (refine, tag, write) by
#: output format, for the default face limit (:func:`meshprep.refine.default_max_faces`).
#: Measured as the rise of the peak resident set on the bunny scan refined to 0.998-0.999
#: (glb 330, gltf 344, ply 320, stl 596, off 993, obj 1827), with margin.
BYTES_PER_FACE = {"glb": 480, "gltf": 480, "ply": 480, "stl": 800, "off": 1300, "obj": 2400}


@dataclass(frozen=True)
class RefineSettings:
    """Everything that decides a refined, tagged output (recorded in batch manifests).

    ``degrees`` is ``"auto"`` or a tuple of degrees to write; ``shader`` a language of
    :data:`SHADER_LANGUAGES` or None. ``theta`` ``"auto"``: the Θ that one of the
    ``degrees`` (``"auto"``: :data:`meshprep.planning.DEFAULT_DEGREES`) needs for
    ``max_error``, the degree adding the fewest faces (:func:`meshprep.planning.choose`).
    """

    theta: float | str
    position: str = "flat"
    shape_factor: float = 0.75
    max_faces: int | None = None
    degrees: tuple[int, ...] | str = "auto"
    max_error: float = export.VISUAL_THRESHOLD
    method: str = "minimax"
    domain: str = "triangle"
    shader: str | None = None

    def __post_init__(self) -> None:
        if self.theta != "auto":
            approx.check_theta(check_theta(self.theta), self.domain)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["degrees"] = self.degrees if isinstance(self.degrees, str) else list(self.degrees)
        return out


def refine_file(source: str | Path, target: str | Path, settings: RefineSettings,
                force: bool = False) -> dict:
    """Refine ``source`` to ``settings.theta``, tag it, and write ``target`` (atomically).

    With ``settings.theta == "auto"`` the Θ and degree come from
    :func:`meshprep.planning.choose`; the report's ``theta`` is that Θ and ``auto`` the
    chosen plan row (None otherwise).

    Returns
    -------
    report : dict with ``faces_in``, ``faces_out``, ``vertices_in``, ``vertices_out``,
        ``rounds``, ``min_cos_phi_in``, ``min_cos_phi_out``, ``min_angle_in/out`` and
        ``p01_min_angle_in/out`` (triangle shape, degrees), ``seconds`` (refinement
        only), ``seconds_total``, ``degree`` and ``max_rel_error_f32`` (the recommended
        polynomial of the loosest mesh), ``tags`` (per mesh) and ``meshes``
    """
    started = time.perf_counter()
    source, target = Path(source), Path(target)
    target_format = io.format_of(target)  # refuse an unknown output format before any work
    if settings.shader is not None:
        snippet_path = shader_path(target, settings.shader)
        if snippet_path.exists() and not force:
            raise io.MeshprepError(f"{snippet_path}: already exists (use --force to overwrite)")
    scene = io.load(source)
    refine_scene = scene_refiner(scene.meshes, settings, BYTES_PER_FACE[target_format])
    choice = None
    if settings.theta == "auto":
        allowed = planning.DEFAULT_DEGREES if settings.degrees == "auto" else settings.degrees
        choice, meshes, reports = planning.choose(refine_scene, settings.max_error, allowed,
                                                  settings.domain, settings.method)
        settings = replace(settings, theta=choice["theta"], degrees=(choice["degree"],))
    else:
        meshes, reports = refine_scene(settings.theta)
    refined = tag_scene(scene.with_meshes(meshes), settings, target_format)
    worst = min((m.tags for m in refined.meshes), key=lambda tags: tags["theta"])  # safe for all
    chosen = export.recommended(worst)
    io.save(refined, target, force=force)
    if settings.shader is not None:
        io.write_atomic(snippet_path, shaders.snippet(chosen, settings.shader).encode())
    return {
        "file": str(source),
        "output": str(target),
        "theta": settings.theta,
        "auto": choice,
        "position": settings.position,
        **combined(reports),
        **angle_report(scene.meshes, "_in"),
        **angle_report(meshes, "_out"),
        "degree": chosen.degree,
        "max_rel_error": chosen.max_rel_error,
        "max_rel_error_f32": chosen.max_rel_error_f32,
        "theta_achieved": worst["theta"],
        "shader": str(snippet_path) if settings.shader else None,
        "warnings": warnings(scene.meshes),
        "seconds_total": time.perf_counter() - started,
        "meshes": reports,
    }


def scene_refiner(meshes: Sequence[Mesh], settings: RefineSettings,
                  bytes_per_face: int = BYTES_PER_FACE["glb"]) -> planning.RefineScene:
    """``meshes`` refined to a given Θ with the options of ``settings``, as a function."""
    def refine_scene(theta: float) -> tuple[list[Mesh], list[dict]]:
        return refine_meshes(meshes, theta, position=settings.position,
                             shape_factor=settings.shape_factor, max_faces=settings.max_faces,
                             bytes_per_face=bytes_per_face)
    return refine_scene


def plan_file(source: str | Path, settings: RefineSettings, degrees: Sequence[int]) -> dict:
    """:func:`meshprep.planning.plan` for the file ``source``, refined in memory.

    ``settings`` gives the budget (``max_error``), domain, method and refine options.
    Returns the plan with ``file``, ``position``, ``faces_in`` and ``vertices_in``.
    """
    scene = io.load(source)
    result = planning.plan(scene_refiner(scene.meshes, settings), settings.max_error, degrees,
                           settings.domain, settings.method)
    return {"file": str(source), "position": settings.position,
            "faces_in": sum(m.face_count for m in scene.meshes),
            "vertices_in": sum(m.vertex_count for m in scene.meshes), **result}


def refine_meshes(meshes: Sequence[Mesh], theta: float, **options) -> tuple[list[Mesh], list[dict]]:
    """Refine every mesh; primitives of one glTF mesh are refined as one.

    Primitives of one glTF mesh (``info["source_mesh"]``) share the edges along which
    their materials meet, possibly as hard edges with other normals on each side. Refined
    apart, one side could split such an edge and the other not; refined as one mesh,
    both sides split alike and the seam stays closed. ``options`` go to
    :func:`meshprep.refine.refine`.

    Returns
    -------
    meshes : the refined meshes, one for each input, in order
    reports : one refine report per refined unit (a mesh, or a glTF mesh's primitives
        together), with ``name``
    """
    units: dict[object, list[int]] = {}
    for index, mesh in enumerate(meshes):
        units.setdefault(mesh.info.get("source_mesh", ("alone", index)), []).append(index)
    refined: list[Mesh] = list(meshes)
    reports = []
    for members in units.values():
        parts = [meshes[i] for i in members]
        joined, width = join(parts)
        result, report = refine(joined, theta, **options)
        pieces = split(result, parts, width) if len(parts) > 1 else [result]
        for i, piece in zip(members, pieces):
            refined[i] = piece
        reports.append({"name": ", ".join(m.name for m in parts), **report})
    return refined, reports


def tag_scene(scene: Scene, settings: RefineSettings, target_format: str) -> Scene:
    """``scene`` with every mesh tagged for writing as ``target_format``.

    glTF to glTF: one tag per glTF mesh (over its primitives); a new glTF gets one per
    mesh; other formats hold one mesh, so one tag covers the whole file.
    """
    gltf_out = target_format in ("gltf", "glb")
    sources = (scene.document or {}).get("sources") if scene.format in ("gltf", "glb") else None
    groups: dict[int, list[int]] = {}
    for index in range(len(scene.meshes)):
        key = (sources[index][0] if sources else index) if gltf_out else 0
        groups.setdefault(key, []).append(index)
    tagged: list[Mesh] = list(scene.meshes)
    for members in groups.values():
        tags = export.make_tags([scene.meshes[i] for i in members], settings.theta,
                                settings.degrees, settings.max_error, settings.method,
                                settings.domain)
        for i in members:
            tagged[i] = scene.meshes[i].copy()
            tagged[i].tags = tags
    return scene.with_meshes(tagged)


def shader_path(target: Path, language: str) -> Path:
    """Where the snippet for ``target`` goes: ``OUT.glsl`` (``.hlsl``, ``.wgsl``)."""
    return target.with_name(f"{target.name}.{language}")


def combined(reports: list[dict]) -> dict:
    """The :func:`~meshprep.refine.refine` reports of a scene's meshes taken together."""
    total = {key: sum(r[key] for r in reports)
             for key in ("faces_in", "faces_out", "vertices_in", "vertices_out", "seconds")}
    total["rounds"] = max(r["rounds"] for r in reports)
    for key in ("min_cos_phi_in", "min_cos_phi_out"):
        values = [r[key] for r in reports if r[key] is not None]
        total[key] = min(values) if values else None
    return total
