"""Shared fixtures: the real meshes beside the project, and small generated ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from meshprep.mesh import Mesh

SHARED_MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"
REAL_MESHES = sorted(p.name for p in SHARED_MESHES.glob("*") if p.suffix in {".obj", ".ply", ".glb"})


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    """The folder of real public test meshes (``../shared/meshes``); required, never skipped."""
    assert SHARED_MESHES.is_dir(), f"{SHARED_MESHES} is missing: the tests need ../shared/meshes"
    return SHARED_MESHES


def corner_records(mesh: Mesh) -> np.ndarray:
    """(F*3, k) float64: every face corner's position, normal and attributes, in face order.

    Two meshes with equal corner records describe the same authored data, whatever
    their vertex order.
    """
    columns = [mesh.positions, mesh.normals] + [mesh.attributes[k] for k in sorted(mesh.attributes)]
    return np.concatenate(columns, axis=1)[mesh.faces.ravel()]


def hard_edged_quad_strip() -> Mesh:
    """Two quads folded 90° along a hard edge: the crease vertices are split by normal.

    Each side has its own vertices on the crease (same positions, different normals) and
    its own UVs, as exporters write hard edges and seams.
    """
    positions = np.array([
        [0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],      # floor, normal +z
        [0, 1, 0], [1, 1, 0], [1, 1, 1], [0, 1, 1],      # wall, normal -y
    ], dtype=float)
    normals = np.array([[0, 0, 1]] * 4 + [[0, -1, 0]] * 4, dtype=float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0], [1, 0], [1, 0.5], [0, 0.5]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    return Mesh(positions=positions, faces=faces, normals=normals, attributes={"uv": uv},
                name="strip")
