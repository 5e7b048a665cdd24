"""Convexity analysis: per-triangle cos φ, per-edge normal dot products, summaries.

The paper (Obidnyk & Romanyuk 2013) measures a triangle's convexity as cos φ, the
cosine of the largest angle between its unit vertex normals, i.e. the smallest of the
three pairwise dot products. A triangle meets the level Θ when ``cos φ ≥ Θ``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.normals import normals_source

#: The paper's six thresholds: 0, 1/2, 3/4, 7/8, 15/16, 31/32.
PAPER_THETAS: tuple[float, ...] = (0.0, 0.5, 0.75, 0.875, 0.9375, 0.96875)

#: Edge k of a face joins corners EDGE_CORNERS[k]: edge 0 = (0, 1), 1 = (1, 2), 2 = (2, 0).
EDGE_CORNERS = np.array([[0, 1], [1, 2], [2, 0]])


def check_theta(theta: float) -> float:
    """Θ as a float if it is a finite number in [-1, 1], else a :class:`MeshprepError`."""
    try:
        if isinstance(theta, bool):
            raise TypeError
        value = float(theta)
    except (TypeError, ValueError):
        raise MeshprepError(f"theta {theta!r} is not a number: theta must be a finite number "
                            "in [-1, 1]") from None
    if not (math.isfinite(value) and -1.0 <= value <= 1.0):
        raise MeshprepError(f"theta {theta!r} is not a number in [-1, 1] (Θ must be finite)")  # as the CLI
    return value


#: Faces per block in :func:`face_cos_phi`: the gathered normals of a block stay in cache.
CHUNK_FACES = 1 << 15


def face_cos_phi(normals: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convexity of every triangle.

    Parameters
    ----------
    normals : (V, 3) float64, unit vertex normals
    faces : (F, 3) int, vertex indices

    Returns
    -------
    cos_phi : (F,) float64, the smallest pairwise dot product of the face's normals
    worst_edge : (F,) int8, which edge attains it (0 = corners 0-1, 1 = 1-2, 2 = 2-0; the
        lowest such edge on ties)
    """
    normals = np.asarray(normals, dtype=np.float64)
    count = len(faces)
    cos_phi = np.empty(count)
    worst = np.empty(count, dtype=np.int8)
    gathered = np.empty((min(count, CHUNK_FACES), 3, 3))
    # Block by block, gathering into one reused buffer: this runs at the speed of the
    # gather itself (see benchmarks/bench_analyze.py).
    for start in range(0, count, CHUNK_FACES):
        block = faces[start:start + CHUNK_FACES]
        corners = gathered[: len(block)]
        np.take(normals, block, axis=0, out=corners)
        a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
        d0 = np.einsum("ij,ij->i", a, b)
        d1 = np.einsum("ij,ij->i", b, c)
        d2 = np.einsum("ij,ij->i", c, a)
        low = np.minimum(np.minimum(d0, d1), d2)
        worst[start:start + len(block)] = np.where(d0 == low, 0, np.where(d1 == low, 1, 2))
        # opposite normals a rounding longer than 1 dot to below -1, which no cos φ is
        cos_phi[start:start + len(block)] = np.maximum(low, -1.0)
    return cos_phi, worst


def face_edge_dots(normals: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Dot products of the end normals of each face's three edges.

    Returns
    -------
    dots : (F, 3) float64, column k for edge k (see :data:`EDGE_CORNERS`)
    """
    # (a take gathers rows several times faster than indexing)
    n0, n1, n2 = (np.take(normals, faces[:, k], axis=0) for k in range(3))
    return np.stack(
        [np.einsum("ij,ij->i", n0, n1), np.einsum("ij,ij->i", n1, n2),
         np.einsum("ij,ij->i", n2, n0)],
        axis=1,
    )


def edge_dots(normals: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique (vertex-index) edges and the dot product of their end normals.

    Returns
    -------
    edges : (E, 2) int64, sorted vertex pairs, each edge once
    dots : (E,) float64
    """
    edges = np.sort(faces[:, EDGE_CORNERS].reshape(-1, 2), axis=1)
    edges = np.unique(edges, axis=0)
    return edges, np.einsum("ij,ij->i", normals[edges[:, 0]], normals[edges[:, 1]])


def halvings_needed(cos_phi_min: float, theta: float) -> int:
    """Edge halvings the worst edge needs to reach Θ: ``ceil(log2(angle / arccos Θ))``.

    Halving an edge's arc halves the angle between its end normals. Returns 0 when the
    edge already meets Θ, and -1 when no number of halvings can (Θ = 1 on a curved edge).
    """
    if cos_phi_min >= theta:
        return 0
    target = math.acos(min(1.0, max(-1.0, theta)))
    if target == 0.0:
        return -1
    angle = math.acos(min(1.0, max(-1.0, cos_phi_min)))
    return max(0, math.ceil(math.log2(angle / target)))


def summarize(
    mesh: Mesh | Sequence[Mesh],
    thetas: Sequence[float] = PAPER_THETAS,
    bins: int = 20,
) -> dict:
    """A JSON-ready summary of one mesh, or of several meshes taken together.

    Returns a dict with ``faces``, ``vertices``, ``cos_phi`` (``min``, ``mean``, ``p01``,
    ``p05``, ``p50``), ``failing`` (Θ as a decimal string -> ``count``, ``fraction``,
    ``halvings``), and ``histogram`` (``edges``, ``counts``; ``bins`` equal bins over
    [-1, 1]).
    """
    meshes = [mesh] if isinstance(mesh, Mesh) else list(mesh)
    cos_phi = np.concatenate(
        [face_cos_phi(m.normals, m.faces)[0] for m in meshes] or [np.empty(0)]
    )
    faces = int(cos_phi.size)
    if not np.isfinite(cos_phi).all():  # loaded meshes never have such normals; built ones may
        bad = int(np.count_nonzero(~np.isfinite(cos_phi)))
        raise MeshprepError(f"{bad} triangle(s) have NaN or infinite vertex normals: no cos φ")
    summary: dict = {
        "faces": faces,
        "vertices": int(sum(m.vertex_count for m in meshes)),
    }
    if faces:
        p01, p05, p50 = np.percentile(cos_phi, [1, 5, 50])
        summary["cos_phi"] = {
            "min": float(cos_phi.min()),
            "mean": float(cos_phi.mean()),
            "p01": float(p01),
            "p05": float(p05),
            "p50": float(p50),
        }
    else:
        summary["cos_phi"] = dict.fromkeys(("min", "mean", "p01", "p05", "p50"))
    summary["failing"] = {}
    for theta in thetas:
        count = int(np.count_nonzero(cos_phi < theta))
        summary["failing"][theta_key(theta)] = {
            "count": count,
            "fraction": count / faces if faces else 0.0,
            "halvings": halvings_needed(float(cos_phi.min()), theta) if faces else 0,
        }
    counts, edges = np.histogram(np.clip(cos_phi, -1.0, 1.0), bins=bins, range=(-1.0, 1.0))
    summary["histogram"] = {"edges": edges.tolist(), "counts": counts.tolist()}
    return summary


def theta_key(theta: float) -> str:
    """Θ written as the shortest decimal string that reads back to it (0.875 -> "0.875")."""
    return repr(float(theta))


def scene_report(
    meshes: Sequence[Mesh], thetas: Sequence[float] = PAPER_THETAS, bins: int = 20
) -> dict:
    """The :func:`summarize` dict for a whole scene plus how its normals were obtained.

    Adds ``normals_source`` (:func:`meshprep.normals.normals_source`, or ``"mixed"``),
    ``normals_renormalized``, ``normals_repaired`` and ``polygons_triangulated`` (counts
    from ``Mesh.info``), and ``meshes``: one such report per mesh (with its ``name``).
    """
    meshes = list(meshes)

    def one(group: Sequence[Mesh]) -> dict:
        report = summarize(group, thetas, bins)
        sources = {normals_source(m.info) for m in group}
        report["normals_source"] = sources.pop() if len(sources) == 1 else "mixed"
        for key in ("normals_computed", "normals_renormalized", "normals_repaired",
                    "polygons_triangulated"):
            report[key] = int(sum(m.info.get(key, 0) for m in group))
        return report

    report = one(meshes)
    report["meshes"] = [{"name": m.name, **one([m])} for m in meshes]
    report["warnings"] = warnings(meshes)
    return report


def warnings(meshes: Sequence[Mesh]) -> list[str]:
    """What a user must know before trusting cos φ (and any tag) for these meshes; the
    poses they are drawn in are :func:`meshprep.poses.scene_summary`'s."""
    return [f"mesh {mesh.name!r}: its meshprep tag is ignored: {mesh.info['tag_rejected']}"
            for mesh in meshes if mesh.info.get("tag_rejected")]
