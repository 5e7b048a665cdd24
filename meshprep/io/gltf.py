"""glTF and GLB, edited in place.

Reading checks every primitive's accessors against what its attribute semantics allow
(:data:`_ALLOWED`). A primitive without ``NORMAL`` is flat-shaded (glTF 2.0, 3.7.2.1):
it is loaded with its corners unwelded and each face's own normal, so cos φ is 1 on
every triangle (up to the rounding of ``n · n``) and ``info["normals_source"]`` is
``"flat"``; it is never given a ``NORMAL`` accessor.

Writing works on the document's JSON: only the primitives whose data changed get new
accessors, in the component type, ``normalized`` flag and type of the accessors they
replace (integer data of untouched vertices is copied bit for bit; quantized normals that
would no longer meet the tag's Θ, or whose mesh is drawn in other poses, are written as
float instead); replaced accessors
are pruned and every accessor and bufferView reference in the document, extensions
included, is renumbered by one walk over it (:func:`_references`). So node transforms,
materials, textures, cameras, skins, animations, extensions and extras survive. A
``.glb`` embeds every buffer and image; a ``.gltf`` keeps its binary data in
``OUT.bin`` beside it (:func:`companion_paths`).
"""

from __future__ import annotations

import base64
import copy
import json
import struct
from dataclasses import replace
from pathlib import Path
from urllib.parse import quote, unquote

import numpy as np
import pygltflib

from meshprep import quantize
from meshprep.errors import MeshprepError
from meshprep.io import gltf_codecs, gltf_json, materials
from meshprep.io.common import flipped_uv, input_file, protect, read_input
from meshprep.io.gltf_checks import check_document, check_glb
from meshprep.mesh import Mesh, Scene, unique_rows_in_order
from meshprep.normals import repair_normals

_FLOAT, _BYTE, _UBYTE, _SHORT, _USHORT, _UINT = 5126, 5120, 5121, 5122, 5123, 5125
_COMPONENT = {_BYTE: np.int8, _UBYTE: np.uint8, _SHORT: np.int16, _USHORT: np.uint16,
              _UINT: np.uint32, _FLOAT: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TYPE_OF_WIDTH = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}
_NORMALIZE = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}
#: glTF attribute name -> Mesh.attributes key (see :func:`_mesh_key`).
_GLTF_ATTRIBUTE_KEYS = {"TEXCOORD_0": "uv", "TEXCOORD_1": "uv1", "COLOR_0": "color",
                        "TANGENT": "tangent"}
_MESH_ATTRIBUTE_NAMES = {v: k for k, v in _GLTF_ATTRIBUTE_KEYS.items()}
#: Attribute semantics the specification defines (others must start with "_").
_STANDARD = ("POSITION", "NORMAL", "TANGENT", "TEXCOORD_", "COLOR_", "JOINTS_", "WEIGHTS_")
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_QUANTIZATION = "KHR_mesh_quantization"

_F, _N, _I = (_FLOAT, False), True, False  # float; then "normalized" flags for integers
_SIGNED_N = {(_BYTE, _N), (_SHORT, _N)}
_UNSIGNED_N = {(_UBYTE, _N), (_USHORT, _N)}
_ANY_16 = {(c, n) for c in (_BYTE, _UBYTE, _SHORT, _USHORT) for n in (_N, _I)}
#: semantic -> (allowed types, allowed (componentType, normalized), also allowed with
#: KHR_mesh_quantization); from the glTF 2.0 specification (3.7.2.1) and the extension.
_ALLOWED = {
    "POSITION": ({"VEC3"}, {_F}, _ANY_16),
    "NORMAL": ({"VEC3"}, {_F}, _SIGNED_N),
    "TANGENT": ({"VEC4"}, {_F}, _SIGNED_N),
    "TEXCOORD_": ({"VEC2"}, {_F} | _UNSIGNED_N, _ANY_16),
    "COLOR_": ({"VEC3", "VEC4"}, {_F} | _UNSIGNED_N, set()),
    "JOINTS_": ({"VEC4"}, {(_UBYTE, _I), (_USHORT, _I)}, set()),
    "WEIGHTS_": ({"VEC4"}, {_F} | _UNSIGNED_N, set()),
}
#: Morph targets: displacements (3.7.2.2), quantized as signed integers by the extension.
_TARGET_ALLOWED = {
    "POSITION": ({"VEC3"}, {_F}, {(_BYTE, _N), (_SHORT, _N), (_BYTE, _I), (_SHORT, _I)}),
    "NORMAL": ({"VEC3"}, {_F}, _SIGNED_N),
    "TANGENT": ({"VEC3"}, {_F}, _SIGNED_N),
}
_INDEX_COMPONENTS = {_UBYTE, _USHORT, _UINT}

def read(path: Path, data: bytes) -> Scene:
    """The file's triangle primitives as meshes; ``Scene.document`` holds what writing
    needs: ``gltf`` (the pygltflib document), ``json`` (the file's own JSON, which the
    writer edits), ``buffers`` (bytes of each buffer), ``sources`` ((mesh, primitive) of
    each mesh) and ``originals`` (the meshes as read, to tell which changed)."""
    text, blob = check_glb(data) if path.suffix.lower() == ".glb" else (data, None)
    try:
        source_json = gltf_json.parse(text)
        check_document(source_json)  # before pygltflib or any view sees a number of it
    except (ValueError, RecursionError) as error:
        raise MeshprepError(f"{path}: not a readable {path.suffix[1:].upper()} file (its JSON: "
                            f"{error})") from None
    document = gltf_json.document(gltf_json.parse(text))  # (shares nothing with source_json)
    if blob is not None:
        document.set_binary_blob(blob)
    # a meshopt fallback buffer may hold no data (its bufferViews are decoded instead)
    empty = [gltf_codecs.is_fallback(b) and "uri" not in b for b in source_json.get("buffers", [])]
    buffers = [b"" if empty[i] else _buffer_bytes(path, document, i)
               for i in range(len(document.buffers))]
    for index, (buffer, blob) in enumerate(zip(document.buffers, buffers)):
        if len(blob) < buffer.byteLength and not empty[index]:
            raise MeshprepError(f"{path}: buffer {index} holds {len(blob)} bytes, "
                                f"{buffer.byteLength} declared (truncated file?)")
    codecs = gltf_codecs.decompress(path, source_json, buffers)
    if codecs is not None:  # the reader and writer see the decoded document
        document = gltf_json.document(gltf_json.parse(json.dumps(source_json)))
    for image in document.images:  # files an output may embed or point at: inputs too
        if image.uri and not image.uri.startswith("data:") and "://" not in image.uri:
            protect(path.parent / _file_name(image.uri))  # read (inside the tree) only to embed
    meshes, sources = [], []
    for mesh_index, gltf_mesh in enumerate(document.meshes):
        for prim_index, primitive in enumerate(gltf_mesh.primitives):
            if primitive.mode not in (_TRIANGLES, _STRIP, _FAN, None):
                continue  # points and lines carry no shading normals to approximate
            name = gltf_mesh.name or f"mesh{mesh_index}"
            if len(gltf_mesh.primitives) > 1:
                name = f"{name}/{prim_index}"
            mesh = _primitive_mesh(path, document, buffers, primitive, name)
            mesh.info["source_mesh"] = mesh_index  # primitives of one mesh share edges
            extras = gltf_mesh.extras if isinstance(gltf_mesh.extras, dict) else {}
            mesh.tags = extras.get("meshprep")
            meshes.append(mesh)
            sources.append((mesh_index, prim_index))
    originals = [m.copy() for m in meshes]
    return Scene(meshes, source=str(path), format=path.suffix.lower()[1:],
                 document={"gltf": document, "json": source_json, "buffers": buffers,
                           "sources": sources, "originals": originals, "codecs": codecs})


def _buffer_bytes(path: Path, document: pygltflib.GLTF2, index: int) -> bytes:
    buffer = document.buffers[index]
    if buffer.uri is None:
        blob = document.binary_blob()
        if blob is None:
            raise MeshprepError(f"{path}: buffer {index} has no data")
        return blob
    if buffer.uri.startswith("data:"):
        return base64.b64decode(buffer.uri.split(",", 1)[1])
    target = input_file(path, _file_name(buffer.uri))
    if not target.is_file():
        raise MeshprepError(f"{path}: buffer file {buffer.uri!r} is missing")
    return read_input(target, buffer.byteLength)  # the declared bytes, not a huge file's rest


def _file_name(uri: str) -> str:
    """The file name a relative URI names; a percent-escape that is not UTF-8 is the byte
    it stands for (as :func:`os.fsdecode` names such a file)."""
    return unquote(uri, errors="surrogateescape")


def _uri(name: str) -> str:
    """The relative URI of file ``name`` (inverse of :func:`_file_name`)."""
    return quote(name, errors="surrogateescape")


def _stored_values(path: Path, document: pygltflib.GLTF2, buffers: list[bytes],
                   index: int) -> np.ndarray:
    """Accessor ``index`` as stored: a (count, width) array of its component type."""
    accessor = document.accessors[index]
    dtype = np.dtype(_COMPONENT[accessor.componentType]).newbyteorder("<")
    width = _WIDTH[accessor.type]
    count = accessor.count
    values = np.zeros((count, width), dtype=dtype)
    if accessor.bufferView is not None:
        view = document.bufferViews[accessor.bufferView]
        blob = buffers[view.buffer]
        start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
        item = dtype.itemsize * width
        stride = view.byteStride or item
        end = start + stride * (count - 1) + item
        if count and end > len(blob):
            raise MeshprepError(f"{path}: accessor {index} runs past the end of its buffer "
                                "(truncated file?)")
        if count:
            raw = np.frombuffer(blob, dtype=np.uint8, count=end - start, offset=start)
            rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1))
            values = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
    if accessor.sparse is not None:
        sparse = accessor.sparse
        idx_view = document.bufferViews[sparse.indices.bufferView]
        idx_type = np.dtype(_COMPONENT[sparse.indices.componentType]).newbyteorder("<")
        idx = np.frombuffer(buffers[idx_view.buffer], dtype=idx_type, count=sparse.count,
                            offset=(idx_view.byteOffset or 0) + (sparse.indices.byteOffset or 0))
        val_view = document.bufferViews[sparse.values.bufferView]
        vals = np.frombuffer(buffers[val_view.buffer], dtype=dtype, count=sparse.count * width,
                             offset=(val_view.byteOffset or 0) + (sparse.values.byteOffset or 0))
        if len(idx) and int(idx.max()) >= count:
            raise MeshprepError(f"{path}: accessor {index}: sparse index {int(idx.max())} out "
                                f"of range (count {count})")
        values = values.copy()
        values[idx] = vals.reshape(-1, width)
    return values


def _decoded(values: np.ndarray, normalized: bool) -> np.ndarray:
    """Stored accessor values as the client sees them: float64 (or int64 indices/joints)."""
    if values.dtype.kind == "f":
        return values.astype(np.float64)
    if normalized:
        return np.maximum(values.astype(np.float64) / _NORMALIZE[values.dtype.type], -1.0)
    return values.astype(np.int64)


def read_accessor(path: Path, document: pygltflib.GLTF2, buffers: list[bytes],
                  index: int) -> np.ndarray:
    """Accessor ``index`` as the client sees it, (count, width) float64 or int64: for the
    stages that read skins, animations and instances."""
    return _decoded(_stored_values(path, document, buffers, index),
                    bool(document.accessors[index].normalized))


def _check_accessor(path: Path, document: pygltflib.GLTF2, mesh: str, label: str,
                    index: int, allowed: tuple | None, count: int | None) -> None:
    """One line naming the file, mesh and attribute if accessor ``index`` is not allowed."""
    where = f"{path}: mesh {mesh!r} {label}"
    if not isinstance(index, int) or not 0 <= index < len(document.accessors):
        raise MeshprepError(f"{where}: accessor {index!r} does not exist")
    accessor = document.accessors[index]
    if accessor.componentType not in _COMPONENT or accessor.type not in _WIDTH:
        raise MeshprepError(f"{where}: accessor {index} has unknown componentType "
                            f"{accessor.componentType!r} or type {accessor.type!r}")
    if allowed is not None:
        types, components, quantized = allowed
        if _QUANTIZATION in (document.extensionsUsed or []):
            components = components | quantized
        kind = (accessor.componentType, bool(accessor.normalized)
                if accessor.componentType != _FLOAT else False)
        if accessor.type not in types or kind not in components:
            norm = " normalized" if accessor.normalized else ""
            raise MeshprepError(
                f"{where}: accessor {index} is {accessor.type} of "
                f"{np.dtype(_COMPONENT[accessor.componentType]).name}{norm}; allowed: "
                f"{'/'.join(sorted(types))} of {_component_names(components)}")
    if count is not None and accessor.count != count:
        raise MeshprepError(f"{where}: accessor {index} has {accessor.count} elements, "
                            f"POSITION has {count}")


def _component_names(components: set) -> str:
    return ", ".join(sorted(np.dtype(_COMPONENT[c]).name + (" normalized" if n and c != _FLOAT else "")
                            for c, n in components))


def _rule(semantic: str, table: dict) -> tuple | None:
    """The allowed types for ``semantic`` (``TEXCOORD_1`` -> the ``TEXCOORD_`` rule)."""
    for key, rule in table.items():
        if semantic == key or (key.endswith("_") and semantic.startswith(key)):
            return rule
    if semantic.startswith("_"):  # application-specific: anything but unsigned int
        return (set(_TYPE_OF_WIDTH.values()) | {"MAT2", "MAT3", "MAT4"},
                {_F} | _ANY_16, set())
    return None


def _primitive_mesh(path: Path, document: pygltflib.GLTF2, buffers: list[bytes],
                    primitive: pygltflib.Primitive, name: str) -> Mesh:
    attributes = {k: v for k, v in vars(primitive.attributes).items() if v is not None}
    if "POSITION" not in attributes:
        raise MeshprepError(f"{path}: mesh {name!r} has no POSITION attribute")
    check = lambda label, i, rule, count: _check_accessor(  # noqa: E731
        path, document, name, label, i, rule, count)
    check("attribute 'POSITION'", attributes["POSITION"], _ALLOWED["POSITION"], None)
    count = document.accessors[attributes["POSITION"]].count
    for semantic, index in attributes.items():
        check(f"attribute {semantic!r}", index, _rule(semantic, _ALLOWED), count)
    for t, target in enumerate(primitive.targets or []):
        for semantic, index in target.items():
            check(f"morph target {t} attribute {semantic!r}", index,
                  _rule(semantic, _TARGET_ALLOWED), count)

    def read(index: int) -> np.ndarray:
        return read_accessor(path, document, buffers, index)

    positions = read(attributes.pop("POSITION"))
    normal_type = (document.accessors[attributes["NORMAL"]].componentType
                   if "NORMAL" in attributes else _FLOAT)
    normals = read(attributes.pop("NORMAL")) if "NORMAL" in attributes else None
    data = {_mesh_key(k): read(i) for k, i in sorted(attributes.items())}
    for t, target in enumerate(primitive.targets or []):
        for key, index in sorted(target.items()):
            data[f"target{t}:{key}"] = read(index)
    if primitive.indices is not None:
        check("indices", primitive.indices, ({"SCALAR"}, {(c, False) for c in _INDEX_COMPONENTS},
                                             set()), None)
        indices = read(primitive.indices).reshape(-1)
        if len(indices) and int(indices.max()) >= count:
            raise MeshprepError(f"{path}: mesh {name!r} indices: index {int(indices.max())} out "
                                f"of range (POSITION has {count} elements)")
    else:
        indices = np.arange(len(positions))
    mode = _TRIANGLES if primitive.mode is None else primitive.mode
    try:
        faces, triangulated = _gltf_triangles(indices, mode)
    except MeshprepError as error:
        raise MeshprepError(f"{path}: mesh {name!r}: {error}") from None
    info = {"polygons_triangulated": triangulated}
    if normal_type != _FLOAT:  # what a reader decodes: max(c / (2^(b-1) - 1), -1)
        info["normals_encoding"] = f"snorm{8 * np.dtype(_COMPONENT[normal_type]).itemsize}"
    if mode != _TRIANGLES:
        info["triangulated_from"] = {_STRIP: "TRIANGLE_STRIP", _FAN: "TRIANGLE_FAN"}[mode]
    if normals is None:
        return _flat_mesh(positions, faces, data, name, info)
    return Mesh(positions=positions, faces=faces, normals=normals, attributes=data,
                name=name, info=info)


def _flat_mesh(positions: np.ndarray, faces: np.ndarray, attributes: dict, name: str,
               info: dict) -> Mesh:
    """A primitive without normals, as glTF draws it: flat. Every corner becomes its own
    vertex carrying its face's unit normal, so cos φ = n · n on every face."""
    corners = faces.reshape(-1)
    normals = np.cross(positions[faces[:, 1]] - positions[faces[:, 0]],
                       positions[faces[:, 2]] - positions[faces[:, 0]])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    # a zero-area face shows nothing; any unit normal keeps cos φ = 1 there
    normals = np.where(length > 0, normals / np.where(length > 0, length, 1.0), (0.0, 0.0, 1.0))
    return Mesh(positions=positions[corners], faces=np.arange(len(corners)).reshape(-1, 3),
                normals=np.repeat(normals, 3, axis=0),
                attributes={k: v[corners] for k, v in attributes.items()}, name=name,
                info={**info, "normals_source": "flat"})


def _mesh_key(name: str) -> str:
    """The Mesh.attributes key of glTF attribute ``name``: ``uv``, ``color``, … for the
    standard ones; application-specific ``_CONFIDENCE`` becomes ``confidence`` (as in PLY),
    other names are kept."""
    if name in _GLTF_ATTRIBUTE_KEYS:
        return _GLTF_ATTRIBUTE_KEYS[name]
    if name.startswith("_") and name[1:] == name[1:].upper() and name[1:].lower() != name[1:]:
        return name[1:].lower()
    return name


def _gltf_name(key: str) -> str:
    """The glTF attribute name of Mesh.attributes ``key`` (inverse of :func:`_mesh_key`):
    a semantic the specification does not define gets the leading underscore it requires
    for application-specific data (``confidence`` -> ``_CONFIDENCE``)."""
    if key in _MESH_ATTRIBUTE_NAMES:
        return _MESH_ATTRIBUTE_NAMES[key]
    if key.startswith("_") or key in ("POSITION", "NORMAL", "TANGENT") or (
            key.startswith(_STANDARD[3:]) and key.rsplit("_", 1)[-1].isdigit()):
        return key
    return "_" + key.upper()


def _gltf_triangles(indices: np.ndarray, mode: int) -> tuple[np.ndarray, int]:
    if mode == _TRIANGLES:
        if len(indices) % 3:
            raise MeshprepError(f"index count {len(indices)} is not a multiple of 3")
        return indices.reshape(-1, 3), 0
    k = np.arange(max(0, len(indices) - 2))
    if mode == _STRIP:
        even = (k % 2) == 0
        a, b = np.where(even, k, k + 1), np.where(even, k + 1, k)
        faces = np.stack([indices[a], indices[b], indices[k + 2]], axis=1)
    else:
        faces = np.stack([np.full_like(k, indices[0]), indices[k + 1], indices[k + 2]], axis=1)
    return faces, 1


# --- writing ------------------------------------------------------------------------------


def companion_paths(path: Path) -> list[Path]:
    """The files a ``.gltf`` output writes beside it: ``OUT.bin`` (none for a ``.glb``)."""
    return [] if path.suffix.lower() == ".glb" else [path.with_suffix(".bin")]


def write(scene: Scene, path: Path) -> bytes | dict[Path, bytes]:
    """The output ``path``: a ``.glb`` is one file; a ``.gltf`` is its JSON and, with
    binary data, ``OUT.bin`` beside it (then a mapping path -> bytes of both)."""
    images: dict[Path, bytes] = {}  # the .gltf's image files beside it
    choice = scene.meshes[0].info.get("write", {}) if scene.meshes else {}
    compress = gltf_codecs.output_compression(scene, choice.get("compress"))
    encodings = gltf_codecs.normal_encodings(scene, compress, choice.get("normal_bits"))
    if scene.format in ("gltf", "glb") and scene.document:
        document, writer = _edited_document(scene, path, images, encodings,
                                            gltf_codecs.normal_encodings(scene, compress, None))
    else:
        document, writer = _new_document(scene, path, images, encodings)
    _require_quantization(document)
    blob = writer.blob()
    if compress == "meshopt" and blob:
        blob, document["buffers"] = gltf_codecs.compress_meshopt(document, blob, writer.filtered)
    else:
        if compress == "draco" and blob:
            blob = gltf_codecs.compress_draco(document, blob, _json_reader(document, blob))
        document["buffers"] = [{"byteLength": len(blob)}] if blob else []
    if not blob:
        document.pop("bufferViews", None)
    try:
        check_document(document)  # what the reader checks first: never write what it refuses
    except MeshprepError as error:
        raise MeshprepError(f"{path}: the output would not read back ({error})") from None
    return serialized(document, blob, path, images)


def serialized(document: dict, blob: bytes, path: Path,
               images: dict[Path, bytes] | None = None) -> bytes | dict[Path, bytes]:
    """``document`` (JSON, one buffer) and its buffer ``blob`` as the files of ``path``: a
    ``.glb``'s bytes, or a ``.gltf``'s JSON with ``OUT.bin`` (and ``images``) beside it."""
    if path.suffix.lower() == ".glb":
        return _glb_bytes(document, blob)
    files = dict(images or {})
    if blob:
        companion = path.with_suffix(".bin")
        document["buffers"][0]["uri"] = _uri(companion.name)
        files[companion] = blob
    # the companion first: the output names it, so it is renamed into place last
    return {**files, path: (json.dumps(document, indent=1) + "\n").encode("utf-8")}


def _glb_bytes(document: dict, blob: bytes) -> bytes:
    """A GLB container: header, JSON chunk (space-padded), BIN chunk (zero-padded)."""
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    chunks = struct.pack("<I4s", len(text), b"JSON") + text
    if blob:
        blob += b"\0" * ((-len(blob)) % 4)
        chunks += struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


class _BlobWriter:
    """Appends aligned bufferViews and accessors to a document (JSON) being written."""

    def __init__(self, document: dict) -> None:
        self.document = document
        self.parts: list[bytes] = []
        self.size = 0
        #: id(bufferView JSON) -> the rows its meshopt OCTAHEDRAL filter encodes (when
        #: compressed; by identity, as pruning renumbers the views)
        self.filtered: dict[int, bytes] = {}
        #: bytes of the meshopt fallback buffer (buffer 1, no data) that copied compressed
        #: views lay out their plain data in, and the extension naming it
        self.fallback = 0
        self.fallback_codec: str | None = None

    def _put(self, payload: bytes) -> int:
        """``payload`` appended to buffer 0, 4-byte aligned; its offset there."""
        pad = (-self.size) % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        self.parts.append(payload)
        self.size += len(payload)
        return self.size - len(payload)

    def view(self, payload: bytes, extra: dict | None = None) -> int:
        views = self.document.setdefault("bufferViews", [])
        views.append({"buffer": 0, "byteOffset": self._put(payload), "byteLength": len(payload),
                      **(extra or {})})
        return len(views) - 1

    def copy_view(self, view: dict, buffers: list[bytes]) -> int:
        """A copy of bufferView ``view`` (JSON) of a document whose buffers hold ``buffers``.

        A view compressed with meshopt keeps its compressed bytes (copied into buffer 0)
        and its plain layout, which now lies in the fallback buffer (buffer 1, which holds
        no data: :meth:`buffers`), so its decoded bytes stay what they were."""
        extra = {k: v for k, v in view.items() if k not in ("buffer", "byteOffset", "byteLength")}
        extensions = extra.get("extensions") or {}
        codec = next((name for name in gltf_codecs.MESHOPT if name in extensions), None)
        if codec is None:
            start = view.get("byteOffset", 0)
            return self.view(buffers[view["buffer"]][start:start + view["byteLength"]], extra)
        compressed = dict(extensions[codec])
        start = compressed.get("byteOffset", 0)
        payload = buffers[compressed["buffer"]][start:start + compressed["byteLength"]]
        compressed.update(buffer=0, byteOffset=self._put(payload))
        self.fallback += (-self.fallback) % 4
        views = self.document.setdefault("bufferViews", [])
        views.append({"buffer": 1, "byteOffset": self.fallback, "byteLength": view["byteLength"],
                      **extra, "extensions": {**extensions, codec: compressed}})
        self.fallback += view["byteLength"]
        self.fallback_codec = codec
        return len(views) - 1

    def buffers(self) -> list[dict]:
        """The document's buffers: buffer 0 (:meth:`blob`, if any), then the fallback buffer
        of copied meshopt views."""
        size = self.size + (-self.size) % 4  # len(self.blob()), without joining the parts
        buffers = [{"byteLength": size}] if size else []
        if self.fallback:
            buffers.append({"byteLength": self.fallback,
                            "extensions": {self.fallback_codec: {"fallback": True}}})
        return buffers

    def accessor(self, stored: np.ndarray, kind: dict, target: int, bounds: bool = False) -> int:
        """A new accessor of ``stored`` ((count, width), the component type's dtype)
        with ``kind``'s componentType, normalized and type (and name)."""
        stored = np.ascontiguousarray(stored)
        item = stored.dtype.itemsize * stored.shape[1]
        extra = {"target": target}
        payload = stored.tobytes()
        if target == _ARRAY_BUFFER and item % 4:
            # vertex attribute elements must be 4-byte aligned: pad each to a stride
            stride = item + (-item) % 4
            padded = np.zeros((len(stored), stride), np.uint8)
            padded[:, :item] = stored.view(np.uint8).reshape(len(stored), item)
            payload, extra["byteStride"] = padded.tobytes(), stride
        accessor = {"bufferView": self.view(payload, extra), "componentType": kind["componentType"],
                    "count": len(stored), "type": kind["type"]}
        if kind.get("normalized"):
            accessor["normalized"] = True
        if kind.get("name"):
            accessor["name"] = kind["name"]
        if bounds:
            accessor["min"] = stored.min(axis=0).tolist() if len(stored) else []
            accessor["max"] = stored.max(axis=0).tolist() if len(stored) else []
        accessors = self.document.setdefault("accessors", [])
        accessors.append(accessor)
        return len(accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.parts) + b"\0" * ((-self.size) % 4)


def _float_kind(width: int) -> dict:
    return {"componentType": _FLOAT, "type": _TYPE_OF_WIDTH[width]}


def _quantized(values: np.ndarray, kind: dict) -> np.ndarray:
    """``values`` (float64, as decoded) in ``kind``'s component type, rounded to nearest."""
    dtype = np.dtype(_COMPONENT[kind["componentType"]])
    if dtype.kind == "f":
        return values.astype(np.float32)
    if kind.get("normalized"):
        scale = _NORMALIZE[dtype.type]
        return np.clip(np.rint(values * scale), -scale if dtype.kind == "i" else 0, scale).astype(dtype)
    limits = np.iinfo(dtype)
    return np.clip(np.rint(values), limits.min, limits.max).astype(dtype)


def _encode_primitive(writer: _BlobWriter, mesh: Mesh, faces: np.ndarray, primitive: dict,
                      kinds: dict[str, dict] | None = None,
                      kept: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                      normals: quantize.NormalEncoding = quantize.FLOAT,
                      keep_normals: bool = False) -> None:
    """Point ``primitive`` (JSON) at new accessors holding ``mesh``'s data for ``faces``.

    ``kinds``: glTF attribute name (``target0:POSITION`` for targets) -> the accessor kind
    to keep (componentType, normalized, type); float otherwise. ``kept``: name -> (rows,
    stored values) of untouched vertices, copied as they are. A flat mesh (no normals in
    the file) is welded back by its data and written without ``NORMAL``. ``normals``:
    how NORMAL is stored (:mod:`meshprep.quantize`); ``keep_normals``: the untouched
    vertices' stored normals are copied (the input's own encoding, per component).
    """
    kinds, kept = kinds or {}, kept or {}
    flat = mesh.info.get("normals_source") == "flat"
    columns = {"POSITION": mesh.positions}
    if not flat:
        columns["NORMAL"] = mesh.normals
    columns.update({_gltf_name(k) if not k.startswith("target") else k: v
                    for k, v in mesh.attributes.items()})
    used, local = np.unique(faces, return_inverse=True)
    local = local.reshape(-1, 3)
    if flat:  # corners with equal data become one vertex again
        rows = np.concatenate([columns[k][used] for k in sorted(columns)], axis=1)
        ids, first = unique_rows_in_order(rows)
        used, local = used[first], ids[local]
    attributes: dict[str, int] = {}
    targets: dict[int, dict[str, int]] = {}
    for name, values in columns.items():
        kind = kinds.get(name, _float_kind(values.shape[1]))
        code = None
        if name == "NORMAL":
            kind = {**kind, **_normal_kind(normals)}
            if normals.scheme == "octahedral":
                code = quantize.octahedral_code(values[used], normals)
                code[:, 3] = 0  # the padding the plain view holds
                stored = gltf_codecs.octahedral(code)[:, :3]
            else:
                stored = quantize.encode(values[used], normals)
        else:
            stored = _quantized(values[used], kind)
        if name in kept and (name != "NORMAL" or keep_normals):
            rows, original = kept[name]
            where = np.flatnonzero(np.isin(used, rows))
            stored[where] = original[used[where]]
        if name.split(":")[-1] == "POSITION" and stored.dtype.kind != "f" and not np.array_equal(
                _decoded(stored, bool(kind.get("normalized"))), values[used]):
            # new vertices off the integer grid: snapped, they would leave the surface
            # (and open seams); float32 holds the grid's values exactly and theirs closely
            kind, stored = {**kind, **_float_kind(3)}, values[used].astype(np.float32)
            kind.pop("normalized", None)
        if name == "NORMAL" and not _keeps_tag(stored, kind, local, mesh, normals):
            kind, stored, code = _float_kind(3), values[used].astype(np.float32), None
        semantic = name.split(":", 1)[-1]
        index = writer.accessor(stored, kind, _ARRAY_BUFFER, bounds=semantic == "POSITION")
        if code is not None:
            view = writer.document["bufferViews"][writer.document["accessors"][index]["bufferView"]]
            writer.filtered[id(view)] = code.tobytes()
        if name.startswith("target"):
            targets.setdefault(int(name[len("target"):].split(":")[0]), {})[semantic] = index
        else:
            attributes[name] = index
    primitive["attributes"] = attributes
    if targets:
        primitive["targets"] = [targets[t] for t in sorted(targets)]
    else:
        primitive.pop("targets", None)
    component = _USHORT if len(used) <= 65535 else _UINT
    primitive["indices"] = writer.accessor(
        local.reshape(-1, 1).astype(_COMPONENT[component]),
        {"componentType": component, "type": "SCALAR"}, _ELEMENT_ARRAY_BUFFER)
    primitive["mode"] = _TRIANGLES


def _json_reader(document: dict, blob: bytes):
    """``read(accessor index)``: an accessor of a document being written (JSON, one
    buffer ``blob``) as stored, for the codecs."""
    gltf = gltf_json.document(gltf_json.parse(json.dumps(document)))
    return lambda index: _stored_values(Path(""), gltf, [blob], index)


def _normal_kind(encoding: quantize.NormalEncoding) -> dict:
    """The NORMAL accessor's componentType and normalized flag for ``encoding``."""
    if not encoding.quantized:
        return {"componentType": _FLOAT, "normalized": False}
    return {"componentType": _BYTE if encoding.dtype == np.int8 else _SHORT, "normalized": True}


def _require_quantization(document: dict) -> None:
    """List KHR_mesh_quantization as used and required when an attribute the core
    specification has as float (POSITION, NORMAL, TANGENT) is stored as integers."""
    accessors = document.get("accessors", [])
    quantized = any(accessors[i]["componentType"] != _FLOAT
                    for mesh in document.get("meshes", []) for p in mesh.get("primitives", [])
                    for k, i in p.get("attributes", {}).items()
                    if k in ("POSITION", "NORMAL", "TANGENT") and isinstance(i, int))
    if quantized:
        gltf_codecs.list_extension(document, _QUANTIZATION)


def _keeps_tag(stored: np.ndarray, kind: dict, faces: np.ndarray, mesh: Mesh,
               normals: quantize.NormalEncoding) -> bool:
    """Whether quantized normals ``stored`` (``normals``) still meet the Θ that
    ``mesh.tags`` promise (the client normalizes them); float normals are what the tag was
    measured on. A tag that covers poses besides mesh space (node transforms, skins,
    morphs) holds for the quantized ones only if its poses were measured on them
    (:data:`meshprep.export.POSED_ENCODING`, on a sealed tag). The integers are measured as
    every reader model of :mod:`meshprep.export` sees them."""
    tags = mesh.tags
    if stored.dtype.kind == "f" or not tags:
        return True
    from meshprep.export import POSED_ENCODING, is_sealed, reader_cos_phi

    if (tags.get("poses") or {}).get("count", 1) > 1 and not (
            mesh.info.get(POSED_ENCODING) == normals and is_sealed(mesh)):
        return False
    low, margin, _ = reader_cos_phi(_decoded(stored, bool(kind.get("normalized"))), faces,
                                     snorm=True)
    return low - margin >= tags["theta"]


def _kept_data(state: dict, document: pygltflib.GLTF2, source: pygltflib.Primitive,
               mesh: Mesh, original: Mesh) -> tuple[dict, dict]:
    """The accessor kinds of ``source``'s attributes, and for its integer (quantized)
    attributes the stored values of the vertices refinement left as they were loaded."""
    names = {k: v for k, v in vars(source.attributes).items() if v is not None}
    names.update({f"target{t}:{k}": v for t, target in enumerate(source.targets or [])
                  for k, v in target.items()})
    kinds, kept = {}, {}
    loaded = repair_normals(original.copy())  # the mesh as load() handed it out
    columns = {"POSITION": (mesh.positions, loaded.positions),
               "NORMAL": (mesh.normals, loaded.normals)}
    columns.update({(_gltf_name(k) if not k.startswith("target") else k): (v, loaded.attributes[k])
                    for k, v in mesh.attributes.items() if k in loaded.attributes})
    for name, index in names.items():
        accessor = document.accessors[index]
        kinds[name] = {"componentType": accessor.componentType, "type": accessor.type,
                       "normalized": bool(accessor.normalized), "name": accessor.name}
        if accessor.componentType == _FLOAT or name not in columns or \
                mesh.info.get("normals_source") == "flat":
            continue  # float data round-trips exactly; flat corners are welded by value
        now, then = columns[name]
        count = min(len(then), len(now))  # simplify drops vertices: compare what is left
        same = np.flatnonzero((now[:count] == then[:count]).all(axis=1))
        kept[name] = (same, _stored_values(Path(""), document, state["buffers"], index))
    return kinds, kept


def _edited_document(scene: Scene, path: Path, images: dict[Path, bytes],
                     encodings: list[quantize.NormalEncoding],
                     own: list[quantize.NormalEncoding]) -> tuple[dict, _BlobWriter]:
    """The source document (JSON) with changed primitives re-encoded and one buffer;
    ``encodings``: each mesh's normal encoding, ``own`` the input's (a primitive whose
    encoding changes is re-encoded too); ``images`` gets the image files a ``.gltf``
    output writes beside it."""
    state = scene.document
    source: pygltflib.GLTF2 = state["gltf"]
    document = _json_copy(state["json"])  # the input's own JSON, as it was written
    writer = _BlobWriter(document)
    _repack_views(document, state["buffers"], writer)
    _place_images(document, writer, Path(scene.source), path, images)
    replaced: set[int] = set()
    for mesh, original, (mesh_index, prim_index), encoding, input_encoding in zip(
            scene.meshes, state["originals"], state["sources"], encodings, own):
        primitive = document["meshes"][mesh_index]["primitives"][prim_index]
        if not _same_mesh(mesh, original) or encoding != input_encoding:
            replaced.update(c[k] for c, k in _references(primitive, "accessor"))
            kinds, kept = _kept_data(state, source, source.meshes[mesh_index].primitives[prim_index],
                                     mesh, original)
            _encode_primitive(writer, mesh, mesh.faces, primitive, kinds, kept, encoding,
                              quantize.keeps_stored(encoding, input_encoding))
    for mesh, (mesh_index, _) in zip(scene.meshes, state["sources"]):
        _set_tags(document["meshes"][mesh_index], mesh.tags)
    _prune(document, replaced)
    return document, writer


def _json_copy(value: object) -> object:
    """A deep copy of a JSON tree: its objects and arrays copied (what else it holds by
    :func:`copy.deepcopy`), several times faster than ``copy.deepcopy`` of all of it."""
    if isinstance(value, dict):
        return {key: _json_copy(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_json_copy(item) for item in value]
    return value if isinstance(value, str | int | float | None) else copy.deepcopy(value)


def _set_tags(gltf_mesh: dict, tags: dict | None) -> None:
    """Put ``tags`` at ``extras.meshprep`` (None: remove the one the input had: it was
    dropped), keeping every other extra."""
    extras = gltf_mesh.get("extras") if isinstance(gltf_mesh.get("extras"), dict) else None
    if tags is not None:
        gltf_mesh["extras"] = {**(extras or {}), "meshprep": copy.deepcopy(tags)}
    elif extras is not None and "meshprep" in extras:
        rest = {k: v for k, v in extras.items() if k != "meshprep"}
        if rest:
            gltf_mesh["extras"] = rest
        else:
            del gltf_mesh["extras"]


def _same_mesh(a: Mesh, b: Mesh) -> bool:
    return (a.faces.shape == b.faces.shape and np.array_equal(a.faces, b.faces)
            and np.array_equal(a.positions, b.positions) and np.array_equal(a.normals, b.normals)
            and a.attributes.keys() == b.attributes.keys()
            and all(np.array_equal(a.attributes[k], b.attributes[k]) for k in a.attributes))


#: Keys whose integer value is an accessor index; keys whose value maps names to them.
_ACCESSOR_KEYS = {"indices", "inverseBindMatrices", "input", "output"}
_ACCESSOR_MAPS = {"attributes"}


def _references(node, kind: str) -> list[tuple[dict, object]]:
    """Every place in a glTF JSON tree that holds an ``"accessor"`` or ``"bufferView"``
    index, as (container, key), in no particular order: primitive attributes and
    indices, morph targets, skins, animation samplers, and the same keys in any extension
    (e.g. the ``attributes`` of ``EXT_mesh_gpu_instancing``); bufferViews of accessors,
    sparse data and images; the bitstream's bufferView of ``KHR_draco_mesh_compression``
    (whose ``attributes`` are Draco's own ids). (A walk with a stack: 100,000 nodes cost
    no generator each.)"""
    found: list[tuple[dict, object]] = []
    pending = [node]
    while pending:
        item = pending.pop()
        if isinstance(item, list):
            pending.extend(item)
            continue
        if not isinstance(item, dict):
            continue
        for key, value in item.items():
            if key == gltf_codecs.DRACO and isinstance(value, dict):
                # its attributes are Draco attribute ids, not accessors
                if kind == "bufferView" and isinstance(value.get("bufferView"), int):
                    found.append((value, "bufferView"))
                continue
            if kind == "bufferView" and key == "bufferView" and isinstance(value, int):
                found.append((item, key))
            elif kind == "accessor" and key in _ACCESSOR_KEYS and isinstance(value, int):
                found.append((item, key))
            elif kind == "accessor" and key in _ACCESSOR_MAPS and isinstance(value, dict):
                found.extend((value, k) for k, v in value.items() if isinstance(v, int))
            elif kind == "accessor" and key == "targets" and isinstance(value, list):
                found.extend((target, k) for target in value if isinstance(target, dict)
                             for k, v in target.items() if isinstance(v, int))
            elif isinstance(value, dict | list):
                pending.append(value)
    return found


def _renumber(document: dict, kind: str, keep: list[int]) -> None:
    """Keep the listed ``kind`` items (in order) and point every reference at them."""
    remap = {old: new for new, old in enumerate(keep)}
    for container, key in _references(document, kind):
        container[key] = remap[container[key]]
    items = document["accessors" if kind == "accessor" else "bufferViews"]
    items[:] = [items[i] for i in keep]


def _prune(document: dict, candidates: set[int]) -> None:
    """Remove replaced accessors nothing refers to any more, then unused bufferViews."""
    referenced = {c[k] for c, k in _references(document, "accessor")}
    accessors = document.get("accessors", [])
    drop = candidates - referenced
    if drop:
        _renumber(document, "accessor", [i for i in range(len(accessors)) if i not in drop])
    views = document.get("bufferViews", [])
    used = {c[k] for c, k in _references(document, "bufferView")}
    if len(used) < len(views):
        _renumber(document, "bufferView", [i for i in range(len(views)) if i in used])


def _repack_views(document: dict, buffers: list[bytes], writer: _BlobWriter) -> None:
    """Copy every bufferView into the writer's buffer, in order (indices kept; meshopt views
    as :meth:`_BlobWriter.copy_view` copies them)."""
    views = document.get("bufferViews", [])
    document["bufferViews"] = []
    for view in views:
        writer.copy_view(view, buffers)


def _place_images(document: dict, writer: _BlobWriter, source: Path, path: Path,
                  images: dict[Path, bytes]) -> None:
    """Images of a ``.glb`` go into its buffer; a ``.gltf``'s image files outside the
    output's folder are copied beside it (into ``images``), so that the output never
    refers back into the input's folder."""
    binary = path.suffix.lower() == ".glb"
    source_dir = source.parent
    library = materials.Library(folders={})
    for index, image in enumerate(document.get("images", [])):
        uri = image.get("uri")
        if not uri:
            continue
        if uri.startswith("data:"):
            if binary:
                header, payload = uri.split(",", 1)
                image.pop("uri")
                image["mimeType"] = image.get("mimeType") or header[5:].split(";")[0]
                image["bufferView"] = writer.view(base64.b64decode(payload))
        elif "://" not in uri:
            file = input_file(source, _file_name(uri))
            if binary and file.is_file():
                image.pop("uri")
                image["mimeType"] = image.get("mimeType") or materials.MIME.get(file.suffix.lower(),
                                                                       "image/png")
                image["bufferView"] = writer.view(read_input(file))
            elif file.is_file():
                library.materials[str(index)] = [("map_Kd", _file_name(uri))]
                library.folders[str(index)] = source_dir
            # (a missing file stays referenced, as in the input)
    names, files = materials.placed_textures(library, path)
    images.update(files)
    for index, image in enumerate(document.get("images", [])):
        if str(index) in library.materials:
            image["uri"] = _uri(names[_file_name(image["uri"]).replace("\\", "/")])


def _texture_maker(document: dict, writer: _BlobWriter, library: materials.Library | None,
                   path: Path, images: dict[Path, bytes]):
    """A function giving the glTF texture index for a ``.mtl`` texture reference (None
    where it names no file), adding its image and texture once."""
    if library is None:
        return lambda reference: None
    names, files = materials.placed_textures(library, path)
    found = materials.texture_files(library)
    made: dict[str, int] = {}

    def texture(reference: str | None) -> int | None:
        if reference not in found:
            return None
        if reference not in made:
            file = found[reference]
            image: dict = {"name": file.stem}
            if path.suffix.lower() == ".glb":
                image["mimeType"] = materials.MIME.get(file.suffix.lower(), "image/png")
                image["bufferView"] = writer.view(read_input(file))
            else:
                image["uri"] = quote(names[reference])
                placed = path.parent / names[reference]
                if placed in files:
                    images[placed] = files[placed]
            document.setdefault("images", []).append(image)
            document.setdefault("textures", []).append({"source": len(document["images"]) - 1})
            made[reference] = len(document["textures"]) - 1
        return made[reference]
    return texture


def _new_document(scene: Scene, path: Path, images: dict[Path, bytes],
                  encodings: list[quantize.NormalEncoding]) -> tuple[dict, _BlobWriter]:
    """A fresh glTF document (JSON) for a scene loaded from another format: an OBJ's
    ``.mtl`` materials become PBR materials (:mod:`meshprep.io.materials`), their images
    embedded in a ``.glb`` or written beside a ``.gltf`` (into ``images``); texture
    coordinates of an OBJ or PLY are turned to glTF's (v down from the image's top, theirs
    up)."""
    document: dict = {"asset": {"generator": "meshprep", "version": "2.0"},
                      "meshes": [], "nodes": [], "materials": []}
    writer = _BlobWriter(document)
    # an OBJ's .mtl, a PLY's TextureFile textures
    library = (scene.document or {}).get("library") if scene.format in ("obj", "ply") else None
    # an OBJ's (o, g) names per face group: the o names the mesh and node where there is
    # one (as Blender names its object), and each primitive carries its o and g in extras
    objects = ((scene.document or {}).get("objects") or []) if scene.format == "obj" else []
    single = {o for o, _ in objects}
    made: dict[str, int] = {}
    texture = _texture_maker(document, writer, library, path, images)
    for mesh, encoding in zip(scene.meshes, encodings):
        if scene.format in ("obj", "ply"):
            mesh = replace(mesh, attributes=flipped_uv(mesh.attributes))
        if len(single) == 1 and None not in single:
            mesh = replace(mesh, name=next(iter(single)))
        gltf_mesh: dict = {"primitives": []}
        if mesh.name:
            gltf_mesh["name"] = mesh.name
        _set_tags(gltf_mesh, mesh.tags)
        for group in np.unique(mesh.face_groups):
            primitive: dict = {}
            name = mesh.group_names[group] if group < len(mesh.group_names) else None
            if name:  # (an OBJ group without usemtl has no material)
                if name not in made:
                    made[name] = len(document["materials"])
                    statements = library.materials.get(name) if library else None
                    document["materials"].append(
                        {"name": name} if statements is None else
                        materials.gltf_material(name, statements, texture))
                primitive["material"] = made[name]
            if group < len(objects) and any(objects[group]):  # the OBJ's o and g names
                primitive["extras"] = {key: name for key, name in zip(("object", "group"), objects[group])
                                       if name is not None}
            _encode_primitive(writer, mesh, mesh.faces[mesh.face_groups == group], primitive,
                              normals=encoding)
            gltf_mesh["primitives"].append(primitive)
        node = {"mesh": len(document["meshes"])}
        if mesh.name:
            node["name"] = mesh.name
        document["nodes"].append(node)
        document["meshes"].append(gltf_mesh)
    if not document["materials"]:
        del document["materials"]
    document["scenes"] = [{"nodes": list(range(len(document["nodes"])))}]
    document["scene"] = 0
    return document, writer
