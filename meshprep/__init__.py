"""meshprep: make cheap polynomial normalization of interpolated normals safe.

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

__version__ = "0.1.0"
