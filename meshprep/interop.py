"""trimesh's in-memory meshes in and out of meshprep's own, so that every function of the
Python API (:mod:`meshprep.api`) takes either and gives back the kind it was given.

A :class:`trimesh.Trimesh` becomes one :class:`~meshprep.mesh.Mesh`: its vertices and
faces as they are (``process=False`` semantics: nothing merged), its vertex normals (the
ones it was given, or those trimesh computes), its UVs and vertex colours; its tag is
``metadata["meshprep"]``. A :class:`trimesh.Scene` becomes one mesh per triangle geometry,
with every node that draws it as a pose (its world transform), so that Θ holds as the
scene is drawn; other geometry (paths, point clouds) is passed through untouched. Input is
checked as a file is (:func:`meshprep.io.accept`, which also makes a meshprep mesh's normals
unit length in place, as loading does): a bad one is a one-line
:class:`~meshprep.errors.MeshprepError` naming its kind, never an error from inside.

trimesh is imported only when a trimesh object is given.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.io import accept
from meshprep.mesh import Mesh, Scene

#: The tag's key in a trimesh object's ``metadata``.
TAG_KEY = "meshprep"
#: What the API takes, in words (for messages).
ACCEPTED = "a meshprep Scene or Mesh, or a trimesh Trimesh or Scene"

#: Turns refined, possibly tagged meshes back into what was given.
Restore = Callable[[Scene], Any]


def kind(data: object) -> str:
    """``data``'s type as a message names it: ``trimesh.Trimesh``, ``Mesh``, ``str``."""
    module = type(data).__module__.split(".")[0]
    return f"{module}.{type(data).__name__}" if module == "trimesh" else type(data).__name__


def as_scene(data: object) -> tuple[Scene, Restore]:
    """``data`` as a checked :class:`Scene`, and the function that turns a scene like it
    (same meshes, refined and tagged) back into ``data``'s kind."""
    label = kind(data)
    if isinstance(data, Scene):
        return accept(label, data), lambda scene: scene
    if isinstance(data, Mesh):
        return accept(label, Scene([data], source=label)), lambda scene: scene.meshes[0]
    if label == "trimesh.Trimesh":
        scene = accept(label, Scene([_mesh(data)], source=label))
        return scene, lambda refined: _trimesh(refined.meshes[0], data)
    if label == "trimesh.Scene":
        return _from_trimesh_scene(data, label)
    if label.startswith("trimesh."):
        raise MeshprepError(f"{label}: contains no triangle mesh ({ACCEPTED} is needed)")
    raise MeshprepError(f"{label}: not a mesh; pass {ACCEPTED}")


def as_meshes(items: list) -> tuple[list[Mesh], Callable[[list[Mesh]], list]]:
    """Each of ``items`` (meshprep or trimesh meshes) as a :class:`Mesh`, and the function that
    turns refined meshes back into the kinds given, one for one."""
    pairs = [as_scene(item) for item in items]
    for (scene, _), item in zip(pairs, items):
        if len(scene.meshes) != 1:
            raise MeshprepError(f"{kind(item)}: a list of meshes takes single meshes, not scenes")
    return ([scene.meshes[0] for scene, _ in pairs],
            lambda meshes: [restore(Scene([m])) for (_, restore), m in zip(pairs, meshes)])


def _mesh(data: Any, name: str = "") -> Mesh:
    """A trimesh.Trimesh as a :class:`Mesh` (arrays copied)."""
    attributes = {}
    visual = data.visual
    uv = getattr(visual, "uv", None)
    if visual.kind == "texture" and uv is not None and len(uv) == len(data.vertices):
        attributes["uv"] = np.array(uv, dtype=np.float64)
    elif visual.kind == "vertex":
        attributes["color"] = np.asarray(visual.vertex_colors, dtype=np.float64) / 255.0
    tags = data.metadata.get(TAG_KEY)
    return Mesh(positions=np.array(data.vertices, dtype=np.float64),
                faces=np.array(data.faces, dtype=np.int64).reshape(-1, 3),
                normals=np.array(data.vertex_normals, dtype=np.float64) if len(data.faces) else
                np.empty((0, 3)),
                attributes=attributes, name=name or str(data.metadata.get("name", "")),
                tags=dict(tags) if isinstance(tags, dict) else None,
                info={"normals_source": "trimesh"})


def _trimesh(mesh: Mesh, like: Any) -> Any:
    """``mesh`` as a trimesh.Trimesh with ``like``'s metadata and material; its tag (or none:
    an old tag says nothing of new geometry) in ``metadata["meshprep"]``."""
    import trimesh

    visual = None
    if "uv" in mesh.attributes:
        visual = trimesh.visual.TextureVisuals(uv=mesh.attributes["uv"],
                                               material=getattr(like.visual, "material", None))
    elif "color" in mesh.attributes:
        visual = trimesh.visual.ColorVisuals(
            vertex_colors=np.round(mesh.attributes["color"] * 255).astype(np.uint8))
    metadata = {key: value for key, value in like.metadata.items() if key != TAG_KEY}
    if mesh.tags is not None:
        metadata[TAG_KEY] = mesh.tags
    return trimesh.Trimesh(vertices=mesh.positions, faces=mesh.faces, vertex_normals=mesh.normals,
                           visual=visual, metadata=metadata, process=False)


def _from_trimesh_scene(data: Any, label: str) -> tuple[Scene, Restore]:
    from meshprep.poses import Pose

    names = [name for name, geometry in data.geometry.items() if kind(geometry) == "trimesh.Trimesh"]
    meshes = [_mesh(data.geometry[name], name) for name in names]
    poses: list[list[Pose]] = [[] for _ in names]
    for node in data.graph.nodes_geometry:
        matrix, geometry = data.graph[node]
        if geometry in names:
            poses[names.index(geometry)].append(Pose(
                label={"animation": None, "time": None, "node": str(node), "instance": None},
                linear=np.asarray(matrix, dtype=np.float64)[:3, :3]))
    scene = accept(label, Scene(meshes, source=label, format="trimesh", document={"poses": poses}))

    def restore(refined: Scene) -> Any:
        out = data.copy()
        for name, mesh in zip(names, refined.meshes):
            out.geometry[name] = _trimesh(mesh, data.geometry[name])
        return out

    return scene, restore
