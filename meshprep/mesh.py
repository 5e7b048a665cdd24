"""The in-memory mesh every stage works on: plain numpy arrays, one vertex per corner kind.

A :class:`Mesh` keeps vertices *split* exactly as authored: two vertices at the same
position with different normals (a hard edge) or UVs (a seam) stay two vertices. Stages
never merge them; where they need geometric adjacency they match vertices by position
(:func:`position_ids`).

Per-vertex attributes other than positions and normals live in ``Mesh.attributes``, a
dict of ``(V, k)`` float64 arrays keyed by name:

- ``"uv"``, ``"uv1"`` …  texture coordinates, ``(V, 2)``
- ``"color"``            vertex colours, ``(V, 3)`` or ``(V, 4)``, in [0, 1]
- ``"tangent"``          ``(V, 4)``: xyz unit tangent, w = handedness ±1
- anything else          generic float data (interpolated linearly by the refiner)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

#: Attribute keys that hold unit tangents with a handedness sign in column 3.
TANGENT_KEYS = ("tangent",)


@dataclass
class Mesh:
    """A triangle mesh with authored per-vertex data.

    Attributes
    ----------
    positions : (V, 3) float64
    faces : (F, 3) int64, counter-clockwise vertex indices
    normals : (V, 3) float64, unit length
    attributes : dict of str -> (V, k) float64, see the module docstring
    face_groups : (F,) int64, material / group index of each face
    group_names : names of the groups, indexed by ``face_groups``
    name : the mesh's name in its file (glTF mesh name, OBJ object), may be empty
    tags : the meshprep tag object stored with the mesh (see :mod:`meshprep.export`), or
        None
    info : facts from loading, e.g. ``normals_source`` (``"file"`` | ``"computed"``),
        ``normals_renormalized``, ``normals_repaired``, ``polygons_triangulated``
    """

    positions: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    face_groups: np.ndarray | None = None
    group_names: list[str] = field(default_factory=list)
    name: str = ""
    tags: dict | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.faces = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        self.normals = np.asarray(self.normals, dtype=np.float64).reshape(-1, 3)
        self.attributes = {
            k: np.asarray(v, dtype=np.float64).reshape(len(self.positions), -1)
            for k, v in self.attributes.items()
        }
        if self.face_groups is None:
            self.face_groups = np.zeros(len(self.faces), dtype=np.int64)
        self.face_groups = np.asarray(self.face_groups, dtype=np.int64).reshape(-1)

    @property
    def vertex_count(self) -> int:
        return len(self.positions)

    @property
    def face_count(self) -> int:
        return len(self.faces)

    def copy(self) -> Mesh:
        """A deep copy (arrays copied)."""
        return replace(
            self,
            positions=self.positions.copy(),
            faces=self.faces.copy(),
            normals=self.normals.copy(),
            attributes={k: v.copy() for k, v in self.attributes.items()},
            face_groups=self.face_groups.copy(),
            group_names=list(self.group_names),
            tags=None if self.tags is None else dict(self.tags),
            info=dict(self.info),
        )


@dataclass
class Scene:
    """Everything loaded from one file: its meshes, and what is needed to write it back.

    Attributes
    ----------
    meshes : the triangle meshes (one per glTF primitive; one for other formats)
    source : the path it was loaded from
    format : ``"obj"``, ``"ply"``, ``"stl"``, ``"off"``, ``"gltf"`` or ``"glb"``
    document : format-specific data kept for a faithful save (the glTF document and
        which primitive each mesh came from); ``None`` where the format has none
    """

    meshes: list[Mesh]
    source: str = ""
    format: str = ""
    document: Any = None

    def with_meshes(self, meshes: list[Mesh]) -> Scene:
        """The same scene with its meshes replaced one for one (same order, same count)."""
        if len(meshes) != len(self.meshes):
            raise ValueError("with_meshes needs one mesh for each mesh of the scene")
        return replace(self, meshes=list(meshes))


def position_ids(positions: np.ndarray) -> np.ndarray:
    """Give vertices at bit-identical positions one shared id.

    Parameters
    ----------
    positions : (V, 3) float

    Returns
    -------
    ids : (V,) int64, ids in order of first occurrence, so identical inputs give
        identical ids.
    """
    # +0.0 folds -0.0 onto 0.0 so that equal coordinates have equal bits.
    bits = np.ascontiguousarray(np.asarray(positions, dtype=np.float64) + 0.0).view(np.uint64)
    bits = bits.reshape(-1, 3)
    return unique_rows_in_order(bits)[0]


def split_by_corner(mesh: Mesh, key: str, corner: np.ndarray) -> Mesh:
    """``mesh`` with per-corner data: ``corner`` (F, 3, k) float64 becomes its ``normals``
    (``key`` ``"normals"``) or attribute ``key``. A vertex takes the value of its first
    corner; every other corner with another value gets a new vertex per distinct (vertex,
    value), placed after the old ones (all other data copied); unused vertices are dropped."""
    vertex_count, corner_vertex = mesh.vertex_count, mesh.faces.reshape(-1)
    values = corner.reshape(len(corner_vertex), -1)
    bits = np.ascontiguousarray(values + 0.0).view(np.uint64)
    first = np.full(vertex_count, len(corner_vertex), dtype=np.int64)
    np.minimum.at(first, corner_vertex, np.arange(len(corner_vertex)))
    used = np.flatnonzero(first < len(corner_vertex))
    moved = np.flatnonzero((bits != bits[first[corner_vertex]]).any(axis=1))
    number, new_first = unique_rows_in_order(np.concatenate(
        [corner_vertex[moved, None].astype(np.uint64), bits[moved]], axis=1)) \
        if len(moved) else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    renumber = np.full(vertex_count, -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    faces = renumber[corner_vertex]
    faces[moved] = len(used) + number
    origin = np.concatenate([used, corner_vertex[moved[new_first]]])
    value = np.concatenate([values[first[used]], values[moved[new_first]]])
    attributes = {k: v[origin] for k, v in mesh.attributes.items()}
    normals = mesh.normals[origin] if len(mesh.normals) == vertex_count else mesh.normals
    if key == "normals":
        normals = value
    else:
        attributes[key] = value
    return replace(mesh, positions=mesh.positions[origin], faces=faces.reshape(-1, 3),
                   normals=normals, attributes=attributes, info=dict(mesh.info))


def unique_rows_in_order(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Number the distinct rows of ``rows`` in order of first occurrence.

    Parameters
    ----------
    rows : (N, k) array; float rows compare by value (-0.0 equals 0.0)

    Returns
    -------
    ids : (N,) int64, the number of each row's distinct value
    first : (U,) int64, where each distinct value first occurs, in id order
    """
    rows = np.asarray(rows)
    if rows.dtype.kind == "f":
        rows = rows + 0.0
    rows = np.ascontiguousarray(rows)
    if rows.dtype.itemsize == 8 and rows.ndim == 2 and len(rows):
        # One 64-bit key per row sorts several times faster than the rows as bytes; a
        # collision is caught by checking that every row equals its group's first.
        bits = rows.view(np.uint64)
        keys = _mix64(bits[:, 0])
        for column in range(1, bits.shape[1]):
            keys = _mix64(keys ^ bits[:, column])
        ordered = np.sort(keys)
        if not (ordered[1:] == ordered[:-1]).any():  # all distinct (most indexed meshes)
            every = np.arange(len(keys), dtype=np.int64)
            return every, every.copy()
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        if np.array_equal(bits[first[inverse.ravel()]], bits):
            return _in_order(first, inverse.ravel())
    keys = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return _in_order(first, inverse.ravel())


def _in_order(first: np.ndarray, inverse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Renumber :func:`numpy.unique`'s groups (key order) by first occurrence."""
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse].astype(np.int64), first[order].astype(np.int64)


def _mix64(values: np.ndarray) -> np.ndarray:
    """The splitmix64 finalizer, elementwise on uint64: every input bit moves every output bit.

    (A plain multiply-xor would map mirrored positions such as (x, y, z) and (-x, -y, z)
    to one key.)
    """
    with np.errstate(over="ignore"):
        values = (values ^ (values >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        values = (values ^ (values >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return values ^ (values >> np.uint64(31))


def join(meshes: Sequence[Mesh]) -> tuple[Mesh, int]:
    """One mesh of all ``meshes``; face group ``g`` of mesh ``i`` becomes ``i * width + g``.

    Attributes some meshes lack are zero-filled there; :func:`split` drops them again
    (a face's vertices all come from one mesh, so the filler never mixes with real data).
    """
    meshes = list(meshes)
    if len(meshes) == 1:
        return meshes[0], 1
    widths: dict[str, int] = {}
    for mesh in meshes:
        for key, values in mesh.attributes.items():
            widths.setdefault(key, values.shape[1])
    width = max(int(m.face_groups.max(initial=0)) for m in meshes) + 1
    offsets = np.cumsum([0] + [m.vertex_count for m in meshes[:-1]])
    return Mesh(
        positions=np.concatenate([m.positions for m in meshes]),
        faces=np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]),
        normals=np.concatenate([m.normals for m in meshes]),
        attributes={key: np.concatenate([m.attributes.get(key, np.zeros((m.vertex_count, w)))
                                         for m in meshes]) for key, w in widths.items()},
        face_groups=np.concatenate([m.face_groups + i * width for i, m in enumerate(meshes)]),
        name=meshes[0].name,
    ), width


def split(joined: Mesh, meshes: Sequence[Mesh], width: int) -> list[Mesh]:
    """Undo :func:`join` on the refined mesh: each part keeps its vertices in order,
    its new vertices after them, and its faces in order."""
    owner_of_face = joined.face_groups // width
    owner = np.empty(joined.vertex_count, dtype=np.int64)
    owner[: sum(m.vertex_count for m in meshes)] = np.repeat(
        np.arange(len(meshes)), [m.vertex_count for m in meshes])
    owner[joined.faces.ravel()] = np.repeat(owner_of_face, 3)  # new vertices: their faces'
    parts = []
    for index, mesh in enumerate(meshes):
        vertices = np.flatnonzero(owner == index)
        remap = np.full(joined.vertex_count, -1, dtype=np.int64)
        remap[vertices] = np.arange(len(vertices))
        mine = owner_of_face == index
        parts.append(replace(
            mesh,
            positions=joined.positions[vertices],
            faces=remap[joined.faces[mine]],
            normals=joined.normals[vertices],
            attributes={key: joined.attributes[key][vertices] for key in mesh.attributes},
            face_groups=joined.face_groups[mine] % width,
            info={**mesh.info, "refine": joined.info.get("refine")},
        ))
    return parts
