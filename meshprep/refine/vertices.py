"""The vertices of a mesh being refined, and the data of the new ones.

The input's vertices come first and never change; each round appends the new vertices
on the edges it splits (:meth:`Vertices.append`). See :mod:`meshprep.refine` ("New
vertex data") for what a new vertex gets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshprep import skin
from meshprep.mesh import TANGENT_KEYS, Mesh, position_ids
from meshprep.normals import as_float32, unit_length
from meshprep.refine.patterns import _gather

#: ``|n_a + n_b|`` below this: the end normals (nearly) cancel and have no arc midpoint.
OPPOSITE_TOLERANCE = 1e-3


@dataclass
class Vertices:
    """Every per-vertex array of the mesh being refined, V vertices so far.

    Attributes
    ----------
    positions, normals : (V, 3) float64
    attributes : per key (V, k) arrays (UVs, colours, tangents, skins, morph deltas)
    pid : (V,) int64, each vertex's position id (:func:`~meshprep.mesh.position_ids`;
        new vertices: one id per geometric edge split)
    pid_count : the number of position ids
    shares : (V,) bool, the vertex's position has other vertices too (its edges may be
        seam or hard edges)
    on_edge : (V, 2) int64, the input edge each vertex lies on, as its two input
        vertices; -1 inside an input face; an input vertex ``v``: ``(v, v)``
        (:func:`_edge_of_new`)
    input_count : the input's vertex count (vertices from there on are new)
    """

    positions: np.ndarray
    normals: np.ndarray
    attributes: dict[str, np.ndarray]
    pid: np.ndarray
    pid_count: int
    shares: np.ndarray
    on_edge: np.ndarray
    input_count: int

    @classmethod
    def of(cls, mesh: Mesh) -> Vertices:
        """The input's vertices (its arrays, not copies: they are never written)."""
        pid = position_ids(mesh.positions)
        pid_count = int(pid.max()) + 1 if len(pid) else 0
        count = len(mesh.positions)
        return cls(positions=mesh.positions, normals=mesh.normals,
                   attributes=dict(mesh.attributes), pid=pid, pid_count=pid_count,
                   shares=np.bincount(pid, minlength=pid_count)[pid] > 1,
                   on_edge=np.tile(np.arange(count, dtype=np.int64)[:, None], (1, 2)),
                   input_count=count)

    def __len__(self) -> int:
        return len(self.positions)

    def append(self, positions: np.ndarray, a: np.ndarray, b: np.ndarray, t: np.ndarray,
               pair_mark: np.ndarray, edge_count: int) -> None:
        """Append one new vertex per vertex edge ``(a, b)`` (``a < b``, (P,) int64).

        ``positions`` : (P, 3) float64 where they go; ``t`` : (P, 1) float64 each one's
        linear parameter from ``a`` to ``b``; ``pair_mark`` : (P,) int64 the geometric
        edge (0 .. ``edge_count`` - 1) of each: its new vertices share one new position
        id. The normal is the float32-rounded normalized blend of the end normals.
        """
        normals = as_float32(unit_length((1.0 - t) * _gather(self.normals, a)
                                         + t * _gather(self.normals, b)))
        on_edge = _edge_of_new(self.on_edge, a, b, self.input_count)
        self.positions = np.concatenate([self.positions, positions])
        self.normals = np.concatenate([self.normals, normals])
        self.attributes = _extend_attributes(self.attributes, a, b, t)
        self.pid = np.concatenate([self.pid, self.pid_count + pair_mark])
        self.pid_count += edge_count
        self.shares = np.concatenate([self.shares, np.bincount(pair_mark)[pair_mark] > 1])
        self.on_edge = np.concatenate([self.on_edge, on_edge])


def _edge_of_new(on_edge: np.ndarray, a: np.ndarray, b: np.ndarray,
                 input_vertices: int) -> np.ndarray:
    """The input edge each new vertex on vertex edge ``(a, b)`` (``a < b``) lies on.

    ``on_edge`` : (V, 2) int64, each vertex's input edge as its two input vertices, -1
    inside an input face (an input vertex ``v``: ``(v, v)``). A new vertex lies on an
    input edge when its two ends do: two input vertices (an edge between them is an
    input edge: new edges always end at a new vertex), an input vertex and a point of
    an edge it ends, or two points of one edge.

    Returns
    -------
    on_edge : (P, 2) int64
    """
    ends_a, ends_b = _gather(on_edge, a), _gather(on_edge, b)
    both_input = b < input_vertices  # then a is one too (a < b)
    a_input = a < input_vertices
    a_ends_b = (ends_b == a[:, None]).any(axis=1)
    same_edge = (ends_a == ends_b).all(axis=1) & (ends_a[:, 0] >= 0)
    edge = np.where(both_input[:, None], np.stack([a, b], axis=1), ends_b)
    inside = ~both_input & ~np.where(a_input, a_ends_b, same_edge)
    return np.where(inside[:, None], -1, edge)


def _extend_attributes(attributes: dict[str, np.ndarray], a: np.ndarray, b: np.ndarray,
                       t: np.ndarray | float = 0.5) -> dict[str, np.ndarray]:
    """Every attribute with the new vertices on vertex edges ``(a, b)`` (at ``t``) appended."""
    skinned = skin.midpoint_attributes(attributes, a, b, t)
    return {key: np.concatenate([values, skinned[key] if key in skinned
                                 else _interpolate(key, values, a, b, t)])
            for key, values in attributes.items()}


def _interpolate(key: str, values: np.ndarray, a: np.ndarray, b: np.ndarray,
                t: np.ndarray | float = 0.5) -> np.ndarray:
    """Attribute ``key`` (not a skin set) of the new vertices on vertex edges ``(a, b)``, ``a < b``.

    ``t`` is each new vertex's parameter from ``a`` to ``b`` ((P, 1) or a number; the
    midpoint by default): the value is ``(1 - t)·values[a] + t·values[b]``.

    Returns
    -------
    values : (P, k) float64; tangents (``(P, 4)``) normalized with ``a``'s handedness
    """
    if key not in TANGENT_KEYS or values.shape[1] != 4:
        return (1.0 - t) * _gather(values, a) + t * _gather(values, b)
    xyz = (1.0 - t) * values[a, :3] + t * values[b, :3]
    length = np.linalg.norm(xyz, axis=1, keepdims=True)
    xyz = np.where(length > OPPOSITE_TOLERANCE, xyz / np.maximum(length, 1e-300),
                   values[a, :3])
    return np.concatenate([xyz, values[a, 3:]], axis=1)
