"""glTF ``MSFT_lod``: levels of detail of a mesh as nodes of one file.

The extension (KhronosGroup/glTF, ``extensions/2.0/Vendor/MSFT_lod``) sits on the node of
the highest level; its ``ids`` name the nodes of the lower levels, best first, and the
node's ``extras.MSFT_screencoverage`` holds one switching hint per level: level ``k`` is
drawn while the object covers at least ``coverage[k]`` of the screen. It is listed in
``extensionsUsed`` only: a reader that does not know it draws level 0 and ignores the rest.

How readers draw a level node (the spec says only "used as the lower LOD level"):
Babylon.js (``loaders/src/glTF/2.0/Extensions/MSFT_lod.ts``) loads each level node with its
own transform, skin, morph weights and children in level 0's place (under level 0's
parent), and animates it only by channels that target it (``glTFLoader.ts`` resolves a
channel's node to that node's own Babylon node). three.js with takahirox's
``three-gltf-extensions`` ``MSFT_lod.js`` puts a ``THREE.LOD`` in level 0's place whose
levels are the level nodes, each with its own transform and children; a channel at level
0 moves the ``LOD`` (translation, rotation, scale: on top of each level's own transform)
and its weights reach no mesh; a channel at a level node moves that level. Both share
skins by index (the same joints) and keep ``EXT_mesh_gpu_instancing`` per node.

So that every level is drawn where and how level 0 is in both, :func:`add_levels` puts the
chain on a node that nothing animates but morph weights and that has no children: where
the level-0 node has children or animated translation, rotation or scale, its mesh moves
to a new child ``NAME LOD0`` (for a skinned mesh, whose node transform and parents are
ignored: a root) with its skin, weights and instancing, and the level nodes copy that
node. Every weights channel of the chain's node is repeated for each level node (the same
sampler); ``KHR_animation_pointer`` channels at ``/nodes/N/…`` count as channels at N,
and those at ``/meshes/M/weights`` are repeated for each level mesh of M.

It builds such a file from level files written alone (each a GLB of the same scene, the
same materials): the level meshes' accessors are copied byte for byte (a compressed level's
as compressed: its Draco bitstreams, its meshopt views), so each level mesh keeps the tag
measured on exactly its data. :func:`reader_view` is the document as these
readers draw its levels, for posing them.
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Iterator, Mapping, Sequence

from meshprep.errors import MeshprepError
from meshprep.io.gltf import _BlobWriter, _references, _repack_views
from meshprep.io.gltf_checks import check_document, check_glb

EXTENSION = "MSFT_lod"
COVERAGE = "MSFT_screencoverage"
#: What a level node takes over from the node of level 0: where it is, how it is skinned
#: and morphed; its children and camera stay with level 0.
_NODE_KEYS = ("matrix", "translation", "rotation", "scale", "skin", "weights")
#: What moves with a mesh to its own node: how it is skinned, morphed and instanced.
_MESH_KEYS = ("mesh", "skin", "weights")
_INSTANCING = "EXT_mesh_gpu_instancing"
_POINTER = "KHR_animation_pointer"
_NODE_POINTER = re.compile(r"/nodes/(\d+)/(translation|rotation|scale|weights)")
_MESH_POINTER = re.compile(r"/meshes/(\d+)/weights")
_TRS = ("translation", "rotation", "scale")


def unpack_glb(data: bytes) -> tuple[dict, bytes]:
    """The JSON document and BIN chunk (b"" without one) of the GLB ``data``."""
    text, blob = check_glb(data)
    return json.loads(text), bytes(blob or b"")


def add_levels(base: tuple[dict, bytes], levels: Sequence[tuple[dict, bytes]]
               ) -> tuple[dict, bytes]:
    """``base`` (document, buffer) with the meshes of each of ``levels`` added as lower
    levels of detail: every node of ``base`` that has a mesh gets one node per level (the
    level's mesh of the same index, named ``NAME LODk``), listed in its ``MSFT_lod`` ids,
    drawn as level 0 is (the module docstring: a node with children or animated
    translation, rotation or scale first gets its mesh on a node ``NAME LOD0`` of its own).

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
        views: dict[int, int] = {}  # (a Draco primitive's bitstream)
        indices = []
        for index, mesh in enumerate(other["meshes"]):
            mesh = copy.deepcopy(mesh)
            for container, key in list(_references(mesh, "accessor")):
                if container[key] not in copied:
                    copied[container[key]] = _copy_accessor(writer, other, blob, container[key])
                container[key] = copied[container[key]]
            for container, key in list(_references(mesh, "bufferView")):
                if container[key] not in views:
                    views[container[key]] = writer.copy_view(other["bufferViews"][container[key]],
                                                             [blob])
                container[key] = views[container[key]]
            mesh["name"] = f"{mesh.get('name') or f'mesh{index}'} LOD{level}"
            indices.append(len(meshes))
            meshes.append(mesh)
        added.append(indices)
    _repeat_mesh_weights(document, added)
    nodes = document.get("nodes", [])
    moved = _animated(document, _TRS)
    for index in [i for i, node in enumerate(nodes) if "mesh" in node]:
        name = nodes[index].get("name") or f"node{index}"
        if nodes[index].get("children") or index in moved:
            index = _own_node(document, index, f"{name} LOD0")
        node = nodes[index]
        ids = []
        for level, indices in enumerate(added, start=1):
            ids.append(len(nodes))
            lod = {"name": f"{name} LOD{level}",
                   "mesh": indices[node["mesh"]],
                   **{k: copy.deepcopy(node[k]) for k in _NODE_KEYS if k in node}}
            if node.get("extensions"):  # e.g. EXT_mesh_gpu_instancing: drawn as often
                lod["extensions"] = copy.deepcopy(node["extensions"])
            nodes.append(lod)
        _repeat_channels(document, index, ids, "weights")
        node.setdefault("extensions", {})[EXTENSION] = {"ids": ids}
    used = document.setdefault("extensionsUsed", [])
    if EXTENSION not in used:
        used.append(EXTENSION)
    blob = writer.blob()
    document["buffers"] = writer.buffers()
    if not blob:
        document.pop("bufferViews", None)
    check_document(document)  # what the reader checks first
    return document, blob


def _animated(document: dict, paths: Sequence[str]) -> set[int]:
    """The nodes a channel of ``document`` animates along one of ``paths``."""
    return {node for _, _, node, path in _node_channels(document) if path in paths}


def _node_channels(document: dict) -> Iterator[tuple[list, dict, int, str]]:
    """Every channel of ``document`` at a node (``KHR_animation_pointer`` at
    ``/nodes/N/…`` too): ``(its animation's channels, the channel, node, path)``."""
    for animation in document.get("animations", []):
        channels = animation.get("channels", [])
        for channel in list(channels):
            target = _dict(channel.get("target"))
            pointer = _dict(_dict(target.get("extensions")).get(_POINTER)).get("pointer")
            found = _NODE_POINTER.fullmatch(pointer) if isinstance(pointer, str) else None
            if found:
                yield channels, channel, int(found[1]), found[2]
            elif isinstance(target.get("node"), int):
                yield channels, channel, target["node"], target.get("path")


def _aim(channel: dict, node: int) -> dict:
    """``channel`` (changed) aimed at ``node`` instead, by its pointer if it has one."""
    target = channel["target"]
    pointer = _dict(_dict(target.get("extensions")).get(_POINTER))
    if isinstance(pointer.get("pointer"), str) and _NODE_POINTER.fullmatch(pointer["pointer"]):
        pointer["pointer"] = re.sub(r"^/nodes/\d+/", f"/nodes/{node}/", pointer["pointer"])
    else:
        target["node"] = node
    return channel


def _own_node(document: dict, index: int, name: str) -> int:
    """Move the mesh of node ``index`` (with its skin, weights, instancing and weights
    channels) to a new node drawn as it was: a child without a transform, or for a skinned
    mesh (whose node transform and parents no reader applies) a root of the scenes that
    draw the node. Returns the new node's index."""
    nodes = document["nodes"]
    node = nodes[index]
    mesh = {"name": name, **{k: node.pop(k) for k in _MESH_KEYS if k in node}}
    extensions = node.get("extensions") or {}
    if _INSTANCING in extensions:
        mesh["extensions"] = {_INSTANCING: extensions.pop(_INSTANCING)}
        if not extensions:
            del node["extensions"]
    nodes.append(mesh)
    new = len(nodes) - 1
    if "skin" not in mesh:
        node.setdefault("children", []).append(new)
    else:  # a root in the scenes that draw the node
        parents = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
        root = index
        while root in parents:
            root = parents[root]
        for scene in document.get("scenes", []):
            if root in scene.get("nodes", []):
                scene["nodes"].append(new)
    for _, channel, node, path in list(_node_channels(document)):
        if node == index and path == "weights":
            _aim(channel, new)
    return new


def _repeat_channels(document: dict, index: int, others: Sequence[int], path: str) -> None:
    """Repeat every ``path`` channel of node ``index`` for each of ``others`` (same sampler)."""
    for channels, channel, node, kind in list(_node_channels(document)):
        if node == index and kind == path:
            channels += [_aim(copy.deepcopy(channel), other) for other in others]


def _repeat_mesh_weights(document: dict, added: Sequence[Sequence[int]]) -> None:
    """Repeat every ``KHR_animation_pointer`` channel at ``/meshes/M/weights`` for each
    level mesh of M (``added``: per level, the level mesh of each mesh), same sampler."""
    for animation in document.get("animations", []):
        channels = animation.get("channels", [])
        for channel in list(channels):
            pointer = _dict(_dict(_dict(channel.get("target")).get("extensions")).get(_POINTER))
            found = _MESH_POINTER.fullmatch(pointer["pointer"]) \
                if isinstance(pointer.get("pointer"), str) else None
            if found and int(found[1]) < len(added[0] if added else ()):
                for indices in added:
                    repeated = copy.deepcopy(channel)
                    repeated["target"]["extensions"][_POINTER]["pointer"] = \
                        f"/meshes/{indices[int(found[1])]}/weights"
                    channels.append(repeated)


def _copy_accessor(writer: _BlobWriter, document: dict, blob: bytes, index: int) -> int:
    """Accessor ``index`` of ``document`` (its bufferViews' bytes from ``blob``) appended to
    the writer's document; its new index."""
    accessor = copy.deepcopy(document["accessors"][index])
    for container, key in list(_references(accessor, "bufferView")):
        container[key] = writer.copy_view(document["bufferViews"][container[key]], [blob])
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
    nodes = _list(document.get("nodes"))
    found: dict[int, tuple[int, int]] = {}
    for chain in chain_nodes(document):
        for level, index in enumerate(chain):
            found.setdefault(nodes[index]["mesh"], (level, nodes[chain[0]]["mesh"]))
    return found


def chain_nodes(document: dict) -> list[list[int]]:
    """Each ``MSFT_lod`` chain of ``document`` (its JSON) as node indices, level 0 first;
    only levels that are nodes with a mesh count."""
    nodes = [_dict(n) for n in _list(document.get("nodes"))]
    chains = []
    for index, node in enumerate(nodes):  # (any file may name the extension: anything
        ids = _dict(_dict(node.get("extensions")).get(EXTENSION)).get("ids")  # malformed is no chain)
        if isinstance(node.get("mesh"), int) and isinstance(ids, list):
            chains.append([index] + [i for i in ids if isinstance(i, int) and 0 <= i < len(nodes)
                                     and isinstance(nodes[i].get("mesh"), int)])
    return chains


def reader_view(document: dict) -> dict:
    """A loaded glTF's ``Scene.document`` (``gltf``: pygltflib, ``json``: its JSON; not
    changed) with its ``MSFT_lod`` levels drawn as the readers draw them (module
    docstring), for :mod:`meshprep.poses`: each level node also a child of level 0's
    parent (Babylon.js), and where a channel moves level 0's translation, rotation or scale,
    a copy of every level of the chain (level 0 included) under a new node in level 0's
    place that those channels move, each level copy moved by its own level's channels
    (three.js: the copies keep their own transforms, without children)."""
    from pygltflib import Node  # (a glTF was read: pygltflib is loaded)

    gltf, json_nodes = copy.copy(document["gltf"]), list(document["json"].get("nodes", []))
    gltf.nodes = [copy.copy(node) for node in gltf.nodes]
    gltf.animations = [copy.copy(animation) for animation in gltf.animations]
    for node in gltf.nodes:
        node.children = list(node.children or [])
    for animation in gltf.animations:
        animation.channels = list(animation.channels)
    parents = {child: index for index, node in enumerate(gltf.nodes) for child in node.children}
    moved = {_pygltf_target(c)[0] for a in gltf.animations for c in a.channels
             if _pygltf_target(c)[1] in _TRS}

    def add(node, like: int | None, parent: int | None) -> int:
        gltf.nodes.append(node)
        json_nodes.append({} if like is None else json_nodes[like])
        if parent is not None:
            gltf.nodes[parent].children.append(len(gltf.nodes) - 1)
        return len(gltf.nodes) - 1

    for chain in chain_nodes(document["json"]):
        parent = parents.get(chain[0])
        for index in chain[1:]:
            if parent is not None and index not in parents:
                gltf.nodes[parent].children.append(index)
        if chain[0] not in moved:
            continue
        holder = add(Node(), None, parent)
        _repeat_pygltf(gltf, chain[0], holder, _TRS)
        for level, index in enumerate(chain):
            twin = add(copy.copy(gltf.nodes[index]), index, holder)
            gltf.nodes[twin].children = []
            if level:
                _repeat_pygltf(gltf, index, twin, _TRS + ("weights",))
    return {**document, "gltf": gltf, "json": {**document["json"], "nodes": json_nodes}}


def _repeat_pygltf(gltf, index: int, other: int, paths: Sequence[str]) -> None:
    """Repeat the channels of pygltflib ``gltf`` at node ``index`` along ``paths`` for
    node ``other``."""
    for animation in gltf.animations:
        for channel in [c for c in animation.channels if _pygltf_target(c) in
                        [(index, path) for path in paths]]:
            twin = copy.copy(channel)
            twin.target = copy.copy(channel.target)
            if channel.target.node is None:  # by its pointer
                twin.target.extensions = copy.deepcopy(channel.target.extensions)
                _aim({"target": {"extensions": twin.target.extensions}}, other)
            else:
                twin.target.node = other
            animation.channels.append(twin)


def _pygltf_target(channel) -> tuple[int | None, str | None]:
    """(node, path) a pygltflib channel animates, by its node or its pointer."""
    return next(((node, path) for _, _, node, path in _node_channels(
        {"animations": [{"channels": [{"target": {"node": channel.target.node,
                                                  "path": channel.target.path,
                                                  "extensions": channel.target.extensions}}]}]})),
                (None, None))


def _dict(value: object) -> dict:
    return value if isinstance(value, dict) else {}


def _list(value: object) -> list:
    return value if isinstance(value, list) else []
