"""glTF ``MSFT_lod``: levels of detail of a mesh as nodes of one file.

The extension (KhronosGroup/glTF, ``extensions/2.0/Vendor/MSFT_lod``) sits on the node of
the highest level; its ``ids`` name the nodes of the lower levels, best first, and the
node's ``extras.MSFT_screencoverage`` holds one switching hint per level: level ``k`` is
drawn while the object covers at least ``coverage[k]`` of the screen. It is listed in
``extensionsUsed`` only: a reader that does not know it draws level 0 and ignores the rest.

:func:`add_levels` builds such a file from level files written alone (each a GLB of the
same scene, the same materials): the level meshes' accessors are copied byte for byte, so
each level mesh keeps the tag measured on exactly its data.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping, Sequence

from meshprep.errors import MeshprepError
from meshprep.io.gltf import _BlobWriter, _references, _repack_views
from meshprep.io.gltf_checks import check_document, check_glb

EXTENSION = "MSFT_lod"
COVERAGE = "MSFT_screencoverage"
#: What a level node takes over from the node of level 0: where it is, how it is skinned
#: and morphed, and its extensions (instancing); its children, camera and animations stay
#: with level 0.
_NODE_KEYS = ("matrix", "translation", "rotation", "scale", "skin", "weights")


def unpack_glb(data: bytes) -> tuple[dict, bytes]:
    """The JSON document and BIN chunk (b"" without one) of the GLB ``data``."""
    text, blob = check_glb(data)
    return json.loads(text), bytes(blob or b"")


def add_levels(base: tuple[dict, bytes], levels: Sequence[tuple[dict, bytes]]
               ) -> tuple[dict, bytes]:
    """``base`` (document, buffer) with the meshes of each of ``levels`` added as lower
    levels of detail: every node of ``base`` that has a mesh gets one node per level (the
    level's mesh of the same index, named ``NAME LODk``), listed in its ``MSFT_lod`` ids.

    Each level must be the same scene as ``base`` (same meshes in the same order, the
    same materials), and ``base`` must have no ``MSFT_lod`` chain yet: a
    :class:`MeshprepError` otherwise. Returns the new document and buffer; ``base`` is not
    changed.
    """
    if level_meshes(base[0]):  # its level nodes would get levels of their own
        raise MeshprepError("it has MSFT_lod levels already: make a chain from a file without")
    document = copy.deepcopy(base[0])
    writer = _BlobWriter(document)
    _repack_views(document, [base[1]], writer)
    meshes = document.get("meshes", [])
    count = len(meshes)
    added: list[list[int]] = []  # per level, the new index of each mesh
    for level, (other, blob) in enumerate(levels, start=1):
        if len(other.get("meshes", [])) != count or \
                other.get("materials") != document.get("materials"):
            raise MeshprepError(f"level {level} of detail is not the same scene as level 0 "
                                "(other meshes or materials)")
        copied: dict[int, int] = {}
        indices = []
        for index, mesh in enumerate(other["meshes"]):
            mesh = copy.deepcopy(mesh)
            for container, key in list(_references(mesh, "accessor")):
                if container[key] not in copied:
                    copied[container[key]] = _copy_accessor(writer, other, blob, container[key])
                container[key] = copied[container[key]]
            mesh["name"] = f"{mesh.get('name') or f'mesh{index}'} LOD{level}"
            indices.append(len(meshes))
            meshes.append(mesh)
        added.append(indices)
    nodes = document.get("nodes", [])
    for index, node in enumerate(list(nodes)):
        if "mesh" not in node:
            continue
        ids = []
        for level, indices in enumerate(added, start=1):
            ids.append(len(nodes))
            lod = {"name": f"{node.get('name') or f'node{index}'} LOD{level}",
                   "mesh": indices[node["mesh"]],
                   **{k: copy.deepcopy(node[k]) for k in _NODE_KEYS if k in node}}
            if node.get("extensions"):  # e.g. EXT_mesh_gpu_instancing: drawn as often
                lod["extensions"] = copy.deepcopy(node["extensions"])
            nodes.append(lod)
        node.setdefault("extensions", {})[EXTENSION] = {"ids": ids}
    used = document.setdefault("extensionsUsed", [])
    if EXTENSION not in used:
        used.append(EXTENSION)
    blob = writer.blob()
    document["buffers"] = [{"byteLength": len(blob)}] if blob else []
    if not blob:
        document.pop("bufferViews", None)
    check_document(document)  # what the reader checks first
    return document, blob


def _copy_accessor(writer: _BlobWriter, document: dict, blob: bytes, index: int) -> int:
    """Accessor ``index`` of ``document`` (its bufferViews' bytes from ``blob``) appended to
    the writer's document; its new index."""
    accessor = copy.deepcopy(document["accessors"][index])
    for container, key in list(_references(accessor, "bufferView")):
        view = document["bufferViews"][container[key]]
        start = view.get("byteOffset", 0)
        container[key] = writer.view(blob[start:start + view["byteLength"]],
                                     {k: v for k, v in view.items()
                                      if k not in ("buffer", "byteOffset", "byteLength")})
    accessors = writer.document.setdefault("accessors", [])
    accessors.append(accessor)
    return len(accessors) - 1


def set_coverage(document: dict, coverage: Mapping[int, Sequence[float]]) -> None:
    """Put ``coverage[mesh]`` (one hint per level) at ``extras.MSFT_screencoverage`` of
    every level-0 node of ``mesh``, keeping the node's other extras."""
    for node in document.get("nodes", []):
        if EXTENSION in node.get("extensions", {}) and node.get("mesh") in coverage:
            extras = node.get("extras") if isinstance(node.get("extras"), dict) else {}
            node["extras"] = {**extras, COVERAGE: [float(c) for c in coverage[node["mesh"]]]}


def level_meshes(document: dict) -> dict[int, tuple[int, int]]:
    """Per mesh index that an ``MSFT_lod`` chain names: (its level, level 0's mesh index);
    level 0 is the mesh of the node that holds the extension."""
    nodes = [n if isinstance(n, dict) else {} for n in document.get("nodes") or []]
    found: dict[int, tuple[int, int]] = {}
    for node in nodes:  # (any file may name the extension: anything malformed is no chain)
        extension = _dict(_dict(node.get("extensions")).get(EXTENSION))
        ids = extension.get("ids")
        if not isinstance(node.get("mesh"), int) or not isinstance(ids, list):
            continue
        found.setdefault(node["mesh"], (0, node["mesh"]))
        for level, other in enumerate(ids, start=1):
            if isinstance(other, int) and 0 <= other < len(nodes) and \
                    isinstance(nodes[other].get("mesh"), int):
                found.setdefault(nodes[other]["mesh"], (level, node["mesh"]))
    return found


def _dict(value: object) -> dict:
    return value if isinstance(value, dict) else {}
