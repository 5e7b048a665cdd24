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


def is_fallback(buffer: dict) -> bool:
    """Whether glTF ``buffer`` (JSON) is a meshopt fallback buffer, which may hold no data."""
    extensions = buffer.get("extensions") or {}
    return any(bool((extensions.get(name) or {}).get("fallback")) for name in MESHOPT)


def decompress(path: Path, document: dict, buffers: list[bytes]) -> dict | None:
    """Decode every compressed bufferView and primitive of ``document`` (the file's JSON,
    edited in place; ``buffers`` gets the decoded buffers appended). Returns what was
    decoded, ``{"meshopt": extension name or None, "draco": bool}``, or None for a file
    without compression."""
    used = set(document.get("extensionsUsed") or [])
    meshopt_name = next((name for name in MESHOPT if name in used), None)
    draco = DRACO in used
    if meshopt_name is None and not draco:
        return None
    users = _view_users(document)
    if meshopt_name is not None:
        _decode_meshopt(path, document, buffers, meshopt_name, users)
    if draco:
        _decode_draco(path, document, buffers)
    for key in ("extensionsUsed", "extensionsRequired"):
        left = [name for name in document.get(key) or [] if name not in DECODED]
        if left:
            document[key] = left
        else:
            document.pop(key, None)
    return {"meshopt": meshopt_name, "draco": draco}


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
                    users: dict[int, str]) -> None:
    """Replace each compressed bufferView by its decoded bytes in one new buffer."""
    required = name in (document.get("extensionsRequired") or [])
    try:
        import meshopt
    except ImportError:
        meshopt = None
    if meshopt is None and (required or not _fallbacks_hold_data(document, buffers, name)):
        raise MeshprepError(f"{path}: {name} needs the meshopt package: {_EXTRA}")
    packer = _Packer()
    for index, view in enumerate(document.get("bufferViews") or []):
        spec = (view.get("extensions") or {}).get(name)
        if spec is None:
            continue
        view["extensions"].pop(name)
        if not view["extensions"]:
            view.pop("extensions")
        if meshopt is None:
            continue  # the view's own buffer, byteOffset and byteLength are the fallback's
        where = f"{path}: {users.get(index, f'bufferView {index}')}: {name}"
        packer.place(view, _meshopt_view(meshopt, spec, buffers, view, name, where))
    packer.append(document, buffers)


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
        import DracoPy
    except ImportError:
        raise MeshprepError(f"{path}: {DRACO} needs the DracoPy package: {_EXTRA}") from None
    accessors = document.get("accessors") or []
    views = document.setdefault("bufferViews", [])
    packer = _Packer()

    def place(values: np.ndarray, accessor: dict) -> None:
        views.append({})
        packer.place(views[-1], values.astype(values.dtype.newbyteorder("<")).tobytes())
        accessor["bufferView"], accessor["byteOffset"] = len(views) - 1, 0

    for m, mesh in enumerate(document.get("meshes") or []):
        for primitive in mesh.get("primitives") or []:
            spec = (primitive.get("extensions") or {}).pop(DRACO, None)
            if spec is None:
                continue
            if not primitive["extensions"]:
                primitive.pop("extensions")
            where = f"{path}: mesh {mesh.get('name') or f'mesh{m}'!r}: {DRACO}"
            decoded = _draco_mesh(DracoPy, spec, document, buffers, where)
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


def _draco_mesh(DracoPy, spec: dict, document: dict, buffers: list[bytes], where: str):
    view_index = spec.get("bufferView")
    views = document.get("bufferViews") or []
    if not isinstance(view_index, int) or not 0 <= view_index < len(views):
        raise MeshprepError(f"{where}: bufferView {view_index!r} does not exist")
    view = views[view_index]
    start = view.get("byteOffset", 0)
    blob = buffers[view.get("buffer", 0)][start:start + view.get("byteLength", 0)]
    try:
        decoded = DracoPy.decode(blob)
    except Exception as error:  # DracoPy raises its own and ValueError/TypeError types
        raise MeshprepError(f"{where}: cannot decode: {error}") from None
    if not hasattr(decoded, "faces"):
        raise MeshprepError(f"{where}: the Draco data is a point cloud, not a mesh")
    return decoded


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
