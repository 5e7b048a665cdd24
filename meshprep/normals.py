"""Vertex normals as meshprep needs them: unit length, repaired, or computed.

Loading leaves every mesh with unit normals (:func:`repair_normals`) and records in
``Mesh.info`` what was done (``normals_source``, ``normals_computed``,
``normals_renormalized``, ``normals_repaired``). A file that gives normals for some
vertices only keeps those and gets the rest computed (:func:`fill_missing_normals`).
"""

from __future__ import annotations

import numpy as np

from meshprep.mesh import Mesh, position_ids

#: A normal whose length differs from 1 by more than float32 rounding explains (4 units
#: of 2**-24) is renormalized.
UNIT_TOLERANCE = 2.0**-22


def as_float32(values: np.ndarray) -> np.ndarray:
    """``values`` (float64) rounded to the nearest float32 values, kept as float64: the
    data as a file (glTF, float32 PLY) and a shader hold it."""
    return values.astype(np.float32).astype(np.float64)


def unit_length(vectors: np.ndarray) -> np.ndarray:
    """(…, 3) float64 rows scaled to unit length; zero rows stay zero."""
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.divide(vectors, length, out=np.zeros_like(vectors), where=length > 0)


def repair_normals(mesh: Mesh) -> Mesh:
    """Make every normal of ``mesh`` unit length, in place, and record what was done.

    A mesh without normals (``normals`` empty) gets angle-weighted vertex normals,
    computed over vertices merged by position. Non-unit normals are normalized; zero or
    non-finite ones are replaced by the area-weighted normal of the faces at that position.
    """
    info = mesh.info
    if len(mesh.normals) != mesh.vertex_count:
        mesh.normals = computed_normals(mesh.positions, mesh.faces)
        info.update(normals_source="computed", normals_computed=mesh.vertex_count,
                    normals_renormalized=0, normals_repaired=0)
        return mesh
    info.setdefault("normals_source", "file")
    info.setdefault("normals_computed", 0)
    normals = mesh.normals
    length = np.linalg.norm(normals, axis=1)
    broken = ~np.isfinite(length) | (length < 1e-12)
    off_unit = ~broken & (np.abs(length - 1.0) > UNIT_TOLERANCE)
    if off_unit.any():
        normals[off_unit] /= length[off_unit, None]
    if broken.any():
        normals[broken] = _area_weighted_normals(mesh.positions, mesh.faces)[broken]
        # Only zero-area faces are around such a vertex: no normal is defined, any unit one
        # is as good (the faces cover no pixel), and NaN must not reach cos φ or a tag.
        normals[~np.isfinite(normals).all(axis=1)] = (0.0, 0.0, 1.0)
    info["normals_renormalized"] = int(off_unit.sum())
    info["normals_repaired"] = int(broken.sum())
    return mesh


def fill_missing_normals(mesh: Mesh, missing: np.ndarray) -> Mesh:
    """Compute the normals of the vertices a file gave none (``missing``: (V,) bool), in
    place, keeping the authored ones; ``Mesh.info`` says ``normals_source:
    "file+computed"`` and ``normals_computed``: how many were computed.

    The computed ones are :func:`computed_normals` (angle-weighted over all faces at the
    position), as for a file without normals.
    """
    missing = np.asarray(missing, dtype=bool)
    mesh.normals[missing] = computed_normals(mesh.positions, mesh.faces)[missing]
    mesh.info.update(normals_source="file+computed", normals_computed=int(missing.sum()))
    return mesh


def computed_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Angle-weighted vertex normals, shared by all vertices at one position (Thürrner &
    Wüthrich 1998: each face's unit normal weighted by its angle at the corner).

    Plain numpy over the face corners (one ``bincount`` per axis), at memory speed.

    Returns
    -------
    normals : (V, 3) float64, unit length (area-weighted where angles give nothing)
    """
    ids = position_ids(positions)
    count = int(ids.max()) + 1
    identity = count == len(ids)  # every position distinct: ids are 0, 1, 2 … (no gathers)
    cross, unit, angles = _face_geometry(positions, faces)
    normals = unit_length(_corner_sums(faces if identity else ids[faces], unit, angles, count))
    return _fill_degenerate(normals if identity else normals[ids], positions, faces, ids, cross)


def _face_geometry(positions: np.ndarray, faces: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each face's cross product (F, 3) (twice its area along its normal), unit normal
    (F, 3) (zero for a degenerate face) and corner angles (F, 3) in radians.

    Two corners' angles are ``atan2(|cross|, dot of their two edges)`` (accurate for thin
    triangles too), the third is what they leave of π."""
    # Plain (F,) arrays, axis by axis: edge k runs from corner k to corner k + 1.
    columns, corner_ids = np.ascontiguousarray(positions.T), np.ascontiguousarray(faces.T)
    corner = [[columns[axis][corner_ids[k]] for axis in range(3)] for k in range(3)]
    edge = [[b - a for a, b in zip(corner[k], corner[(k + 1) % 3])] for k in range(3)]
    (ax, ay, az), (bx, by, bz) = edge[0], edge[2]  # corner 0's edge out, and in
    cross = np.stack([az * by - ay * bz, ax * bz - az * bx, ay * bx - ax * by], axis=1)
    length = np.sqrt(np.einsum("fx,fx->f", cross, cross))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = cross / length[:, None]
    if not (length > 0).all():
        unit[~(length > 0)] = 0.0
    angles = np.empty((len(faces), 3))
    for k in (0, 1):  # the angle between corner k's edge out and its edge in, reversed
        np.arctan2(length, -sum(u * w for u, w in zip(edge[k], edge[k - 1])), out=angles[:, k])
    np.subtract(np.pi - angles[:, 0], angles[:, 1], out=angles[:, 2])
    return cross, unit, angles


def _corner_sums(corners: np.ndarray, vectors: np.ndarray, weights: np.ndarray | None,
                 count: int) -> np.ndarray:
    """(count, 3): the sum of each face's vector (``vectors``, (F, 3)) times its corner's
    weight (``weights``, (F, 3), or 1), over the corners with each id (``corners``, (F, 3))."""
    flat = corners.ravel()
    sums = np.empty((count, 3))
    for axis in range(3):
        values = vectors[:, axis, None] * (1.0 if weights is None else weights)
        sums[:, axis] = np.bincount(flat, weights=np.broadcast_to(values, corners.shape).ravel(),
                                    minlength=count)
    return sums


def _area_weighted_normals(positions: np.ndarray, faces: np.ndarray,
                           ids: np.ndarray | None = None, cross: np.ndarray | None = None
                           ) -> np.ndarray:
    """Sum of the (area-scaled) face normals around each position, normalized, NaN where
    the sum is zero; (V, 3). ``ids`` and ``cross`` where already computed."""
    ids = position_ids(positions) if ids is None else ids
    cross = _face_geometry(positions, faces)[0] if cross is None else cross
    sums = _corner_sums(ids[faces], cross, None, int(ids.max()) + 1)
    length = np.linalg.norm(sums, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(length > 0, sums / length, np.nan)
    return unit[ids]


def _fill_degenerate(normals: np.ndarray, positions: np.ndarray, faces: np.ndarray,
                     ids: np.ndarray | None = None, cross: np.ndarray | None = None) -> np.ndarray:
    """Replace non-unit rows by area-weighted normals, then by +Z where nothing is defined."""
    bad = ~np.isfinite(normals).all(axis=1) | (np.abs(np.linalg.norm(normals, axis=1) - 1) > 1e-6)
    if bad.any():
        normals[bad] = _area_weighted_normals(positions, faces, ids, cross)[bad]
        still = ~np.isfinite(normals).all(axis=1)
        normals[still] = (0.0, 0.0, 1.0)
    return normals
