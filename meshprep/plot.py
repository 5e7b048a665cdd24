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
