"""Wide faces: triangles whose corner normals span more than 90° (a negative cos φ).

Every new vertex normal is a normalized blend of two normals, so for a face whose edge
dots are all ≥ 0 every new edge's dot is a convex combination of the face's dots (and
1) divided by lengths ≤ 1: never below the face's cos φ, whatever the pattern. A wide
face has no such guarantee: the edge from the midpoint of one side to the opposite
corner can be worse than every side (a tetrahedron's smooth normals: dots -1/3, the
median -0.577), so a round that splits it by a one- or two-edge pattern can lower the
minimum, and rounds need not end. Split on all three edges at their midpoints, each
child edge is at least as good as the worst side (the corner children's halve an angle;
the middle child's are sampled in ``tests/test_refine_monotone.py``), so a wide face
that is split at all is split so (:func:`_split_wide`), its neighbours conforming.

A face whose normals' blend vanishes inside it (the origin on the triangle the three
unit normals span: three normals in a plane, 120° apart) has a middle child congruent to
itself: no refinement ends, and it is refused (:func:`_check_cancelling`).
"""

from __future__ import annotations

import numpy as np

from meshprep.analysis import EDGE_CORNERS
from meshprep.errors import MeshprepError
from meshprep.refine.vertices import OPPOSITE_TOLERANCE, Vertices


def _edge_keys(faces: np.ndarray, vertices: Vertices) -> np.ndarray:
    """(F, 3) int64: the geometric edge (position-id pair) of each face edge."""
    ends = vertices.pid[faces[:, EDGE_CORNERS]]
    return ends.min(axis=2) * vertices.pid_count + ends.max(axis=2)


def _spread(split: np.ndarray, rows: np.ndarray, faces: np.ndarray,
            vertices: Vertices) -> tuple[np.ndarray, np.ndarray]:
    """Every edge of ``faces`` ((F, 3) int64) that shares a geometric edge with an edge of
    ``rows`` ((F,) bool) marked in ``split`` ((F, 3) bool), marked; and the marked keys."""
    keys = _edge_keys(faces, vertices)
    marked = np.unique(keys[rows][split[rows]])
    return split | np.isin(keys, marked), marked


def _split_wide(split: np.ndarray, faces: np.ndarray, wide: np.ndarray,
                vertices: Vertices) -> tuple[np.ndarray, np.ndarray]:
    """The split marks with every wide face that is split at all split on all three
    edges, and the same geometric edges split on every face of ``faces`` that has them
    (repeated until no wide face has one or two marks).

    Parameters
    ----------
    split : (F, 3) bool, the round's marks
    faces : (F, 3) int64, the faces the round may split
    wide : (F,) bool, the faces with a negative cos φ

    Returns
    -------
    split : (F, 3) bool
    keys : (K,) int64, the geometric edges (:func:`_edge_keys`) the widening marked:
        faces outside ``faces`` that have one must be split too
    """
    added = [np.empty(0, dtype=np.int64)]
    while True:
        rows = wide & split.any(axis=1) & ~split.all(axis=1)
        if not rows.any():
            return split, np.unique(np.concatenate(added))
        split = split.copy()
        split[rows] = True
        split, keys = _spread(split, rows, faces, vertices)
        added.append(keys)


def _check_cancelling(normals: np.ndarray, faces: np.ndarray) -> None:
    """Refuse faces ((F, 3) int64) whose unit normals' blend (nearly) vanishes inside them:
    the origin within ``OPPOSITE_TOLERANCE / 2`` of the triangle the normals span (the
    rule for an edge, ``|n_a + n_b| < OPPOSITE_TOLERANCE``, is the same distance)."""
    if not len(faces):
        return
    bad = np.flatnonzero(_blend_distance(normals, faces) < OPPOSITE_TOLERANCE / 2)
    if not len(bad):
        return
    listed = ", ".join("-".join(str(v) for v in faces[i]) for i in bad[:5])
    more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
    raise MeshprepError(
        f"{len(bad)} triangle(s) to split have normals that cancel inside them (their "
        f"blend vanishes), so no refinement reaches Θ: vertices {listed}{more}; fix or "
        "split the normals there")


def _blend_distance(normals: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64: the shortest blend ``Σ λ_k n_k`` (``λ ≥ 0``, ``Σ λ = 1``) of each
    face's corner normals, the distance from the origin to the triangle they span."""
    corner = normals[faces]  # (F, 3, 3)
    start, end = corner, corner[:, [1, 2, 0]]
    side = end - start
    length = np.einsum("fkj,fkj->fk", side, side)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(np.where(length > 0, -np.einsum("fkj,fkj->fk", start, side) / length, 0.0),
                    0.0, 1.0)
    distance = np.linalg.norm(start + t[..., None] * side, axis=2).min(axis=1)
    normal = np.cross(side[:, 0], -side[:, 2])
    area = np.linalg.norm(normal, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        plane = np.abs(np.einsum("fj,fj->f", corner[:, 0], normal)) / area
        foot = normal * (np.einsum("fj,fj->f", corner[:, 0], normal) / area**2)[:, None]
    inside = (area > 0) & (np.einsum("fkj,fj->fk", np.cross(side, foot[:, None] - start),
                                     normal) >= 0).all(axis=1)
    return np.where(inside, np.minimum(distance, plane), distance)
