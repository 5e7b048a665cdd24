"""What :func:`~meshprep.refine.refine` accepts: its modes, its knobs, and the mesh data.

The knobs (:class:`Knobs`) are the settings a user rarely touches: how many rounds, what
part of memory the default face limit plans for, and the flat-mode passes a benchmark
switches off to measure their share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.refine.limits import BYTES_PER_OUTPUT_FACE, MEMORY_SHARE

#: Accepted values of ``position``.
POSITION_MODES = ("flat", "phong", "pn")

#: Accepted values of ``triangles``: fewest faces, or longest-edge closure for shape.
TRIANGLE_MODES = ("fewest", "well-shaped")

#: Rounds before :func:`~meshprep.refine.refine` gives up. The worst failing angle roughly halves per
#: round, so real inputs need a handful; 64 only stops inputs that can never meet Θ.
DEFAULT_MAX_ROUNDS = 64
#: Rounds in a row without the worst cos φ rising after which refinement stops: a split
#: halves the angle along an edge, so only broken data (normals a pose flips, antipodal
#: ends at one position) stalls, and each such round is wasted work.
STALL_ROUNDS = 12
#: A round's worst cos φ counts as risen when its gap to Θ is this share smaller than the
#: best gap so far (a split shrinks it far more; broken data jitters by rounding).
STALL_GAIN = 2.0**-6

#: The PN-triangle edge midpoint is the Phong tessellation one with this shape factor.
PN_SHAPE_FACTOR = 0.5

#: Largest accepted deviation of an input normal's length from 1.
UNIT_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Knobs:
    """The refiner's settings besides Θ and the modes (every default is the product's).

    Attributes
    ----------
    max_rounds : most rounds of splitting (a whole number ≥ 0)
    bytes_per_face : peak bytes per output face that the default face limit plans for
        (a caller that also writes the result passes what writing costs too)
    memory_share : the part of the memory available that the default face limit plans
        for (a batch divides it among the workers that refine side by side)
    flips : in flat mode, flip new edges inside input faces towards better-shaped
        triangles where Θ allows (:func:`meshprep.refine.flips._flip_new_edges`)
    odd_cuts : in flat mode, cut an edge that needs an odd number ``k`` of pieces at
        ``⌊k/2⌋ / k`` of its arc, so that it ends in ``k`` pieces
        (:func:`meshprep.refine.edges._edge_points`); ``False`` halves every edge
    retriangulate : with ``triangles="fewest"``, flat: triangulate refined input faces
        anew from their edge points (:mod:`meshprep.refine.retriangulate`); ``False``
        keeps the rounds' patterns
    pose_sets : how many normal sets the ``pose_normals`` hook gives (the poses): with
        the faces, the work each check costs
    max_pose_work : most pose sets × faces a refinement may plan for (None:
        :data:`meshprep.refine.limits.MAX_POSE_WORK`): more is refused at once, as faces
        over the face limit are
    """

    max_rounds: int = DEFAULT_MAX_ROUNDS
    bytes_per_face: int = BYTES_PER_OUTPUT_FACE
    memory_share: float = MEMORY_SHARE
    flips: bool = True
    odd_cuts: bool = True
    retriangulate: bool = True
    pose_sets: int = 0
    max_pose_work: int | None = None

    def __post_init__(self) -> None:
        rounds = self.max_rounds
        if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0:
            raise MeshprepError(f"max rounds {rounds!r} is not a whole number ≥ 0")


#: The product's settings.
DEFAULT_KNOBS = Knobs()


def _check_options(position: str, shape_factor: float, triangles: str) -> float:
    """Validate the options; returns the shape factor as a float."""
    if position not in POSITION_MODES:
        raise MeshprepError(f"position {position!r} is not one of {', '.join(POSITION_MODES)}")
    if triangles not in TRIANGLE_MODES:
        raise MeshprepError(f"triangles {triangles!r} is not one of {', '.join(TRIANGLE_MODES)}")
    try:
        alpha = float(shape_factor)
    except (TypeError, ValueError):
        raise MeshprepError(f"shape factor {shape_factor!r} is not a number") from None
    if not 0.0 <= alpha <= 1.0:
        raise MeshprepError(f"shape factor {shape_factor!r} is not in [0, 1]")
    return alpha


def _check_mesh(mesh: Mesh) -> None:
    """Refuse data the refiner cannot work on, naming the first offending item."""
    count = mesh.vertex_count
    if mesh.faces.size and (mesh.faces.min() < 0 or mesh.faces.max() >= count):
        face = int(np.flatnonzero(((mesh.faces < 0) | (mesh.faces >= count)).any(axis=1))[0])
        raise MeshprepError(f"face {face} refers to a vertex outside 0..{count - 1}")
    if mesh.normals.shape != mesh.positions.shape:
        raise MeshprepError(f"{len(mesh.normals)} normals for {count} vertices")
    for label, values in (("position", mesh.positions), ("normal", mesh.normals)):
        bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
        if len(bad):
            raise MeshprepError(f"{len(bad)} vertices have a non-finite {label}, "
                                f"first vertex {bad[0]}")
    lengths = np.linalg.norm(mesh.normals, axis=1)
    bad = np.flatnonzero(np.abs(lengths - 1.0) > UNIT_TOLERANCE)
    if len(bad):
        raise MeshprepError(f"{len(bad)} normals are not unit length, first vertex {bad[0]} "
                            f"(length {lengths[bad[0]]:.6g})")
    if len(mesh.face_groups) != mesh.face_count:
        raise MeshprepError(f"{len(mesh.face_groups)} face groups for {mesh.face_count} faces")
