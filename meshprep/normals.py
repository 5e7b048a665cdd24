"""Vertex normals as meshprep needs them: unit length, repaired, or computed.

Loading leaves every mesh with unit normals (:func:`repair_normals`) and records in
``Mesh.info`` what was done (``normals_source``, ``normals_computed``,
``normals_renormalized``, ``normals_repaired``). A file that gives normals for some
vertices only keeps those and gets the rest computed (:func:`fill_missing_normals`).
"""

from __future__ import annotations

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, position_ids, split_by_corner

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


def repair_normals(mesh: Mesh, normals: str | None = None) -> Mesh:
    """Make every normal of ``mesh`` unit length, in place, and record what was done.

    A mesh without normals (``normals`` empty) gets them computed as the mode ``normals``
    says (:func:`with_computed_normals`; :data:`DEFAULT_NORMALS` where None): the mesh
    returned is then a new one where vertices were split. Non-unit normals are normalized;
    zero or non-finite ones are replaced by the area-weighted normal of the faces at that
    position. A reader that has normals for some vertices only marks the others
    ``info["normals_missing"]`` ((V,) bool): those are computed as ``normals`` says
    (:func:`fill_missing_normals`).
    """
    info = mesh.info
    if len(mesh.normals) != mesh.vertex_count:
        return with_computed_normals(mesh, normals or DEFAULT_NORMALS)
    if info.get("normals_missing") is not None:
        mesh = fill_missing_normals(mesh, info.pop("normals_missing"), normals or DEFAULT_NORMALS)
        info = mesh.info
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
    # counts add up: a second call (a loaded scene given to the API) finds nothing more to do
    info["normals_renormalized"] = info.get("normals_renormalized", 0) + int(off_unit.sum())
    info["normals_repaired"] = info.get("normals_repaired", 0) + int(broken.sum())
    return mesh


def fill_missing_normals(mesh: Mesh, missing: np.ndarray, mode: str) -> Mesh:
    """Compute the normals of the vertices a file gave none (``missing``: (V,) bool) as
    ``mode`` says (:data:`NORMALS_CHOICES`, as for a file without normals: the faces
    around each of those positions, authored or not, joined across the edges within the
    crease angle), keeping the authored ones; ``Mesh.info`` says ``normals_source:
    "file+computed"``, ``normals_mode`` and ``normals_computed``: how many were computed.

    In place where every missing vertex gets its position's smooth normal; otherwise a new
    mesh whose missing vertices are split where their corners' normals differ.
    """
    missing = np.asarray(missing, dtype=bool)
    smooth, corner = _mode_normals(mesh, mode)
    authored = len(missing) - int(missing.sum())
    if corner is None:
        mesh.normals[missing] = smooth[missing]
        result = mesh
    else:
        keep = ~missing[mesh.faces]  # the authored corners keep theirs (one per vertex)
        corner[keep] = mesh.normals[mesh.faces[keep]]
        result = split_by_corner(mesh, "normals", corner)
    result.info.update(normals_source="file+computed", normals_mode=mode,
                       normals_computed=result.vertex_count - authored)
    return result


def computed_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Angle-weighted vertex normals, shared by all vertices at one position (Thürrner &
    Wüthrich 1998: each face's unit normal weighted by its angle at the corner).

    Plain numpy over the face corners (one ``bincount`` per axis), at memory speed.

    Returns
    -------
    normals : (V, 3) float64, unit length (area-weighted where angles give nothing)
    """
    return _smooth_normals(position_ids(positions), faces, _Geometry(positions, faces), positions)


#: Faces per block of the per-face arithmetic: a block's temporaries stay in the cache
#: and are reused, where whole-array temporaries would each be new memory to fault in.
_BLOCK = 1 << 14


def _blocks(count: int) -> list[slice]:
    return [slice(start, start + _BLOCK) for start in range(0, count, _BLOCK)]


class _Geometry:
    """Each face's unit normal as three (F,) float64 columns ``unit`` (x, y, z; zero
    where the face is ``degenerate``, (F,) bool: no area) and its corner angles
    ``angles`` (F, 3) in radians.

    Two corners' angles are ``atan2(|cross|, dot of their two edges)`` (accurate for thin
    triangles too), the third is what they leave of π. Computed in blocks of faces,
    column by column (plain arrays cost a fraction of strided ones)."""

    def __init__(self, positions: np.ndarray, faces: np.ndarray) -> None:
        count = len(faces)
        self._columns, self._faces = np.ascontiguousarray(positions.T), faces
        self.unit = tuple(np.empty(count) for _ in range(3))
        self.angles = np.empty((count, 3))
        self.degenerate = np.empty(count, dtype=bool)
        for rows in _blocks(count):
            edge, cross = self._edges_and_cross(rows)
            # (einsum, not a sum of columns: its rounding is what earlier outputs hold)
            length = np.sqrt(np.einsum("fx,fx->f", cross, cross))
            np.logical_not(length > 0, out=self.degenerate[rows])
            with np.errstate(invalid="ignore", divide="ignore"):
                for axis, column in enumerate(self.unit):
                    np.divide(cross[:, axis], length, out=column[rows])
            angles = self.angles[rows]
            for k in (0, 1):  # the angle between corner k's edge out and its edge in, reversed
                np.arctan2(length, -sum(u * w for u, w in zip(edge[k], edge[k - 1])),
                           out=angles[:, k])
            np.subtract(np.pi - angles[:, 0], angles[:, 1], out=angles[:, 2])
        if self.degenerate.any():
            for column in self.unit:
                column[self.degenerate] = 0.0

    def _edges_and_cross(self, rows: slice) -> tuple[list[list[np.ndarray]], np.ndarray]:
        """The edges (edge k, axis) (block,) of the faces ``rows`` and their cross
        products (block, 3)."""
        corner_ids = np.ascontiguousarray(self._faces[rows].T)
        corner = [[self._columns[axis][corner_ids[k]] for axis in range(3)] for k in range(3)]
        # edge k runs from corner k to corner k + 1
        edge = [[b - a for a, b in zip(corner[k], corner[(k + 1) % 3])] for k in range(3)]
        (ax, ay, az), (bx, by, bz) = edge[0], edge[2]  # corner 0's edge out, and in
        return edge, np.stack([az * by - ay * bz, ax * bz - az * bx, ay * bx - ax * by], axis=1)

    def cross(self) -> tuple[np.ndarray, ...]:
        """The cross products as three (F,) columns (computed again: only a repair
        needs them)."""
        return tuple(self._edges_and_cross(slice(None))[1].T)

    def unit_rows(self) -> np.ndarray:
        """The unit normals as (F, 3) rows."""
        return np.stack(self.unit, axis=1)


def _face_geometry(positions: np.ndarray, faces: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:class:`_Geometry` as (F, 3) rows: cross products, unit normals, corner angles."""
    geometry = _Geometry(positions, faces)
    return np.stack(geometry.cross(), axis=1), geometry.unit_rows(), geometry.angles


def _corner_sums(corners: np.ndarray, vectors: tuple[np.ndarray, ...],
                 weights: np.ndarray | None, count: int) -> list[np.ndarray]:
    """Three (count,) columns: the sum of each face's vector (``vectors``: three (F,)
    columns) times its corner's weight (``weights``, (F, 3), or 1), over the corners with
    each id (``corners``, (F, 3)).

    Block by block, each block's products added in place by ``np.add.at`` (in corner
    order f, k over all blocks: the order of one ``bincount`` over all corners, which
    earlier outputs summed in, so the same bits), from one small buffer that the blocks
    reuse: no (F, 3) array of products to fault in (a third less time in a fresh process)."""
    sums = [np.zeros(count) for _ in vectors]
    product = np.empty((min(_BLOCK, len(corners)), 3))
    for rows in _blocks(len(corners)):
        at = corners[rows].ravel()
        buffer = product[:len(at) // 3]
        for column, total in zip(vectors, sums):
            if weights is None:
                buffer[:] = column[rows, None]
            else:
                np.multiply(column[rows, None], weights[rows], out=buffer)
            np.add.at(total, at, buffer.ravel())
    return sums


def _unit_columns(columns: list[np.ndarray]) -> list[np.ndarray]:
    """Rows (three (V,) columns) scaled to unit length, as :func:`unit_length` does
    them; rows of zero length stay zero."""
    x, y, z = columns
    length = np.sqrt(x * x + y * y + z * z)  # (np.linalg.norm's order, bit for bit)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = [c / length for c in columns]
    zero = ~(length > 0)
    if zero.any():
        for column in unit:
            column[zero] = 0.0
    return unit


def _area_weighted_normals(positions: np.ndarray, faces: np.ndarray,
                           ids: np.ndarray | None = None, geometry: _Geometry | None = None
                           ) -> np.ndarray:
    """Sum of the (area-scaled) face normals around each position, normalized, NaN where
    the sum is zero; (V, 3). ``ids`` and ``geometry`` where already computed."""
    ids = position_ids(positions) if ids is None else ids
    geometry = _Geometry(positions, faces) if geometry is None else geometry
    sums = np.stack(_corner_sums(ids[faces], geometry.cross(), None, int(ids.max()) + 1), axis=1)
    length = np.linalg.norm(sums, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(length > 0, sums / length, np.nan)
    return unit[ids]


def _fill_degenerate(normals: np.ndarray, positions: np.ndarray, faces: np.ndarray,
                     ids: np.ndarray | None = None, geometry: _Geometry | None = None) -> np.ndarray:
    """Replace non-unit rows of ``normals`` ((V, 3), in place) by area-weighted normals,
    then by +Z where nothing is defined."""
    x, y, z = normals.T
    bad = ~(np.abs(np.sqrt(x * x + y * y + z * z) - 1) <= 1e-6)  # (NaN, infinite: bad too)
    if bad.any():
        normals[bad] = _area_weighted_normals(positions, faces, ids, geometry)[bad]
        still = ~np.isfinite(normals).all(axis=1)
        normals[still] = (0.0, 0.0, 1.0)
    return normals


#: What ``--normals`` offers for a file without normals: ``smooth`` (one normal per
#: position, over every edge), ``flat`` (each face its own normal) or ``angle:DEGREES``
#: (smooth across edges whose faces meet within DEGREES, split where they do not).
NORMALS_CHOICES = ("smooth", "flat", "angle:DEGREES")
#: The default: Blender's auto-smooth angle. Every computed corner normal then lies within
#: 30° of its face's normal, so an edge's two end normals are at most 60° apart: never
#: near opposite, which the refiner must refuse (smooth normals of a thin sheet or a
#: two-sided surface can be), and a cube keeps its 12 flat faces.
DEFAULT_NORMALS = "angle:30"


def normals_source(info: dict) -> str:
    """Where a loaded mesh's normals came from, as reports and tags say it: ``file``,
    ``file+computed``, ``flat`` (a glTF without normals) or ``computed (MODE)``."""
    source = info.get("normals_source", "file")
    mode = info.get("normals_mode")
    return f"{source} ({mode})" if mode else source


def crease_angle(mode: str) -> float | None:
    """The crease angle in degrees of a ``--normals`` mode (``flat``: 0), None for
    ``smooth``; a one-line :class:`MeshprepError` naming the choices for anything else."""
    if mode == "smooth":
        return None
    if mode == "flat":
        return 0.0
    head, _, degrees = mode.partition(":")
    try:
        angle = float(degrees)
    except ValueError:
        angle = float("nan")
    if head != "angle" or not 0.0 <= angle < 180.0:
        raise MeshprepError(f"--normals {mode!r}: expected one of smooth, flat, angle:DEGREES "
                         "(0 <= DEGREES < 180)")
    return angle


def _mode_normals(mesh: Mesh, mode: str) -> tuple[np.ndarray, np.ndarray | None]:
    """The (V, 3) smooth normals of ``mesh`` and the (F, 3, 3) corner normals ``mode``
    gives (None where every corner keeps its vertex's smooth normal)."""
    angle = crease_angle(mode)
    ids = position_ids(mesh.positions)
    geometry = _Geometry(mesh.positions, mesh.faces)
    smooth = _smooth_normals(ids, mesh.faces, geometry, mesh.positions)
    corner = None if angle is None else _corner_normals(ids, mesh.faces, geometry, smooth, angle)
    return smooth, corner


def with_computed_normals(mesh: Mesh, mode: str = DEFAULT_NORMALS) -> Mesh:
    """``mesh`` (without normals) with normals computed as ``mode`` says (see
    :data:`NORMALS_CHOICES`), and ``info`` saying so (``normals_source: "computed"``,
    ``normals_mode``). Where every vertex gets the smooth normal, ``mesh`` is filled in
    place; otherwise a new mesh is returned whose vertices are split where their corners'
    normals differ (every attribute copied to the split vertices, faces and groups as
    they were)."""
    smooth, corner = _mode_normals(mesh, mode)
    if corner is None:
        mesh.normals = smooth
        result = mesh
    else:
        result = split_by_corner(mesh, "normals", corner)
    result.info.update(normals_source="computed", normals_mode=mode,
                       normals_computed=result.vertex_count, normals_renormalized=0,
                       normals_repaired=0)
    return result


def _corner_normals(ids: np.ndarray, faces: np.ndarray, geometry: _Geometry,
                    smooth: np.ndarray, angle: float) -> np.ndarray | None:
    """(F, 3, 3) corner normals for the crease ``angle`` (0: flat), or None where every
    corner keeps its vertex's ``smooth`` normal ((V, 3)); ``ids``: (V,) position ids.

    Corners whose faces all lie within ``angle / 2`` of their position's smooth normal
    keep it (no two of those faces are more than ``angle`` apart); at the other positions
    the faces are grouped across the edges within the angle
    (:func:`_creased_corner_normals`). A degenerate face's corners keep the smooth normal.
    The test is per corner, column by column; the (F, 3, 3) array is built only where some
    corner is off."""
    ux, uy, uz = geometry.unit
    has_own = (ux != 0) | (uy != 0) | (uz != 0)
    if angle == 0:
        corner = np.take(smooth, faces, axis=0)
        corner[has_own] = geometry.unit_rows()[has_own, None, :]
        return corner
    limit = np.cos(np.radians(angle / 2))
    sx, sy, sz = smooth.T
    off = np.empty(faces.shape, dtype=bool)
    for rows in _blocks(len(faces)):
        for k, at in enumerate(np.ascontiguousarray(faces[rows].T)):
            off[rows, k] = sx[at] * ux[rows] + sy[at] * uy[rows] + sz[at] * uz[rows] < limit
    off &= has_own[:, None]
    if not off.any():  # smooth everywhere (a finely tessellated smooth surface)
        return None
    corners = ids[faces]
    touched = np.zeros(int(corners.max()) + 1, dtype=bool)
    touched[corners[off]] = True
    at = touched[corners]
    subset = np.flatnonzero(at.any(axis=1))
    corner = np.take(smooth, faces, axis=0)
    creased = _creased_corner_normals(corners[subset], geometry.unit_rows()[subset],
                                      geometry.angles[subset], angle)
    replace_at = at[subset] & np.isfinite(creased).all(axis=2)
    corner[subset] = np.where(replace_at[..., None], creased, corner[subset])
    return corner


def _smooth_normals(ids: np.ndarray, faces: np.ndarray, geometry: _Geometry,
                    positions: np.ndarray) -> np.ndarray:
    """:func:`computed_normals` ((V, 3)) from the faces' ``geometry``."""
    count = int(ids.max()) + 1
    identity = count == len(ids)  # every position distinct: ids are 0, 1, 2 … (no gathers)
    unit = _unit_columns(_corner_sums(faces if identity else ids[faces], geometry.unit,
                                      geometry.angles, count))
    normals = np.stack(unit if identity else [c[ids] for c in unit], axis=1)
    return _fill_degenerate(normals, positions, faces, ids, geometry)


def _creased_corner_normals(corners: np.ndarray, unit: np.ndarray, angles: np.ndarray,
                            angle: float) -> np.ndarray:
    """(F, 3, 3) unit normals of the corners of faces (position ids ``corners`` (F, 3),
    unit normals and corner angles (F, 3) from :func:`_face_geometry`): the
    angle-weighted normal of the faces around the corner's position reached across edges
    whose two faces' normals are within ``angle`` degrees — or the face's own normal where
    that would lie more than ``angle`` from it, so no corner normal is further than
    ``angle`` from its face's normal. NaN where no face around has a normal."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    count = len(corners)
    limit = np.cos(np.radians(angle))
    # Every face edge as (lower, higher) position id; faces sharing one meet there.
    start, end = corners.ravel(), np.roll(corners, -1, axis=1).ravel()
    keys = np.minimum(start, end) * (int(corners.max()) + 1) + np.maximum(start, end)
    order = np.argsort(keys, kind="stable")
    pair = np.flatnonzero(keys[order][1:] == keys[order][:-1])
    a, b = order[pair], order[pair + 1]  # edge records (3 f + k) of two faces at one edge
    fa, fb = a // 3, b // 3
    smooth = (np.einsum("ex,ex->e", unit[fa], unit[fb]) >= limit) & (fa != fb)
    a, b = a[smooth], b[smooth]
    # The corners at the edge's ends: record 3 f + k runs from corner k to corner k + 1.
    a_next, b_next = a - a % 3 + (a % 3 + 1) % 3, b - b % 3 + (b % 3 + 1) % 3
    same = start[a] == start[b]  # both edges run the same way (faces turned apart)
    join_a = np.concatenate([a, a_next])
    join_b = np.concatenate([np.where(same, b, b_next), np.where(same, b_next, b)])
    graph = coo_matrix((np.ones(len(join_a), np.int8), (join_a, join_b)), shape=(3 * count,) * 2)
    groups, labels = connected_components(graph, directed=False)
    weighted = (unit[:, None, :] * angles[:, :, None]).reshape(-1, 3)
    sums = np.stack([np.bincount(labels, weights=weighted[:, axis], minlength=groups)
                     for axis in range(3)], axis=1)
    length = np.linalg.norm(sums, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = (sums / length)[labels].reshape(count, 3, 3)
    own = np.broadcast_to(unit[:, None, :], normals.shape)
    has_own = (unit != 0).any(axis=1)[:, None]
    too_far = ~(np.einsum("fkx,fkx->fk", normals, own) >= limit - 1e-12) & has_own
    normals[too_far] = own[too_far]
    return normals
