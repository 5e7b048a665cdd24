"""glTF and GLB, edited in place with pygltflib.

Only the primitives whose data changed get new accessors, so node transforms, materials,
textures, cameras, extensions and extras survive a round trip; replaced accessors are
pruned and every reference to the others is renumbered.
"""

from __future__ import annotations

import base64
import copy
from pathlib import Path
from urllib.parse import quote, unquote

import numpy as np
import pygltflib

from meshprep.errors import MeshprepError
from meshprep.io.common import relocated
from meshprep.mesh import Mesh, Scene

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16,
              5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORMALIZE = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}
#: glTF attribute name -> Mesh.attributes key (others keep their glTF name).
_GLTF_ATTRIBUTE_KEYS = {"TEXCOORD_0": "uv", "TEXCOORD_1": "uv1", "COLOR_0": "color",
                        "TANGENT": "tangent"}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6
#: Extensions whose geometry lives in compressed blobs this reader does not decode.
_COMPRESSION_EXTENSIONS = {"KHR_draco_mesh_compression", "EXT_meshopt_compression",
                           "KHR_meshopt_compression"}


def read(path: Path, data: bytes) -> Scene:
    if path.suffix.lower() == ".glb":
        if data[:4] != b"glTF":
            raise MeshprepError(f"{path}: not a GLB file (no 'glTF' magic)")
        declared = int.from_bytes(data[8:12], "little") if len(data) >= 12 else -1
        if declared != len(data):
            raise MeshprepError(f"{path}: truncated or padded GLB: header says {declared} bytes, "
                                f"file has {len(data)}")
        document = pygltflib.GLTF2.load_from_bytes(data)
    else:
        document = pygltflib.GLTF2.gltf_from_json(data.decode("utf-8"))
    compressed = sorted(set(document.extensionsUsed or []) & _COMPRESSION_EXTENSIONS)
    if compressed:
        raise MeshprepError(f"{path}: compressed glTF ({', '.join(compressed)}) is not "
                            "supported; decompress it first (e.g. gltf-transform copy)")
    buffers = [_buffer_bytes(path, document, i) for i in range(len(document.buffers))]
    for index, (buffer, blob) in enumerate(zip(document.buffers, buffers)):
        if len(blob) < buffer.byteLength:
            raise MeshprepError(f"{path}: buffer {index} holds {len(blob)} bytes, "
                                f"{buffer.byteLength} declared (truncated file?)")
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
    stretched = _stretching_nodes(document)
    for mesh in meshes:
        nodes = stretched.get(mesh.info["source_mesh"])
        if nodes:
            mesh.info["nonuniform_scale_nodes"] = nodes
    originals = [m.copy() for m in meshes]
    return Scene(meshes, source=str(path), format=path.suffix.lower()[1:],
                 document={"gltf": document, "buffers": buffers, "sources": sources,
                           "originals": originals})


def _stretching_nodes(document: pygltflib.GLTF2) -> dict[int, list[str]]:
    """glTF mesh index -> the nodes that draw it with a non-uniform world scale.

    A shader transforms normals by the inverse transpose of such a node's matrix, which
    changes the angles between them: cos φ measured on the mesh does not hold there.
    """
    local = []
    for node in document.nodes:
        if node.matrix is not None:
            local.append(np.asarray(node.matrix, dtype=float).reshape(4, 4).T[:3, :3])
        else:
            x, y, z, w = node.rotation if node.rotation is not None else (0.0, 0.0, 0.0, 1.0)
            rotation = np.array([
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            local.append(rotation * np.asarray(node.scale or (1.0, 1.0, 1.0), dtype=float))
    parents = {child: index for index, node in enumerate(document.nodes)
               for child in node.children or []}
    found: dict[int, list[str]] = {}
    for index, node in enumerate(document.nodes):
        if node.mesh is None:
            continue
        world, at = local[index], index
        while at in parents and len(world):  # walk up to the root
            at = parents[at]
            world = local[at] @ world
        singular = np.linalg.svd(world, compute_uv=False)
        if singular.max() > (1 + 1e-6) * singular.min():
            found.setdefault(node.mesh, []).append(node.name or f"node {index}")
    return found


def _buffer_bytes(path: Path, document: pygltflib.GLTF2, index: int) -> bytes:
    buffer = document.buffers[index]
    if buffer.uri is None:
        blob = document.binary_blob()
        if blob is None:
            raise MeshprepError(f"{path}: buffer {index} has no data")
        return blob
    if buffer.uri.startswith("data:"):
        return base64.b64decode(buffer.uri.split(",", 1)[1])
    target = path.parent / buffer.uri
    if not target.is_file():
        raise MeshprepError(f"{path}: buffer file {buffer.uri!r} is missing")
    return target.read_bytes()


def _accessor(path: Path, document: pygltflib.GLTF2, buffers: list[bytes],
              index: int) -> np.ndarray:
    """Decode accessor ``index`` to an (count, width) float64 or int64 array."""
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
        raw = np.frombuffer(blob, dtype=np.uint8, count=end - start, offset=start) if count \
            else np.empty(0, np.uint8)
        if count:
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
        values = values.copy()
        values[idx] = vals.reshape(-1, width)
    if dtype.kind == "f":
        return values.astype(np.float64)
    if accessor.normalized:
        return np.maximum(values.astype(np.float64) / _NORMALIZE[dtype.type], -1.0)
    return values.astype(np.int64)


def _primitive_mesh(path: Path, document: pygltflib.GLTF2, buffers: list[bytes],
                    primitive: pygltflib.Primitive, name: str) -> Mesh:
    attributes = {k: v for k, v in vars(primitive.attributes).items() if v is not None}
    if "POSITION" not in attributes:
        raise MeshprepError(f"{path}: mesh {name!r} has no POSITION attribute")
    read = lambda i: _accessor(path, document, buffers, i)  # noqa: E731
    positions = read(attributes.pop("POSITION"))
    normals = read(attributes.pop("NORMAL")) if "NORMAL" in attributes else np.empty((0, 3))
    data = {_GLTF_ATTRIBUTE_KEYS.get(k, k): read(i) for k, i in sorted(attributes.items())}
    for t, target in enumerate(primitive.targets or []):
        for key, index in sorted(target.items()):
            data[f"target{t}:{key}"] = read(index)
    if primitive.indices is not None:
        indices = read(primitive.indices).reshape(-1)
    else:
        indices = np.arange(len(positions))
    mode = _TRIANGLES if primitive.mode is None else primitive.mode
    faces, triangulated = _gltf_triangles(indices, mode)
    info = {"polygons_triangulated": triangulated}
    if mode != _TRIANGLES:
        info["triangulated_from"] = {_STRIP: "TRIANGLE_STRIP", _FAN: "TRIANGLE_FAN"}[mode]
    return Mesh(positions=positions, faces=faces, normals=normals, attributes=data,
                name=name, info=info)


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


def write(scene: Scene, path: Path) -> bytes:
    binary = path.suffix.lower() == ".glb"
    if scene.format in ("gltf", "glb") and scene.document:
        document, blob = _edited_document(scene)
        _relocate_image_uris(document, Path(scene.source).parent, path.parent)
    else:
        document, blob = _new_document(scene)
    document.buffers = [pygltflib.Buffer(byteLength=len(blob))] if blob else []
    if binary:
        document.set_binary_blob(blob)
        return b"".join(document.save_to_bytes())
    if blob:
        document.buffers[0].uri = ("data:application/octet-stream;base64,"
                                   + base64.b64encode(blob).decode("ascii"))
    return document.gltf_to_json().encode("utf-8")


def _relocate_image_uris(document: pygltflib.GLTF2, source_dir: Path, target_dir: Path) -> None:
    """Point relative image URIs at the same files from ``target_dir``."""
    for image in document.images:
        if image.uri and not image.uri.startswith("data:") and "://" not in image.uri:
            image.uri = quote(relocated(unquote(image.uri), source_dir, target_dir))


class _BlobWriter:
    """Appends aligned bufferViews and accessors to a document being written."""

    def __init__(self, document: pygltflib.GLTF2) -> None:
        self.document = document
        self.parts: list[bytes] = []
        self.size = 0

    def view(self, payload: bytes, target: int | None = None) -> int:
        pad = (-self.size) % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        self.document.bufferViews.append(pygltflib.BufferView(
            buffer=0, byteOffset=self.size, byteLength=len(payload), target=target))
        self.parts.append(payload)
        self.size += len(payload)
        return len(self.document.bufferViews) - 1

    def accessor(self, values: np.ndarray, indices: bool = False, bounds: bool = False) -> int:
        if indices:
            dtype = np.uint16 if values.max(initial=0) < 65535 else np.uint32
            values = values.reshape(-1).astype(dtype)
            kind, component, target = "SCALAR", 5123 if dtype == np.uint16 else 5125, 34963
        else:
            values = np.asarray(values, dtype=np.float32).reshape(len(values), -1)
            kind = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[values.shape[1]]
            component, target = 5126, 34962
        accessor = pygltflib.Accessor(
            bufferView=self.view(np.ascontiguousarray(values).tobytes(), target),
            componentType=component, count=len(values), type=kind)
        if bounds:
            accessor.min = values.min(axis=0).astype(float).tolist()
            accessor.max = values.max(axis=0).astype(float).tolist()
        self.document.accessors.append(accessor)
        return len(self.document.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.parts) + b"\0" * ((-self.size) % 4)


def _encode_primitive(writer: _BlobWriter, mesh: Mesh, faces: np.ndarray,
                      primitive: pygltflib.Primitive) -> None:
    """Point ``primitive`` at new accessors holding ``mesh``'s data for ``faces``."""
    used, local = np.unique(faces, return_inverse=True)
    keys = {v: k for k, v in _GLTF_ATTRIBUTE_KEYS.items()}
    attributes = pygltflib.Attributes(
        POSITION=writer.accessor(mesh.positions[used], bounds=True),
        NORMAL=writer.accessor(mesh.normals[used]))
    targets: dict[int, dict[str, int]] = {}
    for key, values in mesh.attributes.items():
        index = writer.accessor(values[used])
        if key.startswith("target") and ":" in key:
            number, name = key[len("target"):].split(":", 1)
            targets.setdefault(int(number), {})[name] = index
        else:
            setattr(attributes, keys.get(key, key), index)
    primitive.attributes = attributes
    primitive.targets = [targets[t] for t in sorted(targets)]
    primitive.indices = writer.accessor(local.reshape(-1, 3), indices=True)
    primitive.mode = _TRIANGLES


def _edited_document(scene: Scene) -> tuple[pygltflib.GLTF2, bytes]:
    """The source document with changed primitives re-encoded and the buffer repacked."""
    state = scene.document
    document = copy.deepcopy(state["gltf"])
    replaced: set[int] = set()
    changed = []
    for mesh, original, (mesh_index, prim_index) in zip(
            scene.meshes, state["originals"], state["sources"]):
        if not _same_mesh(mesh, original):
            primitive = document.meshes[mesh_index].primitives[prim_index]
            replaced.update(_primitive_accessors(primitive))
            changed.append((mesh, primitive))
    for mesh, (mesh_index, _) in zip(scene.meshes, state["sources"]):
        _set_tags(document.meshes[mesh_index], mesh.tags)
    writer = _BlobWriter(document)
    _repack_views(document, state["buffers"], writer)
    for mesh, primitive in changed:
        _encode_primitive(writer, mesh, mesh.faces, primitive)
    _prune(document, replaced)
    return document, writer.blob()


def _set_tags(gltf_mesh: pygltflib.Mesh, tags: dict | None) -> None:
    """Put ``tags`` at ``extras.meshprep``, keeping every other extra."""
    if tags is not None:
        extras = gltf_mesh.extras if isinstance(gltf_mesh.extras, dict) else {}
        gltf_mesh.extras = {**extras, "meshprep": tags}


def _same_mesh(a: Mesh, b: Mesh) -> bool:
    return (a.faces.shape == b.faces.shape and np.array_equal(a.faces, b.faces)
            and np.array_equal(a.positions, b.positions) and np.array_equal(a.normals, b.normals)
            and a.attributes.keys() == b.attributes.keys()
            and all(np.array_equal(a.attributes[k], b.attributes[k]) for k in a.attributes))


def _primitive_accessors(primitive: pygltflib.Primitive) -> list[int]:
    found = [v for v in vars(primitive.attributes).values() if v is not None]
    found += [v for target in primitive.targets or [] for v in target.values()]
    if primitive.indices is not None:
        found.append(primitive.indices)
    return found


def _repack_views(document: pygltflib.GLTF2, buffers: list[bytes], writer: _BlobWriter) -> None:
    """Copy every bufferView into the writer's single buffer, in order (indices kept)."""
    views = document.bufferViews
    document.bufferViews = []
    for view in views:
        start = view.byteOffset or 0
        payload = buffers[view.buffer][start:start + view.byteLength]
        index = writer.view(payload, view.target)
        new = document.bufferViews[index]
        new.byteStride, new.name, new.extras = view.byteStride, view.name, view.extras
        new.extensions = view.extensions


def _prune(document: pygltflib.GLTF2, candidates: set[int]) -> None:
    """Remove replaced accessors nothing refers to any more, and their bufferViews."""
    referenced: set[int] = set()
    for gltf_mesh in document.meshes:
        for primitive in gltf_mesh.primitives:
            referenced.update(_primitive_accessors(primitive))
    for skin in document.skins:
        if skin.inverseBindMatrices is not None:
            referenced.add(skin.inverseBindMatrices)
    for animation in document.animations:
        for sampler in animation.samplers:
            referenced.update((sampler.input, sampler.output))
    drop = sorted(candidates - referenced)
    if not drop:
        return
    keep = [i for i in range(len(document.accessors)) if i not in set(drop)]
    remap = {old: new for new, old in enumerate(keep)}
    dropped_views = {document.accessors[i].bufferView for i in drop} - {None}
    document.accessors = [document.accessors[i] for i in keep]
    _remap_accessor_refs(document, remap)
    used_views = {a.bufferView for a in document.accessors} | {
        v for a in document.accessors if a.sparse
        for v in (a.sparse.indices.bufferView, a.sparse.values.bufferView)}
    used_views |= {image.bufferView for image in document.images}
    _drop_views(document, sorted(dropped_views - used_views))


def _remap_accessor_refs(document: pygltflib.GLTF2, remap: dict[int, int]) -> None:
    for gltf_mesh in document.meshes:
        for primitive in gltf_mesh.primitives:
            for key, value in vars(primitive.attributes).items():
                if value is not None:
                    setattr(primitive.attributes, key, remap[value])
            primitive.targets = [{k: remap[v] for k, v in t.items()}
                                 for t in primitive.targets or []]
            if primitive.indices is not None:
                primitive.indices = remap[primitive.indices]
    for skin in document.skins:
        if skin.inverseBindMatrices is not None:
            skin.inverseBindMatrices = remap[skin.inverseBindMatrices]
    for animation in document.animations:
        for sampler in animation.samplers:
            sampler.input, sampler.output = remap[sampler.input], remap[sampler.output]


def _drop_views(document: pygltflib.GLTF2, drop: list[int]) -> None:
    if not drop:
        return
    keep = [i for i in range(len(document.bufferViews)) if i not in set(drop)]
    remap = {old: new for new, old in enumerate(keep)}
    document.bufferViews = [document.bufferViews[i] for i in keep]
    for accessor in document.accessors:
        if accessor.bufferView is not None:
            accessor.bufferView = remap[accessor.bufferView]
        if accessor.sparse:
            accessor.sparse.indices.bufferView = remap[accessor.sparse.indices.bufferView]
            accessor.sparse.values.bufferView = remap[accessor.sparse.values.bufferView]
    for image in document.images:
        if image.bufferView is not None:
            image.bufferView = remap[image.bufferView]


def _new_document(scene: Scene) -> tuple[pygltflib.GLTF2, bytes]:
    """A fresh glTF document for a scene loaded from another format."""
    document = pygltflib.GLTF2(asset=pygltflib.Asset(generator="meshprep", version="2.0"))
    writer = _BlobWriter(document)
    for mesh in scene.meshes:
        gltf_mesh = pygltflib.Mesh(name=mesh.name or None)
        _set_tags(gltf_mesh, mesh.tags)
        for group in np.unique(mesh.face_groups):
            primitive = pygltflib.Primitive()
            name = mesh.group_names[group] if group < len(mesh.group_names) else None
            if name is not None:
                primitive.material = len(document.materials)
                document.materials.append(pygltflib.Material(name=name))
            _encode_primitive(writer, mesh, mesh.faces[mesh.face_groups == group], primitive)
            gltf_mesh.primitives.append(primitive)
        document.nodes.append(pygltflib.Node(mesh=len(document.meshes), name=mesh.name or None))
        document.meshes.append(gltf_mesh)
    document.scenes = [pygltflib.Scene(nodes=list(range(len(document.nodes))))]
    document.scene = 0
    return document, writer.blob()
