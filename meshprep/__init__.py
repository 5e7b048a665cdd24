"""meshprep: make cheap polynomial normalization of interpolated normals safe.

Pipeline stages, one module each:

- :mod:`meshprep.mesh`     the in-memory mesh (plain numpy arrays)
- :mod:`meshprep.io`       loading and saving OBJ, PLY, STL, OFF, glTF/GLB
- :mod:`meshprep.analysis` per-triangle convexity cos φ and summaries
- :mod:`meshprep.approx`   coefficients of P(d) ≈ 1/sqrt(d) and proven error bounds
- :mod:`meshprep.refine`   conforming adaptive refinement until cos φ ≥ Θ
"""

__version__ = "0.1.0"
