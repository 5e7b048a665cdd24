"""The corpus test (issue 9): ``inspect`` and ``refine`` at Θ = 7/8 and 31/32 over every file
in ``../shared/meshes`` (the Khronos gltf-samples included), every output checked with
readers that are not meshprep's own:

- the Khronos glTF-Validator reports no error or warning code the input did not have;
- nodes, transforms, materials, textures, images, cameras, animations, skins, morph
  targets, extensions and extras are as in the input (accessor data compared by value);
- watertight by position in means watertight out;
- Θ recomputed from the written normals meets the tag, in every pose the check covers
  (:func:`covered_poses`: the rest pose for now).
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from conftest import SHARED_MESHES
from meshprep_cli.commands import main
from test_export import validate_gltf
from trimesh.exchange import obj as trimesh_obj
from trimesh.exchange import ply as trimesh_ply

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".gltf", ".glb")
CORPUS = sorted(p for p in SHARED_MESHES.rglob("*") if p.suffix.lower() in MESH_SUFFIXES)
THETAS = (7 / 8, 31 / 32)
#: Inputs whose every triangle primitive lacks NORMAL: flat-shaded by the glTF spec.
FLAT = {"Fox.glb", "SimpleSkin.gltf", "SimpleMorph.gltf", "SimpleSparseAccessor.gltf",
        "MeshPrimitiveModes.gltf"}
#: Inputs that ``refine`` still refuses, with the one-line error it gives (none today:
#: the skinned samples need no split at these Θ; see the ``anim`` work for skins).
EXPECTED_REFUSALS: dict[tuple[str, float], str] = {}
#: The tag's Θ is a float64 dot product of unit normals; summed in another order (as here)
#: it can come out a few units in the last place lower (seen: 1 ulp on spot.obj at 31/32).
DOT_ROUNDING = 4 * 2.0**-53
_COMPONENT = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_SCALE = {"<i1": 127.0, "<u1": 255.0, "<i2": 32767.0, "<u2": 65535.0}


def outputs_for(source: Path) -> list[str]:
    """The output suffixes checked for ``source``: its own format (glTF: both), and GLB."""
    own = source.suffix.lower()
    if own in (".gltf", ".glb"):
        return [".glb", ".gltf"]
    return [own, ".glb"] if own in (".obj", ".ply") else [".ply", ".glb"]


# --- an independent glTF reader (pygltflib-free JSON + numpy) -----------------------------


class Gltf:
    """A glTF or GLB file's JSON, buffers and decoded accessors."""

    def __init__(self, path: Path) -> None:
        data = path.read_bytes()
        self.path, chunk = path, None
        if data[:4] == b"glTF":
            length = struct.unpack_from("<I", data, 12)[0]
            self.json = json.loads(data[20:20 + length])
            rest = 20 + length
            if rest < len(data):
                size = struct.unpack_from("<I", data, rest)[0]
                chunk = data[rest + 8:rest + 8 + size]
        else:
            self.json = json.loads(data)
        self.buffers = []
        for buffer in self.json.get("buffers", []):
            uri = buffer.get("uri")
            if uri is None:
                self.buffers.append(chunk)
            elif uri.startswith("data:"):
                self.buffers.append(base64.b64decode(uri.split(",", 1)[1]))
            else:
                self.buffers.append((path.parent / unquote(uri)).read_bytes())

    def view_bytes(self, index: int) -> bytes:
        view = self.json["bufferViews"][index]
        start = view.get("byteOffset", 0)
        return self.buffers[view["buffer"]][start:start + view["byteLength"]]

    def accessor(self, index: int, decode: bool = True) -> np.ndarray:
        accessor = self.json["accessors"][index]
        dtype = np.dtype(_COMPONENT[accessor["componentType"]])
        width, count = _WIDTH[accessor["type"]], accessor["count"]
        values = np.zeros((count, width), dtype)
        if "bufferView" in accessor:
            view = self.json["bufferViews"][accessor["bufferView"]]
            item = dtype.itemsize * width
            stride = view.get("byteStride") or item
            raw = np.frombuffer(self.view_bytes(accessor["bufferView"]), np.uint8,
                                offset=accessor.get("byteOffset", 0))
            assert count == 0 or (count - 1) * stride + item <= len(raw), "accessor overruns"
            rows = np.lib.stride_tricks.as_strided(raw, (count, item), (stride, 1))
            values = rows.copy().view(dtype).reshape(count, width)
        if "sparse" in accessor:
            sparse = accessor["sparse"]
            idx = np.frombuffer(self.view_bytes(sparse["indices"]["bufferView"]),
                                _COMPONENT[sparse["indices"]["componentType"]],
                                sparse["count"], sparse["indices"].get("byteOffset", 0))
            vals = np.frombuffer(self.view_bytes(sparse["values"]["bufferView"]), dtype,
                                 sparse["count"] * width, sparse["values"].get("byteOffset", 0))
            values[idx] = vals.reshape(-1, width)
        if decode and accessor.get("normalized"):
            return np.maximum(values / _SCALE[_COMPONENT[accessor["componentType"]]], -1.0)
        return values.astype(np.float64) if decode else values

    def image_bytes(self, image: dict) -> bytes | None:
        if "bufferView" in image:
            return self.view_bytes(image["bufferView"])
        uri = image["uri"]
        if uri.startswith("data:"):
            return base64.b64decode(uri.split(",", 1)[1])
        file = self.path.parent / unquote(uri)
        return file.read_bytes() if file.is_file() else None

    def triangles(self, primitive: dict) -> np.ndarray | None:
        """(F, 3) vertex indices of a triangle primitive, None for points and lines."""
        mode = primitive.get("mode", 4)
        if mode not in (4, 5, 6):
            return None
        count = self.json["accessors"][primitive["attributes"]["POSITION"]]["count"]
        indices = (self.accessor(primitive["indices"], decode=False).reshape(-1).astype(np.int64)
                   if "indices" in primitive else np.arange(count))
        if mode == 4:
            return indices.reshape(-1, 3)
        k = np.arange(len(indices) - 2)
        if mode == 5:
            return np.stack([indices[k + k % 2], indices[k + 1 - k % 2], indices[k + 2]], axis=1)
        return np.stack([np.full_like(k, indices[0]), indices[k + 1], indices[k + 2]], axis=1)


def with_data(gltf: Gltf, node):
    """``node`` (JSON) with the accessor references the checks compare replaced by the
    accessor's values, so that renumbering does not matter and changed data does."""
    node = json.loads(json.dumps(node))
    for item in node.get("nodes", []):
        instancing = item.get("extensions", {}).get("EXT_mesh_gpu_instancing")
        if instancing:
            instancing["attributes"] = {k: gltf.accessor(v).tolist()
                                        for k, v in instancing["attributes"].items()}
    for skin in node.get("skins", []):
        if "inverseBindMatrices" in skin:
            skin["inverseBindMatrices"] = gltf.accessor(skin["inverseBindMatrices"]).tolist()
    for animation in node.get("animations", []):
        for sampler in animation["samplers"]:
            sampler["input"] = gltf.accessor(sampler["input"]).tolist()
            sampler["output"] = gltf.accessor(sampler["output"]).tolist()
    return node


KEPT = ("asset", "scene", "scenes", "nodes", "cameras", "skins", "animations", "materials",
        "textures", "samplers", "extensionsUsed", "extensionsRequired", "extras", "extensions")


def assert_same_structure(source: Gltf, out: Gltf) -> None:
    a, b = with_data(source, source.json), with_data(out, out.json)
    for key in KEPT:
        assert a.get(key) == b.get(key), f"{out.path.name}: {key} differs from the input"
    assert len(a.get("images", [])) == len(b.get("images", []))
    for image_a, image_b in zip(a.get("images", []), b.get("images", [])):
        assert image_a.get("name") == image_b.get("name")
        data = source.image_bytes(image_a)
        if data is not None:  # (block-coin.glb's texture is not shipped)
            assert out.image_bytes(image_b) == data, f"{out.path.name}: an image differs"
    assert len(a.get("meshes", [])) == len(b.get("meshes", []))
    for mesh_a, mesh_b in zip(a.get("meshes", []), b.get("meshes", [])):
        extras_b = {k: v for k, v in mesh_b.get("extras", {}).items() if k != "meshprep"}
        assert mesh_a.get("extras", {}) == extras_b  # targetNames included
        for key in ("name", "weights", "extensions"):
            assert mesh_a.get(key) == mesh_b.get(key)
        assert len(mesh_a["primitives"]) == len(mesh_b["primitives"])
        for prim_a, prim_b in zip(mesh_a["primitives"], mesh_b["primitives"]):
            for key in ("material", "extensions", "extras"):
                assert prim_a.get(key) == prim_b.get(key)
            assert set(prim_a["attributes"]) == set(prim_b["attributes"])
            assert [set(t) for t in prim_a.get("targets", [])] == \
                [set(t) for t in prim_b.get("targets", [])]
            mode_a, mode_b = prim_a.get("mode", 4), prim_b.get("mode", 4)
            assert mode_b == mode_a or (mode_a in (5, 6) and mode_b == 4)
            if mode_a not in (4, 5, 6):  # points and lines: left exactly as they were
                for name, index in prim_a["attributes"].items():
                    assert np.array_equal(source.accessor(index),
                                          out.accessor(prim_b["attributes"][name]))


# --- geometry and normals from any output ------------------------------------------------


def gltf_meshes(gltf: Gltf) -> list[dict]:
    """Per glTF mesh: positions, faces, per-face corner normals (None: flat), and tag."""
    meshes = []
    for mesh in gltf.json.get("meshes", []):
        positions, faces, corner_normals, offset = [], [], [], 0
        for primitive in mesh["primitives"]:
            triangles = gltf.triangles(primitive)
            if triangles is None:
                continue
            points = gltf.accessor(primitive["attributes"]["POSITION"])
            positions.append(points)
            faces.append(triangles + offset)
            offset += len(points)
            normal = primitive["attributes"].get("NORMAL")
            if normal is None:  # flat: the face normal at every corner, cos φ = 1
                corner_normals.append(None)
            else:
                normals = gltf.accessor(normal)
                if gltf.json["accessors"][normal]["componentType"] != 5126:
                    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
                corner_normals.append(normals[triangles])
        if faces:
            meshes.append({"positions": np.concatenate(positions), "faces": np.concatenate(faces),
                           "corner_normals": corner_normals,
                           "tag": mesh.get("extras", {}).get("meshprep")})
    return meshes


def tag_lines(text: str, prefix: str) -> dict | None:
    chunks = [line[len(prefix):] for line in text.splitlines() if line.startswith(prefix)]
    return json.loads("".join(chunks)) if chunks else None


def other_meshes(path: Path) -> list[dict]:
    """An OBJ or PLY file as trimesh's parsers read it (normals as stored; the Trimesh
    object would recompute them), its tag from its comments or sidecar."""
    if path.suffix == ".ply":
        with path.open("rb") as handle:
            parts = [trimesh_ply.load_ply(handle)]
        header = path.read_bytes().split(b"end_header")[0].decode("ascii")
        tag = tag_lines(header, "comment meshprep ")
    else:
        with path.open() as handle:
            parts = list(trimesh_obj.load_obj(handle)["geometry"].values())
        sidecar = path.with_name(path.name + ".meshprep.json")
        tag = json.loads(sidecar.read_text()) if sidecar.is_file() else None
    offsets = np.cumsum([0] + [len(p["vertices"]) for p in parts[:-1]])
    faces = np.concatenate([np.asarray(p["faces"]) + o for p, o in zip(parts, offsets)])
    stored = all("vertex_normals" in p for p in parts)  # (an input may have none)
    normals = np.concatenate([np.asarray(p["vertex_normals"]) for p in parts]) if stored else None
    return [{"positions": np.concatenate([np.asarray(p["vertices"]) for p in parts]),
             "faces": faces, "corner_normals": [normals[faces] if stored else None],
             "tag": tag}]


def read_meshes(path: Path) -> list[dict]:
    return gltf_meshes(Gltf(path)) if path.suffix in (".gltf", ".glb") else other_meshes(path)


def watertight(mesh: dict) -> bool:
    """Closed and manifold once vertices are merged by position."""
    _, ids = np.unique(mesh["positions"].astype(np.float32), axis=0, return_inverse=True)
    return trimesh.Trimesh(np.zeros((ids.max() + 1, 3)), ids.reshape(-1)[mesh["faces"]],
                           process=False).is_watertight


def covered_poses(tag: dict) -> list[str]:
    """The poses whose normals are checked against the tag. Only the rest pose for now;
    once tags name poses (skins, morph weights at keyframes), evaluate each of them here
    and hand them to :func:`worst_cos_phi`."""
    return ["rest"]


def worst_cos_phi(mesh: dict, pose: str) -> float:
    assert pose == "rest", pose
    low = 1.0
    for corners in mesh["corner_normals"]:
        if corners is None:
            continue
        a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
        dots = np.stack([(a * b).sum(1), (b * c).sum(1), (c * a).sum(1)])
        low = min(low, float(dots.min(initial=1.0)))
    return low


# --- the test ---------------------------------------------------------------------------------


def test_the_corpus_is_there():
    names = {p.name for p in CORPUS}
    assert len(CORPUS) >= 19 and FLAT <= names and "Fox.glb" in names


@pytest.mark.parametrize("source", CORPUS, ids=[p.name for p in CORPUS])
def test_inspect_and_refine_keep_every_promise(source, tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["inspect", str(source), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["faces"] > 0
    if source.name in FLAT:
        assert report["normals_source"] == "flat"
    outputs = []
    for theta in THETAS:
        for suffix in outputs_for(source):
            out = tmp_path / f"{source.stem}-{theta}{suffix}"
            result = runner.invoke(main, ["refine", str(source), str(out), "--theta", repr(theta)])
            expected = EXPECTED_REFUSALS.get((source.name, theta))
            if expected is not None:
                assert result.exit_code == 1 and result.output.strip() == expected
                continue
            assert result.exit_code == 0, result.output
            outputs.append((theta, out))
            assert runner.invoke(main, ["inspect", str(out), "--json"]).exit_code == 0
    inputs_closed = [watertight(m) for m in read_meshes(source)]
    for theta, out in outputs:
        meshes = read_meshes(out)
        assert len(meshes) == len(inputs_closed)
        for mesh, closed in zip(meshes, inputs_closed):
            assert watertight(mesh) or not closed, f"{out.name} cracked"
        for mesh in meshes:
            tag = mesh["tag"]
            assert tag is not None and tag["theta"] >= theta, out.name
            if out.suffix in (".obj", ".ply"):
                assert mesh["corner_normals"][0] is not None, f"{out.name} lost its normals"
            for pose in covered_poses(tag):
                assert worst_cos_phi(mesh, pose) >= tag["theta"] - DOT_ROUNDING, (out.name, pose)
    gltf_outputs = [out for _, out in outputs if out.suffix in (".gltf", ".glb")]
    is_gltf = source.suffix in (".gltf", ".glb")
    reports = validate_gltf(*([source] if is_gltf else []), *gltf_outputs)
    allowed = {m["code"] for m in reports[0]["messages"] if m["severity"] <= 1} if is_gltf \
        else set()
    for out, issues in zip(gltf_outputs, reports[1:] if is_gltf else reports):
        found = {m["code"] for m in issues["messages"] if m["severity"] <= 1}
        assert found <= allowed, (out.name, [m for m in issues["messages"]
                                             if m["code"] not in allowed])
        if is_gltf:
            assert_same_structure(Gltf(source), Gltf(out))
