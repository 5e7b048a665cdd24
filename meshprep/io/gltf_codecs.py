"""Compressed glTF, decoded to a plain document before reading.

``EXT_meshopt_compression`` (and its ratified twin ``KHR_meshopt_compression``) compresses
bufferViews; ``KHR_draco_mesh_compression`` compresses whole primitives. Both are decoded
by their reference implementations: meshoptimizer's decoder through the ``meshopt``
package (its JavaScript module's API: modes ATTRIBUTES, TRIANGLES, INDICES and filters
OCTAHEDRAL, QUATERNION, EXPONENTIAL, COLOR) and Google's Draco through ``DracoPy``. The
decoded bytes go into new buffers and the document (JSON) is rewritten to point at them,
without the extensions, so the reader sees what a client's decoder hands its renderer and
the writer repacks plain data. Both packages are the ``compressed`` extra: a file that
needs a missing one is refused with one line naming the extension and the extra, unless
its meshopt extension is optional and the fallback buffer holds the uncompressed data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from meshprep.errors import MeshprepError

MESHOPT = ("EXT_meshopt_compression", "KHR_meshopt_compression")
DRACO = "KHR_draco_mesh_compression"
#: The compression extensions this module decodes.
DECODED = (*MESHOPT, DRACO)
_EXTRA = "pip install 'meshprep[compressed]'"
_MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")
_FILTERS = {"EXT_meshopt_compression": ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL"),
            "KHR_meshopt_compression": ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL", "COLOR")}
#: glTF componentType -> numpy dtype, for the accessors Draco fills.
_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
              5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def require_meshopt():
    """The ``meshopt`` module, or a one-line error naming the extra that installs it."""
    try:
        import meshopt
    except ImportError:
        raise MeshprepError(f"EXT_meshopt_compression needs the meshopt package: {_EXTRA}") \
            from None
    return meshopt


def is_fallback(buffer: dict) -> bool:
    """Whether glTF ``buffer`` (JSON) is a meshopt fallback buffer, which may hold no data."""
    extensions = buffer.get("extensions") or {}
    return any(bool((extensions.get(name) or {}).get("fallback")) for name in MESHOPT)


def decompress(path: Path, document: dict, buffers: list[bytes]) -> dict | None:
    """Decode every compressed bufferView and primitive of ``document`` (the file's JSON,
    edited in place; ``buffers`` gets the decoded buffers appended). Returns what was
    decoded, ``{"meshopt": extension name or None, "draco": bool, "filters": {bufferView:
    (filter, storage bits)}}`` (8 or 16 for an OCTAHEDRAL view), or None for a file without compression."""
    used = set(document.get("extensionsUsed") or [])
    meshopt_name = next((name for name in MESHOPT if name in used), None)
    draco = DRACO in used
    if meshopt_name is None and not draco:
        return None
    users = _view_users(document)
    filters = {}
    if meshopt_name is not None:
        filters = _decode_meshopt(path, document, buffers, meshopt_name, users)
    if draco:
        _decode_draco(path, document, buffers)
    for key in ("extensionsUsed", "extensionsRequired"):
        left = [name for name in document.get(key) or [] if name not in DECODED]
        if left:
            document[key] = left
        else:
            document.pop(key, None)
    return {"meshopt": meshopt_name, "draco": draco, "filters": filters}


def _view_users(document: dict) -> dict[int, str]:
    """bufferView index -> the mesh whose accessors read it (for error messages)."""
    accessors = document.get("accessors") or []
    users: dict[int, str] = {}
    for m, mesh in enumerate(document.get("meshes") or []):
        for primitive in mesh.get("primitives") or []:
            indices = [*(primitive.get("attributes") or {}).values(), primitive.get("indices")]
            indices += [i for target in primitive.get("targets") or [] for i in target.values()]
            for index in indices:
                if isinstance(index, int) and 0 <= index < len(accessors):
                    view = accessors[index].get("bufferView")
                    users.setdefault(view, f"mesh {mesh.get('name') or f'mesh{m}'!r}")
    return users


class _Packer:
    """Decoded blobs laid out 4-byte aligned in one new buffer; the bufferViews placed
    in it carry buffer index -1 until :meth:`append` gives them the real one."""

    def __init__(self) -> None:
        self.parts: list[tuple[int, bytes]] = []
        self.size = 0

    def place(self, view: dict, blob: bytes) -> None:
        self.size += (-self.size) % 4
        self.parts.append((self.size, blob))
        view.update({"buffer": -1, "byteOffset": self.size, "byteLength": len(blob)})
        self.size += len(blob)

    def append(self, document: dict, buffers: list[bytes]) -> None:
        if not self.parts:
            return
        merged = bytearray(self.size)
        for offset, blob in self.parts:
            merged[offset:offset + len(blob)] = blob
        document.setdefault("buffers", []).append({"byteLength": self.size})
        buffers.append(bytes(merged))
        for view in document.get("bufferViews") or []:
            if view.get("buffer") == -1:
                view["buffer"] = len(buffers) - 1


def _decode_meshopt(path: Path, document: dict, buffers: list[bytes], name: str,
                    users: dict[int, str]) -> dict[int, tuple[str, int]]:
    """Replace each compressed bufferView by its decoded bytes in one new buffer; the
    filter of each filtered view."""
    required = name in (document.get("extensionsRequired") or [])
    try:
        meshopt = require_meshopt()
    except MeshprepError:
        if required or not _fallbacks_hold_data(document, buffers, name):
            raise MeshprepError(f"{path}: {name} needs the meshopt package: {_EXTRA}") from None
        meshopt = None
    if meshopt is not None:
        _check_decoded_size(path, document, name)
    packer, filters = _Packer(), {}
    for index, view in enumerate(document.get("bufferViews") or []):
        spec = (view.get("extensions") or {}).get(name)
        if spec is None:
            continue
        if spec.get("filter", "NONE") != "NONE":
            filters[index] = (spec["filter"], 8 * (spec.get("byteStride") or 0) // 4)
        view["extensions"].pop(name)
        if not view["extensions"]:
            view.pop("extensions")
        if meshopt is None:
            continue  # the view's own buffer, byteOffset and byteLength are the fallback's
        where = f"{path}: {users.get(index, f'bufferView {index}')}: {name}"
        packer.place(view, _meshopt_view(meshopt, spec, buffers, view, name, where))
    packer.append(document, buffers)
    return filters


#: Bytes held per decoded byte while the compressed views are decoded and packed (the
#: decoder's array, its bytes, the packed buffer).
_DECODING_COPIES = 3


def _check_decoded_size(path: Path, document: dict, name: str) -> None:
    """Refuse, before decoding, compressed views that decode to more than the memory
    available can hold (a few MB of meshopt data can declare gigabytes, and an
    allocation the system overcommits ends in the OOM killer, not an error)."""
    from meshprep.refine.limits import available_memory

    total = 0
    for view in document.get("bufferViews") or []:
        spec = (view.get("extensions") or {}).get(name) or {}
        count, stride = spec.get("count"), spec.get("byteStride")
        if isinstance(count, int) and isinstance(stride, int) and count > 0 and stride > 0:
            total += count * stride
    available = available_memory()
    if _DECODING_COPIES * total > available:
        raise MeshprepError(f"{path}: its {name} data decodes to {total:,} bytes, more than "
                            f"the {available / 2**30:.2f} GiB of memory available can hold "
                            "while decoding")


def _fallbacks_hold_data(document: dict, buffers: list[bytes], name: str) -> bool:
    """Whether every bufferView compressed with ``name`` can be read from its fallback."""
    for view in document.get("bufferViews") or []:
        if name in (view.get("extensions") or {}):
            index = view.get("buffer", 0)
            end = view.get("byteOffset", 0) + view.get("byteLength", 0)
            if not 0 <= index < len(buffers) or len(buffers[index]) < end:
                return False
    return True


def _meshopt_view(meshopt, spec: dict, buffers: list[bytes], view: dict, name: str,
                  where: str) -> bytes:
    """The decoded bytes of one compressed bufferView (``spec`` is its extension object)."""
    mode, filter_ = spec.get("mode"), spec.get("filter", "NONE")
    count, stride = spec.get("count"), spec.get("byteStride")
    buffer, offset, length = spec.get("buffer"), spec.get("byteOffset", 0), spec.get("byteLength")
    if mode not in _MODES or filter_ not in _FILTERS[name] or not all(
            isinstance(v, int) and v >= 0 for v in (count, stride, buffer, offset, length)):
        raise MeshprepError(f"{where}: mode {mode!r}, filter {filter_!r}, count {count!r}, "
                            f"byteStride {stride!r} or its buffer range is not valid")
    if count * stride != view.get("byteLength"):
        raise MeshprepError(f"{where}: decodes to {count} × {stride} bytes, the bufferView "
                            f"declares {view.get('byteLength')}")
    if buffer >= len(buffers) or offset + length > len(buffers[buffer]):
        raise MeshprepError(f"{where}: compressed data runs past the end of buffer {buffer}")
    data = buffers[buffer][offset:offset + length]
    try:  # the octahedral filter is undone below, as the clients' decoder does it
        decoded = meshopt.decode_gltf_buffer(
            data, count, stride, mode, None if filter_ in ("NONE", "OCTAHEDRAL") else filter_)
    except ValueError as error:
        raise MeshprepError(f"{where}: cannot decode: {error}") from None
    if filter_ == "OCTAHEDRAL":
        if stride not in (4, 8):
            raise MeshprepError(f"{where}: OCTAHEDRAL needs byteStride 4 or 8, not {stride}")
        return octahedral(np.ascontiguousarray(decoded).view(np.int8 if stride == 4 else np.int16)
                          .reshape(count, 4)).tobytes()
    return np.ascontiguousarray(decoded).tobytes()


def octahedral(encoded: np.ndarray) -> np.ndarray:
    """Undo the OCTAHEDRAL filter: (n, 4) int8 or int16 rows (x, y, one, w) -> (n, 4) of the
    same dtype, (x, y, z) the unit vector scaled to the type's maximum, w kept.

    This is meshoptimizer's WebAssembly decoder, the one web clients (three.js, Babylon.js,
    glTF-Transform) run, step for step in float32 with rounding to nearest even. The
    specification's pseudo-code rounds half away from zero, and meshoptimizer 1.3's
    native decoder (inside the ``meshopt`` package) gives other integers on some inputs
    (off by one in x or y on about 0.5 % of spot's normals); a tag is measured on what
    the clients decode."""
    wide = encoded.astype(np.int32)
    maximum = np.float32(np.iinfo(encoded.dtype).max)
    if encoded.dtype == np.int16:
        wide[:, 2] &= 0x7FFF  # the decoder reads "one" as unsigned
    x, y, one = (wide[:, k].astype(np.float32) for k in range(3))
    z = one - (np.abs(x) + np.abs(y))
    t = np.minimum(z, np.float32(0))
    x = x + np.where(x < 0, -t, t)
    y = y + np.where(y < 0, -t, t)
    scale = maximum / np.sqrt(x * x + (y * y + z * z))
    result = encoded.copy()
    for k, value in enumerate((x, y, z)):
        result[:, k] = np.rint(value * scale).astype(np.int32).astype(encoded.dtype)
    return result


def _decode_draco(path: Path, document: dict, buffers: list[bytes]) -> None:
    """Give every accessor of each Draco primitive a bufferView of its decoded data."""
    try:
        DracoPy = require_draco()
    except MeshprepError as error:
        raise MeshprepError(f"{path}: {error}") from None
    accessors = document.get("accessors") or []
    views = document.setdefault("bufferViews", [])
    packer = _Packer()

    def place(values: np.ndarray, accessor: dict) -> None:
        views.append({})
        packer.place(views[-1], values.astype(values.dtype.newbyteorder("<")).tobytes())
        accessor["bufferView"], accessor["byteOffset"] = len(views) - 1, 0
        if values.dtype.kind == "f" and len(values) and "min" in accessor and "max" in accessor:
            # an encoder states the bounds of its input, not of what its quantization decodes
            # to; the accessor now holds the decoded values (written as they are, uncompressed)
            accessor["min"], accessor["max"] = values.min(axis=0).tolist(), values.max(axis=0).tolist()

    for m, mesh in enumerate(document.get("meshes") or []):
        for primitive in mesh.get("primitives") or []:
            spec = (primitive.get("extensions") or {}).pop(DRACO, None)
            if spec is None:
                continue
            if not primitive["extensions"]:
                primitive.pop("extensions")
            where = f"{path}: mesh {mesh.get('name') or f'mesh{m}'!r}: {DRACO}"
            decoded = _draco_mesh(DracoPy, spec, primitive, document, buffers, where)
            faces = np.asarray(decoded.faces).reshape(-1)
            ids = spec.get("attributes") or {}
            for semantic, unique_id in ids.items():
                index = (primitive.get("attributes") or {}).get(semantic)
                if not isinstance(index, int) or not 0 <= index < len(accessors):
                    raise MeshprepError(f"{where}: attribute {semantic!r} has no accessor")
                attribute = decoded.get_attribute_by_unique_id(unique_id) \
                    if isinstance(unique_id, int) else None
                if attribute is None:
                    raise MeshprepError(f"{where}: no Draco attribute {unique_id!r} for "
                                        f"{semantic!r}")
                place(_accessor_values(attribute["data"], accessors[index], semantic, where),
                      accessors[index])
            if isinstance(primitive.get("indices"), int):
                accessor = accessors[primitive["indices"]]
                place(_accessor_values(faces, accessor, "indices", where), accessor)
    packer.append(document, buffers)


def _draco_mesh(DracoPy, spec: dict, primitive: dict, document: dict, buffers: list[bytes],
                where: str):
    view_index = spec.get("bufferView")
    views = document.get("bufferViews") or []
    if not isinstance(view_index, int) or not 0 <= view_index < len(views):
        raise MeshprepError(f"{where}: bufferView {view_index!r} does not exist")
    view = views[view_index]
    start = view.get("byteOffset", 0)
    blob = buffers[view.get("buffer", 0)][start:start + view.get("byteLength", 0)]
    _check_draco_faces(blob, primitive, document, where)
    try:
        decoded = DracoPy.decode(blob)
    except MemoryError:
        raise
    except Exception as error:  # DracoPy raises its own and ValueError/TypeError types
        raise MeshprepError(f"{where}: cannot decode: {error}") from None
    if not hasattr(decoded, "faces"):
        raise MeshprepError(f"{where}: the Draco data is a point cloud, not a mesh")
    return decoded


#: Bytes Draco's decoder allocates per triangle an edgebreaker stream declares, before it
#: reads one (its corner table; measured: 4.8 GB for a 3 KB stream declaring 200 M).
_DRACO_BYTES_PER_FACE = 24


def _check_draco_faces(blob: bytes, primitive: dict, document: dict, where: str) -> None:
    """Refuse, before decoding, an edgebreaker stream whose declared triangle count is not
    its indices accessor's (the decoded faces must match it, so such a file is refused
    anyway, but only after the decoder has allocated for the declared count) or needs more
    memory than is available."""
    from meshprep.refine.limits import available_memory

    faces = _draco_edgebreaker_faces(blob)
    if faces is None:
        return
    accessors = document.get("accessors") or []
    index = primitive.get("indices")
    if isinstance(index, int) and 0 <= index < len(accessors):
        count = accessors[index].get("count")
        if count != 3 * faces:
            raise MeshprepError(f"{where}: its Draco data declares {faces:,} triangles, its "
                                f"indices accessor {count!r} indices")
    available = available_memory()
    if faces * _DRACO_BYTES_PER_FACE > available:
        raise MeshprepError(f"{where}: its Draco data declares {faces:,} triangles, more than "
                            f"the {available / 2**30:.2f} GiB of memory available can decode")


def _draco_edgebreaker_faces(blob: bytes) -> int | None:
    """The triangle count a Draco edgebreaker mesh stream declares in its header, or None
    for any other stream or one too short to say (the decoder then reports it).

    The layout is the Draco bitstream specification's (versions 1.x and 2.x): header,
    metadata (from 1.3, when flagged), the traversal type, then the connectivity counts,
    varints from 2.0 (before that uint32), ``num_new_vertices`` first below 2.2."""
    reader = _Bytes(blob)
    try:
        if reader.take(5) != b"DRACO":
            return None
        major, minor, encoder_type, method = reader.take(4)
        flags = int.from_bytes(reader.take(2), "little")
        if encoder_type != 1 or method != 1:  # a triangular mesh, edgebreaker
            return None
        version = (major, minor)
        if version >= (1, 3) and flags & 0x8000:
            reader.skip_metadata()
        reader.take(1)  # the traversal decoder type
        count = reader.varint if version >= (2, 0) else reader.uint32
        if version < (2, 2):
            count()  # new vertices
        count()  # encoded vertices
        return count()
    except IndexError:
        return None


class _Bytes:
    """A cursor over bytes reading Draco's integer forms; IndexError past the end."""

    def __init__(self, data: bytes) -> None:
        self.data, self.at = data, 0

    def take(self, size: int) -> bytes:
        if self.at + size > len(self.data):
            raise IndexError
        self.at += size
        return self.data[self.at - size:self.at]

    def uint32(self) -> int:
        return int.from_bytes(self.take(4), "little")

    def varint(self) -> int:
        value, shift = 0, 0
        while True:
            byte = self.take(1)[0]
            value |= (byte & 0x7F) << shift
            if not byte & 0x80 or shift > 28:
                return value
            shift += 7

    def skip_metadata(self) -> None:
        """Past the geometry metadata: attribute metadata, then the file's, each a tree of
        named entries."""
        pending = self.varint()  # attribute metadata, each after its attribute id
        for _ in range(pending):
            self.varint()
            self._skip_element()
        self._skip_element()

    def _skip_element(self) -> None:
        """One metadata element and its children, depth first (each child a name, then
        an element: so a count of the elements still to read is enough)."""
        pending, named = 1, False
        while pending:
            pending -= 1
            if named:
                self.take(self.take(1)[0])
            named = True
            for _ in range(self.varint()):  # entries: a name, then sized data
                self.take(self.take(1)[0])
                self.take(self.varint())
            children = self.varint()
            if children > len(self.data) - self.at:
                raise IndexError
            pending += children


def _accessor_values(data, accessor: dict, semantic: str, where: str) -> np.ndarray:
    """Decoded Draco ``data`` in the component type and shape ``accessor`` declares."""
    dtype = _COMPONENT.get(accessor.get("componentType"))
    width = _WIDTH.get(accessor.get("type"))
    values = np.asarray(data)
    if dtype is None or width is None or values.size != accessor.get("count", -1) * width:
        raise MeshprepError(f"{where}: {semantic!r} decodes to {values.size} values, its "
                            f"accessor declares {accessor.get('count')} of {accessor.get('type')}")
    values = values.reshape(-1, width)
    cast = values.astype(dtype)
    if cast.dtype.kind != "f" and not np.array_equal(cast, values):
        raise MeshprepError(f"{where}: {semantic!r} decodes to values outside its accessor's "
                            f"{np.dtype(dtype).name}")
    return cast


# --- writing ------------------------------------------------------------------------------

_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_ITEM = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}


def compress_meshopt(document: dict, blob: bytes, filtered: dict[int, bytes]) -> tuple[bytes, list]:
    """``document``'s bufferViews (all in ``blob``, buffer 0) compressed with
    ``EXT_meshopt_compression`` where the codec applies: vertex attributes and data of
    4-byte multiples (ATTRIBUTES), triangle indices (TRIANGLES), other 16- and 32-bit
    indices (INDICES). ``filtered``: ``id`` of a bufferView (JSON) -> the rows its
    OCTAHEDRAL filter encodes (the view holds what the filter decodes them to). Returns the new buffer 0
    and the document's buffers: buffer 0, then the fallback buffer (no data) that the
    compressed views' plain layout refers to. The document is edited in place."""
    meshopt = require_meshopt()
    strides = _view_strides(document)
    parts, size, fallback = [], 0, 0

    def put(payload: bytes) -> int:
        nonlocal size
        pad = (-size) % 4
        parts.append(b"\0" * pad + payload)
        size += pad + len(payload)
        return size - len(payload)

    for index, view in enumerate(document.get("bufferViews") or []):
        start, length = view.get("byteOffset", 0), view["byteLength"]
        payload = blob[start:start + length]
        mode_stride = strides.get(index)
        if mode_stride is None or length == 0 or length % mode_stride[1]:
            view["buffer"], view["byteOffset"] = 0, put(payload)
            continue
        mode, stride = mode_stride
        count = length // stride
        extension = {"buffer": 0, "byteLength": 0, "byteStride": stride, "count": count,
                     "mode": mode}
        if id(view) in filtered:
            data = np.frombuffer(filtered[id(view)], np.uint8).reshape(count, stride)
            extension["filter"] = "OCTAHEDRAL"
        elif mode == "ATTRIBUTES":
            data = np.frombuffer(payload, np.uint8).reshape(count, stride)
        else:
            data = np.frombuffer(payload, np.uint16 if stride == 2 else np.uint32)
        encoded = meshopt.encode_gltf_buffer(data.astype(np.uint32) if mode != "ATTRIBUTES"
                                             else data, mode)
        extension["byteOffset"], extension["byteLength"] = put(encoded), len(encoded)
        fallback += (-fallback) % 4
        view.update({"buffer": 1, "byteOffset": fallback,
                     "extensions": {**view.get("extensions", {}), MESHOPT[0]: extension}})
        fallback += length
    buffers = [{"byteLength": size}]
    if fallback:
        buffers.append({"byteLength": fallback, "extensions": {MESHOPT[0]: {"fallback": True}}})
        list_extension(document, MESHOPT[0])
    return b"".join(parts), buffers


def list_extension(document: dict, name: str) -> None:
    """List extension ``name`` as used and required (once)."""
    for key in ("extensionsUsed", "extensionsRequired"):
        if name not in (document.get(key) or []):
            document[key] = [*(document.get(key) or []), name]


def _view_strides(document: dict) -> dict[int, tuple[str, int]]:
    """bufferView -> (mode, element stride) for each view the meshopt codec can hold."""
    accessors = document.get("accessors") or []
    views = document.get("bufferViews") or []
    modes = {}  # index accessor -> whether every primitive using it draws triangles
    for mesh in document.get("meshes") or []:
        for primitive in mesh.get("primitives") or []:
            if isinstance(primitive.get("indices"), int):
                index = primitive["indices"]
                modes[index] = modes.get(index, True) and primitive.get("mode", 4) == 4
    users: dict[int, set] = {}
    for a, accessor in enumerate(accessors):
        view = accessor.get("bufferView")
        if isinstance(view, int) and "sparse" not in accessor:
            item = _ITEM.get(accessor.get("componentType"), 0) * _WIDTH.get(accessor.get("type"), 0)
            users.setdefault(view, set()).add((a, item, accessor.get("byteOffset", 0)))
    strides = {}
    for index, view in enumerate(views):
        used = users.get(index)
        if not used or "extensions" in view:
            continue
        if view.get("target") == _ELEMENT_ARRAY_BUFFER or any(a in modes for a, _, _ in used):
            if len(used) != 1:
                continue
            (a, item, offset), = used
            if item in (2, 4) and offset == 0:
                triangles = modes.get(a, False) and accessors[a]["count"] % 3 == 0
                strides[index] = ("TRIANGLES" if triangles else "INDICES", item)
            continue
        stride = view.get("byteStride") or (used.pop()[1] if len({u[1] for u in used}) == 1
                                            and all(o == 0 for _, _, o in used) else 0)
        if stride and stride % 4 == 0 and stride <= 256:
            strides[index] = ("ATTRIBUTES", stride)
    return strides


#: ``--compress`` choices.
COMPRESSIONS = ("none", "meshopt", "draco")


def output_compression(scene, compress: str | None) -> str:
    """``compress`` if chosen, else the input's own (``meshopt``, ``draco`` or ``none``);
    a one-line error at once if its encoder is not installed."""
    if compress is not None and compress not in COMPRESSIONS:
        raise MeshprepError(f"compress {compress!r} is not one of {', '.join(COMPRESSIONS)}")
    if compress is None:
        codecs = (scene.document or {}).get("codecs") if scene.format in ("gltf", "glb") else None
        compress = "none" if not codecs else "meshopt" if codecs["meshopt"] else "draco"
    if compress == "meshopt":
        require_meshopt()
    elif compress == "draco":
        require_draco()
    return compress


def require_draco():
    """The ``DracoPy`` module, or a one-line error naming the extra that installs it."""
    try:
        import DracoPy
    except ImportError:
        raise MeshprepError(f"{DRACO} needs the DracoPy package: {_EXTRA}") from None
    return DracoPy


def normal_encodings(scene, compress: str, normal_bits: int | None) -> list:
    """Each mesh's :class:`~meshprep.quantize.NormalEncoding` in an output compressed
    with ``compress``: ``normal_bits``' (:func:`meshprep.quantize.for_bits`) if chosen,
    else the input's own: its NORMAL accessor's component type, octahedral where its
    bufferView was OCTAHEDRAL-filtered and the output is meshopt-compressed; float for
    meshes from other formats and flat ones."""
    from meshprep import quantize
    flat = [m.info.get("normals_source") == "flat" for m in scene.meshes]
    if normal_bits is not None:
        if compress == "draco" and normal_bits != 32:
            raise MeshprepError(f"--compress draco stores normals losslessly as float32: "
                                f"--normal-bits {normal_bits} is not available with it (32 is)")
        encoding = quantize.for_bits(normal_bits, compress == "meshopt")
        return [quantize.FLOAT if f else encoding for f in flat]
    state = scene.document if scene.format in ("gltf", "glb") and scene.document else None
    if state is None:
        return [quantize.FLOAT] * len(scene.meshes)
    document, filters = state["gltf"], (state.get("codecs") or {}).get("filters", {})
    encodings = []
    for is_flat, (m, p) in zip(flat, state["sources"]):
        index = document.meshes[m].primitives[p].attributes.NORMAL
        accessor = document.accessors[index] if index is not None and not is_flat else None
        if accessor is None or accessor.componentType == 5126:
            encodings.append(quantize.FLOAT)
            continue
        bits = 8 if accessor.componentType == 5120 else 16
        octahedral = filters.get(accessor.bufferView, ("NONE",))[0] == "OCTAHEDRAL"
        encodings.append(quantize.NormalEncoding(
            "octahedral" if octahedral and compress == "meshopt" else "snorm", bits))
    return encodings


#: Draco position and texture coordinate quantization (glTF-Transform's defaults);
#: normals and every other attribute are stored losslessly (float32 as written), so the
#: tag measured on them holds for what a Draco decoder returns.
DRACO_POSITION_BITS, DRACO_TEXCOORD_BITS = 14, 12
_GENERIC = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}


def compress_draco(document: dict, blob: bytes, read) -> bytes:
    """``document``'s triangle primitives (float positions, no morph targets) compressed
    with ``KHR_draco_mesh_compression``; their plain bufferViews are dropped and the
    other views repacked. ``read(accessor index) -> (count, width)`` stored values.
    Returns the new buffer 0 (the document is edited in place)."""
    DracoPy = require_draco()
    accessors = document.get("accessors") or []
    compressed: list[tuple[dict, bytes]] = []
    for mesh in document.get("meshes") or []:
        for primitive in mesh.get("primitives") or []:
            attributes = primitive.get("attributes") or {}
            kinds = {k: accessors[i].get("componentType") for k, i in attributes.items()}
            if primitive.get("mode", 4) != 4 or primitive.get("targets") or \
                    "indices" not in primitive or kinds.get("POSITION") != 5126 or \
                    kinds.get("NORMAL", 5126) != 5126 or \
                    any(c not in _GENERIC or accessors[attributes[k]].get("normalized")
                        and c == 5126 for k, c in kinds.items()):
                continue  # left plain: the attributes Draco cannot hold as written
            faces = read(primitive["indices"]).reshape(-1, 3).astype(np.uint32)
            named = {"points": "POSITION", "normals": "NORMAL", "tex_coord": "TEXCOORD_0"}
            arguments = {key: read(attributes[name]).astype(np.float64)
                         for key, name in named.items() if name in attributes}
            others = [k for k in sorted(attributes) if k not in named.values()]
            generic = {i: read(attributes[k]).astype(_GENERIC[kinds[k]])
                       for i, k in enumerate(others)}
            encoded = DracoPy.encode(
                arguments.pop("points"), faces, quantization_bits=DRACO_POSITION_BITS,
                preserve_order=True, tex_coord_quantization_bits=DRACO_TEXCOORD_BITS,
                generic_attributes=generic or None, **arguments)
            ids = {i: k for i, k in enumerate(others)}
            types = {0: "POSITION", 1: "NORMAL", 3: "TEXCOORD_0"}
            mapping = {}
            for attribute in DracoPy.decode(encoded).attributes:
                unique = attribute["unique_id"]
                mapping[types.get(attribute["attribute_type"]) if attribute["attribute_type"] != 4
                        else ids[unique]] = unique
            for index in [*attributes.values(), primitive["indices"]]:
                accessors[index].pop("bufferView", None)
                accessors[index].pop("byteOffset", None)
            extension = {"attributes": mapping}
            primitive.setdefault("extensions", {})[DRACO] = extension
            compressed.append((extension, encoded))
    if not compressed:
        return blob
    # repack the views still referenced, then the Draco blobs
    views = document.get("bufferViews") or []
    referenced = {a["bufferView"] for a in accessors if "bufferView" in a}
    referenced |= {a["sparse"][k]["bufferView"] for a in accessors if "sparse" in a
                   for k in ("indices", "values")}
    referenced |= {i["bufferView"] for i in document.get("images") or [] if "bufferView" in i}
    parts, size, remap, kept = [], 0, {}, []
    for index, view in enumerate(views):
        if index not in referenced:
            continue
        start = view.get("byteOffset", 0)
        size += (-size) % 4
        parts.append((size, blob[start:start + view["byteLength"]]))
        view["byteOffset"], view["buffer"] = size, 0
        size += view["byteLength"]
        remap[index] = len(kept)
        kept.append(view)
    for extension, encoded in compressed:
        size += (-size) % 4
        parts.append((size, encoded))
        kept.append({"buffer": 0, "byteOffset": size, "byteLength": len(encoded)})
        extension["bufferView"] = len(kept) - 1
        size += len(encoded)
    for accessor in accessors:
        if "bufferView" in accessor:
            accessor["bufferView"] = remap[accessor["bufferView"]]
        for key in ("indices", "values"):
            if key in accessor.get("sparse", {}):
                accessor["sparse"][key]["bufferView"] = remap[accessor["sparse"][key]["bufferView"]]
    for image in document.get("images") or []:
        if "bufferView" in image:
            image["bufferView"] = remap[image["bufferView"]]
    document["bufferViews"] = kept
    list_extension(document, DRACO)
    merged = bytearray(size)
    for offset, payload in parts:
        merged[offset:offset + len(payload)] = payload
    return bytes(merged)
