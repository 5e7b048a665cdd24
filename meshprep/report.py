"""A self-contained HTML report: the mesh in 3D coloured by cos φ, beside the numbers.

The page works offline from a ``file://`` URL: three.js (vendored at build time into
``meshprep/data/vendor/``, see ``js/README.md``) and the page's own script are inlined,
and the meshes travel as base64 of little-endian typed arrays (``Float32Array``
positions, normals and cos φ, ``Uint32Array`` indices, ``Uint8Array`` levels), not as
JSON number lists, so a million faces parse in well under a second.

Past :data:`PREVIEW_FACES` faces the 3D view shows a preview, every k-th face of each
mesh, and says so; every count, table and histogram is still over all faces.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from meshprep import api, export, io, planning, poses
from meshprep.analysis import check_theta, face_cos_phi, summarize, theta_key
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene, position_ids

#: Most faces the 3D view draws (all meshes and both views together); past it, a preview.
PREVIEW_FACES = 1_000_000
#: Θ the report counts failing triangles for when none is asked: the paper's 1/2 … 31/32.
DEFAULT_THETAS: tuple[float, ...] = (0.5, 0.75, 0.875, 0.9375, 0.96875)
#: The cos φ colour scale (viridis, sRGB 8-bit stops at equal steps from its low end to 1).
COLORMAP: tuple[tuple[int, int, int], ...] = (
    (68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37),
)
#: Colour of the triangles that fail the selected Θ (far from every colour of the scale).
HIGHLIGHT = (255, 0, 255)
HISTOGRAM_BINS = 40


def write_report(source: str | os.PathLike, target: str | os.PathLike,
                 thetas: Sequence[float] = (), refine_theta: float | None = None,
                 max_error: float = export.VISUAL_THRESHOLD, preview_faces: int = PREVIEW_FACES,
                 force: bool = False, triangles: str = "fewest",
                 max_distance: float | str | None = None) -> dict:
    """Load ``source``, build its report and write it to ``target`` (atomically). With
    ``max_distance``, ``source`` is simplified to ``refine_theta`` within it
    (:func:`simplify_scene`) and the report shows it after the input.

    Returns
    -------
    dict with ``faces`` (all meshes), ``faces_shown`` (what the 3D view draws, both
    views), ``bytes`` (of the HTML), ``refine`` (the combined refine report or None) and
    ``simplify`` (the simplify report or None)
    """
    target = os.fspath(target)
    if not target.lower().endswith((".html", ".htm")):
        raise MeshprepError(f"{target}: the report is HTML; name it OUT.html")
    if os.path.exists(target) and not force:
        raise MeshprepError(f"{target}: already exists (use --force to overwrite)")
    if max_distance is not None and refine_theta is None:
        raise MeshprepError("--simplify needs --refine Θ: the Θ the simplified mesh keeps")
    scene = io.load(source)
    simplified = None
    if max_distance is not None:
        simplified = simplify_scene(Path(source), Path(target), refine_theta, max_distance,
                                    max_error, triangles)
    page, facts = build_report(scene, thetas, refine_theta, max_error, preview_faces,
                               title=os.path.basename(os.fspath(source)), triangles=triangles,
                               simplified=simplified)
    payload = page.encode()
    io.write_atomic(Path(target), payload)
    return {**facts, "bytes": len(payload)}


def simplify_scene(source: Path, target: Path, theta: float, max_distance: float | str,
                   max_error: float = export.VISUAL_THRESHOLD, triangles: str = "fewest"
                   ) -> tuple[Scene, dict]:
    """``source`` as ``meshprep simplify --theta THETA --max-distance E`` writes it (a GLB
    in memory, read back as a reader sees it: tagged), and the simplify report. Nothing is
    written; ``target`` (the report) only names the file's place."""
    from meshprep.io import gltf
    from meshprep.simplify import simplify_file

    settings = api.RefineSettings(theta=theta, max_error=max_error, triangles=triangles)
    place = Path(f"{target}.glb")
    report = simplify_file(source, place, settings, max_distance, force=True, unwritten=True)
    data = report.pop("files")[place]
    return io.accept(source, gltf.read(place, data)), report


def build_report(scene: Scene, thetas: Sequence[float] = (), refine_theta: float | None = None,
                 max_error: float = export.VISUAL_THRESHOLD, preview_faces: int = PREVIEW_FACES,
                 title: str = "", triangles: str = "fewest",
                 simplified: tuple[Scene, dict] | None = None) -> tuple[str, dict]:
    """The report page of ``scene`` as one HTML string, and facts about it.

    Parameters
    ----------
    thetas : the Θ to count and highlight failing triangles for (default
        :data:`DEFAULT_THETAS`), sorted; ``refine_theta`` is added to them
    refine_theta : also refine to this Θ, tag as ``meshprep refine`` would, and add the
        refined view, the refine report and the ``plan`` trade table
    max_error : the error budget of the tags and of the trade table
    preview_faces : most faces the 3D view draws before it shows every k-th face
    triangles : how the refinements split (:data:`meshprep.refine.TRIANGLE_MODES`)
    simplified : instead of the refinement, ``scene`` simplified and its simplify report
        (:func:`simplify_scene`): the after view (changed triangles outlined) and the
        before/after table (:func:`simplify_table`) in place of the refine sections
    """
    extra = () if refine_theta is None else (refine_theta,)
    thetas = sorted({check_theta(t) for t in (*(thetas or DEFAULT_THETAS), *extra)})
    meshes = scene.meshes
    refined = refine_report = refined_tags = None
    if simplified is not None:
        refined, refined_tags = simplified[0].meshes, [m.tags for m in simplified[0].meshes]
    elif refine_theta is not None:
        settings = api.RefineSettings(theta=refine_theta, max_error=max_error, triangles=triangles)
        tag_format = scene.format if scene.format in api.TARGET_FORMATS else "ply"  # one tag a file
        refined_scene, refine_report = api.prepare(scene, settings, tag_format)
        refined = refined_scene.meshes
        refined_tags = [m.tags for m in refined]
    total = sum(m.face_count for m in meshes) + sum(m.face_count for m in refined or ())
    stride = max(1, math.ceil(total / preview_faces))
    views = {"input": [view_payload(m, thetas, stride) for m in meshes]}
    if simplified is not None:
        views["refined"] = [view_payload(r, thetas, stride, fresh=changed_faces(m, r))
                            for r, m in zip(refined, meshes)]
    elif refined is not None:
        views["refined"] = [view_payload(r, thetas, stride, original=m)
                            for r, m in zip(refined, meshes)]
    input_cos = np.concatenate([face_cos_phi(m.normals, m.faces)[0] for m in meshes]
                               or [np.empty(0)])
    # the scale starts at a round value below every cos φ and Θ, and below 1 (Θ = 1 alone)
    scale_low = max(-1.0, min(math.floor(min(input_cos.min(initial=1.0), thetas[0]) * 20) / 20,
                              0.95))
    data = {
        "thetas": thetas,
        "thetaKeys": [theta_key(t) for t in thetas],
        "scale": {"low": scale_low, "stops": COLORMAP},
        "highlight": HIGHLIGHT,
        "stride": stride,
        "views": views,
        "refineTheta": refine_theta,
        "afterLabel": (f"refined to Θ = {refine_theta!r}" if simplified is None else
                       f"simplified (Θ = {refine_theta!r}, within "
                       f"{simplified[1]['max_distance']:.4g})"),
        "newLabel": "new" if simplified is None else "changed",
    }
    summary = summarize(meshes, thetas)
    sections = [
        _preview_note(stride, total),
        _warnings_html(poses.scene_summary(scene)[2]),
        "<h2>cos φ</h2>",
        histogram_svg(input_cos, thetas, scale_low),
        "<h2>Failing triangles</h2>",
        failing_table(summary, meshes, thetas),
        "<h2>Tags read back</h2>",
        _tags_html(meshes, [m.tags for m in meshes]),
    ]
    if simplified is not None:
        sections += [
            f"<h2>Simplified: Θ = {refine_theta!r} within {simplified[1]['max_distance']:.4g}</h2>",
            simplify_table(simplified[1], meshes, refined),
            "<h3>Its tags</h3>",
            _tags_html(refined, refined_tags),
        ]
    elif refine_theta is not None:
        sections += [
            f"<h2>Refined to Θ = {refine_theta!r}</h2>",
            refine_table(refine_report),
            "<h3>Its tags</h3>",
            _tags_html(meshes, refined_tags),
            f"<h2>Plan: the loosest Θ per degree within {max_error:.3g} (float32 bound)</h2>",
            plan_table(plan_rows(meshes, max_error, triangles=triangles)),
        ]
    page = _page(title or "meshprep report", data, "\n".join(s for s in sections if s))
    facts = {
        "faces": sum(m.face_count for m in meshes),
        "faces_shown": sum(v["faces"] for vs in views.values() for v in vs),
        "refine": refine_report,
        "simplify": None if simplified is None else simplified[1],
    }
    return page, facts


def view_payload(mesh: Mesh, thetas: Sequence[float], stride: int = 1,
                 original: Mesh | None = None, fresh: np.ndarray | None = None) -> dict:
    """What the page draws of one mesh: base64 typed arrays and per-Θ failing counts.

    Parameters
    ----------
    thetas : ascending Θ
    stride : draw every ``stride``-th face (1: all)
    original : the mesh ``mesh`` was refined from; its faces mark which faces are new
    fresh : or which faces are new, given ((F,) bool)

    Returns
    -------
    dict with ``name``, ``faces`` (drawn), ``facesTotal``, ``failing`` (count per Θ over
    all faces), and base64 arrays ``positions`` and ``normals`` ((V', 3) float32),
    ``indices`` ((F', 3) uint32), ``cos`` ((F',) float32), ``levels`` ((F',) uint8: how
    many Θ the face meets, so it fails Θ[i] exactly when ``levels <= i``) and, with
    ``original``, ``isNew`` ((F',) uint8, 1 for faces not in ``original``)
    """
    cos_phi = face_cos_phi(mesh.normals, mesh.faces)[0]
    levels = np.searchsorted(np.asarray(thetas), cos_phi, side="right").astype(np.uint8)
    failing = [int(np.count_nonzero(cos_phi < t)) for t in thetas]
    shown = np.arange(0, mesh.face_count, stride)
    used, indices = np.unique(mesh.faces[shown], return_inverse=True)
    payload = {
        "name": mesh.name,
        "faces": int(len(shown)),
        "facesTotal": mesh.face_count,
        "failing": failing,
        "positions": _b64(mesh.positions[used], np.float32),
        "normals": _b64(mesh.normals[used], np.float32),
        "indices": _b64(indices.reshape(-1, 3), np.uint32),
        "cos": _b64(cos_phi[shown], np.float32),
        "levels": _b64(levels[shown], np.uint8),
    }
    if original is not None:
        fresh = new_faces(original.faces, mesh.faces)
    if fresh is not None:
        payload["isNew"] = _b64(fresh[shown], np.uint8)
        payload["newTotal"] = int(np.count_nonzero(fresh))
    return payload


def new_faces(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Which faces of a refined mesh are not faces of the mesh it was refined from.

    :func:`meshprep.refine.refine` keeps the input's vertices first, so an untouched face
    keeps its vertex indices (compared as sorted triples: its winding may start anywhere).

    Returns
    -------
    (F_after,) bool
    """
    rows = np.sort(np.concatenate([before, after]).astype(np.int64), axis=1)
    _, inverse = np.unique(rows, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return ~np.isin(inverse[len(before):], inverse[:len(before)])


def changed_faces(before: Mesh, after: Mesh) -> np.ndarray:
    """Which faces of ``after`` (a simplification of ``before``, vertices renumbered) are
    not faces of ``before``: compared by their corners' positions in float32 (as a glTF
    stores them; a kept vertex keeps its position exactly).

    Returns
    -------
    (F_after,) bool
    """
    ids = position_ids(np.concatenate([before.positions, after.positions]).astype(np.float32))
    return new_faces(ids[before.faces], ids[len(before.positions):][after.faces])


def face_areas(mesh: Mesh) -> np.ndarray:
    """(F,) float64: each face's area."""
    corners = mesh.positions[mesh.faces]
    return 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0],
                                         corners[:, 2] - corners[:, 0]), axis=1)


def _b64(values: np.ndarray, dtype: type) -> str:
    return base64.b64encode(np.ascontiguousarray(values, dtype=np.dtype(dtype).newbyteorder("<"))
                            .tobytes()).decode("ascii")


def plan_rows(meshes: Sequence[Mesh], max_error: float,
              degrees: Sequence[int] = planning.DEFAULT_DEGREES,
              triangles: str = "fewest") -> list[dict]:
    """``meshprep plan``'s trade table for these meshes (:func:`meshprep.planning.plan`):
    per degree, Θ, bound and faces.

    Returns
    -------
    list of dicts with ``degree``, ``theta`` (the loosest Θ within ``max_error``, None if
    unreachable), ``max_rel_error_f32``, ``faces`` (after refining every mesh to that Θ,
    None when refinement stops at a limit) and ``note`` (why, or "")
    """
    def refine_scene(theta: float) -> tuple[list[Mesh], list[dict]]:
        refined, report = api.refine(Scene(list(meshes)), theta, triangles=triangles)
        return refined.meshes, report["meshes"]

    result = planning.plan(refine_scene, max_error, degrees)
    return [{"degree": row["degree"], "theta": row["theta"],
             "max_rel_error_f32": row.get("max_rel_error_f32"), "faces": row.get("faces_out"),
             "note": row.get("error", "")} for row in result["degrees"]]


# ----------------------------------------------------------------------------- HTML parts


def histogram_svg(cos_phi: np.ndarray, thetas: Sequence[float], low: float,
                  bins: int = HISTOGRAM_BINS, width: int = 420, height: int = 180) -> str:
    """An inline SVG histogram of cos φ over ``[low, 1]`` (log counts), Θ drawn as lines."""
    counts, edges = np.histogram(np.clip(cos_phi, low, 1.0), bins=bins, range=(low, 1.0))
    pad, plot_w, plot_h = 34, width - 44, height - 40
    top = math.log10(max(int(counts.max(initial=0)), 1) + 1)

    def x(value: float) -> float:
        return pad + plot_w * (value - low) / (1.0 - low)

    parts = [f'<svg class="histogram" width="{width}" height="{height}" role="img" '
             f'aria-label="histogram of cos φ">']
    for count, left, right in zip(counts, edges, edges[1:]):
        bar = plot_h * math.log10(count + 1) / top if count else 0.0
        colour = "#{:02x}{:02x}{:02x}".format(*_colour((left + right) / 2, low))
        parts.append(f'<rect x="{x(left):.1f}" y="{10 + plot_h - bar:.1f}" '
                     f'width="{max(x(right) - x(left) - 1, 1):.1f}" height="{bar:.1f}" '
                     f'fill="{colour}"><title>[{left:.3f}, {right:.3f}): {count:,}</title></rect>')
    for theta in thetas:
        parts.append(f'<line x1="{x(theta):.1f}" x2="{x(theta):.1f}" y1="6" y2="{10 + plot_h}" '
                     f'stroke="#d00" stroke-dasharray="3 2"/><text x="{x(theta):.1f}" y="6" '
                     f'font-size="9" text-anchor="middle" fill="#d00">{theta:g}</text>')
    base = 10 + plot_h
    parts.append(f'<line x1="{pad}" x2="{pad + plot_w}" y1="{base}" y2="{base}" stroke="#333"/>')
    for tick in np.linspace(low, 1.0, 5):
        parts.append(f'<text x="{x(tick):.1f}" y="{base + 14}" font-size="10" '
                     f'text-anchor="middle">{tick:.2f}</text>')
    parts.append(f'<text x="4" y="{base}" font-size="9">log</text></svg>')
    return "".join(parts)


def _colour(value: float, low: float) -> tuple[int, int, int]:
    """The scale's colour of cos φ = ``value`` (the same interpolation as the page)."""
    t = min(max((value - low) / (1.0 - low), 0.0), 1.0) * (len(COLORMAP) - 1)
    i = min(int(t), len(COLORMAP) - 2)
    a, b = np.array(COLORMAP[i]), np.array(COLORMAP[i + 1])
    return tuple(int(round(c)) for c in a + (t - i) * (b - a))


def failing_table(summary: dict, meshes: Sequence[Mesh], thetas: Sequence[float]) -> str:
    """Per Θ: failing triangles (count, fraction) and halvings, for all meshes together."""
    rows = []
    for theta in thetas:
        fail = summary["failing"][theta_key(theta)]
        halvings = "never" if fail["halvings"] < 0 else str(fail["halvings"])
        rows.append(f'<tr data-theta="{theta_key(theta)}"><td>{theta:g}</td>'
                    f'<td class="count">{fail["count"]:,}</td><td>{100 * fail["fraction"]:.2f} %</td>'
                    f'<td>{halvings}</td></tr>')
    cos = summary["cos_phi"]
    stats = (f'<p>{summary["faces"]:,} faces, {summary["vertices"]:,} vertices in '
             f'{len(meshes)} mesh(es); cos φ min {cos["min"]:.6f}, mean {cos["mean"]:.6f}, '
             f'p01 {cos["p01"]:.6f}</p>') if summary["faces"] else "<p>no faces</p>"
    return (stats + '<table id="failing"><tr><th>Θ</th><th>failing</th><th>fraction</th>'
            '<th>halvings</th></tr>' + "".join(rows) + "</table>")


def refine_table(report: dict) -> str:
    """The refine report: per mesh faces, vertices, rounds and min cos φ, in and out."""
    rows = [f'<tr><td>{html.escape(r["name"]) or "(unnamed)"}</td>'
            f'<td>{r["faces_in"]:,} → {r["faces_out"]:,}</td>'
            f'<td>{r["vertices_in"]:,} → {r["vertices_out"]:,}</td><td>{r["rounds"]}</td>'
            f'<td>{_num(r["min_cos_phi_in"])} → {_num(r["min_cos_phi_out"])}</td>'
            f'<td>{r["seconds"]:.3f} s</td></tr>'
            for r in report["meshes"]]
    return ('<table id="refine"><tr><th>mesh</th><th>faces</th><th>vertices</th><th>rounds</th>'
            '<th>min cos φ</th><th>time</th></tr>' + "".join(rows) + "</table>")


def simplify_table(report: dict, before: Sequence[Mesh], after: Sequence[Mesh]) -> str:
    """Before and after per mesh: faces (input, refined to Θ, simplified), vertices, the
    removed area (the share of the input's surface whose triangles are gone: collapsed
    or re-triangulated), the measured Hausdorff distance and the proven bound (pymeshlab
    measures in float32: the measurement can exceed a bound of 0 by its rounding), and what
    stopped it (``theta``, ``distance``, ``faces`` or ``topology``)."""
    rows = []
    for r, old, new in zip(report["meshes"], before, after):
        area = face_areas(old)
        removed = changed_faces(new, old)  # the input's faces the output does not have
        share = float(area[removed].sum() / area.sum()) if area.sum() > 0 else 0.0
        rows.append(f'<tr><td>{html.escape(r["name"] or "") or "(unnamed)"}</td>'
                    f'<td>{r["faces_in"]:,} → {r["refined"]:,} → {new.face_count:,}</td>'
                    f'<td>{old.vertex_count:,} → {new.vertex_count:,}</td>'
                    f'<td class="removed">{int(np.count_nonzero(removed)):,} faces, '
                    f'{100 * share:.2f} % of the area</td>'
                    f'<td>{r["hausdorff"]:.4g}</td><td>{r["distance_bound"]:.4g}</td>'
                    f'<td class="binds">{html.escape(r["binds"])}</td></tr>')
    return (f'<p>Θ = {report["theta"]!r} holds (min cos φ ≥ {report["theta_achieved"]:.6f}); '
            f'distance budget {report["max_distance"]:.4g}; the after view outlines the '
            'triangles that are not the input\'s.</p>'
            '<table id="simplify"><tr><th>mesh</th><th>faces in → refined → out</th>'
            '<th>vertices</th><th>removed</th><th>Hausdorff measured</th><th>proven bound</th>'
            '<th>stopped by</th></tr>' + "".join(rows) + "</table>")


def plan_table(rows: Sequence[dict]) -> str:
    """The trade table of :func:`plan_rows`."""
    body = []
    for row in rows:
        theta = "unreachable" if row["theta"] is None else f'{row["theta"]:.6f}'
        bound = "" if row["max_rel_error_f32"] is None else f'{row["max_rel_error_f32"]:.3g}'
        faces = "" if row["faces"] is None else f'{row["faces"]:,}'
        body.append(f'<tr><td>{row["degree"]}</td><td>{theta}</td><td>{bound}</td>'
                    f'<td>{faces}</td><td>{html.escape(row["note"])}</td></tr>')
    return ('<table id="plan"><tr><th>degree</th><th>loosest Θ</th><th>f32 bound</th>'
            '<th>faces</th><th></th></tr>' + "".join(body) + "</table>")


def _num(value: float | None) -> str:
    return "—" if value is None else f"{value:.6f}"


def _tags_html(meshes: Sequence[Mesh], tags: Sequence[dict | None]) -> str:
    parts = []
    for mesh, tag in zip(meshes, tags):
        name = html.escape(mesh.name) or "(unnamed)"
        text = "no meshprep tag" if tag is None else html.escape(json.dumps(tag, indent=1))
        parts.append(f"<details{' open' if tag else ''}><summary>{name}</summary>"
                     f'<pre class="tags">{text}</pre></details>')
    return "".join(parts)


def _warnings_html(found: Sequence[str]) -> str:
    return "".join(f'<p class="warning">warning: {html.escape(w)}</p>' for w in found)


def _preview_note(stride: int, total: int) -> str:
    if stride == 1:
        return ""
    return (f'<p class="warning" id="preview">Preview: the 3D view draws every {stride}th face '
            f"({total:,} faces in all are more than the {PREVIEW_FACES:,} it draws in full); "
            "the numbers below count every face.</p>")


def _asset(name: str) -> str:
    return resources.files("meshprep").joinpath(f"data/{name}").read_text(encoding="utf-8")


def _page(title: str, data: dict, side: str) -> str:
    # "</" inside a script element would end it; JSON allows "<\/" for "</".
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    parts = {"title": html.escape(title), "side": side, "three": _asset("vendor/three.min.js"),
             "script": _asset("report.js"), "data": blob}
    # one pass, so that no inserted text is read as a placeholder
    return re.sub(r"\{\{(\w+)\}\}", lambda match: parts[match[1]], _asset("report.html"))
