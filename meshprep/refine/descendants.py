"""The descendants of refined input faces: their places in the output, the blocks the
passes after the rounds work in, and the new vertices no descendant uses."""

from __future__ import annotations

import numpy as np

from meshprep.refine.patterns import _gather, _rows

#: Descendants per block of edge flips and re-triangulation (whole input faces per block).
BLOCK_FACES = 1 << 15


def _blocks(roots: np.ndarray, size: int = BLOCK_FACES) -> list[tuple[int, int]]:
    """(first, stop) slices of about ``size`` faces, of whole input faces (``roots``
    sorted): they keep the temporaries of the passes after the rounds small."""
    starts = np.unique(np.searchsorted(roots, roots[::size]))
    return list(zip(starts.tolist(), [*starts[1:].tolist(), len(roots)]))


def _place_descendants(faces: np.ndarray, groups: np.ndarray, descendants: np.ndarray,
                       roots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The output faces: each refined input face's first descendant takes its index.

    Parameters
    ----------
    faces : (F, 3) int64, the input faces
    groups : (F,) int64, their groups
    descendants : (D, 3) int64, the descendants of refined input faces
    roots : (D,) int64, the input face of each descendant

    Returns
    -------
    faces : (F', 3) int64: the untouched input faces at their indices, the first
        descendant of a refined face at its index, then the other descendants, input
        face by input face
    groups : (F',) int64, each output face's group (its input face's)
    """
    order = np.argsort(roots, kind="stable")
    descendants, roots = _gather(descendants, order), roots[order]
    first = np.ones(len(roots), dtype=bool)
    np.not_equal(roots[1:], roots[:-1], out=first[1:])
    out = np.concatenate([faces, _rows(descendants, ~first)])
    out[roots[first]] = _rows(descendants, first)
    return out, np.concatenate([groups, groups[roots[~first]]])


def _drop_unused_new(faces: np.ndarray, input_vertices: int, arrays: list[np.ndarray],
                     attributes: dict[str, np.ndarray]
                     ) -> tuple[np.ndarray, list[np.ndarray], dict[str, np.ndarray]]:
    """Drop the new vertices no face uses (inside re-triangulated faces), keeping order.

    ``faces`` (D, 3) int64 hold every face that uses a new vertex; ``arrays`` and
    ``attributes`` are per-vertex. Returns them renumbered and filtered.
    """
    keep = np.zeros(len(arrays[0]), dtype=bool)
    keep[:input_vertices] = True
    keep[faces.reshape(-1)] = True
    if keep.all():
        return faces, arrays, attributes
    return ((np.cumsum(keep) - 1)[faces], [_rows(values, keep) for values in arrays],
            {key: _rows(values, keep) for key, values in attributes.items()})
