"""PNG figures (matplotlib, optional dependency ``meshprep[plot]``)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

from meshprep.errors import MeshprepError


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:
        raise MeshprepError("plots need matplotlib: pip install 'meshprep[plot]'") from error
    return plt


def histogram_png(summary: dict, thetas: Sequence[float], title: str = "") -> bytes:
    """A histogram of cos φ with each Θ drawn as a vertical line, as PNG bytes.

    ``summary`` is a :func:`meshprep.analysis.summarize` dict (its ``histogram``).
    """
    plt = _pyplot()
    edges = summary["histogram"]["edges"]
    counts = summary["histogram"]["counts"]
    figure, axes = plt.subplots(figsize=(7, 4), dpi=110)
    axes.stairs(counts, edges, fill=True, color="#4c72b0", alpha=0.8, label="triangles")
    for theta in thetas:
        failing = summary["failing"][repr(float(theta))]
        axes.axvline(theta, color="#c44e52", linewidth=1, linestyle="--")
        axes.annotate(f"Θ={theta:g}\n{100 * failing['fraction']:.1f}% fail", (theta, 1),
                      xycoords=("data", "axes fraction"), fontsize=7, rotation=90,
                      va="top", ha="right")
    axes.set_xlabel("cos φ (smallest pairwise dot product of vertex normals)")
    axes.set_ylabel("triangles")
    axes.set_yscale("symlog", linthresh=1)
    axes.set_title(title or "Convexity of triangles")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    plt.close(figure)
    return buffer.getvalue()


def check_png_path(path: str | Path) -> Path:
    """``path`` as a Path, refused unless it names a .png file in an existing folder."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise MeshprepError(f"{path}: plots are written as PNG; use a .png file name")
    if not path.parent.is_dir():
        raise MeshprepError(f"{path}: folder {path.parent} does not exist")
    return path


# ----------------------------------------------------------------- meshprep compare figures

#: Colours of the compare figures' methods, by row label.
_LABEL_COLOURS = {"none": "#8c8c8c", "poly-1": "#4c72b0", "poly-2": "#55a868",
                  "poly-3": "#8172b2", "newton": "#c44e52", "fast_rsqrt": "#dd8452",
                  "exact": "#000000"}
#: Where a zero error is drawn on a log axis (exact against itself).
ZERO_ERROR_PLOTTED_AT = 2.0**-26


def _png(figure, plt) -> bytes:
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    plt.close(figure)
    return buffer.getvalue()


def _labels(rows: Sequence[dict]) -> list[str]:
    return list(dict.fromkeys(row["label"] for row in rows))


def error_vs_theta_png(rows: Sequence[dict], title: str = "", dpi: int = 100) -> bytes:
    """Measured max relative intensity error against Θ, one line per method, log scale.

    ``rows`` are :func:`meshprep.measure.compare` rows. Dashed lines of the same colour
    are the float32 bounds; horizontal lines mark the 4 % visual threshold and 1/255.
    ``exact`` (the reference, error 0) is left out.
    """
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7, 4.5), dpi=dpi)
    for label in _labels(rows):
        if label == "exact":
            continue
        mine = [r for r in rows if r["label"] == label and r["max_rel_error"] is not None]
        colour = _LABEL_COLOURS.get(label)
        axes.plot([r["theta"] for r in mine],
                  [max(r["max_rel_error"], ZERO_ERROR_PLOTTED_AT) for r in mine],
                  marker="o", color=colour, label=label)
        if all(r["bound"] is not None for r in mine):
            axes.plot([r["theta"] for r in mine], [r["bound"] for r in mine], linestyle="--",
                      linewidth=0.8, color=colour)
    _error_axes(axes, "Θ (refined until every triangle's cos φ ≥ Θ)",
                "max relative intensity error vs exact",
                title or "Measured error (solid) and float32 bound (dashed)")
    return _png(figure, plt)


def _error_axes(axes, xlabel: str, ylabel: str, title: str) -> None:
    """Finish an error plot: log y, labelled lines at the 4 % visual threshold and at one
    8-bit level, labels, title and legend."""
    from meshprep.measure import ONE_LEVEL, VISUAL_THRESHOLD

    for level, text in ((VISUAL_THRESHOLD, "4 % visual threshold"), (ONE_LEVEL, "1/255")):
        axes.axhline(level, color="#333333", linewidth=0.8, linestyle=":")
        axes.annotate(text, (0.0, level), xycoords=("axes fraction", "data"), fontsize=7,
                      va="bottom", xytext=(3, 1), textcoords="offset points")
    axes.set_yscale("log")
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.legend(fontsize=7, ncol=2)


def faces_vs_theta_png(refinement: Sequence[dict], title: str = "", dpi: int = 100) -> bytes:
    """Triangles and vertices after refinement against Θ.

    ``refinement`` is :func:`meshprep.measure.compare`'s list of per-Θ cost dicts.
    """
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7, 4), dpi=dpi)
    thetas = [c["theta"] for c in refinement]
    axes.plot(thetas, [c["faces"] for c in refinement], marker="o", label="triangles")
    axes.plot(thetas, [c["vertices"] for c in refinement], marker="s", label="vertices")
    axes.axhline(refinement[0]["faces_in"], color="#888888", linestyle=":", linewidth=0.8,
                 label="input triangles")
    axes.set_xlabel("Θ")
    axes.set_ylabel("count after refinement")
    axes.set_title(title or "Mesh size after refinement")
    axes.legend(fontsize=8)
    return _png(figure, plt)


def pareto_png(rows: Sequence[dict], cost: dict | None = None, title: str = "",
               dpi: int = 100) -> bytes:
    """Max relative error against cost, every (Θ, method); the Pareto front ringed.

    With ``cost`` (a :func:`meshprep.shader_cost.measure_cost` result) the cost is the
    method's isolated ns per normalization on its first rasterizer, the same at every Θ
    (rows whose method it did not time are left out); without it, the row's ``frame_ms``:
    the refined mesh drawn with that method, which grows with both the shader and the
    triangles. Rows without a time are left out; ``exact`` (error 0) is drawn at
    :data:`ZERO_ERROR_PLOTTED_AT`.
    """
    from meshprep.measure import pareto_front

    plt = _pyplot()
    rows = [r for r in rows if r["max_rel_error"] is not None]
    if cost is not None:
        name, timing = next(iter(cost["timings"].items()))
        ns = {row["label"]: row[name]["ns"] for row in cost["methods"]}
        timed = [dict(r, cost=ns[r["label"]]) for r in rows if r["label"] in ns]
        xlabel = (f"ns per normalization on {timing['renderer'].split(' (')[0]} (median; "
                  f"K = {cost['settings']['count']} per pixel, less no normalization)")
    else:
        timed = [dict(r, cost=r["frame_ms"]) for r in rows if r["frame_ms"] is not None]
        xlabel = "frame time, ms (median; this machine's rasterizer)"
    figure, axes = plt.subplots(figsize=(7, 4.5), dpi=dpi)
    costs = [r["cost"] for r in timed]
    errors = [r["max_rel_error"] for r in timed]
    front = pareto_front(costs, errors)
    for label in _labels(timed):
        mine = [r for r in timed if r["label"] == label]
        axes.scatter([r["cost"] for r in mine],
                     [max(r["max_rel_error"], ZERO_ERROR_PLOTTED_AT) for r in mine],
                     s=18, color=_LABEL_COLOURS.get(label), label=label)
    # Equal points on the front (exact at every Θ) get one label naming their Θ range.
    groups: dict[tuple[float, float, str], list[float]] = {}
    for c, e, r, keep in zip(costs, errors, timed, front):
        if keep:
            groups.setdefault((c, max(e, ZERO_ERROR_PLOTTED_AT), r["label"]), []).append(r["theta"])
    best = sorted((c, e, f"{label} Θ={min(t):g}" + (f"–{max(t):g}" if len(t) > 1 else ""))
                  for (c, e, label), t in groups.items())
    axes.scatter([b[0] for b in best], [b[1] for b in best], s=70, facecolors="none",
                 edgecolors="black", label="Pareto front")
    axes.step([b[0] for b in best], [b[1] for b in best], where="post", color="black",
              linewidth=0.6)
    for c, error, text in best:
        axes.annotate(text, (c, error), fontsize=6, xytext=(4, 2), textcoords="offset points")
    _error_axes(axes, xlabel, "max relative intensity error vs exact (exact: drawn at 2⁻²⁶)",
                title or "Error against cost")
    return _png(figure, plt)


def renders_png(images: dict, poly: str = "poly-1", title: str = "", dpi: int = 100) -> bytes:
    """Side-by-side renders (exact, none, ``poly``) and heat maps of their error.

    Parameters
    ----------
    images : :func:`meshprep.measure.compare`'s ``images``: ``theta``, ``mask`` (H, W)
        bool and ``labels``, label -> (H, W) float32 intensity
    poly : the label of the polynomial shown

    The heat maps show ``|I - I_exact|`` in 8-bit levels on one shared log colour scale.
    """
    import numpy as np

    plt = _pyplot()  # (first: a one-line error without matplotlib)
    from matplotlib.colors import LogNorm

    shown = ("exact", "none", poly)
    pictures = images["labels"]
    mask = images["mask"]
    errors = {label: np.where(mask, 255.0 * np.abs(pictures[label].astype(np.float64)
                                                   - pictures["exact"]), np.nan)
              for label in shown[1:]}
    top = max(float(np.nanmax(e)) for e in errors.values())
    norm = LogNorm(vmin=max(top * 1e-4, 1e-6), vmax=max(top, 2e-6), clip=True)
    figure, grid = plt.subplots(2, 3, figsize=(9, 6.2), dpi=dpi)
    for axes, label in zip(grid[0], shown):
        axes.imshow(pictures[label], cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        axes.set_title(label, fontsize=9)
    grid[1][0].axis("off")
    grid[1][0].text(0.0, 0.5, f"Θ = {images['theta']:g}\nbelow: |I − I_exact|\nin 8-bit levels"
                    "\n(log scale)", fontsize=9, va="center")
    for axes, label in zip(grid[1][1:], shown[1:]):
        heat = axes.imshow(np.maximum(errors[label], norm.vmin), cmap="inferno", norm=norm,
                           interpolation="nearest")
        axes.set_title(f"{label}: max {np.nanmax(errors[label]):.3g} levels", fontsize=9)
    for axes in grid.ravel():
        axes.set_xticks([])
        axes.set_yticks([])
    figure.colorbar(heat, ax=list(grid[1][1:]), shrink=0.8, label="8-bit levels")
    figure.suptitle(title or "Renders and error against exact")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    plt.close(figure)
    return buffer.getvalue()
