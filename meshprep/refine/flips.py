"""Lawson flips of the new edges inside input faces (flat mode), within Θ."""

from __future__ import annotations

import numpy as np

from meshprep.refine.criterion import Criterion
from meshprep.refine.patterns import _gather, _pick
from meshprep.refine.shape import _cot

#: Most passes of edge flips after refinement (flat mode; see :func:`_flip_new_edges`).
MAX_FLIP_PASSES = 1

#: A new edge is flipped when the cotangents of its two opposite angles add up below
#: minus this (strictly non-Delaunay, so cocircular quadrilaterals never flip back).
FLIP_TOLERANCE = 1e-9


def _flip_new_edges(faces: np.ndarray, roots: np.ndarray, positions: np.ndarray,
                    criterion: Criterion, passes: int = MAX_FLIP_PASSES) -> np.ndarray:
    """Lawson flips of new edges inside input faces, towards Delaunay, keeping Θ.

    Only an edge between two descendants of one input face is flipped (flat mode: the
    two lie in that face's plane, so the surface stays exactly the same), when the two
    angles opposite it add up to more than π (their quadrilateral is then convex and the
    flip raises the smaller angles) and the new diagonal's end normals meet Θ (as
    stored too). Each pass flips a set of edges with no face in common, the most
    non-Delaunay first; vertices, seams, hard edges and face roots are untouched.

    Parameters
    ----------
    faces : (D, 3) int64, the descendants of refined input faces
    roots : (D,) int64, the input face of each, sorted
    positions : (V, 3) float64
    criterion : what the new diagonal's end normals must meet

    Returns
    -------
    faces : (D, 3) int64, same winding
    """
    faces = faces.copy()
    for _ in range(passes):
        one, two, k_one, k_two = _inner_edge_pairs(faces, roots)
        u = _pick(faces, one, k_one)
        v = _pick(faces, one, (k_one + 1) % 3)
        c = _pick(faces, one, (k_one + 2) % 3)
        d = _pick(faces, two, (k_two + 2) % 3)
        dot = criterion.pair_dots(c, d)
        keep = np.flatnonzero((dot >= criterion.theta) & (c != d))
        one, two, u, v, c, d, dot = (x[keep] for x in (one, two, u, v, c, d, dot))
        with np.errstate(divide="ignore", invalid="ignore"):
            at_u, at_v = _gather(positions, u), _gather(positions, v)
            score = (_cot(_gather(positions, c), at_u, at_v)
                     + _cot(_gather(positions, d), at_v, at_u))
        take = np.flatnonzero(score < -FLIP_TOLERANCE)
        if not len(take):
            break
        # one flip per face and pass: a face goes to its most negative score
        rank = np.empty(len(take), dtype=np.int64)
        rank[np.lexsort((take, score[take]))] = np.arange(len(take))
        claim = np.full(len(faces), len(take), dtype=np.int64)
        touching = np.concatenate([one[take], two[take]])
        ranks = np.concatenate([rank, rank])
        order = np.lexsort((ranks, touching))
        touching, ranks = touching[order], ranks[order]
        lowest = np.ones(len(order), dtype=bool)  # the first (lowest rank) of each face
        np.not_equal(touching[1:], touching[:-1], out=lowest[1:])
        claim[touching[lowest]] = ranks[lowest]
        take = take[(claim[one[take]] == rank) & (claim[two[take]] == rank)]
        # quadrilateral u, d, v, c counter-clockwise: (u, d, c) and (d, v, c)
        faces[one[take]] = np.stack([u[take], d[take], c[take]], axis=1)
        faces[two[take]] = np.stack([d[take], v[take], c[take]], axis=1)
    return faces


def _inner_edge_pairs(faces: np.ndarray, roots: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Edges shared by exactly two faces of one root, in opposite directions.

    ``faces`` must come sorted by ``roots``; the edges come root by root, by vertex pair
    within a root.

    Returns
    -------
    one, two : (E,) int64, the two faces (edge ``k_one`` of ``one`` runs u → v, edge
        ``k_two`` of ``two`` runs v → u)
    k_one, k_two : (E,) int64
    """
    start = faces.reshape(-1)
    end = faces[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(start, end) * (int(faces.max()) + 1) + np.maximum(start, end)
    # half-edges grouped by (root, edge): faces come sorted by root, so the keys come
    # nearly sorted (and sort fast) when the root's rank leads them
    rank = np.repeat(np.concatenate([[0], np.cumsum(roots[1:] != roots[:-1])]), 3)
    span = int(key.max()) + 1
    if int(rank[-1]) < (np.iinfo(np.int64).max - span) // span:
        order = np.argsort(rank * span + key, kind="stable")
    else:
        order = np.lexsort((key, rank))
    key, rank = key[order], rank[order]
    same = (key[1:] == key[:-1]) & (rank[1:] == rank[:-1])
    # exactly two half-edges: a match whose neighbours on both sides do not match
    alone = np.ones(len(same) + 2, dtype=bool)
    alone[1:-1] = ~same
    pair = np.flatnonzero(same & alone[:-2] & alone[2:])
    # the earlier half-edge of a pair first; pairs come root by root (a face's edges
    # all lie in its root, so only their order within a root matters: by edge there)
    first = np.minimum(order[pair], order[pair + 1])
    second = np.maximum(order[pair], order[pair + 1])
    opposite = start[first] == end[second]
    first, second = first[opposite], second[opposite]
    return first // 3, second // 3, first % 3, second % 3
