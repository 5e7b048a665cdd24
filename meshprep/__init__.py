"""meshprep: make cheap polynomial normalization of interpolated normals safe.

The Python API (:mod:`meshprep.api`; imported at first use, so ``import meshprep`` stays
light): :func:`load`, :func:`save`, :func:`analyze`, :func:`refine`, :func:`prepare`,
:func:`simplify`, :func:`check`, :func:`fit`, :func:`snippet`, with
:class:`RefineSettings`, :class:`MeshprepError`, :class:`Scene` and :class:`Mesh`. Each
function taking a mesh takes meshprep's Scene or Mesh, or a trimesh Trimesh or Scene, and
gives back the kind it was given.

Pipeline stages, one module each (plain functions over numpy arrays):

- :mod:`meshprep.mesh`      the in-memory mesh and scene
- :mod:`meshprep.io`        loading and saving OBJ, PLY, STL, OFF, glTF/GLB
- :mod:`meshprep.analysis`  per-triangle convexity cos φ and summaries
- :mod:`meshprep.refine`    conforming adaptive refinement until cos φ ≥ Θ
- :mod:`meshprep.approx`    coefficients of P(d) ≈ 1/sqrt(d) and proven error bounds
- :mod:`meshprep.shaders`   GLSL/HLSL/WGSL snippets of a fitted polynomial
- :mod:`meshprep.paper`     the paper's tables against recomputed values
- :mod:`meshprep.export`    the tags a refined mesh carries
- :mod:`meshprep.pipeline`  one file through refine, tag and save
- :mod:`meshprep.batch`     whole folders on a process pool or a Dask cluster
- :mod:`meshprep.render`    headless EGL rendering through moderngl
- :mod:`meshprep.measure`   measured image error and cost over Θ and methods
- :mod:`meshprep.plot`      PNG figures
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Name -> the module that defines it.
_EXPORTS = {
    **dict.fromkeys(("load", "save", "analyze", "refine", "prepare", "simplify", "check", "fit",
                     "snippet"), "meshprep.api"),
    "RefineSettings": "meshprep.pipeline",
    "MeshprepError": "meshprep.errors",
    "Scene": "meshprep.mesh",
    "Mesh": "meshprep.mesh",
}
__all__ = ["__version__", "load", "save", "analyze", "refine", "prepare", "simplify", "check", "fit",
           "snippet", "RefineSettings", "MeshprepError", "Scene", "Mesh"]

if TYPE_CHECKING:
    from meshprep.api import analyze, check, fit, load, prepare, refine, save, simplify, snippet
    from meshprep.errors import MeshprepError
    from meshprep.mesh import Mesh, Scene
    from meshprep.pipeline import RefineSettings


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'meshprep' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)


def __dir__() -> list[str]:
    return sorted(__all__)


class _Package(types.ModuleType):
    """meshprep itself, whose API names stay the API's: importing the submodule
    ``meshprep.refine`` (or ``meshprep.check``, ``meshprep.simplify``) would otherwise set
    ``meshprep.refine`` to that module, over the function (the module stays
    ``sys.modules["meshprep.refine"]``; ``importlib.import_module`` gives it)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
