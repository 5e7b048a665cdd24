"""Limits: what cannot be reached is refused before any work, and what would not fit
(faces, memory) before a round allocates it.

The face limit is ``max_faces``, or by default :func:`default_max_faces`: a multiple of
the input's faces, but no more than a share of the memory available holds.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from meshprep.analysis import face_edge_dots
from meshprep.errors import MeshprepError
from meshprep.normals import as_float32
from meshprep.refine.criterion import FLOAT32_DOT_ERROR

try:
    import resource
except ImportError:  # not on Windows: no RLIMIT_AS there
    resource = None  # type: ignore[assignment]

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

#: How far :func:`_least_faces` lowers Θ (normals of length 1 ± 2⁻²² and float32 dot
#: rounding move a dot by less than 2⁻²⁰), and what it adds to a midpoint piece's angle
#: (the float32 rounding of each cut's normal, about 1e-7 rad, over up to 64 rounds).
LEAST_FACES_MARGIN = 2.0 ** -20
LEAST_FACES_SLACK = 1e-5

#: Most measurements of a face in a pose (poses × faces) that one refinement or one
#: inspection of a mesh may plan for: every face is measured in every pose it is drawn
#: in, a few million a second on one core (``benchmarks/bench_scene_scale.py``), so this
#: is half an hour or more.
MAX_POSE_WORK = 10**10

#: Where the cgroup file systems and /proc are mounted (:func:`available_memory`).
CGROUP_ROOT = Path("/sys/fs/cgroup")
PROC = Path("/proc")

#: A cgroup v1 memory limit at or above this is "no limit" (v1 writes 2⁶³ less a page).
NO_CGROUP_LIMIT = 2**62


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


def _least_faces(normals: np.ndarray, faces: np.ndarray, theta: float, dyadic: bool) -> int:
    """A lower bound of the faces that ``faces`` become, refined until they meet Θ.

    Each edge of angle ψ between its end normals ends in pieces that each meet Θ, so of
    angle at most ``arccos Θ``, and whose angles add up to at least ψ (the triangle
    inequality of angles): at least ``k = ⌈ψ / arccos Θ⌉`` pieces; ``dyadic`` (every cut
    a midpoint: well-shaped, curved positions, no odd cuts) ``2^⌈log₂ k⌉``, since each
    piece is then a ``2^-d`` part of the arc. A face whose edges end in ``m`` pieces in
    all becomes at least ``m - 2`` triangles, whatever happens inside it. Θ is lowered
    by a margin that covers normals of any accepted length and float32 rounding, so the
    bound never exceeds what refinement reaches.

    Parameters
    ----------
    normals : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    faces : at least ``F``; ``F`` for Θ ≤ 0, where no bound is taken
    """
    if theta <= 0.0 or not len(faces):
        return len(faces)
    lengths = np.linalg.norm(normals, axis=1)
    longest = max(float(lengths.max()), 1.0 + FLOAT32_DOT_ERROR)
    lowered = theta / (longest * longest) - LEAST_FACES_MARGIN
    if lowered <= 0.0:
        return len(faces)
    unit = normals / np.maximum(lengths, 1e-300)[:, None]
    dots = face_edge_dots(unit, faces)
    pieces = np.ones(dots.shape)
    longer = dots < lowered  # the others need one piece
    angles = np.arccos(np.clip(dots[longer], -1.0, 1.0))
    if dyadic:
        # a midpoint of normals of lengths 1 ± ε parts the arc within a factor 1 ± ε;
        # later cuts (float32 unit normals) add their rounding only
        skew = 1.0 - float(np.abs(lengths - 1.0).max()) - FLOAT32_DOT_ERROR
        ratio = angles * skew / (math.acos(lowered) + LEAST_FACES_SLACK)
        pieces[longer] = np.exp2(np.ceil(np.log2(np.maximum(ratio, 1.0)) - 1e-9))
    else:
        pieces[longer] = np.maximum(np.ceil(angles / math.acos(lowered) - 1e-9), 1.0)
    return int(np.maximum(pieces.sum(axis=1) - 2, 1).sum())


def _least_faces_by_area(normals: np.ndarray, faces: np.ndarray, theta: float
                         ) -> tuple[int, str]:
    """A lower bound of the faces the whole mesh ``faces`` becomes, refined until every
    face meets Θ, from the solid angle its normals span; and the reason, for messages.

    Each face's corner normals span a spherical triangle of signed solid angle Ω. A cut
    puts its new normal on the arc between its edge's end normals (the normalized blend:
    :meth:`meshprep.refine.vertices.Vertices.append`), so splits keep the sum of Ω over
    the faces; so do flips and re-triangulations, which keep the boundary of what they
    replace. A face meeting Θ has every side at most ``a = arccos Θ``, so spans at most
    the equilateral triangle of side ``a``: at least ``|Σ Ω| / Ω(a)`` faces, whatever
    the cuts. Θ is lowered and ``a`` widened as :func:`_least_faces` does (normals of any
    accepted length, float32 rounding of the cuts). Taken where every face's corner
    normals are pairwise less than 90° apart (all in an open hemisphere, where solid
    angles add); otherwise the bound is 0.

    Parameters
    ----------
    normals : (V, 3) float64; faces : (F, 3) int64, every face of the mesh

    Returns
    -------
    faces : the bound (0: none taken); reason : what it counts
    """
    lengths = np.linalg.norm(normals, axis=1)
    if theta <= 0.0 or not len(faces) or not lengths.min() > 0.0:
        return 0, ""
    longest = max(float(lengths.max()), 1.0 + FLOAT32_DOT_ERROR)
    lowered = theta / (longest * longest) - LEAST_FACES_MARGIN
    unit = normals / lengths[:, None]
    if lowered <= 0.0 or not (face_edge_dots(unit, faces) > 0.0).all():
        return 0, ""
    a, b, c = unit[faces[:, 0]], unit[faces[:, 1]], unit[faces[:, 2]]
    # (Van Oosterom and Strackee's solid angle of a triangle, signed by its winding)
    spanned = abs(float(np.sum(2.0 * np.arctan2(
        np.einsum("ij,ij->i", a, np.cross(b, c)),
        1.0 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c)
        + np.einsum("ij,ij->i", c, a)))))
    side = math.acos(lowered) + LEAST_FACES_SLACK
    # (L'Huilier: tan(E/4) = √(tan(s/2) tan³((s - a)/2)), s = 3a/2, no cancellation)
    most = 4.0 * math.atan(math.sqrt(math.tan(0.75 * side) * math.tan(0.25 * side) ** 3))
    return math.ceil(spanned / most - 1e-9), (
        f"its normals span {spanned:.4g} sr, and a triangle meeting Θ at most {most:.3g} sr")


def check_pose_work(poses: int, faces: int, what: str, limit: int | None = None) -> None:
    """Refuse at once work of ``poses`` × ``faces`` face measurements over ``limit``
    (None: :data:`MAX_POSE_WORK`); ``what`` says which faces, e.g. "at least 6,556,643
    faces"."""
    limit = MAX_POSE_WORK if limit is None else limit
    if poses * faces > limit:
        raise MeshprepError(
            f"{poses:,} poses × {what} are {poses * faces:,} face measurements, more than "
            f"the limit of {limit:,}: measure fewer poses (--poses rest) or split the scene")


def _limit_error(reason: str, cos_phi: np.ndarray, theta: float) -> MeshprepError:
    """The error for a reached limit: how many triangles still fail, and the worst.

    ``cos_phi`` holds (at least) every failing face's cos φ.
    """
    failing = int(np.count_nonzero(cos_phi < theta))
    return MeshprepError(f"{reason}: {failing:,} triangles still fail, worst cos φ = "
                         f"{float(cos_phi.min()):.6f}")


def available_memory(cgroup_root: Path = CGROUP_ROOT, proc: Path = PROC) -> int:
    """Bytes of memory this process can still allocate: the smallest of what the host has
    available (``MemAvailable``), what its memory cgroup leaves (:func:`cgroup_available`)
    and what its address-space limit ``RLIMIT_AS`` leaves (:func:`rlimit_available`).

    ``cgroup_root`` and ``proc`` are where the cgroup file systems and /proc are mounted
    (parameters for tests).
    """
    bounds = [_host_available(proc / "meminfo"),
              cgroup_available(cgroup_root, proc / "self" / "cgroup"),
              rlimit_available(proc / "self" / "statm")]
    return max(0, min(bound for bound in bounds if bound is not None))


def _host_available(meminfo: Path) -> int:
    """``MemAvailable`` of ``meminfo`` (/proc/meminfo), else the free pages."""
    try:
        with open(meminfo, encoding="ascii") as lines:
            for line in lines:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def cgroup_available(root: Path, membership: Path) -> int | None:
    """Bytes the memory cgroups of this process leave, or None without a limit.

    ``membership`` (/proc/self/cgroup) names the process's cgroup: ``0::/path`` in the
    unified hierarchy (v2: ``memory.max`` and ``memory.current`` under ``root/path``),
    ``N:...memory...:/path`` in v1 (``memory.limit_in_bytes`` and
    ``memory.usage_in_bytes`` under ``root/memory/path``). Every level from there up to
    the mount's root limits it; at each, what is left is the limit less the usage, the
    inactive page cache (which the kernel reclaims before it kills) not counted as used.
    A path the mount does not show (a container without its own cgroup namespace) is
    read at the mount's root.
    """
    try:
        lines = membership.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    levels = []
    for line in lines:
        _, controllers, path = (line.split(":", 2) + ["", ""])[:3]
        if controllers == "" and (root / "cgroup.controllers").exists():
            levels.append((root, path, "memory.max", "memory.current", "inactive_file"))
        elif "memory" in controllers.split(","):
            levels.append((root / "memory", path, "memory.limit_in_bytes",
                           "memory.usage_in_bytes", "total_inactive_file"))
    left = None
    for base, path, limit_name, usage_name, cache_name in levels:
        folder = base / path.strip("/")
        if not folder.is_dir():
            folder = base
        while True:
            free = _cgroup_level(folder, limit_name, usage_name, cache_name)
            if free is not None:
                left = free if left is None else min(left, free)
            if folder == base or base not in folder.parents:
                break
            folder = folder.parent
    return left


def _cgroup_level(folder: Path, limit_name: str, usage_name: str, cache_name: str
                  ) -> int | None:
    """What one cgroup's memory limit leaves (None: no limit, or unreadable)."""
    try:
        limit_text = (folder / limit_name).read_text(encoding="ascii").strip()
        if limit_text == "max":
            return None
        limit = int(limit_text)
        usage = int((folder / usage_name).read_text(encoding="ascii").strip())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if limit >= NO_CGROUP_LIMIT:  # v1 writes "no limit" as a number near 2⁶³
        return None
    cache = 0
    try:
        for line in (folder / "memory.stat").read_text(encoding="ascii").splitlines():
            key, _, value = line.partition(" ")
            if key == cache_name:
                cache = int(value)
    except (OSError, ValueError, UnicodeDecodeError):
        pass
    return limit - max(usage - cache, 0)


def rlimit_available(statm: Path) -> int | None:
    """Bytes of address space ``RLIMIT_AS`` leaves this process (its soft limit less the
    size mapped now, from ``statm``: /proc/self/statm), or None without a limit."""
    if resource is None:
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        mapped = int(statm.read_text(encoding="ascii").split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        mapped = 0
    return soft - mapped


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
