"""Shape measures of triangles: smallest angles, longest edges, cotangents."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from meshprep.mesh import Mesh
from meshprep.refine.patterns import _gather


def smallest_angles(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Each triangle's smallest interior angle, degrees.

    Parameters
    ----------
    positions : (V, 3) float64
    faces : (F, 3) int

    Returns
    -------
    angles : (F,) float64 in [0, 60]; 0 for a triangle with a zero-length side
    """
    sides = _sides(positions, faces)
    lengths = np.linalg.norm(sides, axis=2)
    # the angle at corner k lies between side k and the reversed side k - 1
    dots = -np.einsum("fkj,fkj->fk", sides, np.roll(sides, 1, axis=1))
    scale = lengths * np.roll(lengths, 1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cosines = np.where(scale > 0, dots / scale, 1.0)
    return np.degrees(np.arccos(np.clip(cosines, -1.0, 1.0))).min(axis=1)


def _sides(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3, 3) float64: side k of each face runs from corner k to corner k + 1."""
    corners = positions[faces]  # one gather, then the corners rolled
    return corners[:, [1, 2, 0]] - corners


def angle_report(meshes: Sequence[Mesh], suffix: str = "") -> dict:
    """``min_angle`` and ``p01_min_angle`` (1st percentile) of the triangles' smallest angles.

    Degrees, over the faces of all ``meshes`` together; None without faces. ``suffix`` is
    appended to both keys (``"_in"``, ``"_out"``).
    """
    angles = np.concatenate([smallest_angles(m.positions, m.faces) for m in meshes]
                            or [np.empty(0)])
    empty = not len(angles)
    return {f"min_angle{suffix}": None if empty else float(angles.min()),
            f"p01_min_angle{suffix}": None if empty else float(np.percentile(angles, 1))}


def _longest_edges(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) int64: each face's longest edge (edge k runs corner k → k + 1; ties: the
    lowest k)."""
    corners = [_gather(positions, faces[:, k]) for k in range(3)]
    # one (F, 3) einsum per edge: the squared lengths of the (F, 3, 3) one, fewer copies
    squared = [np.einsum("ij,ij->i", side, side) for side in
               (corners[1] - corners[0], corners[2] - corners[1], corners[0] - corners[2])]
    return np.argmax(np.stack(squared, axis=1), axis=1)


def _cot(apex: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Cotangent of the angle at ``apex`` between the edges to ``left`` and ``right``
    ((K, 3) float64 points each; (K,) float64)."""
    e1 = left - apex
    e2 = right - apex
    dot = np.einsum("ij,ij->i", e1, e2)
    # |e1 × e2| from Lagrange's identity; NaN or inf (never a flip) where it vanishes
    cross = np.sqrt(np.einsum("ij,ij->i", e1, e1) * np.einsum("ij,ij->i", e2, e2) - dot * dot)
    return dot / cross
