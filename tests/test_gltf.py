"""glTF correctness: flat primitives, accessor kinds kept, references remapped,
self-contained outputs, and accessors checked against their semantics (issues 9, 10)."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
import trimesh
from click.testing import CliRunner
from meshprep_cli.commands import main
from test_export import validate_gltf

from meshprep import io
from meshprep.pipeline import RefineSettings, refine_file

SAMPLES = "gltf-samples"


def sample(shared_meshes, name: str):
    return next((shared_meshes / SAMPLES / name).glob("glTF*/*.gl*"))


def build_glb(path, attributes: dict, indices: np.ndarray | None = None,
              targets: list[dict] | None = None, extensions: list[str] | None = None) -> None:
    """Write a one-primitive GLB. ``attributes``: semantic -> (stored array, normalized)."""
    document = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0"),
                               extensionsUsed=extensions or [],
                               extensionsRequired=extensions or [])
    blob = bytearray()

    def add(values: np.ndarray, normalized: bool = False, bounds: bool = False,
            target: int | None = 34962) -> int:
        values = np.ascontiguousarray(values)
        blob.extend(b"\0" * ((-len(blob)) % 4))
        width = values.shape[1] if values.ndim == 2 else 1
        item = values.dtype.itemsize * width
        stride = item + (-item) % 4 if target == 34962 and item % 4 else None
        payload = values.reshape(len(values), -1).view(np.uint8).reshape(len(values), item)
        if stride:
            padded = np.zeros((len(values), stride), np.uint8)
            padded[:, :item] = payload
            payload = padded
        document.bufferViews.append(pygltflib.BufferView(
            buffer=0, byteOffset=len(blob), byteLength=payload.size, byteStride=stride,
            target=target))
        blob.extend(payload.tobytes())
        component = {np.dtype(np.float32): 5126, np.dtype(np.int8): 5120,
                     np.dtype(np.uint8): 5121, np.dtype(np.int16): 5122,
                     np.dtype(np.uint16): 5123, np.dtype(np.uint32): 5125}[values.dtype]
        accessor = pygltflib.Accessor(
            bufferView=len(document.bufferViews) - 1, componentType=component,
            count=len(values), type={1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}[width],
            normalized=normalized or None)
        if bounds:
            accessor.min = values.reshape(len(values), -1).min(axis=0).tolist()
            accessor.max = values.reshape(len(values), -1).max(axis=0).tolist()
        document.accessors.append(accessor)
        return len(document.accessors) - 1

    primitive = pygltflib.Primitive(attributes=pygltflib.Attributes(**{
        k: add(v, n, bounds=k == "POSITION") for k, (v, n) in attributes.items()}))
    if indices is not None:
        primitive.indices = add(indices.reshape(-1, 1), target=34963)
    primitive.targets = [{k: add(v, n, bounds=k == "POSITION") for k, (v, n) in t.items()}
                         for t in targets or []] or None
    document.meshes = [pygltflib.Mesh(primitives=[primitive])]
    document.nodes = [pygltflib.Node(mesh=0)]
    document.scenes = [pygltflib.Scene(nodes=[0])]
    document.buffers = [pygltflib.Buffer(byteLength=len(blob))]
    document.set_binary_blob(bytes(blob))
    document.save_binary(str(path))


def cube() -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box()
    return np.asarray(box.vertices, np.float32), np.asarray(box.faces, np.uint16)


def codes(issues: dict) -> set[str]:
    """The validator's error and warning codes."""
    return {m["code"] for m in issues["messages"] if m["severity"] <= 1}


def accessor_json(path) -> list[dict]:
    document = pygltflib.GLTF2().load(str(path))
    return [json.loads(a.to_json()) for a in document.accessors]


# --- a primitive without NORMAL is flat-shaded -------------------------------------------


def test_primitive_without_normals_is_flat_and_left_as_it_is(tmp_path):
    positions, faces = cube()
    source = tmp_path / "flat.glb"
    build_glb(source, {"POSITION": (positions, False)}, faces)
    report = json.loads(CliRunner().invoke(main, ["inspect", str(source), "--json"]).output)
    assert report["normals_source"] == "flat"
    assert report["cos_phi"]["min"] >= 1 - 2.0**-52  # n · n of a unit face normal
    assert all(entry["count"] == 0 for entry in report["failing"].values())
    out = tmp_path / "flat_refined.glb"
    result = refine_file(source, out, RefineSettings(theta=0.96875))
    assert result["faces_out"] == 12  # the spec's flat cube needs nothing (was 288 smooth)
    assert accessor_json(out) == accessor_json(source)
    written = pygltflib.GLTF2().load(str(out))
    assert written.meshes[0].primitives[0].attributes.NORMAL is None
    assert written.meshes[0].extras["meshprep"]["theta"] >= 0.96875
    assert not codes(validate_gltf(out)[0])


def test_rewritten_flat_primitive_is_welded_back_and_stays_flat(tmp_path):
    positions, faces = cube()
    source = tmp_path / "flat.glb"
    build_glb(source, {"POSITION": (positions, False)}, faces)
    scene = io.load(source)
    mesh = scene.meshes[0].copy()
    assert mesh.vertex_count == 36  # one vertex per corner, with its face's normal
    mesh.faces = mesh.faces[::-1].copy()  # a real change: the primitive is re-encoded
    out = tmp_path / "edited.glb"
    io.save(scene.with_meshes([mesh]), out)
    primitive = pygltflib.GLTF2().load(str(out)).meshes[0].primitives[0]
    assert primitive.attributes.NORMAL is None
    assert pygltflib.GLTF2().load(str(out)).accessors[primitive.attributes.POSITION].count == 8
    assert io.load(out).meshes[0].info["normals_source"] == "flat"


def test_obj_without_normals_keeps_computed_smooth_normals(shared_meshes):
    mesh = io.load(shared_meshes / "spot.ply").meshes[0]  # positions only
    assert mesh.info["normals_source"] == "computed"


# --- rewritten accessors keep their kinds ------------------------------------------------


def _rewritten(tmp_path, path):
    """Save ``path`` with its first primitive changed (faces reversed), so it is re-encoded."""
    scene = io.load(path)
    meshes = [m.copy() for m in scene.meshes]
    meshes[0].faces = meshes[0].faces[::-1].copy()
    out = tmp_path / (path.stem + "_edited.glb")
    io.save(scene.with_meshes(meshes), out)
    return out


def test_rewritten_joints_stay_unsigned_short(shared_meshes, tmp_path):
    source = sample(shared_meshes, "SimpleSkin")
    out = _rewritten(tmp_path, source)
    document = pygltflib.GLTF2().load(str(out))
    attributes = document.meshes[0].primitives[0].attributes
    assert document.accessors[attributes.JOINTS_0].componentType == 5123
    assert document.accessors[attributes.JOINTS_0].type == "VEC4"
    before, after = validate_gltf(source, out)
    assert codes(after) <= codes(before), after["messages"]


def test_rewritten_morph_target_positions_have_bounds(shared_meshes, tmp_path):
    source = sample(shared_meshes, "SimpleMorph")
    out = _rewritten(tmp_path, source)
    document = pygltflib.GLTF2().load(str(out))
    for target in document.meshes[0].primitives[0].targets:
        accessor = document.accessors[target["POSITION"]]
        assert accessor.min is not None and accessor.max is not None
    before, after = validate_gltf(source, out)
    assert codes(after) <= codes(before), after["messages"]


def quantized_dome(path) -> dict:
    """A curved patch stored with KHR_mesh_quantization types; returns its stored arrays."""
    grid = trimesh.creation.icosphere(subdivisions=1)
    upper = grid.vertices[:, 2] > -0.2
    keep = upper[grid.faces].all(axis=1)
    used = np.unique(grid.faces[keep])
    remap = np.full(len(grid.vertices), -1)
    remap[used] = np.arange(len(used))
    faces = remap[grid.faces[keep]].astype(np.uint16)
    vertices = grid.vertices[used]
    stored = {
        "POSITION": (np.rint(vertices * 1000).astype(np.int16), False),
        "NORMAL": (np.rint(vertices / np.linalg.norm(vertices, axis=1, keepdims=True) * 127)
                   .astype(np.int8), True),
        "TEXCOORD_0": (np.rint((vertices[:, :2] * 0.5 + 0.5) * 65535).astype(np.uint16), True),
        "COLOR_0": (np.rint(np.c_[vertices * 0.5 + 0.5, np.ones(len(vertices))] * 255)
                    .astype(np.uint8), True),
    }
    build_glb(path, stored, faces, extensions=["KHR_mesh_quantization"])
    return stored


def stored_attribute(document: pygltflib.GLTF2, index: int, dtype: np.dtype) -> np.ndarray:
    """Accessor ``index`` of a GLB as stored (its bytes viewed as ``dtype``)."""
    accessor = document.accessors[index]
    view = document.bufferViews[accessor.bufferView]
    width = int(accessor.type[-1])
    item = np.dtype(dtype).itemsize * width
    stride = view.byteStride or item
    rows = np.frombuffer(document.binary_blob(), np.uint8,
                         count=stride * (accessor.count - 1) + item,
                         offset=view.byteOffset + (accessor.byteOffset or 0))
    rows = np.lib.stride_tricks.as_strided(rows, (accessor.count, item), (stride, 1))
    return rows.copy().view(dtype).reshape(accessor.count, width)


COMPONENTS = {np.int8: 5120, np.uint8: 5121, np.int16: 5122, np.uint16: 5123, np.float32: 5126}


def test_quantized_accessors_are_written_back_in_their_types(tmp_path):
    source = tmp_path / "dome.glb"
    stored = quantized_dome(source)
    scene = io.load(source)
    mesh = scene.meshes[0].copy()
    mesh.faces = mesh.faces[::-1].copy()  # re-encoded, no tag to keep
    out = tmp_path / "dome_edited.glb"
    io.save(scene.with_meshes([mesh]), out)
    document = pygltflib.GLTF2().load(str(out))
    attributes = document.meshes[0].primitives[0].attributes
    for name, (values, normalized) in stored.items():
        accessor = document.accessors[getattr(attributes, name)]
        assert accessor.componentType == COMPONENTS[values.dtype.type], name
        assert bool(accessor.normalized) == normalized, name
        written = stored_attribute(document, getattr(attributes, name), values.dtype)
        assert np.array_equal(written, values), f"{name}: untouched vertices changed"
    position = document.accessors[attributes.POSITION]
    assert position.min is not None and all(float(v).is_integer() for v in position.min)
    before, after = validate_gltf(source, out)
    assert codes(after) <= codes(before), after["messages"]


@pytest.mark.parametrize("theta", [0.875, 0.96875])
def test_refined_quantized_mesh_keeps_its_types_and_a_true_tag(tmp_path, theta):
    from gltf_reference import Gltf
    from test_corpus import gltf_meshes, pose_cos_phi

    source = tmp_path / "dome.glb"
    stored = quantized_dome(source)
    out = tmp_path / "dome_refined.glb"
    report = refine_file(source, out, RefineSettings(theta=theta))
    assert report["faces_out"] > report["faces_in"]
    document = pygltflib.GLTF2().load(str(out))
    attributes = document.meshes[0].primitives[0].attributes
    for name, (values, normalized) in stored.items():
        accessor = document.accessors[getattr(attributes, name)]
        if name == "NORMAL" and accessor.componentType == 5126:
            # rounding the new normals to int8 would have broken the tag: float instead
            written = stored_attribute(document, attributes.NORMAL, np.float32)[:len(values)]
            unit = values / np.linalg.norm(values.astype(float), axis=1, keepdims=True)
            assert np.allclose(written, unit, atol=1e-6)
            continue
        if name == "POSITION" and accessor.componentType == 5126:
            # new vertices off the integer grid: float32, holding the old ones exactly
            written = stored_attribute(document, attributes.POSITION, np.float32)[:len(values)]
            assert np.array_equal(written, values.astype(np.float32))
            continue
        assert accessor.componentType == COMPONENTS[values.dtype.type], name
        assert bool(accessor.normalized) == normalized, name
        written = stored_attribute(document, getattr(attributes, name), values.dtype)
        assert np.array_equal(written[:len(values)], values), f"{name}: old vertices changed"
    (mesh,) = gltf_meshes(Gltf(out))
    assert min(low for _, low in pose_cos_phi(mesh)) >= mesh["tag"]["theta"] >= theta
    before, after = validate_gltf(source, out)
    assert codes(after) <= codes(before), after["messages"]


# --- references from extensions -----------------------------------------------------------


def test_instancing_attributes_still_point_at_their_data(shared_meshes, tmp_path):
    source = sample(shared_meshes, "SimpleInstancing")
    out = _rewritten(tmp_path, source)

    def instances(path):
        document = pygltflib.GLTF2().load(str(path))
        blob = document.binary_blob()
        found = {}
        for node in document.nodes:
            for name, index in node.extensions["EXT_mesh_gpu_instancing"]["attributes"].items():
                accessor = document.accessors[index]
                view = document.bufferViews[accessor.bufferView]
                found[name] = (accessor.type, blob[view.byteOffset + (accessor.byteOffset or 0):][
                    :accessor.count * 4 * int(accessor.type[-1])])
        return found

    assert instances(out) == instances(source)
    before, after = validate_gltf(source, out)
    assert codes(after) <= codes(before), after["messages"]


# --- self-contained outputs ------------------------------------------------------------------


def test_glb_from_gltf_embeds_images_and_gltf_gets_a_bin(shared_meshes, tmp_path):
    source = sample(shared_meshes, "Suzanne")
    glb, gltf = tmp_path / "suzanne.glb", tmp_path / "suzanne.gltf"
    for out in (glb, gltf):
        refine_file(source, out, RefineSettings(theta=0.875))
    embedded = pygltflib.GLTF2().load(str(glb))
    assert embedded.images and all(i.uri is None and i.bufferView is not None
                                   for i in embedded.images)
    assert [b.uri for b in embedded.buffers] == [None]
    document = json.loads(gltf.read_text())
    assert [b["uri"] for b in document["buffers"]] == ["suzanne.bin"]
    assert (tmp_path / "suzanne.bin").stat().st_size == document["buffers"][0]["byteLength"]
    assert all(not i["uri"].startswith("data:") for i in document["images"])
    for issues in validate_gltf(glb, gltf):
        assert issues["numErrors"] == 0, issues["messages"]


def test_existing_bin_companion_is_not_overwritten(shared_meshes, tmp_path):
    (tmp_path / "out.bin").write_bytes(b"mine")
    with pytest.raises(io.MeshprepError, match="out.bin: already exists"):
        refine_file(sample(shared_meshes, "Suzanne"), tmp_path / "out.gltf",
                    RefineSettings(theta=0.875))
    assert (tmp_path / "out.bin").read_bytes() == b"mine"
    assert not (tmp_path / "out.gltf").exists()


# --- accessors checked against their semantics --------------------------------------------


def _bad(positions, faces):
    return {"POSITION": (positions, False)}, faces


@pytest.mark.parametrize("case, message", [
    ("position_vec4", "attribute 'POSITION': accessor 0 is VEC4 of float32"),
    ("float_indices", "indices: accessor 1 is SCALAR of float32"),
    ("normal_vec2", "attribute 'NORMAL': accessor 1 is VEC2 of float32"),
    ("joints_float", "attribute 'JOINTS_0': accessor 1 is VEC4 of float32"),
    ("short_uv", "attribute 'TEXCOORD_0': accessor 1 has 7 elements, POSITION has 8"),
    ("index_range", "indices: index 8 out of range (POSITION has 8 elements)"),
    ("quantized_without_extension", "attribute 'POSITION': accessor 0 is VEC3 of int16"),
])
def test_invalid_accessors_are_refused_naming_file_mesh_and_attribute(tmp_path, case, message):
    positions, faces = cube()
    attributes = {"POSITION": (positions, False)}
    indices = faces
    if case == "position_vec4":
        attributes["POSITION"] = (np.c_[positions, np.ones(8, np.float32)], False)
    elif case == "float_indices":
        indices = faces.astype(np.float32)
    elif case == "normal_vec2":
        attributes["NORMAL"] = (positions[:, :2].copy(), False)
    elif case == "joints_float":
        attributes["JOINTS_0"] = (np.zeros((8, 4), np.float32), False)
    elif case == "short_uv":
        attributes["TEXCOORD_0"] = (positions[:7, :2].copy(), False)
    elif case == "index_range":
        indices = faces.copy()
        indices[0, 0] = 8
    elif case == "quantized_without_extension":
        attributes["POSITION"] = (positions.astype(np.int16), False)
    path = tmp_path / f"{case}.glb"
    build_glb(path, attributes, indices)
    result = CliRunner().invoke(main, ["inspect", str(path)])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "mesh 'mesh0'" in lines[0]
    assert message in lines[0], lines[0]


def test_flat_primitive_beside_a_smooth_one_is_split_alike_and_stays_flat(tmp_path):
    """A ball: smooth upper primitive, flat (no NORMAL) lower one, meeting at the equator.
    The upper side's splits reach the shared edges; the flat side splits them too (no
    T-junctions) and is written back without NORMAL."""
    from meshprep.mesh import Mesh, Scene

    sphere = trimesh.creation.icosphere(subdivisions=2)
    positions, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    upper = positions[faces].mean(axis=1)[:, 2] > 0
    corners = positions[faces].reshape(-1, 3)
    mesh = Mesh(positions=corners, faces=np.arange(len(corners)).reshape(-1, 3),
                normals=corners / np.linalg.norm(corners, axis=1, keepdims=True),
                face_groups=(~upper).astype(int), group_names=["top", "base"], name="ball")
    smooth = tmp_path / "smooth.glb"
    io.save(Scene([mesh]), smooth)
    document = pygltflib.GLTF2().load(str(smooth))
    document.meshes[0].primitives[1].attributes.NORMAL = None  # the base: flat-shaded
    source = tmp_path / "ball.glb"
    document.save(str(source))
    out = tmp_path / "ball_refined.glb"
    report = refine_file(source, out, RefineSettings(theta=0.99))
    assert report["faces_out"] > report["faces_in"]
    written = pygltflib.GLTF2().load(str(out))
    top, base = written.meshes[0].primitives
    assert top.attributes.NORMAL is not None and base.attributes.NORMAL is None
    parts = io.load(out).meshes
    assert parts[1].info["normals_source"] == "flat"
    assert parts[1].face_count > int((~upper).sum())  # split along the shared edges
    welded_positions = np.concatenate([p.positions for p in parts]).astype(np.float32)
    _, ids = np.unique(welded_positions, axis=0, return_inverse=True)
    offsets = np.cumsum([0] + [p.vertex_count for p in parts[:-1]])
    faces_out = np.concatenate([p.faces + o for p, o in zip(parts, offsets)])
    assert trimesh.Trimesh(np.zeros((ids.max() + 1, 3)), ids.reshape(-1)[faces_out],
                           process=False).is_watertight
    before, after = validate_gltf(source, out)
    assert codes(after) <= codes(before), after["messages"]


def test_bin_companion_never_replaces_a_file_of_the_input(shared_meshes, tmp_path):
    import shutil

    folder = tmp_path / "suzanne"
    shutil.copytree(sample(shared_meshes, "Suzanne").parent, folder)
    (folder / "Suzanne.gltf").rename(folder / "source.gltf")  # still reads Suzanne.bin
    before = (folder / "Suzanne.bin").read_bytes()
    with pytest.raises(io.MeshprepError, match="Suzanne.bin: is an input file"):
        refine_file(folder / "source.gltf", folder / "Suzanne.gltf", RefineSettings(theta=0.875),
                    force=True)
    assert (folder / "Suzanne.bin").read_bytes() == before
    assert not (folder / "Suzanne.gltf").exists()
