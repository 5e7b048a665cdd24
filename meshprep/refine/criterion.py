"""The criterion: what every triangle must meet, and the two seams where it grows.

A triangle meets Θ when every edge's end normals have a dot product ≥ Θ in every
*normal set* (:class:`Criterion`): the mesh's own normals, as given and as stored, and
the normals of each pose it is drawn in. The split decision (:func:`edges_failing`), the
rounds' cos φ, the flips' new diagonals and the polygon programme's chords all ask this
one object.

Seams
    Poses: the normal sets besides the mesh's own come from the caller's
    ``pose_normals`` hook (:func:`_normal_sets`, once per round, for every vertex so
    far; :class:`meshprep.pipeline._PoseHook` computes only the vertices added since its
    last call). Every check is made on the faces it is given only: the rounds pass the
    faces that are new since the last round, the passes after the rounds only the
    descendants they change, so a hook that evaluates only touched faces or vertices
    across poses plugs in here without the rest of the refiner knowing.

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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from meshprep.analysis import EDGE_CORNERS, face_cos_phi, face_edge_dots
from meshprep.export import reader_normals
from meshprep.mesh import Mesh

if TYPE_CHECKING:
    from meshprep.refine.vertices import Vertices

#: Most a dot product of two float32-rounded unit vectors moves by their rounding (2⁻²³).
FLOAT32_DOT_ERROR = 2.0 ** -23

#: Values (dots, cos φ) in ``[Θ, Θ + STORED_DOT_WINDOW)`` are recomputed in the stored
#: forms: rounding to float32 moves a dot by at most 2⁻²³, rescaling by less than 2⁻²², and
#: a float32 normalization by less than 21·2⁻²⁴ (:data:`meshprep.export.READER_SPREAD`).
STORED_DOT_WINDOW = 2.0**-19


@dataclass(frozen=True)
class Criterion:
    """What a triangle must meet this round: Θ in every normal set, the first as stored too.

    Attributes
    ----------
    normal_sets : (V, 3) float64 normal sets of the vertices so far: the mesh's own
        first, then one per pose (:func:`_normal_sets`)
    theta : Θ
    check_stored : whether the mesh's own normals can differ from their stored forms
        (:func:`_stored_forms`); without it the stored checks are skipped
    """

    normal_sets: Sequence[np.ndarray]
    theta: float
    check_stored: bool

    @property
    def normals(self) -> np.ndarray:
        """(V, 3) float64, the mesh's own normals."""
        return self.normal_sets[0]

    @property
    def posed(self) -> Sequence[np.ndarray]:
        """The pose normal sets, (V, 3) float64 each."""
        return self.normal_sets[1:]

    def cos_phi(self, faces: np.ndarray) -> np.ndarray:
        """(F,) float64 cos φ of the (F, 3) int64 ``faces``: the smallest over every
        normal set, the first as stored too (:func:`_lowered_to_stored`)."""
        cos_phi = face_cos_phi(self.normals, faces)[0]
        if self.check_stored:
            cos_phi = _lowered_to_stored(cos_phi, self.normals, faces, self.theta)
        for normal_set in self.posed:
            cos_phi = np.minimum(cos_phi, face_cos_phi(normal_set, faces)[0])
        return cos_phi

    def edges_failing(self, faces: np.ndarray) -> np.ndarray:
        """(F, 3) bool: edge k of each of the (F, 3) int64 ``faces`` fails Θ."""
        dots = face_edge_dots(self.normals, faces)
        if self.check_stored:
            dots = _lowered_to_stored(dots, self.normals, faces, self.theta)
        posed_dots = [face_edge_dots(posed, faces) for posed in self.posed]
        return edges_failing([dots, *posed_dots], self.theta)

    def lowered(self, dots: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """The mesh's own normals' ``dots`` of the vertex pairs ``first``, ``second`` (int
        arrays shaped like ``dots``) lowered to their stored forms' where that matters."""
        if not self.check_stored:
            return dots
        return _lowered_pairs(dots, self.theta, self.normals, first, second)

    def pair_dots(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """(K,) float64: the smallest dot of the (K,) int64 vertex pairs' normals over
        every normal set, the mesh's own as stored too."""
        dots = self.lowered(np.einsum("ij,ij->i", self.normals[first], self.normals[second]),
                            first, second)
        for normal_set in self.posed:
            dots = np.minimum(dots, np.einsum("ij,ij->i", normal_set[first], normal_set[second]))
        return dots


def _normal_sets(vertices: Vertices, pose_normals: Callable[[Mesh], np.ndarray] | None
                 ) -> list[np.ndarray]:
    """The (V, 3) normal sets Θ must hold in: the mesh's own, then each pose's (the
    ``pose_normals`` hook of :func:`~meshprep.refine.refine`, called with the vertices so
    far as a mesh without faces)."""
    if pose_normals is None:
        return [vertices.normals]
    current = Mesh(positions=vertices.positions, faces=np.empty((0, 3), dtype=np.int64),
                   normals=vertices.normals, attributes=vertices.attributes)
    return [vertices.normals, *pose_normals(current)]


def _cos_phi(normal_sets: Sequence[np.ndarray], faces: np.ndarray, theta: float,
             check_stored: bool) -> np.ndarray:
    """(F,) cos φ of ``faces``: the smallest over every normal set, the first (the mesh's
    own) as stored too (:func:`_lowered_to_stored`)."""
    cos_phi = face_cos_phi(normal_sets[0], faces)[0]
    if check_stored:
        cos_phi = _lowered_to_stored(cos_phi, normal_sets[0], faces, theta)
    for normal_set in normal_sets[1:]:
        cos_phi = np.minimum(cos_phi, face_cos_phi(normal_set, faces)[0])
    return cos_phi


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
