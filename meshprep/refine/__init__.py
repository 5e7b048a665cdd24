"""Conforming adaptive refinement until every triangle meets ``cos φ ≥ Θ``.

Each round splits, once (see "Where an edge is cut"), every edge whose end normals have
a dot product below Θ, and re-triangulates each touched triangle by a fixed pattern (one split edge:
2 triangles, two: 3, three: 4). Untouched triangles are kept as they are.

Split vertices (seams, hard edges)
    A :class:`~meshprep.mesh.Mesh` keeps vertices split where normals or UVs differ, so
    one *geometric* edge (a pair of positions, :func:`~meshprep.mesh.position_ids`) may
    be shared by several *vertex* edges (pairs of vertex indices). A geometric edge is
    split when any of its vertex edges fails, and then on every face that has it. Each
    distinct vertex edge gets its own new vertex (split data stays split), and all new
    vertices of one geometric edge get one identical position, so the result has no
    T-junctions and a mesh that is watertight when merged by position stays watertight.

New vertex data
    The normal is the normalized blend ``(1 - t)·n_a + t·n_b`` of the end normals (for
    ``t = 1/2`` the arc midpoint: it halves the angle), rounded to float32, the
    precision glTF stores it in. Tangents (:data:`~meshprep.mesh.TANGENT_KEYS`) get the
    normalized blend of the end tangents and the handedness ``w`` of the end with the
    lower vertex index (the xyz of that end where the two tangents cancel). Skins
    (``JOINTS_n`` / ``WEIGHTS_n``): the union of both ends' joints with their blended
    weights ``(1 - t)·w_a + t·w_b`` (a joint missing at one end counts 0 there), the
    largest that fit the mesh's sets (4 per set), scaled to sum to 1
    (:mod:`meshprep.skin`; the caller puts weights stored as normalized integers on
    their grid with :func:`meshprep.skin.quantize_weights`). Every other attribute, UVs,
    colours and morph-target deltas included, the blend ``(1 - t)·a + t·b`` (the mean
    for a midpoint). Original vertices are never changed; a child face keeps its
    parent's group.

Where an edge is cut
    Curved modes and hard edges: at the midpoint (the normal's arc midpoint). Flat mode:
    an edge of angle ψ that needs an odd number ``k = ⌈ψ / arccos Θ⌉ ≥ 3`` of pieces is
    cut at ``⌊k/2⌋ / k`` of its arc, so that it ends in ``k`` equal arcs instead of the
    next power of two (3 pieces, not 4); the position and the attributes take the same
    linear parameter ``t`` as the (unnormalized) normal blend, ``(1 - t)·a + t·b``.
    The arc is measured from the end that leaves fewer edges from the cut to the
    opposite corners of the edge's faces failing Θ (:func:`~meshprep.refine.edges._better_end`; on a tie from
    the lower vertex index of the geometric edge's first vertex edge).

Positions
    ``flat``: the straight point at ``t``. ``phong``: Phong tessellation (Boubekeur &
    Alexa 2008) at the edge midpoint, ``p* - α/4 · (w_ab n_a + w_ba n_b)`` with
    ``p* = (p_a + p_b)/2`` and ``w_ab = (p_b - p_a)·n_a``. ``pn``: the midpoint of the
    cubic edge curve of PN triangles (Vlachos et al. 2001), which works out to the same
    expression with α = 1/2. A geometric edge whose vertex edges disagree on the end
    normals (a hard edge) gets the straight midpoint in every mode.

Triangles: fewest or well-shaped
    Fewer faces and better-shaped ones pull apart: a face whose edge needs 3 pieces
    either becomes a fan of thin triangles or gets more vertices. ``triangles`` picks
    the end.

    - ``"fewest"`` (the default) splits only the edges that fail Θ. Flat mode, after the
      last round, each refined input face whose rounds added vertices inside it is
      triangulated anew from the points on its edges alone (:mod:`~meshprep.refine.retriangulate`):
      the triangulation with the largest smallest angle among those whose edges all
      meet Θ, with the fewest faces possible; the inside vertices it no longer uses are
      dropped. The points on an input edge are then what Θ needs, ⌈ψ / arccos Θ⌉
      pieces, so the face count nears its lower bound (the bunny scan at Θ = 31/32:
      1.27× its faces; the bound is 1.26×). Smallest angles fall to about 0.4× the
      input's.
    - ``"well-shaped"`` also splits every refined triangle through its longest edge
      (Rivara's longest-edge closure, :func:`~meshprep.refine.patterns._longest_edge_closure`, at midpoints):
      smallest angles stay at least half the input's, in practice near the input's
      (0.98× on the bunny), at more faces (1.64× the bunny's at 31/32).

    Then (flat mode, both) one pass of Lawson flips (:mod:`~meshprep.refine.flips`) turns new
    edges between two descendants of one input face (coplanar, so the surface stays
    exactly the same) towards the Delaunay triangulation, where the new diagonal's end
    normals meet Θ; vertices are unchanged. ``Knobs(flips=False)`` leaves the patterns as
    they are.

Rules for degenerate input
    - An edge to split whose end normals (nearly) cancel (``|n_a + n_b| < 1e-3``, an
      angle above 179.94°) has no arc midpoint: :class:`MeshprepError` naming the
      vertices.
    - A triangle whose normals' blend vanishes inside it (three normals in a plane
      around it, as computed normals give two tetrahedra sharing a face) can never meet
      Θ: :class:`MeshprepError` naming the vertices, in the round that would split it.
    - A wide triangle (normals more than 90° apart, cos φ < 0) that is split at all is
      split on all three edges at their midpoints, so that no round lowers the worst
      cos φ (:mod:`~meshprep.refine.wide`).
    - Zero-area triangles, duplicate faces, repeated corners and non-manifold edges are
      refined like any other: an edge shared by three or more faces is split on all of
      them, two corners at one position share that position with every new vertex
      between them. Termination comes from the normals alone (a split leaves at most
      2/3 of an angle), never from the geometry.
    - Non-finite positions or normals, normals that are not unit length and face indices
      out of range are refused.

Normals as stored
    Every triangle meets Θ both in the normals as given and in their float32 rounding
    (what glTF and float32 PLY store): an edge is split when either dot is below Θ
    (:func:`edges_failing`), so the tags, which check both, never refuse the result.

Termination
    Every failing edge is split. A child's edges are parts of split edges (at most 2/3
    of the angle: an odd cut leaves ⌊k/2⌋ and ⌈k/2⌉ of k pieces, k ≥ 3), unsplit edges
    of the parent (which pass) or new edges inside the parent.
    While the normals of a triangle are close enough to behave like points in a plane,
    an edge from a midpoint to the opposite corner passes when the parent's two other
    edges pass, and of a two-split quadrilateral's diagonals the one taken (the larger
    normal dot) is at most √3/2 of the parent's longest failing edge, so the worst
    failing angle shrinks geometrically round by round. What cannot end is refused
    before any work: Θ = 1 on a curved mesh, Θ above :data:`MAX_REACHABLE_THETA` (beyond
    what float32 normals resolve) and input normals shorter than Θ at failing triangles.
    ``knobs.max_rounds`` and ``max_faces`` bound every other case with a
    :class:`MeshprepError`; the face limit is checked before a round allocates (its face
    count follows from the split patterns), and its default follows from the memory
    available (:func:`default_max_faces`).

Order
    New vertices are appended after the originals, round by round, in the order of
    their vertex-index pairs (less those a re-triangulation drops). An untouched input
    face keeps its index; a refined one
    gives its index to its first descendant, and its other descendants follow the
    input's faces, input face by input face (a flip keeps both faces' places). The
    output is a deterministic function of the input.

The package
    :mod:`~meshprep.refine.rounds` (the round loop, :func:`refine`),
    :mod:`~meshprep.refine.criterion` (what a triangle must meet: normal sets, poses and
    stored forms, the seams where those plug in), :mod:`~meshprep.refine.vertices` (the
    per-vertex arrays that travel together, new vertex data),
    :mod:`~meshprep.refine.edges` (which edges split, where they are cut),
    :mod:`~meshprep.refine.patterns` (split patterns, longest-edge closure),
    :mod:`~meshprep.refine.wide` (faces whose normals span more than 90°),
    :mod:`~meshprep.refine.retriangulate`, :mod:`~meshprep.refine.flips`,
    :mod:`~meshprep.refine.descendants` (the output's face order),
    :mod:`~meshprep.refine.limits` (faces, memory, what cannot be reached),
    :mod:`~meshprep.refine.shape` (shape measures) and :mod:`~meshprep.refine.options`
    (modes, :class:`Knobs`, input checks).
"""

from meshprep.refine.criterion import FLOAT32_DOT_ERROR, Criterion, edges_failing
from meshprep.refine.edges import _better_end  # noqa: F401
from meshprep.refine.limits import (
    BYTES_PER_ATTRIBUTE_COLUMN,
    BYTES_PER_OUTPUT_FACE,
    DEFAULT_FACE_FACTOR,
    MAX_REACHABLE_THETA,
    MEMORY_SHARE,
    MIN_DEFAULT_MAX_FACES,
    available_memory,
    default_max_faces,
)
from meshprep.refine.options import (
    DEFAULT_KNOBS,
    DEFAULT_MAX_ROUNDS,
    POSITION_MODES,
    TRIANGLE_MODES,
    Knobs,
)
from meshprep.refine.patterns import _longest_edge_closure  # noqa: F401
from meshprep.refine.retriangulate import _best_triangulations  # noqa: F401
from meshprep.refine.rounds import refine
from meshprep.refine.shape import (
    _longest_edges,  # noqa: F401
    angle_report,
    smallest_angles,
)

# (the private primitives above: tests check them on their own, and import them from
# here as before the package split)
__all__ = [
    "BYTES_PER_ATTRIBUTE_COLUMN",
    "BYTES_PER_OUTPUT_FACE",
    "DEFAULT_FACE_FACTOR",
    "DEFAULT_KNOBS",
    "DEFAULT_MAX_ROUNDS",
    "FLOAT32_DOT_ERROR",
    "MAX_REACHABLE_THETA",
    "MEMORY_SHARE",
    "MIN_DEFAULT_MAX_FACES",
    "POSITION_MODES",
    "TRIANGLE_MODES",
    "Criterion",
    "Knobs",
    "angle_report",
    "available_memory",
    "default_max_faces",
    "edges_failing",
    "refine",
    "smallest_angles",
]
