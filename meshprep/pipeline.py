"""One file through the whole pipeline: load, refine to Θ, tag, save, emit a shader snippet.

:func:`refine_file` is the job that ``meshprep refine`` runs once and ``meshprep batch``
runs for every file, locally or on a Dask worker (it only takes and returns plain
picklable values).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from meshprep import approx, export, interop, io, planning, poses, quantize, shaders, skin
from meshprep.analysis import check_theta, warnings
from meshprep.errors import MeshprepError, about
from meshprep.io import gltf_codecs, obj
from meshprep.io.common import MESHLAB_FORMATS, NO_NORMAL_FORMATS, no_normals_error, read_only_error
from meshprep.mesh import Mesh, Scene, join, split
from meshprep.normals import DEFAULT_NORMALS, as_float32, crease_angle, normals_source, unit_length
from meshprep.refine import MEMORY_SHARE, Knobs, angle_report, refine
from meshprep.refine.criterion import ArraySets, NormalSets

SHADER_LANGUAGES = ("glsl", "hlsl", "wgsl")
#: Where ``batch`` writes STL and OFF inputs by default (PLY keeps their welded vertices).
NORMALS_OUTPUT = ".ply"

#: Peak bytes per output face of a whole :func:`refine_file` (refine, tag, write) by
#: output format, for the default face limit (:func:`meshprep.refine.default_max_faces`).
#: Measured as the rise of the peak resident set on the bunny scan refined to 0.998-0.999
#: (glb 330, gltf 344, ply 320, stl 596, off 993, obj 1827), with margin.
BYTES_PER_FACE = {"glb": 480, "gltf": 480, "ply": 480, "stl": 800, "off": 1300, "obj": 2400}


@dataclass(frozen=True)
class RefineSettings:
    """Everything that decides a refined, tagged output (recorded in batch manifests).

    ``degrees`` is ``"auto"`` or a tuple of degrees to write; ``shader`` a language of
    :data:`SHADER_LANGUAGES` or None; ``poses`` which poses Θ must hold in
    (:data:`meshprep.poses.POSE_MODES`). ``theta`` ``"auto"``: the Θ that one of the
    ``degrees`` (``"auto"``: :data:`meshprep.planning.DEFAULT_DEGREES`) needs for
    ``max_error``, the degree adding the fewest faces (:func:`meshprep.planning.choose`).
    ``compress`` (:data:`meshprep.io.gltf_codecs.COMPRESSIONS`) and ``normal_bits``
    (:data:`meshprep.quantize.NORMAL_BITS`): how a glTF output stores its data; None: as
    the input does. Θ holds for the normals as stored.
    ``normals``: how normals are computed for an input without them
    (:func:`meshprep.normals.with_computed_normals`).
    """

    theta: float | str
    position: str = "flat"
    shape_factor: float = 0.75
    triangles: str = "fewest"
    max_faces: int | None = None
    degrees: tuple[int, ...] | str = "auto"
    max_error: float = export.VISUAL_THRESHOLD
    method: str = "minimax"
    domain: str = "triangle"
    shader: str | None = None
    poses: str = "keyframes"
    compress: str | None = None
    normal_bits: int | None = None
    normals: str = DEFAULT_NORMALS

    def __post_init__(self) -> None:
        crease_angle(self.normals)
        if self.theta != "auto":
            approx.check_theta(check_theta(self.theta), self.domain)
        if self.poses not in poses.POSE_MODES:
            raise MeshprepError(f"poses {self.poses!r} is not one of {', '.join(poses.POSE_MODES)}")
        if self.compress is not None and self.compress not in gltf_codecs.COMPRESSIONS:
            raise MeshprepError(f"compress {self.compress!r} is not one of "
                                f"{', '.join(gltf_codecs.COMPRESSIONS)}")
        if self.normal_bits is not None:
            quantize.for_bits(self.normal_bits, False)  # one line for a bad value

    def to_dict(self) -> dict:
        out = asdict(self)
        out["degrees"] = self.degrees if isinstance(self.degrees, str) else list(self.degrees)
        return out


def refine_file(source: str | Path, target: str | Path, settings: RefineSettings,
                force: bool = False, keep_staged: bool = False,
                memory_share: float = 1.0) -> dict:
    """Refine ``source`` to ``settings.theta``, tag it, and write ``target`` (atomically).

    ``target``, its sidecar and its shader snippet are one unit (:func:`meshprep.io.save`):
    every one is checked before the work, and all are written or none. Every
    :class:`~meshprep.errors.MeshprepError` names ``source`` (or the output it is about).
    With ``keep_staged`` the files are left as temporary files for the caller to
    :func:`~meshprep.io.commit` (``report["staged"]``), as a batch does once it has
    recorded them. ``memory_share``: this call's part of the memory the default face
    limit plans for (``1 / workers`` in a batch, whose workers refine side by side).
    With ``settings.theta == "auto"`` the Θ and degree come from
    :func:`meshprep.planning.choose`; the report's ``theta`` is that Θ and ``auto`` the
    chosen plan row (None otherwise).

    Returns
    -------
    report : dict with ``faces_in``, ``faces_out``, ``vertices_in``, ``vertices_out``,
        ``rounds``, ``min_cos_phi_in``, ``min_cos_phi_out``, ``min_angle_in/out`` and
        ``p01_min_angle_in/out`` (triangle shape, degrees), ``seconds`` (refinement
        only), ``seconds_total``, ``degree`` and ``max_rel_error_f32`` (the recommended
        polynomial of the loosest mesh), ``poses`` (what Θ covers: ``mode``, ``count``
        of normal sets over all meshes, ``animations``), ``tags`` (per mesh), ``meshes``,
        ``normals_repaired`` and ``outputs`` (path -> SHA-256 of every file written)
    """
    source, target = Path(source), Path(target)
    try:
        return _refine_file(source, target, settings, force, keep_staged, memory_share)
    except MeshprepError as error:
        raise about(source, error, target) from error


def _refine_file(source: Path, target: Path, settings: RefineSettings, force: bool,
                 keep_staged: bool, memory_share: float) -> dict:
    started = time.perf_counter()
    target_format = check_target(target)
    snippet_path = shader_path(target, settings.shader) if settings.shader else None
    io.check_targets(output_files(target, settings), force=force)  # before any work
    refined, prepared = prepare(io.load(source, normals=settings.normals), settings, target_format,
                                memory_share)
    chosen = prepared.pop("approximation")
    snippet = {snippet_path: shaders.snippet(chosen, settings.shader).encode()} if snippet_path else {}
    files = io.encode(refined, target, snippet)
    io.check_targets(files, force=force)
    report = {"file": str(source), "output": str(target), **prepared,
              "shader": str(snippet_path) if snippet_path else None,
              "outputs": {}}
    digests: dict[Path, str] = {}
    report["staged"] = io.stage(files, digests)  # the last step: nothing can fail between it and commit
    report["outputs"].update((str(path), digest) for path, digest in digests.items())
    if not keep_staged:
        io.commit(report.pop("staged"))
    report["seconds_total"] = time.perf_counter() - started
    return report


def prepare(scene: Scene, settings: RefineSettings, target_format: str = "glb",
            memory_share: float = 1.0) -> tuple[Scene, dict]:
    """``scene`` refined to ``settings.theta`` in its poses and tagged for writing as
    ``target_format``: exactly what ``meshprep refine`` writes, in memory.

    ``memory_share`` as for :func:`refine_file`. Returns the tagged scene and the report of
    :func:`refine_file` without its file keys (``file``, ``output``, ``shader``,
    ``outputs``, ``seconds_total``), plus ``approximation``: the
    :class:`~meshprep.approx.Approximation` a shader should use (the recommended polynomial
    of the loosest mesh).
    """
    mesh_poses = poses.scene_poses(scene, settings.poses)
    scene = with_encodings(scene, settings, target_format)
    refine_scene = scene_refiner(scene, settings, mesh_poses, BYTES_PER_FACE[target_format],
                                 memory_share)
    choice = None
    if settings.theta == "auto":
        allowed = planning.DEFAULT_DEGREES if settings.degrees == "auto" else settings.degrees
        choice, meshes, reports = planning.choose(refine_scene, settings.max_error, allowed,
                                                  settings.domain, settings.method)
        settings = replace(settings, theta=choice["theta"], degrees=(choice["degree"],))
    else:
        meshes, reports = refine_scene(settings.theta)
    refined = tag_scene(scene.with_meshes(meshes), settings, target_format, mesh_poses,
                        _last_proof(refine_scene, meshes, settings.theta))
    worst = min((m.tags for m in refined.meshes), key=lambda tags: tags["theta"])  # safe for all
    chosen = export.recommended(worst)
    repaired = sum(m.info.get("normals_repaired", 0) for m in scene.meshes)
    notes = [f"{scene.source}: {repaired} vertex normal(s) were zero or not finite and were "
             "replaced by face normals"] if repaired else []
    notes += obj.elements_not_carried(scene, target_format)
    return refined, {
        "theta": settings.theta,
        "auto": choice,
        "position": settings.position,
        "triangles": settings.triangles,
        **combined(reports),
        **angle_report(scene.meshes, "_in"),
        **angle_report(meshes, "_out"),
        "degree": chosen.degree,
        "max_rel_error": chosen.max_rel_error,
        "max_rel_error_f32": chosen.max_rel_error_f32,
        "theta_achieved": worst["theta"],
        "poses": {**poses.describe([p for found in {id(f): f for f in mesh_poses}.values()
                                    for p in found], worst["poses"]["mode"]),
                  **({"samples": worst["poses"]["samples"]} if "samples" in worst["poses"] else {})},
        "normals_repaired": repaired,
        "warnings": warnings(scene.meshes) + notes,
        "meshes": reports,
        "approximation": chosen,
    }


def with_encodings(scene: Scene, settings: RefineSettings, target_format: str) -> Scene:
    """``scene`` with each mesh's output encoding in ``info["write"]``: ``compress`` and
    ``normal_bits`` as chosen (the writer's), ``normals`` the resolved
    :class:`~meshprep.quantize.NormalEncoding` and ``own`` the input's (what refinement
    and tags measure). Outputs other than glTF store float normals uncompressed."""
    if target_format not in ("gltf", "glb"):
        if settings.compress not in (None, "none") or settings.normal_bits not in (None, 32):
            raise MeshprepError(f"--compress and --normal-bits need a .glb or .gltf output, "
                                f"not .{target_format}")
        encodings = own = [quantize.FLOAT] * len(scene.meshes)
    else:
        compress = gltf_codecs.output_compression(scene, settings.compress)
        encodings = gltf_codecs.normal_encodings(scene, compress, settings.normal_bits)
        own = gltf_codecs.normal_encodings(scene, compress, None)
    meshes = []
    for mesh, encoding, input_encoding in zip(scene.meshes, encodings, own):
        mesh = mesh.copy()
        mesh.info["write"] = {"compress": settings.compress, "normal_bits": settings.normal_bits,
                              "normals": encoding, "own": input_encoding}
        meshes.append(mesh)
    return scene.with_meshes(meshes)


def seen_normals(mesh: Mesh, first_new: int, start: int = 0) -> list[np.ndarray]:
    """The unit normals the readers of the output see for ``mesh``'s vertices from
    ``start`` on, one (V - start, 3) array per reader model, as its ``info["write"]``
    encoding stores them (:func:`meshprep.quantize.readers`); the first ``first_new``
    vertices keep their stored values where the encoding is the input's own
    (:func:`meshprep.quantize.keeps_stored`). Empty for float normals (which the refiner
    and tags check as float32 themselves)."""
    write = mesh.info.get("write") or {}
    encoding = write.get("normals", quantize.FLOAT)
    if not encoding.quantized:
        return []
    normals = mesh.normals[start:]
    seen = quantize.readers(normals, encoding)
    if quantize.keeps_stored(encoding, write.get("own")):
        kept = max(0, first_new - start)
        for reader in seen:
            reader[:kept] = unit_length(normals[:kept])
    return seen


def stored_normals(mesh: Mesh, first_new: int) -> list[np.ndarray]:
    """``mesh``'s normals as its ``info["write"]`` encoding stores them, as each reader
    model dequantizes them (:func:`meshprep.quantize.decoded_readers`: ``max(c / (2^(b-1) -
    1), -1)``, not scaled to unit length: a skin or morph target moves these, and the
    reader models of :mod:`meshprep.export` normalize them), one (V, 3) float64 array per
    model; the first ``first_new`` vertices as the input stored them where the encoding is
    the input's own (``info["normals_decoded"]``). Empty for float normals."""
    write = mesh.info.get("write") or {}
    encoding = write.get("normals", quantize.FLOAT)
    if not encoding.quantized:
        return []
    decoded = quantize.decoded_readers(mesh.normals, encoding)
    loaded = mesh.info.get("normals_decoded")
    if quantize.keeps_stored(encoding, write.get("own")) and loaded is not None \
            and len(loaded) >= first_new:
        for reader in decoded:
            reader[:first_new] = loaded[:first_new]
    return decoded


def check_target(target: str | Path) -> str:
    """The format of output ``target``, or a one-line :class:`MeshprepError` for an unknown
    one, for STL and OFF, which cannot store the normals a tag is about, and for the formats
    meshprep only reads."""
    fmt = io.format_of(target)
    if fmt in NO_NORMAL_FORMATS:
        raise no_normals_error(target)
    if fmt in MESHLAB_FORMATS:
        raise read_only_error(target)
    return fmt


def output_suffix(source: str | Path, suffix: str | None) -> str:
    """The output suffix for ``source``: ``suffix`` if given, else the input's own, except
    that STL and OFF inputs (no normals to carry) and the formats meshprep only reads become
    :data:`NORMALS_OUTPUT` files."""
    if suffix:
        return suffix
    own = Path(source).suffix
    return NORMALS_OUTPUT if own.lower()[1:] in (*NO_NORMAL_FORMATS, *MESHLAB_FORMATS) else own


def scene_refiner(scene: Scene, settings: RefineSettings,
                  mesh_poses: Sequence[Sequence[poses.Pose]] | None = None,
                  bytes_per_face: int = BYTES_PER_FACE["glb"],
                  memory_share: float = 1.0) -> planning.RefineScene:
    """``scene``'s meshes refined to a given Θ with the options of ``settings``, in the
    poses ``mesh_poses`` (:func:`meshprep.poses.scene_poses`), as a function; the default
    face limit plans for ``memory_share`` of the refiner's share of memory
    (:data:`meshprep.refine.MEMORY_SHARE`)."""
    levels = (skin.weight_levels(scene.document["gltf"], scene.document["sources"])
              if scene.format in ("gltf", "glb") and scene.document else None)

    def refine_with(theta: float, found: Sequence[Sequence[poses.Pose]] | None
                    ) -> tuple[list[Mesh], list[dict]]:
        return refine_meshes(scene.meshes, theta, mesh_poses=found, weight_levels=levels,
                             position=settings.position, shape_factor=settings.shape_factor,
                             triangles=settings.triangles,
                             max_faces=settings.max_faces,
                             knobs=Knobs(bytes_per_face=bytes_per_face,
                                         memory_share=MEMORY_SHARE * memory_share))

    def refine_scene(theta: float) -> tuple[list[Mesh], list[dict]]:
        if poses.covered(scene, settings.poses) != "animation":
            return refine_with(theta, mesh_poses)
        meshes, reports, proven = _refine_animated(
            scene, theta, refine_with, mesh_poses or [[] for _ in scene.meshes],
            levels or [None] * len(scene.meshes))
        refine_scene.last_proof = (meshes, theta, proven)  # type: ignore[attr-defined]
        return meshes, reports
    refine_scene.last_proof = None  # type: ignore[attr-defined]  # (for tag_scene: see prepare)
    return refine_scene


def _last_proof(refine_scene: planning.RefineScene, meshes: Sequence[Mesh], theta: float
                ) -> list[dict | None] | None:
    """The proof ``refine_scene`` (:func:`scene_refiner`) made for exactly ``meshes`` at
    ``theta``, if it made one (``--poses animation``), for :func:`tag_scene`."""
    last = getattr(refine_scene, "last_proof", None)
    if last is None or last[1] != theta or len(last[0]) != len(meshes) \
            or not all(a is b for a, b in zip(last[0], meshes)):
        return None
    return last[2]


#: ``--poses animation`` refines this far above Θ (at most a quarter of 1 − Θ) in the
#: poses it measures, so that the proof between them closes within its halvings.
ANIMATION_MARGIN = 2.0 ** -14
#: Most refinements ``--poses animation`` makes, each with the poses its proof failed at.
MAX_PROOF_ROUNDS = 8


def _refine_animated(scene: Scene, theta: float, refine_with, mesh_poses: Sequence[Sequence[poses.Pose]],
                     levels: Sequence[int | None]) -> tuple[list[Mesh], list[dict], list]:
    """``scene``'s meshes refined until ``cos φ ≥ theta`` is proven at every time of its
    animations (:func:`proven_between`), through ``refine_with(Θ, poses)``; with their
    refine reports and the proof.

    Refined to Θ plus :data:`ANIMATION_MARGIN` at the keyframes, then again from the
    input with the poses at every sample time where the proof failed added, until it
    holds (at most :data:`MAX_PROOF_ROUNDS` times; one line if it never does)."""
    aim = theta + min(ANIMATION_MARGIN, (1.0 - theta) / 4)
    found, added, rounds = mesh_poses, {}, 0
    while rounds < MAX_PROOF_ROUNDS:
        rounds += 1
        meshes, reports = refine_with(aim, found)
        bounds = proven_between(scene.with_meshes(meshes), levels, _first_new(scene), theta)
        failing = [(number, times) for bound in bounds if bound
                   for number, times in bound["failing"].items()]
        if not failing and all(b is None or b["cos_phi"] >= theta for b in bounds):
            return meshes, reports, bounds
        if not failing:  # (a bound below Θ names the times it failed at)
            break
        for number, times in failing:
            added[number] = np.unique(np.concatenate([added.get(number, np.zeros(0)), times]))
        timed, joined = poses.scene_poses(scene, "animation", at=added), {}
        found = [joined.setdefault((id(own), id(more)), [*own, *more])  # (shared as before)
                 for own, more in zip(mesh_poses, timed)]
    from meshprep.motion import where_words  # (loaded by proven_between already)

    worst = min((b for b in bounds if b), key=lambda b: b["cos_phi"])
    raise MeshprepError(f"cos φ ≥ {theta:.6g} between keyframes is still not proven after "
                        f"{rounds} refinement(s) (only cos φ ≥ {worst['cos_phi']:.6f}, "
                        f"{where_words(worst)}); "
                        "use --poses keyframes")


def proven_between(scene: Scene, levels: Sequence[int | None], first_new: Sequence[int],
                   target: float | None = None) -> list[dict | None]:
    """Per mesh of ``scene``: :func:`meshprep.motion.between_bounds` (proving ``target``)
    over the data readers pose (:func:`_posings` but the float64 data where a file stores
    other values: as stored, as each reader dequantizes it), the lowest bound with every
    failing time."""
    from meshprep.motion import between_bounds  # (the bound is needed in this mode only)

    variants = [found[1:] or found for found in
                (_posings(mesh, level, new) for mesh, level, new in zip(scene.meshes, levels, first_new))]
    out: list[dict | None] = [None] * len(scene.meshes)
    for k in range(max((len(v) for v in variants), default=0)):
        found = between_bounds(scene.with_meshes([v[min(k, len(v) - 1)] for v in variants]),
                               target=target)
        for i, bound in enumerate(found):
            if bound is None:
                continue
            if out[i] is not None:
                failing = out[i]["failing"]
                for number, times in bound["failing"].items():
                    failing[number] = np.concatenate([failing.get(number, np.zeros(0)), times])
                samples = out[i]["samples"] + bound["samples"]
                bound = {**min(out[i], bound, key=lambda b: b["cos_phi"]), "failing": failing,
                         "samples": samples}
            out[i] = bound
    return out


def _first_new(scene: Scene) -> list[int]:
    """Per mesh: the index of its first vertex that refinement added (0: unknown, all)."""
    originals = (scene.document or {}).get("originals") if scene.format in ("gltf", "glb") else None
    return [m.vertex_count for m in originals] if originals else [0] * len(scene.meshes)


def plan_file(source: str | Path, settings: RefineSettings, degrees: Sequence[int],
              max_distance: float | str | None = None) -> dict:
    """:func:`meshprep.planning.plan` for the file ``source``, refined in memory (in the
    poses ``settings.poses`` names); with ``max_distance`` (a distance budget, as
    ``simplify`` takes it) each refinement also simplified in memory
    (:func:`meshprep.simplify.simplify_refined`): the coarsening side.

    ``settings`` gives the budget (``max_error``), domain, method and refine options.
    Returns the plan with ``file``, ``position``, ``faces_in``, ``vertices_in`` (and
    ``max_distance`` as a length).
    """
    scene = io.load(source, normals=settings.normals)
    mesh_poses = poses.scene_poses(scene, settings.poses)
    refine_scene = scene_refiner(scene, settings, mesh_poses)
    coarsen, extra = None, {}
    if max_distance is not None:
        from meshprep.simplify import (  # (it imports this module)
            ANIMATION_REFUSED,
            distance_budget,
            measuring,
            simplify_refined,
        )

        measuring()
        if settings.position != "flat":
            raise MeshprepError(f"{source}: simplifying needs flat positions, not "
                                f"{settings.position!r} (the distance bound assumes them)")
        if settings.poses == "animation":
            raise MeshprepError(f"{source}: {ANIMATION_REFUSED}")
        try:
            budget = distance_budget(max_distance, scene.meshes)
        except MeshprepError as error:
            raise about(source, error) from error
        extra["max_distance"] = budget

        def coarsen(theta: float, refined: list[Mesh]) -> tuple[list[Mesh], list[dict]]:
            return simplify_refined(scene, refined, theta, budget, None, mesh_poses)
    result = planning.plan(refine_scene, settings.max_error, degrees, settings.domain,
                           settings.method, coarsen)
    return {"file": str(source), "position": settings.position, **extra,
            "triangles": settings.triangles,
            "faces_in": sum(m.face_count for m in scene.meshes),
            "vertices_in": sum(m.vertex_count for m in scene.meshes), **result}


def refine_meshes(meshes: Sequence[Mesh], theta: float,
                  mesh_poses: Sequence[Sequence[poses.Pose]] | None = None,
                  weight_levels: Sequence[int | None] | None = None,
                  **options) -> tuple[list[Mesh], list[dict]]:
    """Refine every mesh; primitives of one glTF mesh are refined as one.

    Primitives of one glTF mesh (``info["source_mesh"]``) share the edges along which
    their materials meet, possibly as hard edges with other normals on each side. Refined
    apart, one side could split such an edge and the other not; refined as one mesh,
    both sides split alike and the seam stays closed. ``options`` go to
    :func:`meshprep.refine.refine`.

    Parameters
    ----------
    mesh_poses : per mesh, the poses Θ must also hold in (:func:`meshprep.poses.scene_poses`;
        primitives of one glTF mesh share theirs); None: mesh space only
    weight_levels : per mesh, the grid of its stored skin weights
        (:func:`meshprep.skin.weight_levels`): new vertices' weights are put on it (the
        first primitive's grid for all of a glTF mesh), and the poses measured with them

    ``meshes`` may also be trimesh meshes (:mod:`meshprep.interop`), which come back as
    trimesh meshes.

    Returns
    -------
    meshes : the refined meshes, one for each input, in order, untagged (a tag read with
        an input is about the input: :func:`tag_scene` measures and tags the output)
    reports : one refine report per refined unit (a mesh, or a glTF mesh's primitives
        together), with ``name`` and ``poses`` (how many poses besides mesh space Θ
        holds in)
    """
    if not all(isinstance(mesh, Mesh) for mesh in meshes):  # trimesh meshes: back as they came
        own, back = interop.as_meshes(list(meshes))
        refined, reports = refine_meshes(own, theta, mesh_poses, weight_levels, **options)
        return back(refined), reports
    units: dict[object, list[int]] = {}
    for index, mesh in enumerate(meshes):
        units.setdefault(mesh.info.get("source_mesh", ("alone", index)), []).append(index)
    refined: list[Mesh] = list(meshes)
    reports = []
    done: dict[bytes, tuple[Mesh, dict]] = {}  # units of equal data and poses: refined once
    for members in units.values():
        parts = [meshes[i] for i in members]
        joined, width = join(parts)
        name = ", ".join(m.name for m in parts)
        unit_poses = list(mesh_poses[members[0]]) if mesh_poses else []
        levels = weight_levels[members[0]] if weight_levels else None
        flat = np.concatenate([np.full(p.vertex_count, p.info.get("normals_source") == "flat")
                               for p in parts])
        key = _unit_key(parts, unit_poses, levels)
        if key in done:
            result, report = done[key]
            report = {**report, "seconds": 0.0}
        else:
            stored = _stored_info(parts)
            encoding = stored["write"].get("normals", quantize.FLOAT)
            hook = None
            try:
                hook = (_PoseHook(unit_poses, joined.vertex_count, levels, flat, stored)
                        if unit_poses and not flat.all() else None)  # flat: no pose changes cos φ
                if encoding.quantized:
                    hook = _StoredHook(stored["write"], joined.vertex_count, hook)
                work = replace(options.get("knobs") or Knobs(),  # (the work limit's poses)
                               pose_sets=len(unit_poses) if hook is not None else 0)
                result, report = refine(joined, theta, pose_normals=hook,
                                        **{**options, "knobs": work})
            except MeshprepError as error:
                found = error
                if isinstance(hook, _StoredHook) and hook.inner:
                    # (a pose can stretch the quantization steps past any refinement)
                    found = MeshprepError(f"{error} (measured on its normals as stored, "
                                          f"{encoding.bits}-bit {encoding.scheme}, in each of "
                                          f"its {len(unit_poses)} poses)")
                if len(meshes) == 1:
                    raise found from error.__cause__
                raise about(f"mesh {name!r}", found) from error  # which mesh of the scene
            done[key] = result, report
        pieces = split(result, parts, width) if len(parts) > 1 else [_as_part(result, parts[0])]
        for i, piece, part in zip(members, pieces, parts):
            refined[i] = skin.snap_new_weights(piece, part.vertex_count, levels)
            refined[i].tags = None  # the input's tag is not about the refined mesh
        reports.append({"name": name, **report, "poses": len(unit_poses)})
    return refined, reports


def _stored_info(parts: Sequence[Mesh]) -> dict:
    """What :func:`stored_normals` reads of a unit's meshes, joined (:func:`meshprep.mesh.join`):
    the output encoding (the first part's: a unit is one glTF mesh) and the input's stored
    normals where every part has them."""
    info = {"write": parts[0].info.get("write") or {}}
    loaded = [part.info.get("normals_decoded") for part in parts]
    if all(values is not None and len(values) == part.vertex_count
           for values, part in zip(loaded, parts)):
        info["normals_decoded"] = np.concatenate(loaded)
    return info


def _unit_key(parts: Sequence[Mesh], found: Sequence[poses.Pose], levels: int | None) -> bytes:
    """A digest of everything refining a unit reads: its meshes' arrays, flat shading,
    output encoding and face group names, its poses' matrices and weights, its weight grid
    (equal digests: the same refinement, e.g. meshes that share accessors)."""
    digest = hashlib.blake2b(repr(levels).encode())
    for part in parts:
        digest.update(repr((part.info.get("normals_source"), part.info.get("write"),
                            part.group_names, sorted(part.attributes))).encode())
        for values in (part.positions, part.faces, part.normals, part.face_groups,
                       *(part.attributes[k] for k in sorted(part.attributes))):
            digest.update(repr((values.dtype.str, values.shape)).encode())
            digest.update(np.ascontiguousarray(values).data)
    for pose in found:
        digest.update(bytes([pose.skinned]))
        for values in (pose.linear, pose.morph_weights):
            digest.update(repr(values.shape).encode())
            digest.update(np.ascontiguousarray(values, dtype=np.float64).data)
    return digest.digest()


def _as_part(result: Mesh, part: Mesh) -> Mesh:
    """The refinement ``result`` of a mesh equal to ``part``, as ``part``'s (its name,
    tags and information)."""
    if result.name == part.name and result.info.get("source_mesh") == part.info.get("source_mesh"):
        return result
    return replace(part, positions=result.positions, faces=result.faces, normals=result.normals,
                   attributes=result.attributes, face_groups=result.face_groups,
                   info={**part.info, "refine": result.info.get("refine")})


class _PoseHook:
    """The refiner's ``pose_normals`` for one mesh: its vertices' normals in each pose,
    evaluated on demand (:class:`meshprep.poses.PoseNormals`), new vertices' weights as
    they will be stored.

    The refiner only appends vertices and never changes one, so each call snaps the
    weights of the vertices added since the last call only. ``flat``: (first_new,) bool,
    the vertices of flat-shaded parts, whose normals no pose changes
    (:func:`meshprep.poses.posed_normals`).
    """

    def __init__(self, found: list[poses.Pose], first_new: int, levels: int | None,
                 flat: np.ndarray, stored: dict | None = None) -> None:
        self.found, self.first_new, self.levels, self.flat = found, first_new, levels, flat
        self.stored = stored or {}  # (:func:`_stored_info`: quantized normals posed as stored)
        self.inverses = poses._inverses(found)
        self.turns: dict[str, np.ndarray] = {}  # (poses.rigid_turns: kept from round to round)
        self.attributes: dict[str, np.ndarray] = {}  # as stored, vertices so far
        self.done = 0

    def __call__(self, mesh: Mesh) -> list[poses.PoseNormals]:
        done = self.done
        if mesh.vertex_count > done:
            tail = Mesh(positions=mesh.positions[done:], faces=np.empty((0, 3), np.int64),
                        normals=mesh.normals[done:],
                        attributes={k: v[done:] for k, v in mesh.attributes.items()})
            tail = skin.snap_new_weights(tail, max(self.first_new - done, 0), self.levels)
            self.attributes = {k: v if not done else np.concatenate([self.attributes[k], v])
                               for k, v in tail.attributes.items()}
            self.done = mesh.vertex_count
        fixed = np.zeros(mesh.vertex_count, dtype=bool)
        fixed[:len(self.flat)] = self.flat
        return [poses.PoseNormals(posing, self.found, fixed if fixed.any() else None,
                                  self.inverses, self.turns)  # the posings a tag measures (tag_scene)
                for posing in _posings(replace(mesh, attributes=self.attributes, info=self.stored),
                                       self.levels, self.first_new)]


class _StoredHook:
    """The refiner's ``pose_normals`` for a mesh written with quantized normals: the unit
    normals its reader sees (:func:`seen_normals`), as float64, float32 and float32
    scaled to unit length (the forms a tag checks, :func:`meshprep.export.achieved_theta`),
    then the sets of ``inner`` (poses), if any, as ``inner`` gives them (posed normals, which
    the refiner checks as the tag reads them). New vertices only are encoded each call
    (the refiner only appends vertices)."""

    def __init__(self, write: dict, first_new: int, inner: _PoseHook | None) -> None:
        self.write, self.first_new, self.inner = write, first_new, inner
        self.seen = np.empty((0, 0, 3))  # (readers, V, 3)

    def __call__(self, mesh: Mesh) -> list[NormalSets]:
        done = self.seen.shape[1]
        if mesh.vertex_count > done:
            current = replace(mesh, info={**mesh.info, "write": self.write})
            tail = np.stack(seen_normals(current, self.first_new, done))
            self.seen = tail if not done else np.concatenate([self.seen, tail], axis=1)
        single = as_float32(self.seen)
        seen = ArraySets(np.concatenate([self.seen, single, unit_length(single)]))
        return [seen, *(self.inner(mesh) if self.inner is not None else ())]


def tag_scene(scene: Scene, settings: RefineSettings, target_format: str,
              mesh_poses: Sequence[Sequence[poses.Pose]] | None = None,
              proven: Sequence[dict | None] | None = None) -> Scene:
    """``scene`` with every mesh tagged for writing as ``target_format``.

    glTF to glTF: one tag per glTF mesh (over its primitives); a new glTF gets one per
    mesh; other formats hold one mesh, so one tag covers the whole file. A tag's Θ holds
    in mesh space and in every pose of ``mesh_poses`` (per mesh), posed from the float64
    data and from the data as a file stores it (:func:`_as_stored`), all poses of a block
    at once (:func:`meshprep.poses.pose_minima`), and its ``poses`` says
    which. For ``animation``, also at every time between keyframes
    (:func:`proven_between`; ``proven``: that proof of ``settings.theta``, where the
    caller made it for these meshes).
    """
    gltf_out = target_format in ("gltf", "glb")
    sources = (scene.document or {}).get("sources") if scene.format in ("gltf", "glb") else None
    groups: dict[int, list[int]] = {}
    for index in range(len(scene.meshes)):
        key = (sources[index][0] if sources else index) if gltf_out else 0
        groups.setdefault(key, []).append(index)
    tagged: list[Mesh] = list(scene.meshes)
    # A reader of another format poses nothing (a PLY keeps joints and weights as plain
    # properties, no skeleton or animation): the tag says rest, what that reader draws.
    mode = poses.covered(scene, settings.poses) if gltf_out else "rest"
    levels = (skin.weight_levels(scene.document["gltf"], sources)
              if sources and scene.document else [None] * len(scene.meshes))
    first_new = _first_new(scene)
    between = [None] * len(scene.meshes)
    if mode == "animation":
        between = proven or proven_between(scene, levels, first_new, settings.theta)
    for members in groups.values():
        views, measured, alike, lowest = [], {}, {}, 1.0
        for i in members:
            found = list(mesh_poses[i]) if mesh_poses else []
            measured.update({id(p): p for p in found})
            # the tag is about the normals as stored, as each reader decodes them
            views += [replace(scene.meshes[i], normals=seen)
                      for seen in seen_normals(scene.meshes[i], first_new[i])]
            # and dequantized, for the float32 reader models
            views += [replace(scene.meshes[i], normals=stored,
                              info={**scene.meshes[i].info, export.SNORM_VIEW: True})
                      for stored in stored_normals(scene.meshes[i], first_new[i])]
            if found:  # meshes posed alike (a glTF mesh's primitives) evaluated together
                alike.setdefault(id(mesh_poses[i]), (found, []))[1].append(i)
        for found, indices in alike.values():
            posings = [posing for i in indices
                       for posing in _posings(scene.meshes[i], levels[i], first_new[i])]
            # measured in the stored and unit models: the float32 ones are READER_SPREAD lower at most
            lowest = min(lowest, float(poses.pose_minima(posings, found, as_read=True).min())
                         - export.READER_SPREAD)
        bounds = [between[i] for i in members if between[i] is not None]
        lowest = min([lowest, *(bound["cos_phi"] for bound in bounds)])
        # (one proof samples the scene's times for all its meshes)
        samples = {"samples": max((b["samples"] for b in bounds), default=0)} if mode == "animation" else {}
        tags = export.make_tags([*(scene.meshes[i] for i in members), *views], settings.theta,
                                settings.degrees, settings.max_error, settings.method,
                                settings.domain, poses={**poses.describe(list(measured.values()), mode),
                                                        **({} if gltf_out else {"animations": []}),
                                                        **samples},
                                lowest=lowest)
        sources = {normals_source(scene.meshes[i].info) for i in members}
        tags["normals_source"] = sources.pop() if len(sources) == 1 else "mixed"
        for i in members:
            tagged[i] = scene.meshes[i].copy()
            tagged[i].tags = tags
            encoding = (tagged[i].info.get("write") or {}).get("normals", quantize.FLOAT)
            if encoding.quantized:  # (its poses were measured as stored too: _posings)
                tagged[i].info[export.POSED_ENCODING] = encoding
            export.seal(tagged[i])  # measured on exactly this data: saved as it is
    return scene.with_meshes(tagged)


def _posings(mesh: Mesh, levels: int | None, first_new: int = 0) -> list[Mesh]:
    """The data a tag poses: ``mesh``, :func:`_as_stored` of it where that differs, and
    for normals written quantized, each reader model's dequantized normals
    (:func:`stored_normals`) as stored."""
    stored = _as_stored(mesh, levels)
    return [mesh, *([] if stored is mesh else [stored]),
            *(_as_stored(replace(mesh, normals=decoded), levels)
              for decoded in stored_normals(mesh, first_new))]


def _as_stored(mesh: Mesh, levels: int | None) -> Mesh:
    """``mesh`` with the float data that posing reads (normals, morph target normals, and
    weights not on an integer grid) rounded to float32, as a file stores it: a reader poses
    those, and posed normals can differ from float64 ones by more than their rounding."""
    posing = {k: as_float32(v) for k, v in mesh.attributes.items()
              if k.endswith(":NORMAL") or (levels is None and k.startswith("WEIGHTS_"))}
    normals = as_float32(mesh.normals)
    if np.array_equal(normals, mesh.normals) and all(
            np.array_equal(v, mesh.attributes[k]) for k, v in posing.items()):
        return mesh  # float32 values already: stored as it is
    return replace(mesh, normals=normals, attributes={**mesh.attributes, **posing})


def shader_path(target: Path, language: str) -> Path:
    """Where the snippet for ``target`` goes: ``OUT.glsl`` (``.hlsl``, ``.wgsl``)."""
    return target.with_name(f"{target.name}.{language}")


def output_files(target: Path, settings: RefineSettings) -> list[Path]:
    """Every file a job writing ``target`` writes (refine, simplify, a batch's file): the
    mesh files (:func:`meshprep.io.output_paths`) and the shader snippet."""
    snippet = [shader_path(target, settings.shader)] if settings.shader else []
    return io.output_paths(target) + snippet


def combined(reports: list[dict]) -> dict:
    """The :func:`~meshprep.refine.refine` reports of a scene's meshes taken together."""
    total = {key: sum(r[key] for r in reports)
             for key in ("faces_in", "faces_out", "vertices_in", "vertices_out", "seconds")}
    total["rounds"] = max(r["rounds"] for r in reports)
    for key in ("min_cos_phi_in", "min_cos_phi_out"):
        values = [r[key] for r in reports if r[key] is not None]
        total[key] = min(values) if values else None
    return total
