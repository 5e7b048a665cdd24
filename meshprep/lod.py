"""Levels of detail: one simplified level per distance budget, each meeting Θ with its own
tag, written as one glTF with ``MSFT_lod`` nodes or as separate files, all or none.

Each level is :func:`meshprep.simplify.simplify_file` of the input within its budget (from
the input, not from the level before, so each level's distance is to the input), the input
loaded and refined once for all (:func:`meshprep.simplify.simplify_levels`). A glTF
output holds them all (:mod:`meshprep.io.gltf_lod`): level 0 as the scene's own meshes and
nodes, level ``k`` as meshes ``NAME LODk`` on nodes listed in the level-0 node's
``MSFT_lod`` ids, with screen-coverage hints (:func:`screen_coverage`). The merged file is
read back and every level's tag checked (:func:`meshprep.check.check_scene`) before
anything is written.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from meshprep import io
from meshprep.analysis import check_theta
from meshprep.errors import MeshprepError
from meshprep.pipeline import RefineSettings, output_files, shader_path
from meshprep.simplify import distance_budget, simplify_levels

#: The screen the coverage hints assume: this many pixels high, a level's distance budget
#: allowed to show as at most :data:`PIXEL_ERROR` pixels.
SCREEN_PIXELS = 1080
PIXEL_ERROR = 1.0


def lod_path(target: str | Path, level: int) -> Path:
    """Where level ``level`` of a chain for ``target`` goes as a file of its own:
    ``OUT.lod{level}.ext``."""
    target = Path(target)
    return target.with_name(f"{target.stem}.lod{level}{target.suffix}")


def one_file(target: str | Path, separate: bool = False) -> bool:
    """Whether a chain for ``target`` is written as one ``MSFT_lod`` glTF (a ``.gltf`` or
    ``.glb`` without ``separate``) rather than as :func:`lod_path` files."""
    return not separate and Path(target).suffix.lower() in (".gltf", ".glb")


def screen_coverage(diagonal: float, budgets: Sequence[float]) -> list[float]:
    """The ``MSFT_screencoverage`` hints of a mesh whose bounding-box diagonal is
    ``diagonal``, for levels within ``budgets`` (lengths, increasing).

    Coverage is the object's diagonal on screen as a share of the screen's height. Seen
    at coverage ``c``, an error ``E`` spans ``c · E / diagonal`` of the screen, i.e.
    ``c · E / diagonal · SCREEN_PIXELS`` pixels; level ``k + 1`` takes over once that is at
    most :data:`PIXEL_ERROR` pixels: ``coverage[k] = min(1, PIXEL_ERROR · diagonal /
    (SCREEN_PIXELS · E[k+1]))``. The last hint is 0: the coarsest level is drawn however
    small the object gets (dropping it is a culling decision, not a level's).
    """
    hints = [min(1.0, PIXEL_ERROR * diagonal / (SCREEN_PIXELS * e)) for e in budgets[1:]]
    return hints + [0.0]


def simplify_chain(source: str | Path, target: str | Path, settings: RefineSettings,
                   budgets: Sequence[float | str], target_faces: int | None = None,
                   ratio: float | None = None, force: bool = False,
                   separate: bool = False, thetas: Sequence[float] | None = None) -> dict:
    """A level of detail per distance budget (:func:`meshprep.simplify.simplify_file` of
    ``source`` within each of ``budgets``, the input loaded once and refined once per Θ:
    :func:`simplify_levels`), written all or none: one ``MSFT_lod`` glTF at ``target``
    where :func:`one_file` (the budgets must then increase), else :func:`lod_path` files.
    ``thetas``: one Θ per level instead of ``settings.theta`` (a coarser level may need a
    looser Θ to get coarser), each level tagged with its own.

    Returns ``{"output", "layout" ("MSFT_lod" or "files"), "outputs" (SHA-256 by path),
    "levels": [the simplify report of each level, with its ``level``]}``; with
    ``MSFT_lod`` also ``coverage`` (per level-0 glTF mesh index, its hints).
    """
    source, target = Path(source), Path(target)
    if not budgets:
        raise MeshprepError("a level-of-detail chain needs at least one distance budget")
    if thetas is not None:
        if len(thetas) != len(budgets):
            raise MeshprepError(f"{len(thetas)} Θ for {len(budgets)} levels: give one Θ per "
                                "distance budget")
        thetas = [check_theta(theta) for theta in thetas]
    single = one_file(target, separate)
    finals = [target] if single else [lod_path(target, k) for k in range(len(budgets))]
    for path in finals:  # before any work
        io.check_targets(output_files(path, settings), force=force)
    document = _document(source) if single else None
    if document is not None:
        from meshprep.io.gltf_lod import level_meshes

        if level_meshes(document):
            raise MeshprepError(f"{source}: it has MSFT_lod levels already: make a chain from "
                                "a file without")
    if single:  # budgets of one kind (all lengths or all shares) compare before any work
        _check_order(target, budgets, _comparable(budgets))
    # an MSFT_lod level is a GLB in memory, never written as such
    paths = [lod_path(target, k).with_suffix(".glb") for k in range(len(budgets))] \
        if single else finals
    reports = simplify_levels(source, list(zip(paths, budgets, thetas or [None] * len(budgets))),
                              settings, target_faces, ratio, force=force or single,
                              unwritten=True)
    lengths = [report["max_distance"] for report in reports]
    if single and len(lengths) > 1 and max(lengths) == 0:  # shares of a diagonal of 0
        raise MeshprepError(f"{source}: its bounding box has no size, so every distance budget "
                            "is 0: an MSFT_lod chain needs budgets that increase")
    if single:
        _check_order(target, budgets, lengths)
    files = {}
    for level, report in enumerate(reports):
        report["level"] = level
        if single:  # its place is in the one output
            report["output"] = str(target)
            del report["outputs"]
        files[level] = report.pop("files")
    result = {"output": str(target), "layout": "MSFT_lod" if single else "files",
              "levels": reports}
    if single:
        written, result["coverage"] = _merged(target, settings, reports, files, lengths)
    else:
        written = {path: data for level in files.values() for path, data in level.items()}
    digests = io.write_atomic_group(written, force=force)
    result["outputs"] = {str(path): digest for path, digest in digests.items()}
    return result


def _comparable(budgets: Sequence[float | str]) -> list[float] | None:
    """The budgets as numbers that order them without the input (all lengths, or all
    shares of the diagonal), else None (mixed, or one the simplify run will refuse)."""
    shares = {isinstance(b, str) and b.strip().endswith("%") for b in budgets}
    try:
        return [distance_budget(str(b).strip().removesuffix("%"), ()) for b in budgets] \
            if len(shares) == 1 else None
    except MeshprepError:
        return None


def _check_order(target: Path, budgets: Sequence[float | str], lengths: list[float] | None
                 ) -> None:
    """A one-line error unless ``lengths`` (of ``budgets``; None: not known yet) increase."""
    if lengths is not None and any(b >= a for a, b in zip(lengths[1:], lengths)):
        raise MeshprepError(f"{target}: the MSFT_lod levels go from fine to coarse: their "
                            f"distance budgets must increase, not {', '.join(map(str, budgets))}")


def _document(source: Path) -> dict | None:
    """The JSON of the glTF ``source`` (its JSON alone is read); None for another format or
    a file that does not read (the load's to report)."""
    suffix = source.suffix.lower()
    if suffix not in (".gltf", ".glb") or not source.is_file():
        return None
    from meshprep.io.gltf_lod import unpack_glb

    try:
        data = source.read_bytes()
        document = unpack_glb(data)[0] if suffix == ".glb" else json.loads(data)
    except (MeshprepError, ValueError, RecursionError):  # (JSON nested too deep)
        return None
    return document if isinstance(document, dict) else None


def _merged(target: Path, settings: RefineSettings, reports: list[dict],
            files: dict[int, dict[Path, bytes]], lengths: list[float]
            ) -> tuple[dict[Path, bytes], dict[str, list[float]]]:
    """The files of the ``MSFT_lod`` glTF of the levels (each level's GLB in ``files``),
    read back and every level's tag checked, and the coverage hints per level-0 mesh."""
    from meshprep.check import check_scene, format_entry
    from meshprep.io import gltf, gltf_lod  # (pygltflib: only where a glTF is written)

    levels = [gltf_lod.unpack_glb(files[k][lod_path(target, k).with_suffix(".glb")])
              for k in range(len(reports))]
    document, blob = gltf_lod.add_levels(levels[0], levels[1:])
    label = target.with_suffix(".glb")
    scene = io.accept(label, gltf.read(label, gltf.serialized(document, blob, label)))
    false = [line for entry in check_scene(scene) if entry["status"] != "true"
             for line in format_entry(str(target), entry)]
    if false:  # each level was tagged on its data, copied byte for byte: a bug, never shipped
        raise MeshprepError(f"the merged levels of detail would carry a false tag: {false[0]}")
    coverage = {}
    for mesh in scene.meshes:
        index = mesh.info["source_mesh"]
        if index < len(levels[0][0].get("meshes", [])):
            low, high = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
            if index in coverage:
                low, high = np.minimum(low, coverage[index][0]), np.maximum(high, coverage[index][1])
            coverage[index] = (low, high)
    hints = {index: screen_coverage(float(np.linalg.norm(high - low)), lengths)
             for index, (low, high) in coverage.items()}
    gltf_lod.set_coverage(document, hints)
    written = gltf.serialized(document, blob, target)
    written = dict(written) if isinstance(written, dict) else {target: written}
    if settings.shader:  # the snippet of the loosest level serves every level
        loosest = min(range(len(reports)), key=lambda k: reports[k]["theta_achieved"])
        written[shader_path(target, settings.shader)] = files[loosest][
            shader_path(lod_path(target, loosest).with_suffix(".glb"), settings.shader)]
    return written, {str(k): v for k, v in hints.items()}

