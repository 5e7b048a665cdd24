"""Θ from an error budget: what each polynomial degree needs, and what a scene pays for it.

A shader's polynomial degree and an error budget fix the loosest Θ that meets the budget
(:func:`meshprep.approx.loosest_theta`); refining a scene to that Θ costs triangles. This
module lists, per degree, that Θ and the cost measured by refining in memory
(:func:`plan`), and picks the degree with the fewest added triangles
(:func:`choose`). The refining itself is the caller's: a function of Θ that returns the
refined meshes and their refine reports (:func:`meshprep.pipeline.refine_meshes` bound
to a scene and its options). With a coarsening function too (:func:`meshprep.simplify.simplify_refined`
bound to the scene and a distance budget), each degree's row also gives the fewest faces that
meet its Θ within the budget: its refinement simplified in memory (a dry-run simplify per Θ).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence

from meshprep import approx
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh

#: The degrees ``--theta auto`` chooses from when the user names none (as ``plan``).
DEFAULT_DEGREES = (0, 1, 2, 3, 4)

#: Refines the scene to Θ: (refined meshes, one refine report per refined unit).
RefineScene = Callable[[float], tuple[list[Mesh], list[dict]]]
#: Simplifies the scene refined to Θ (Θ, refined meshes): (meshes, one simplify report each).
CoarsenScene = Callable[[float, list[Mesh]], tuple[list[Mesh], list[dict]]]


def parse_degrees(text: str) -> tuple[int, ...]:
    """Degrees from ``"2"``, ``"1,2"``, ``"0-4"`` or ``"0-1,3"``, sorted, each once."""
    degrees: set[int] = set()
    try:
        for part in text.split(","):
            low, dash, high = part.partition("-")
            ends = (int(low), int(high)) if dash else (int(low), int(low))
            if not 0 <= ends[0] <= ends[1] <= approx.MAX_DEGREE:  # before a range is built
                raise MeshprepError(f"degrees {text!r}: degrees go from 0 to {approx.MAX_DEGREE}")
            degrees.update(range(ends[0], ends[1] + 1))
    except ValueError:
        raise MeshprepError(f"degrees {text!r}: use degrees like 2, 1,2 or 0-4") from None
    if not degrees:
        raise MeshprepError(f"degrees {text!r}: degrees go from 0 to {approx.MAX_DEGREE}")
    return tuple(sorted(degrees))


def degree_plan(max_error: float, degree: int, domain: str = "triangle",
                method: str = "minimax") -> dict:
    """The loosest Θ for ``degree`` within ``max_error``, and that fit's bounds.

    Returns
    -------
    dict with ``degree``, ``theta`` (None where float32 rounding alone exceeds the
    budget) and, where ``theta`` is a number, ``max_angle_deg``, ``d_min``,
    ``max_rel_error``, ``max_rel_error_f32``
    """
    theta = approx.loosest_theta(max_error, degree, domain, method)
    row: dict = {"degree": degree, "theta": theta}
    if theta is not None:
        result = approx.fit(theta, degree, method, domain)
        row.update(max_angle_deg=math.degrees(math.acos(theta)), d_min=result.d_min,
                   max_rel_error=result.max_rel_error,
                   max_rel_error_f32=result.max_rel_error_f32)
    return row


def plan(refine_scene: RefineScene, max_error: float, degrees: Sequence[int],
         domain: str = "triangle", method: str = "minimax",
         coarsen_scene: CoarsenScene | None = None) -> dict:
    """Per degree, the loosest Θ within ``max_error`` and what refining to it costs; with
    ``coarsen_scene``, also the fewest faces meeting that Θ its simplification reaches.

    Returns
    -------
    dict with ``max_error``, ``domain``, ``method``, ``cheapest`` (the degree with the
    fewest added faces, the lower degree on ties; None when no degree could be refined)
    and ``degrees``: one :func:`degree_plan` row per degree, plus ``faces_out``,
    ``vertices_out``, ``added_faces_pct``, ``seconds`` where the refinement succeeded,
    ``error`` (one line) where it did not, and ``cheapest``. With ``coarsen_scene``,
    ``cheapest_simplified`` (the degree whose simplification has the fewest faces) and per
    refined degree ``simplified_faces``, ``simplified_vertices``, ``binds`` (what stopped
    each mesh: ``theta``, ``distance``, ``faces`` or ``topology``), ``hausdorff``
    (measured, largest over the meshes), ``simplify_seconds``, or ``simplify_error``
    """
    rows = []
    for row, result in _refinements(refine_scene, max_error, degrees, domain, method):
        if coarsen_scene is not None and result is not None:
            _coarsen(row, coarsen_scene, result[0])
        rows.append(row)
    best = _cheapest(rows)
    for row in rows:
        row["cheapest"] = row is best
    result = {"max_error": max_error, "domain": domain, "method": method,
              "cheapest": None if best is None else best["degree"], "degrees": rows}
    if coarsen_scene is not None:
        simplified = [row for row in rows if "simplified_faces" in row]
        result["cheapest_simplified"] = min(
            simplified, key=lambda row: (row["simplified_faces"], row["degree"]))["degree"] \
            if simplified else None
    return result


def _coarsen(row: dict, coarsen_scene: CoarsenScene, refined: list[Mesh]) -> None:
    """Add to ``row`` what simplifying ``refined`` at its Θ reaches (or why it failed)."""
    started = time.perf_counter()
    try:
        meshes, reports = coarsen_scene(row["theta"], refined)
    except MeshprepError as error:
        row["simplify_error"] = str(error)
        return
    row.update(simplified_faces=sum(m.face_count for m in meshes),
               simplified_vertices=sum(m.vertex_count for m in meshes),
               binds=[r["binds"] for r in reports],
               hausdorff=max((r["hausdorff"] for r in reports), default=0.0),
               simplify_seconds=time.perf_counter() - started)


def choose(refine_scene: RefineScene, max_error: float, degrees: Sequence[int],
           domain: str = "triangle", method: str = "minimax"
           ) -> tuple[dict, list[Mesh], list[dict]]:
    """Refine to the Θ of the allowed degree that adds the fewest faces.

    Returns
    -------
    choice : the chosen :func:`plan` row (``degree``, ``theta``, ``faces_out``, ...)
    meshes, reports : its refinement

    Raises
    ------
    MeshprepError
        when no allowed degree can be refined, with each degree's reason
    """
    best: tuple[dict, list[Mesh], list[dict]] | None = None
    rows = []
    for row, result in _refinements(refine_scene, max_error, degrees, domain, method):
        rows.append(row)
        if result is not None and (best is None or _cost(row) < _cost(best[0])):
            best = (row, *result)
    if best is None:
        reasons = "; ".join(f"degree {row['degree']}: {row['error']}" for row in rows)
        raise MeshprepError(f"no allowed degree meets the error budget {max_error!r}: {reasons}")
    return best


def _refinements(refine_scene: RefineScene, max_error: float, degrees: Sequence[int],
                 domain: str, method: str
                 ) -> Iterator[tuple[dict, tuple[list[Mesh], list[dict]] | None]]:
    """Each degree's row and refinement (None where it failed), degree by degree."""
    for degree in degrees:
        row = degree_plan(max_error, degree, domain, method)
        if row["theta"] is None:
            row["error"] = "unreachable: float32 rounding alone exceeds the budget"
            yield row, None
            continue
        started = time.perf_counter()
        try:
            meshes, reports = refine_scene(row["theta"])
        except MeshprepError as error:
            row["error"] = str(error)
            yield row, None
            continue
        faces_in = sum(r["faces_in"] for r in reports)
        faces_out = sum(r["faces_out"] for r in reports)
        row.update(faces_out=faces_out, vertices_out=sum(r["vertices_out"] for r in reports),
                   added_faces_pct=100.0 * (faces_out - faces_in) / max(faces_in, 1),
                   seconds=time.perf_counter() - started)
        yield row, (meshes, reports)


def _cost(row: dict) -> tuple[int, int]:
    """Fewest faces first, then the lower (cheaper to evaluate) degree."""
    return row["faces_out"], row["degree"]


def _cheapest(rows: list[dict]) -> dict | None:
    measured = [row for row in rows if "faces_out" in row]
    return min(measured, key=_cost) if measured else None
