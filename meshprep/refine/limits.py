"""Limits: what cannot be reached is refused before any work, and what would not fit
(faces, memory) before a round allocates it.

The face limit is ``max_faces``, or by default :func:`default_max_faces`: a multiple of
the input's faces, but no more than a share of the memory available holds.
"""

from __future__ import annotations

import os

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.normals import as_float32
from meshprep.refine.criterion import FLOAT32_DOT_ERROR

#: The default face limit is this many times the input's faces (but at least
#: :data:`MIN_DEFAULT_MAX_FACES`), and no more than memory holds (:func:`default_max_faces`).
DEFAULT_FACE_FACTOR = 16
MIN_DEFAULT_MAX_FACES = 100_000

#: Peak memory of :func:`~meshprep.refine.refine` per output face, bytes, plus
#: :data:`BYTES_PER_ATTRIBUTE_COLUMN` for each float column of vertex attributes. Measured
#: as the rise of the peak resident set (benchmarks/bench_refine.py ``--memory``): about
#: 220 on the bunny scan at Θ = 0.999; with margin.
BYTES_PER_OUTPUT_FACE = 320
BYTES_PER_ATTRIBUTE_COLUMN = 16

#: Share of the memory available at the start that a default face limit may plan for.
MEMORY_SHARE = 0.5

#: The largest Θ that refinement can reach with float32 normals: dots of new edges
#: converge to 1 only to within :data:`~meshprep.refine.criterion.FLOAT32_DOT_ERROR`.
MAX_REACHABLE_THETA = 1.0 - 2.0 ** -22


def _check_reachable(theta: float, normals: np.ndarray, failing: np.ndarray,
                     cos_phi: np.ndarray) -> None:
    """Refuse at once a Θ that no finite refinement of the ``failing`` faces meets.

    A split cuts an edge's angle to at most 2/3, so the dots of new edges approach the product of
    their end normals' lengths: 1 up to float32 rounding (2⁻²³ in a dot) for new
    vertices, the input's own length at an input vertex.

    Parameters
    ----------
    normals : (V, 3) float64; their float32 rounding must meet Θ too
    failing : (K, 3) int64, the faces failing Θ (K ≥ 1)
    cos_phi : the current faces' cos φ, for the message
    """
    worst = f"{int(np.count_nonzero(cos_phi < theta)):,} triangles fail, worst cos φ = " \
            f"{float(cos_phi.min()):.9f}"
    if theta == 1.0:
        raise MeshprepError(
            f"Θ = 1 cannot be reached: it needs identical normals at the corners of every "
            f"triangle, and {worst}; each split only halves an angle, so refinement would "
            f"never end (use Θ < 1, at most {MAX_REACHABLE_THETA!r})")
    if theta > MAX_REACHABLE_THETA:
        raise MeshprepError(
            f"Θ = {theta!r} cannot be reached: float32 normals resolve dot products only to "
            f"about 1.2e-7, so refinement might never end ({worst}; use Θ ≤ "
            f"{MAX_REACHABLE_THETA!r})")
    bound = theta + FLOAT32_DOT_ERROR
    if bound <= 0:
        return
    for candidate in (normals, as_float32(normals)):
        short = np.einsum("ij,ij->i", candidate, candidate) < bound * bound
        if short.any():  # rare: then only the corners of failing faces count
            at_failing = np.zeros(len(normals), dtype=bool)
            at_failing[failing.reshape(-1)] = True
            short &= at_failing
        if short.any():
            vertex = int(np.flatnonzero(short)[0])
            raise MeshprepError(
                f"Θ = {theta!r} cannot be reached: {int(short.sum())} vertices of failing "
                f"triangles have normals shorter than Θ (vertex {vertex}, length "
                f"{float(np.linalg.norm(candidate[vertex])):.9f}), and edges at them never "
                f"reach it; normalize the normals")


def _limit_error(reason: str, cos_phi: np.ndarray, theta: float) -> MeshprepError:
    """The error for a reached limit: how many triangles still fail, and the worst.

    ``cos_phi`` holds (at least) every failing face's cos φ.
    """
    failing = int(np.count_nonzero(cos_phi < theta))
    return MeshprepError(f"{reason}: {failing:,} triangles still fail, worst cos φ = "
                         f"{float(cos_phi.min()):.6f}")


def available_memory() -> int:
    """Bytes of memory available now: ``MemAvailable`` of /proc/meminfo, else free pages."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def default_max_faces(faces_in: int, bytes_per_face: int = BYTES_PER_OUTPUT_FACE,
                      memory_share: float = MEMORY_SHARE) -> int:
    """The default face limit for ``faces_in`` input faces.

    ``16 × faces_in`` (at least 100,000), but no more than ``memory_share`` of the
    memory available now holds at ``bytes_per_face`` bytes each (never below
    ``faces_in``: an input that needs no splitting always passes).
    """
    by_count = max(DEFAULT_FACE_FACTOR * faces_in, MIN_DEFAULT_MAX_FACES)
    by_memory = int(available_memory() * memory_share) // max(int(bytes_per_face), 1)
    return max(faces_in, min(by_count, by_memory))


def _check_max_faces(max_faces: int | None, faces_in: int, bytes_per_face: int,
                     memory_share: float) -> tuple[int, str]:
    """The face limit (``max_faces``, or the default) and what to do when it is reached."""
    if max_faces is None:
        limit = default_max_faces(faces_in, bytes_per_face, memory_share)
        if limit < max(DEFAULT_FACE_FACTOR * faces_in, MIN_DEFAULT_MAX_FACES):
            return limit, (f"the default limit is what {memory_share:.0%} of the "
                           f"{available_memory() / 2**30:.2f} GiB of memory available holds at "
                           f"about {bytes_per_face} bytes per face: free memory, or raise "
                           "--max-faces if you know it fits")
        return limit, (f"the default limit is {DEFAULT_FACE_FACTOR} × the input's faces: "
                       "raise --max-faces")
    if isinstance(max_faces, bool) or not isinstance(max_faces, (int, np.integer)) \
            or max_faces < 1:
        raise MeshprepError(f"max faces {max_faces!r} is not a whole number ≥ 1")
    if max_faces < faces_in:
        raise MeshprepError(f"max faces {max_faces:,} is below the input's {faces_in:,} faces")
    return int(max_faces), "raise --max-faces"
