"""The criterion: what every triangle must meet, and the two seams where it grows.

A triangle meets Θ when every edge's end normals have a dot product ≥ Θ in every
*normal set* (:class:`Criterion`): the mesh's own normals, as given and as stored, and
the normals of each pose it is drawn in. The split decision (:func:`edges_failing`), the
rounds' cos φ, the flips' new diagonals and the polygon programme's chords all ask this
one object.

Seams
    Poses: the normal sets besides the mesh's own come from the caller's
    ``pose_normals`` hook (:func:`pose_sets`, once per round, for every vertex so far):
    an array of sets, or :class:`NormalSets` that evaluate the normals of the vertices a
    check asks for, a block of poses at a time (:class:`meshprep.poses.PoseNormals`:
    nothing of P × V is held). Every check is made on the faces it is given only: the
    rounds pass the faces that are new since the last round, the passes after the
    rounds only the descendants they change, so only touched faces are evaluated across
    poses, and each check runs over all sets of a block at once
    (:meth:`Criterion.lowest`), not set by set. Posed values near Θ are lowered to what
    a tag states of them (:func:`_as_read`), so that the tag meets the Θ asked.

    Stored normals: :func:`_stored_forms` lists the forms the mesh's own normals take as
    a reader sees them (float32, and float32 scaled to unit length). Every dot and cos φ
    that could pass in float64 and fail in a stored form is lowered to the stored one
    (:func:`_lowered_to_stored`, :func:`_lowered_pairs`); only values within
    :data:`STORED_DOT_WINDOW` above Θ are recomputed. Quantized encodings
    (:mod:`meshprep.quantize`) enter as one more normal set through the same hook
    (:func:`meshprep.pipeline.refine_meshes` appends the normals as a reader decodes
    them), which every check already covers; one could instead be one more entry of
    :func:`_stored_forms`, with the window widened to its largest change of a dot and
    ``check_stored`` set for inputs it changes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from meshprep.analysis import EDGE_CORNERS, face_cos_phi, face_edge_dots
from meshprep.export import READER_SPREAD, reader_normals
from meshprep.mesh import Mesh
from meshprep.normals import as_float32, unit_length
from meshprep.poses import BLOCK_BYTES, turned_dots

if TYPE_CHECKING:
    from meshprep.refine.vertices import Vertices

#: Most a dot product of two float32-rounded unit vectors moves by their rounding (2⁻²³).
FLOAT32_DOT_ERROR = 2.0 ** -23

#: Values (dots, cos φ) in ``[Θ, Θ + STORED_DOT_WINDOW)`` are recomputed in the stored
#: forms: rounding to float32 moves a dot by at most 2⁻²³, rescaling by less than 2⁻²², and
#: a float32 normalization by less than 21·2⁻²⁴ (:data:`meshprep.export.READER_SPREAD`).
STORED_DOT_WINDOW = 2.0**-19


class NormalSets(Protocol):
    """Normal sets of a mesh's vertices (one per pose), given a block of sets at a time.

    Posed sets may also say which vertices every pose maps alike, and how far apart it can
    turn their normals (``rigid``, as :meth:`meshprep.poses.PoseNormals.rigid`): rows of
    those are bounded from rest where the bound clears Θ (:func:`_rigid_bounds`)."""

    def blocks(self, vertices: np.ndarray, rows: int) -> Iterator[np.ndarray]:
        """(B, K, 3) float64 normals of the (K,) int64 ``vertices`` in consecutive blocks
        of B sets, all sets in all; ``rows``: how many normals per set the caller gathers
        from each block (to size blocks)."""
        ...

    def take(self, kept: np.ndarray) -> NormalSets:
        """The sets of the vertices ``kept`` (int64 indices), in that order."""
        ...

    #: The sets are posed normals: a tag measures them in the stored and unit forms and
    #: bounds the float32 normalizations by :data:`meshprep.export.READER_SPREAD`
    #: (:func:`meshprep.poses.pose_minima`), so values near Θ are lowered to that (:func:`_as_read`).
    as_read: bool


@dataclass(frozen=True)
class ArraySets:
    """:class:`NormalSets` held as arrays: ``sets`` a (S, V, 3) float64 array or a sequence
    of (V, 3) float64 arrays; ``as_read``: as :class:`NormalSets` (posed normals);
    ``turns``: where the sets are poses, what :meth:`meshprep.poses.PoseNormals.rigid`
    says of all V vertices (for :meth:`rigid`)."""

    sets: Sequence[np.ndarray] | np.ndarray
    as_read: bool = False
    turns: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def rigid(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``turns`` of the (K,) int64 ``vertices`` (None without)."""
        return None if self.turns is None else tuple(part[vertices] for part in self.turns)

    def blocks(self, vertices: np.ndarray, rows: int) -> Iterator[np.ndarray]:
        step = max(1, BLOCK_BYTES // (24 * (len(vertices) + 2 * rows) + 1))
        for first in range(0, len(self.sets), step):
            part = self.sets[first:first + step]
            yield (part[:, vertices] if isinstance(part, np.ndarray)
                   else np.stack([normals[vertices] for normals in part]))

    def take(self, kept: np.ndarray) -> ArraySets:
        return ArraySets([normals[kept] for normals in self.sets], self.as_read, self.rigid(kept))


@dataclass(frozen=True)
class Criterion:
    """What a triangle must meet this round: Θ in every normal set, the first as stored too.

    Attributes
    ----------
    normal_sets : (V, 3) float64 normal sets of the vertices so far: the mesh's own
        first, then any more (e.g. its unit-length scaling, as :func:`meshprep.simplify.simplify` gives)
    theta : Θ
    check_stored : whether the mesh's own normals can differ from their stored forms
        (:func:`_stored_forms`); without it the stored checks are skipped
    posed : more normal sets, given in blocks (:func:`pose_sets`: the poses)
    """

    normal_sets: Sequence[np.ndarray]
    theta: float
    check_stored: bool
    posed: Sequence[NormalSets] = ()

    @property
    def normals(self) -> np.ndarray:
        """(V, 3) float64, the mesh's own normals."""
        return self.normal_sets[0]

    @property
    def more(self) -> list[NormalSets]:
        """Every normal set besides the mesh's own, as :class:`NormalSets`."""
        held = [ArraySets(self.normal_sets[1:])] if len(self.normal_sets) > 1 else []
        return held + list(self.posed)

    def cos_phi(self, faces: np.ndarray, decisions: bool = False) -> np.ndarray:
        """(F,) float64 cos φ of the (F, 3) int64 ``faces``: the smallest over every
        normal set, the first as stored too (:func:`_lowered_to_stored`). ``decisions``:
        the caller asks only which faces meet Θ, so faces failing on the mesh's own
        normals are not posed (their values are then bounds below)."""
        cos_phi = face_cos_phi(self.normals, faces)[0]
        if self.check_stored:
            cos_phi = _lowered_to_stored(cos_phi, self.normals, faces, self.theta)
        ignored = np.broadcast_to((cos_phi < self.theta)[:, None], faces.shape) if decisions else None
        low = self.lowest(faces, _edge_dots, ignored=ignored, own=None if decisions else cos_phi)
        if low is not None:  # (as face_cos_phi: a rounding below -1 is -1)
            cos_phi = np.minimum(cos_phi, np.maximum(low.min(axis=1), -1.0))
        return cos_phi

    def edges_failing(self, faces: np.ndarray) -> np.ndarray:
        """(F, 3) bool: edge k of each of the (F, 3) int64 ``faces`` fails Θ."""
        dots = face_edge_dots(self.normals, faces)
        if self.check_stored:
            dots = _lowered_to_stored(dots, self.normals, faces, self.theta)
        low = self.lowest(faces, _edge_dots, ignored=dots < self.theta)
        return edges_failing([dots] if low is None else [dots, low], self.theta)

    def lowered(self, dots: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """The mesh's own normals' ``dots`` of the vertex pairs ``first``, ``second`` (int
        arrays shaped like ``dots``) lowered to their stored forms' where that matters."""
        if not self.check_stored:
            return dots
        return _lowered_pairs(dots, self.theta, self.normals, first, second)

    def pair_dots(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """(K,) float64: the smallest dot of the (K,) int64 vertex pairs' normals over
        every normal set, the mesh's own as stored too; where the mesh's own dot fails Θ
        already, a bound below it (the pair is not posed: it fails all the same)."""
        dots = self.lowered(np.einsum("ij,ij->i", self.normals[first], self.normals[second]),
                            first, second)
        low = self.lowest(np.stack([first, second], axis=1),
                          lambda pairs: np.einsum("ij,ij->i", pairs[:, 0], pairs[:, 1]),
                          ignored=dots < self.theta)
        return dots if low is None else np.minimum(dots, low)

    def lowest(self, index: np.ndarray, measure: Callable[[np.ndarray], np.ndarray],
               ignored: np.ndarray | None = None, own: np.ndarray | None = None
               ) -> np.ndarray | None:
        """The smallest over every normal set but the mesh's own of ``measure`` of the
        normals of the vertices ``index`` (None: no such set), all sets of a block at once.

        Parameters
        ----------
        index : (N, …) int64 vertex indices
        measure : maps (M, …, 3) float64 gathered normals (the N rows of each set of a
            block stacked) to (M, …) values, row by row: dot products of pairs of them
            (so that rows posed rigidly can be bounded from rest, :func:`_rigid_bounds`)
        ignored : (N, …) bool, values the caller fails on the mesh's own normals already:
            only a lower bound of those is given where that saves posing their rows
        own : (N,) float64, where the caller takes each row's smallest value and then the
            smaller of that and this (cos φ) and reads only whether each meets Θ, its
            sign and the smallest of all: rows whose result none of that can change are
            given as bounds (:func:`_rigid_bounds`)

        Returns
        -------
        (N, …) float64, what ``measure`` gives for one set
        """
        if not self.more:
            return None
        if not len(index):
            return measure(np.zeros((0, *index.shape[1:], 3)))
        low = None
        for sets in self.more:
            least, posed = _rigid_bounds(sets, index, measure, self.theta, ignored, own)
            if len(posed):
                least[posed] = self._least(sets, index[posed], measure)
            low = least if low is None else np.minimum(low, least)
        return low

    def _least(self, sets: NormalSets, index: np.ndarray,
               measure: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """:meth:`lowest` over the sets of ``sets`` alone, every one evaluated."""
        used, local = np.unique(index, return_inverse=True)
        local = local.reshape(index.shape)
        low = None
        for block in sets.blocks(used, index.size):
            # (np.take gives the (B, N, …, 3) gather C-ordered: stacking B and N is free)
            gathered = np.take(block, local, axis=1).reshape(-1, *index.shape[1:], 3)
            values = measure(gathered)
            if sets.as_read:
                values = _as_read(values, gathered, measure, self.theta)
            least = values.reshape(len(block), len(index), *values.shape[1:]).min(axis=0)
            low = least if low is None else np.minimum(low, least)
        return low


#: What a bound from the rest normals (:func:`_rigid_bounds`) must clear above Θ: the
#: stored forms' window, so that the posed values are left as they are (:func:`_as_read`),
#: and 1e-7 for the rounding of the values and of the bound itself.
_RIGID_MARGIN = STORED_DOT_WINDOW + 1e-7


def _rigid_bounds(sets: NormalSets, index: np.ndarray,
                  measure: Callable[[np.ndarray], np.ndarray], theta: float,
                  ignored: np.ndarray | None = None, own: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Lower bounds of ``measure`` over the sets of ``sets`` for the rows of ``index`` that
    need no posing, and the rows left to evaluate in every set.

    A row whose vertices every pose maps by one matrix (:func:`meshprep.poses.rigid_turns`)
    has each of its posed dots within ``[cos(α + turn), cos(max(α − turn, 0))]``, ``α``
    the angle at rest. A row is bounded (not posed) where what the caller reads of it is
    the same for any value in there, less :data:`_RIGID_MARGIN` (the float32 forms'
    window, :func:`_as_read`, and rounding):

    - every value's lower end clears max(Θ, 0), or the value is ``ignored``: it passes
      (or the caller fails it anyway);
    - with ``own`` (cos φ: the caller takes the smaller of ``own`` and the row's
      smallest value, and reads whether it meets Θ, its sign and the least over all
      rows), also a row whose ``own`` fails Θ, whose sign is settled (``own`` below 0,
      or every lower end above it) and whose lower end is above the least upper end of
      all rows (so it is not the least).

    Other rows (and all rows of other sets) are evaluated; where nothing better is known a
    bound is -1. So every decision and reported least is the one an evaluation gives, and
    the bounds, below the exact values, stand for them.

    Returns
    -------
    least : (N, …) float64, the bounds (filled where a row is not evaluated)
    posed : (R,) int64 rows of ``index`` to evaluate in every set
    """
    count = len(index)
    shape = measure(np.zeros((0, *index.shape[1:], 3))).shape[1:]
    least = np.full((count, *shape), -1.0)
    needed = np.ones((count, *shape), dtype=bool) if ignored is None else ~ignored
    rigid = getattr(sets, "rigid", None)
    found = None
    if rigid is not None:
        used, local = np.unique(index, return_inverse=True)
        found = rigid(used)
    if found is not None:
        local = local.reshape(count, -1)
        group, turn, unit = found
        groups = group[local]
        rows = np.flatnonzero((groups == groups[:, :1]).all(axis=1) & (groups[:, 0] >= 0))
        if len(rows):
            rest = measure(np.take(unit, local[rows], axis=0).reshape(len(rows), *index.shape[1:], 3))
            lower, upper = turned_dots(rest, turn[local[rows, 0]].reshape(-1, *([1] * len(shape))))
            least[rows] = lower
            needed[rows] &= lower < max(theta, 0.0) + _RIGID_MARGIN
            if own is not None:
                flat = lower.reshape(len(rows), -1)
                upper = upper.reshape(len(rows), -1)
                ceiling = own.copy()  # each row's result is at most this
                ceiling[rows] = np.minimum(ceiling[rows], upper.min(axis=1))
                low = flat.min(axis=1) - _RIGID_MARGIN
                settled = ((own[rows] < theta) & ((own[rows] < 0) | (low >= 0))
                           & (np.minimum(own[rows], low) > ceiling.min()))
                needed[rows[settled]] = False
    return least, np.flatnonzero(needed.reshape(count, -1).any(axis=1))


def _edge_dots(corners: np.ndarray) -> np.ndarray:
    """(M, 3) dots of the (M, 3, 3) corner normals' edges, column k for edge k, as
    :func:`meshprep.analysis.face_edge_dots` and :func:`face_cos_phi` compute them."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    return np.stack([np.einsum("ij,ij->i", a, b), np.einsum("ij,ij->i", b, c),
                     np.einsum("ij,ij->i", c, a)], axis=1)


#: Dots of unit vectors summed in another order (or with a fused multiply-add) differ by
#: less than this: :func:`_as_read` keeps it below the tag's own sums.
_SUM_SLACK = 2.0**-48


def _as_read(values: np.ndarray, gathered: np.ndarray, measure: Callable[[np.ndarray], np.ndarray],
             theta: float) -> np.ndarray:
    """``values`` = ``measure(gathered)`` of posed normals, those in ``[Θ, Θ +
    STORED_DOT_WINDOW)`` lowered to what a tag states of them: the lowest over the normals
    as computed, rounded to float32, and each scaled to unit length, less
    :data:`~meshprep.export.READER_SPREAD` (the float32 normalizations'), so that a face
    passing here is tagged at Θ or more (:func:`meshprep.poses.pose_minima`). The forms
    move a dot by less than 2⁻²¹ and 2⁻¹⁹ − 2⁻²¹ − READER_SPREAD = 3·2⁻²⁴, so values above
    the window are tagged above Θ as they are."""
    near = (values >= theta) & (values < theta + STORED_DOT_WINDOW)
    rows = near.reshape(len(values), -1).any(axis=1)
    if not rows.any():
        return values
    values = values.copy()
    chosen, read = gathered[rows], values[rows]
    single = as_float32(chosen)
    for form in (single, unit_length(chosen), unit_length(single)):
        read = np.minimum(read, measure(form))
    values[rows] = np.where(near[rows], read - (READER_SPREAD + _SUM_SLACK), values[rows])
    return values


def pose_sets(vertices: Vertices, pose_normals: Callable[[Mesh], object] | None
              ) -> list[NormalSets]:
    """The pose normal sets Θ must hold in besides the mesh's own: the ``pose_normals``
    hook of :func:`~meshprep.refine.refine`, called with the vertices so far as a mesh
    without faces; it gives a (P, V, 3) float64 array or a list of :class:`NormalSets`."""
    if pose_normals is None:
        return []
    current = Mesh(positions=vertices.positions, faces=np.empty((0, 3), dtype=np.int64),
                   normals=vertices.normals, attributes=vertices.attributes)
    found = pose_normals(current)
    return [ArraySets(found)] if isinstance(found, np.ndarray) else list(found)


def edges_failing(dots: Sequence[np.ndarray], theta: float) -> np.ndarray:
    """The split decision: an edge fails when its end normals' dot is below Θ in any set.

    Parameters
    ----------
    dots : one (F, 3) float64 array per normal set (so far one: the normals, lowered to
        their float32 rounding's dots where those are smaller), column k for edge k
    theta : Θ

    Returns
    -------
    fails : (F, 3) bool
    """
    fails = dots[0] < theta
    for more in dots[1:]:
        fails |= more < theta
    return fails


def _lowered_to_stored(values: np.ndarray, normals: np.ndarray, faces: np.ndarray,
                       theta: float) -> np.ndarray:
    """Dots (or cos φ) lowered to those of the normals as stored where that matters.

    As stored: rounded to float32, and those rounded normals scaled back to unit length
    (what a shader that normalizes its inputs sees; the tags check both,
    :func:`meshprep.export.achieved_theta`). Rounding moves a dot of unit vectors by at
    most 2⁻²³ (relative rounding 2⁻²⁴ per component, Cauchy–Schwarz) and rescaling by
    less than 2⁻²² more, so only values in ``[Θ, Θ + 2⁻²¹)`` can pass in float64 and fail
    as stored; only those are recomputed.

    Parameters
    ----------
    values : (F, 3) edge dots (:func:`face_edge_dots`) or (F,) cos φ of ``faces``
    normals : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    values : the same shape, each the smallest of its float64 and stored values
    """
    if values.ndim == 1:
        near = (values >= theta) & (values < theta + STORED_DOT_WINDOW)
        if not near.any():
            return values
        values = values.copy()
        rows = faces[near]
        used, local = np.unique(rows, return_inverse=True)
        for stored in _stored_forms(normals[used]):
            values[near] = np.minimum(values[near],
                                      face_cos_phi(stored, local.reshape(-1, 3))[0])
        return values
    return _lowered_pairs(values, theta, normals, faces[:, EDGE_CORNERS[:, 0]],
                          faces[:, EDGE_CORNERS[:, 1]])


def _lowered_pairs(dots: np.ndarray, theta: float, normals: np.ndarray, first: np.ndarray,
                   second: np.ndarray) -> np.ndarray:
    """Dots of the vertex pairs ``first``, ``second`` (int arrays shaped like ``dots``)
    lowered to those of their normals as stored, where that can matter: only dots in
    ``[Θ, Θ + STORED_DOT_WINDOW)`` (:func:`_lowered_to_stored`)."""
    near = np.nonzero((dots >= theta) & (dots < theta + STORED_DOT_WINDOW))
    if not len(near[0]):
        return dots
    dots = dots.copy()
    ends = np.stack([first[near], second[near]], axis=1)  # (K, 2) vertex pairs
    for stored in _stored_forms(normals[ends]):  # (K, 2, 3)
        dots[near] = np.minimum(dots[near], np.einsum("ij,ij->i", stored[:, 0], stored[:, 1]))
    return dots


def _stored_forms(normals: np.ndarray) -> tuple[np.ndarray, ...]:
    """``normals`` (float64, any leading shape, last axis 3) as every reader model of a tag
    other than the float64 values themselves holds them (:func:`meshprep.export.reader_normals`:
    rounded to float32, scaled to unit length, normalized in float32 with and without FMA),
    each float64 of the same shape: what Θ holds in is what the tag states."""
    flat = normals.reshape(-1, 3)
    return tuple(form.reshape(normals.shape) for name, form in reader_normals(flat)
                 if name != "stored")
