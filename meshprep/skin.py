"""Skinning data of new vertices: joint influences blended from an edge's two ends.

glTF stores a vertex's skin as sets of four joint indices (``JOINTS_n``) with four
weights (``WEIGHTS_n``); a mesh with ``S`` sets gives every vertex ``K = 4 S`` influence
slots. In :class:`~meshprep.mesh.Mesh.attributes` joints are ``(V, 4)`` float64 holding
whole numbers and weights ``(V, 4)`` float64 in [0, 1] (normalized integers decoded).

The rule for the midpoint of an edge ``(a, b)``: take the union of both ends' joints,
each with the mean of its weights at the two ends (a joint missing at one end counts 0
there), keep the ``K`` largest (ties: lower joint index first), and scale them to sum to
1. Unused slots get joint 0 with weight 0. Weights stored as normalized unsigned
bytes or shorts are then put on that grid with :func:`quantize_weights`, so their
quantized sum is exactly 1.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np

from meshprep.mesh import Mesh

_SET = re.compile(r"(JOINTS|WEIGHTS)_(\d+)$")


def skin_sets(attributes: dict[str, np.ndarray]) -> list[tuple[str, str]]:
    """The ``(JOINTS_n, WEIGHTS_n)`` key pairs present in ``attributes``, by ``n``."""
    numbers = sorted({int(m.group(2)) for key in attributes if (m := _SET.match(key))})
    return [(f"JOINTS_{n}", f"WEIGHTS_{n}") for n in numbers
            if f"JOINTS_{n}" in attributes and f"WEIGHTS_{n}" in attributes]


def is_skin_key(key: str) -> bool:
    """Whether attribute ``key`` is a ``JOINTS_n`` or ``WEIGHTS_n`` set."""
    return _SET.match(key) is not None


def influences(attributes: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """All influence slots of every vertex.

    Returns
    -------
    joints : (V, K) int64
    weights : (V, K) float64
    """
    sets = skin_sets(attributes)
    if not sets:
        count = len(next(iter(attributes.values()))) if attributes else 0
        return np.zeros((count, 0), dtype=np.int64), np.zeros((count, 0))
    joints = np.concatenate([attributes[j] for j, _ in sets], axis=1)
    weights = np.concatenate([attributes[w] for _, w in sets], axis=1)
    return np.rint(joints).astype(np.int64), weights.astype(np.float64)


def midpoint_attributes(attributes: dict[str, np.ndarray], a: np.ndarray, b: np.ndarray,
                        t: np.ndarray | float = 0.5) -> dict[str, np.ndarray]:
    """The skin attributes (every ``JOINTS_n`` / ``WEIGHTS_n``) of the new vertices on
    ``(a, b)``, each at parameter ``t`` from ``a`` ((P, 1) or a number; the midpoint by
    default).

    Returns
    -------
    dict of key -> (P, 4) float64, following the module's rule
    """
    sets = skin_sets(attributes)
    if not sets:
        return {}
    joints, weights = midpoint_influences(*influences(attributes), a, b, t)
    out = {}
    for n, (joint_key, weight_key) in enumerate(sets):
        out[joint_key] = joints[:, 4 * n:4 * n + 4].astype(np.float64)
        out[weight_key] = weights[:, 4 * n:4 * n + 4]
    return out


def midpoint_influences(joints: np.ndarray, weights: np.ndarray, a: np.ndarray,
                        b: np.ndarray, t: np.ndarray | float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Blend the influences of vertices ``a`` and ``b`` (module rule).

    Parameters
    ----------
    joints : (V, K) int64; weights : (V, K) float64
    a, b : (P,) int64, the edge ends
    t : the new vertices' parameter from ``a`` ((P, 1) or a number): weights blend as
        ``(1 - t)·w_a + t·w_b`` (the mean at the default midpoint)

    Returns
    -------
    joints : (P, K) int64; weights : (P, K) float64, summing to 1 per row (rows whose
        ends have no weight at all stay 0)
    """
    slots = joints.shape[1]
    cand_j = np.concatenate([joints[a], joints[b]], axis=1)  # (P, 2K)
    cand_w = np.concatenate([(1.0 - t) * weights[a], t * weights[b]], axis=1)
    cand_w = np.where(cand_w > 0, cand_w, 0.0)
    # Merge equal joints of a row: sort by joint, sum each run of equal ones into its first.
    order = np.argsort(cand_j, axis=1, kind="stable")
    cand_j = np.take_along_axis(cand_j, order, axis=1)
    cand_w = np.take_along_axis(cand_w, order, axis=1)
    starts = np.ones(cand_j.shape, dtype=bool)
    starts[:, 1:] = cand_j[:, 1:] != cand_j[:, :-1]
    run = np.cumsum(starts, axis=1) - 1
    rows = np.broadcast_to(np.arange(len(cand_j))[:, None], cand_j.shape)
    summed = np.zeros(cand_w.shape)
    np.add.at(summed, (rows, run), cand_w)
    run_joint = np.zeros(cand_j.shape, dtype=np.int64)
    run_joint[rows[starts], run[starts]] = cand_j[starts]
    # Keep the K heaviest; a stable sort on -weight leaves ties in joint order.
    keep = np.argsort(-summed, axis=1, kind="stable")[:, :slots]
    new_w = np.take_along_axis(summed, keep, axis=1)
    new_j = np.where(new_w > 0, np.take_along_axis(run_joint, keep, axis=1), 0)
    total = new_w.sum(axis=1, keepdims=True)
    new_w = np.divide(new_w, total, out=np.zeros_like(new_w), where=total > 0)
    return new_j, new_w


def quantize_weights(weights: np.ndarray, levels: int) -> np.ndarray:
    """Weights on the grid of a normalized unsigned type, each row summing to exactly 1.

    Parameters
    ----------
    weights : (P, K) float64, rows summing to 1 (or all 0)
    levels : 255 (unsigned byte) or 65535 (unsigned short)

    Returns
    -------
    (P, K) float64, multiples of ``1 / levels``: each weight rounded to the nearest
    level, the rows' rounding remainder (at most K/2 levels) given to its largest weight
    """
    steps = np.rint(weights * levels)
    live = weights.sum(axis=1) > 0
    remainder = np.where(live, levels - steps.sum(axis=1), 0.0)
    largest = np.argmax(weights, axis=1)
    steps[np.arange(len(steps)), largest] += remainder
    return steps / levels


#: Grid steps of the normalized unsigned component types weights may use (glTF).
_WEIGHT_LEVELS = {5121: 255, 5123: 65535}


def weight_levels(document: object, sources: list[tuple[int, int]]) -> list[int | None]:
    """For each loaded primitive, the grid of its stored weights.

    Parameters
    ----------
    document : the pygltflib document the primitives come from
    sources : ``(mesh index, primitive index)`` of each loaded mesh

    Returns
    -------
    levels : per primitive, 255 or 65535 where its ``WEIGHTS_n`` are normalized unsigned
        bytes or shorts (the coarsest if sets differ), None for float or no weights
    """
    out: list[int | None] = []
    for mesh_index, prim_index in sources:
        attributes = vars(document.meshes[mesh_index].primitives[prim_index].attributes)
        found = [_WEIGHT_LEVELS.get(document.accessors[index].componentType)
                 for key, index in attributes.items()
                 if index is not None and key.startswith("WEIGHTS_")]
        grids = [level for level in found if level is not None]
        out.append(min(grids) if grids else None)
    return out


def snap_new_weights(mesh: Mesh, first_new: int, levels: int | None) -> Mesh:
    """``mesh`` with the weights of vertices ``first_new`` on put on the ``levels`` grid.

    The weights of all sets together are quantized by :func:`quantize_weights`; a joint
    whose weight rounds to zero becomes joint 0, as the input's unused slots are (the
    glTF-Validator warns of a joint used with zero weight, ACCESSOR_JOINTS_USED_ZERO_WEIGHT).
    Without a grid (float weights) or skin, ``mesh`` itself is returned.
    """
    sets = skin_sets(mesh.attributes)
    if levels is None or not sets or first_new >= mesh.vertex_count:
        return mesh
    weights = np.concatenate([mesh.attributes[w][first_new:] for _, w in sets], axis=1)
    snapped = quantize_weights(weights, levels)
    attributes = dict(mesh.attributes)
    for n, (joint_key, weight_key) in enumerate(sets):
        part = snapped[:, 4 * n:4 * n + 4]
        attributes[weight_key] = np.concatenate([mesh.attributes[weight_key][:first_new], part])
        joints = mesh.attributes[joint_key][first_new:]
        attributes[joint_key] = np.concatenate([mesh.attributes[joint_key][:first_new],
                                                np.where(part == 0, 0, joints)])
    return replace(mesh, attributes=attributes)
