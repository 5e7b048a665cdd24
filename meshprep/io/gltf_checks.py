"""Checks of a glTF document's JSON against the glTF 2.0 schema's types and ranges and
against the bytes that exist, before anything is read through it (issue 19).

Every index must name an existing item, every offset, length, stride and count must be an
integer (``true`` is not 1) in its range, every accessor and bufferView must lie inside the
bytes its buffer declares (and :func:`meshprep.io.gltf.read` makes sure each buffer holds
them), the node hierarchy must be a forest (no node its own ancestor, none with two
parents), and transforms must be finite numbers. A file that fails is refused with one
line naming the item and the field, so no view, stride or recursion ever runs on a
number the file made up.
"""

from __future__ import annotations

import math

from meshprep.errors import MeshprepError

#: componentType -> bytes per component.
COMPONENT_SIZES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
#: accessor type -> components per element.
TYPE_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: Deeper JSON (e.g. extras nested hundreds of levels) is refused: walks over it recurse.
MAX_DEPTH = 64
_TRANSFORM_SIZES = {"matrix": 16, "translation": 3, "rotation": 4, "scale": 3}


def check_glb(data: bytes) -> tuple[bytes, bytes | None]:
    """The JSON chunk of GLB ``data`` and its BIN chunk (None: none), once its header and
    chunk lengths are consistent with the bytes (a :class:`MeshprepError` otherwise)."""
    if data[:4] != b"glTF":
        raise MeshprepError("not a GLB file (no 'glTF' magic)")
    declared = int.from_bytes(data[8:12], "little") if len(data) >= 12 else -1
    if declared != len(data):
        raise MeshprepError(f"truncated or padded GLB: header says {declared} bytes, "
                            f"file has {len(data)}")
    offset = 12
    chunks = []
    while offset + 8 <= len(data):
        length = int.from_bytes(data[offset:offset + 4], "little")
        if offset + 8 + length > len(data):
            raise MeshprepError(f"GLB chunk {len(chunks)} ({length} bytes) runs past the end "
                                f"of the file ({len(data)} bytes)")
        chunks.append((data[offset + 4:offset + 8], offset + 8, length))
        offset += 8 + length + (-length % 4)
    if not chunks or chunks[0][0] != b"JSON":
        raise MeshprepError("GLB has no JSON chunk first")
    if len(chunks) > 1 and chunks[1][0] != b"BIN\0":
        raise MeshprepError("GLB's second chunk is not BIN")
    (_, start, length), *rest = chunks
    binary = data[rest[0][1]:rest[0][1] + rest[0][2]] if rest else None
    return data[start:start + length], binary


def check_document(document: object) -> None:
    """Raise :class:`MeshprepError` (without the file's name: the loader adds it) for the
    first field of ``document`` (the parsed JSON) that is of the wrong type, out of range,
    or points past the bytes its buffer declares."""
    if not isinstance(document, dict):
        raise MeshprepError("the glTF JSON is not an object")
    _check_depth(document)
    items = {name: _items(document, name) for name in (
        "buffers", "bufferViews", "accessors", "meshes", "nodes", "scenes", "skins",
        "animations", "images", "materials", "textures", "samplers", "cameras")}
    counts = {name: len(values) for name, values in items.items()}

    def index(value: object, kind: str, where: str) -> int:
        if not _is_int(value) or not 0 <= value < counts[kind]:
            raise MeshprepError(f"{where} is {value!r}, not one of the {counts[kind]} {kind}")
        return value

    for i, buffer in enumerate(items["buffers"]):
        _integer(buffer, "byteLength", f"buffer {i}", low=1, required=True)
        _optional(buffer, "uri", str, f"buffer {i}")
    for i, view in enumerate(items["bufferViews"]):
        where = f"bufferView {i}"
        buffer = items["buffers"][index(view.get("buffer"), "buffers", f"{where} buffer")]
        offset = _integer(view, "byteOffset", where)
        length = _integer(view, "byteLength", where, low=1, required=True)
        stride = _integer(view, "byteStride", where, low=4, high=252)
        if stride % 4:
            raise MeshprepError(f"{where}: byteStride {stride} is not a multiple of 4")
        if offset + length > buffer["byteLength"]:
            raise MeshprepError(f"{where} (bytes {offset} to {offset + length}) runs past the "
                                f"end of buffer {view['buffer']} ({buffer['byteLength']} bytes)")
    for i, accessor in enumerate(items["accessors"]):
        _check_accessor(accessor, f"accessor {i}", items["bufferViews"], index)
    for i, mesh in enumerate(items["meshes"]):
        primitives = mesh.get("primitives")
        if not isinstance(primitives, list) or not primitives:
            raise MeshprepError(f"mesh {i}: primitives is not a non-empty list")
        for p, primitive in enumerate(primitives):
            _check_primitive(primitive, f"mesh {i} primitive {p}", index)
    _check_nodes(items["nodes"], index, items["accessors"])
    for i, scene in enumerate(items["scenes"]):
        for node in _int_list(scene, "nodes", f"scene {i}"):
            index(node, "nodes", f"scene {i} node")
    if "scene" in document:
        index(document["scene"], "scenes", "scene")
    for i, skin in enumerate(items["skins"]):
        joints = skin.get("joints")
        if not isinstance(joints, list) or not joints:
            raise MeshprepError(f"skin {i}: joints is not a non-empty list")
        for joint in joints:
            index(joint, "nodes", f"skin {i} joint")
        if "skeleton" in skin:
            index(skin["skeleton"], "nodes", f"skin {i} skeleton")
        if "inverseBindMatrices" in skin:
            matrices = items["accessors"][index(skin["inverseBindMatrices"], "accessors",
                                                f"skin {i} inverseBindMatrices")]
            if (matrices["type"], matrices["componentType"]) != ("MAT4", 5126) or \
                    matrices["count"] < len(joints):
                raise MeshprepError(f"skin {i}: inverseBindMatrices (accessor "
                                    f"{skin['inverseBindMatrices']}) is not {len(joints)} "
                                    "float MAT4")
    for i, animation in enumerate(items["animations"]):
        _check_animation(animation, f"animation {i}", index, items["accessors"])
    for i, image in enumerate(items["images"]):
        _optional(image, "uri", str, f"image {i}")
        if "bufferView" in image:
            index(image["bufferView"], "bufferViews", f"image {i} bufferView")
    for i, texture in enumerate(items["textures"]):
        for key, kind in (("source", "images"), ("sampler", "samplers")):
            if key in texture:
                index(texture[key], kind, f"texture {i} {key}")
    for key in ("extensionsUsed", "extensionsRequired"):
        names = document.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise MeshprepError(f"{key} is not a list of names")


def _check_accessor(accessor: dict, where: str, views: list[dict], index) -> None:
    """Type, count and placement of one accessor (and its sparse part) in its views."""
    component = accessor.get("componentType")
    if component not in COMPONENT_SIZES or isinstance(component, bool):
        raise MeshprepError(f"{where}: componentType {component!r} is not a glTF component type")
    kind = accessor.get("type")
    if kind not in TYPE_WIDTHS:
        raise MeshprepError(f"{where}: type {kind!r} is not a glTF accessor type")
    _optional(accessor, "normalized", bool, where)
    count = _integer(accessor, "count", where, low=1, required=True)
    item = COMPONENT_SIZES[component] * TYPE_WIDTHS[kind]
    offset = _integer(accessor, "byteOffset", where)
    if "bufferView" in accessor:
        view = views[index(accessor["bufferView"], "bufferViews", f"{where} bufferView")]
        stride = view.get("byteStride") or item
        if stride < item:
            raise MeshprepError(f"{where}: its bufferView's byteStride {stride} is less than "
                                f"an element ({item} bytes)")
        _inside(where, offset + stride * (count - 1) + item, view, accessor["bufferView"])
    elif offset:
        raise MeshprepError(f"{where}: byteOffset without a bufferView")
    if "sparse" not in accessor:
        return
    sparse = accessor["sparse"]
    if not isinstance(sparse, dict):
        raise MeshprepError(f"{where}: sparse is not an object")
    entries = _integer(sparse, "count", f"{where} sparse", low=1, high=count, required=True)
    for part, size in (("indices", None), ("values", item)):
        block = sparse.get(part)
        label = f"{where} sparse {part}"
        if not isinstance(block, dict):
            raise MeshprepError(f"{label} is not an object")
        if size is None:
            kind_of_index = block.get("componentType")
            if kind_of_index not in (5121, 5123, 5125) or isinstance(kind_of_index, bool):
                raise MeshprepError(f"{label}: componentType {kind_of_index!r} is not an "
                                    "unsigned integer type")
            size = COMPONENT_SIZES[kind_of_index]
        view = index(block.get("bufferView"), "bufferViews", f"{label} bufferView")
        _inside(label, _integer(block, "byteOffset", label) + entries * size, views[view], view)


def _inside(where: str, end: int, view: dict, number: int) -> None:
    if end > view["byteLength"]:
        raise MeshprepError(f"{where} needs {end} bytes of bufferView {number}, which has "
                            f"{view['byteLength']}")


def _check_primitive(primitive: object, where: str, index) -> None:
    if not isinstance(primitive, dict):
        raise MeshprepError(f"{where} is not an object")
    attributes = primitive.get("attributes")
    if not isinstance(attributes, dict):
        raise MeshprepError(f"{where}: attributes is not an object")
    for name, value in attributes.items():
        index(value, "accessors", f"{where} attribute {name!r}")
    if "indices" in primitive:
        index(primitive["indices"], "accessors", f"{where} indices")
    _integer(primitive, "mode", where, high=6)
    if "material" in primitive:
        index(primitive["material"], "materials", f"{where} material")
    targets = primitive.get("targets", [])
    if not isinstance(targets, list) or not all(isinstance(t, dict) for t in targets):
        raise MeshprepError(f"{where}: targets is not a list of objects")
    for t, target in enumerate(targets):
        for name, value in target.items():
            index(value, "accessors", f"{where} target {t} {name!r}")


#: EXT_mesh_gpu_instancing attribute -> its accessor type.
_INSTANCE_TYPES = {"TRANSLATION": "VEC3", "ROTATION": "VEC4", "SCALE": "VEC3"}


def _check_nodes(nodes: list[dict], index, accessors: list[dict]) -> None:
    """References, finite transforms, and a hierarchy that is a forest."""
    parent: dict[int, int] = {}
    for i, node in enumerate(nodes):
        where = f"node {i}"
        for child in _int_list(node, "children", where):
            index(child, "nodes", f"{where} child")
            if child in parent or child == i:
                raise MeshprepError(f"{where}: child {child} already has a parent "
                                    f"(node {parent.get(child, i)}); nodes must form trees")
            parent[child] = i
        for key, kind in (("mesh", "meshes"), ("skin", "skins"), ("camera", "cameras")):
            if key in node:
                index(node[key], kind, f"{where} {key}")
        for key, size in _TRANSFORM_SIZES.items():
            if key in node and not _numbers(node[key], size):
                raise MeshprepError(f"{where}: {key} is not {size} finite numbers")
        if "weights" in node and not _numbers(node["weights"], None):
            raise MeshprepError(f"{where}: weights is not a list of finite numbers")
        instancing = (node.get("extensions") or {}).get("EXT_mesh_gpu_instancing")
        if instancing is not None:
            attributes = instancing.get("attributes") if isinstance(instancing, dict) else None
            if not isinstance(attributes, dict):
                raise MeshprepError(f"{where}: EXT_mesh_gpu_instancing has no attributes object")
            for name, value in attributes.items():
                index(value, "accessors", f"{where} instancing attribute {name!r}")
                if accessors[value]["type"] != _INSTANCE_TYPES.get(name, accessors[value]["type"]):
                    raise MeshprepError(f"{where}: instancing {name} (accessor {value}) is "
                                        f"{accessors[value]['type']}, not {_INSTANCE_TYPES[name]}")
            if len({accessors[value]["count"] for value in attributes.values()}) > 1:
                raise MeshprepError(f"{where}: its instancing attributes differ in count")
    for start in parent:  # with one parent each, a cycle is a walk up that comes back
        seen, node = {start}, start
        while node in parent:
            node = parent[node]
            if node in seen:
                raise MeshprepError(f"node {start} is its own ancestor; nodes must form trees")
            seen.add(node)


#: Animated node property -> the accessor type of its keyframe values.
_CHANNEL_TYPES = {"translation": "VEC3", "rotation": "VEC4", "scale": "VEC3", "weights": "SCALAR"}
_INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


def _check_animation(animation: dict, where: str, index, accessors: list[dict]) -> None:
    samplers = animation.get("samplers", [])
    channels = animation.get("channels", [])
    if not isinstance(samplers, list) or not all(isinstance(s, dict) for s in samplers):
        raise MeshprepError(f"{where}: samplers is not a list of objects")
    if not isinstance(channels, list) or not all(isinstance(c, dict) for c in channels):
        raise MeshprepError(f"{where}: channels is not a list of objects")
    for s, sampler in enumerate(samplers):
        for key in ("input", "output"):
            index(sampler.get(key), "accessors", f"{where} sampler {s} {key}")
        if sampler.get("interpolation", "LINEAR") not in _INTERPOLATIONS:
            raise MeshprepError(f"{where} sampler {s}: interpolation "
                                f"{sampler['interpolation']!r} is not one of {_INTERPOLATIONS}")
    for c, channel in enumerate(channels):
        label = f"{where} channel {c}"
        sampler = channel.get("sampler")
        if not _is_int(sampler) or not 0 <= sampler < len(samplers):
            raise MeshprepError(f"{label}: sampler {sampler!r} does not exist")
        target = channel.get("target")
        if not isinstance(target, dict) or not isinstance(target.get("path"), str):
            raise MeshprepError(f"{label}: target is not an object with a path")
        if "node" in target:
            index(target["node"], "nodes", f"{label} target node")
        if target["path"] in _CHANNEL_TYPES:
            _check_keyframes(samplers[sampler], target["path"], accessors, label)


def _check_keyframes(sampler: dict, path: str, accessors: list[dict], where: str) -> None:
    """A node channel's times are float scalars, one value (three, cubic) per time each."""
    times, values = accessors[sampler["input"]], accessors[sampler["output"]]
    if times["type"] != "SCALAR" or times["componentType"] != 5126:
        raise MeshprepError(f"{where}: its keyframe times (accessor {sampler['input']}) are "
                            "not float scalars")
    if values["type"] != _CHANNEL_TYPES[path]:
        raise MeshprepError(f"{where}: its {path} values (accessor {sampler['output']}) are "
                            f"{values['type']}, not {_CHANNEL_TYPES[path]}")
    per_time = 3 if sampler.get("interpolation") == "CUBICSPLINE" else 1
    step = times["count"] * per_time
    if values["count"] % step if path == "weights" else values["count"] != step:
        raise MeshprepError(f"{where}: {values['count']} {path} values for {times['count']} "
                            "keyframe times")


def _items(document: dict, name: str) -> list[dict]:
    values = document.get(name, [])
    if not isinstance(values, list) or not all(isinstance(v, dict) for v in values):
        raise MeshprepError(f"{name} is not a list of objects")
    return values


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _integer(item: dict, key: str, where: str, low: int = 0, high: int | None = None,
             required: bool = False) -> int:
    """``item[key]`` as an integer in [low, high] (0 when absent and not required)."""
    if key not in item:
        if required:
            raise MeshprepError(f"{where}: {key} is missing")
        return 0
    value = item[key]
    if not _is_int(value) or value < low or (high is not None and value > high):
        span = f"[{low}, {high}]" if high is not None else f"≥ {low}"
        raise MeshprepError(f"{where}: {key} {value!r} is not an integer {span}")
    return value


def _optional(item: dict, key: str, kind: type, where: str) -> None:
    if key in item and not isinstance(item[key], kind):
        raise MeshprepError(f"{where}: {key} {item[key]!r} is not a {kind.__name__}")


def _int_list(item: dict, key: str, where: str) -> list:
    values = item.get(key, [])
    if not isinstance(values, list):
        raise MeshprepError(f"{where}: {key} is not a list")
    return values


def _numbers(values: object, size: int | None) -> bool:
    if not isinstance(values, list) or (size is not None and len(values) != size):
        return False
    if {*map(type, values)} <= {int, float}:  # the JSON parser's numbers (not bool): in C
        return all(map(math.isfinite, values))
    return all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
               for v in values)


def _check_depth(document: object) -> None:
    """Refuse JSON nested deeper than :data:`MAX_DEPTH` (level by level: no recursion)."""
    level, depth = [document], 1
    while level:
        if depth > MAX_DEPTH:
            raise MeshprepError(f"the glTF JSON is nested deeper than {MAX_DEPTH} levels")
        level = [child for value in level for child in _children(value)]
        depth += 1


def _children(value: dict | list) -> list:
    return [v for v in (value.values() if isinstance(value, dict) else value)
            if isinstance(v, dict | list)]
