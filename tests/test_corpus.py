"""The corpus test (issue 9): ``inspect`` and ``refine`` at Θ = 7/8 and 31/32 over every file
in ``../shared/meshes`` (the Khronos gltf-samples included), every output checked with
readers that are not meshprep's own:

- the Khronos glTF-Validator reports no error or warning code the input did not have;
- nodes, transforms, materials, textures, images, cameras, animations, skins, morph
  targets, extensions and extras are as in the input (accessor data compared by value);
- watertight by position in means watertight out;
- Θ recomputed from the written file meets the tag exactly (no tolerance), in mesh space
  and in every pose the tag's ``poses`` names (:func:`pose_cos_phi`, by the independent
  reader and vertex stage of ``gltf_reference``).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from conftest import SHARED_MESHES
from gltf_reference import Gltf, drawn_normals, min_cos_phi
from meshprep_cli.commands import main
from test_export import validate_gltf
from trimesh.exchange import obj as trimesh_obj
from trimesh.exchange import ply as trimesh_ply

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".gltf", ".glb")
CORPUS = sorted(p for p in SHARED_MESHES.rglob("*") if p.suffix.lower() in MESH_SUFFIXES)
THETAS = (7 / 8, 31 / 32)
#: Each Θ with the default triangles, and the last with longest-edge closure too.
RUNS = [*((theta, "fewest") for theta in THETAS), (THETAS[-1], "well-shaped")]
#: Inputs whose every triangle primitive lacks NORMAL: flat-shaded by the glTF spec.
FLAT = {"Fox.glb", "SimpleSkin.gltf", "SimpleMorph.gltf", "SimpleSparseAccessor.gltf",
        "MeshPrimitiveModes.gltf"}
#: Inputs that ``refine`` still refuses, with the one-line error it gives (none today:
#: the skinned samples need no split at these Θ; see the ``anim`` work for skins).
EXPECTED_REFUSALS: dict[tuple[str, float], str] = {}


def outputs_for(source: Path) -> list[str]:
    """The output suffixes checked for ``source``: its own format (glTF: both), and GLB."""
    own = source.suffix.lower()
    if own in (".gltf", ".glb"):
        return [".glb", ".gltf"]
    return [own, ".glb"] if own in (".obj", ".ply") else [".ply", ".glb"]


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
    """Per glTF mesh with triangles: positions, faces, per-primitive corner normals (None:
    flat), the tag, and what :func:`pose_cos_phi` needs to pose it."""
    meshes = []
    for mesh_index, mesh in enumerate(gltf.json.get("meshes", [])):
        positions, faces, corner_normals, triangles, offset = [], [], [], [], 0
        for primitive in mesh["primitives"]:
            local = gltf.triangles(primitive)
            triangles.append(local)
            if local is None:
                continue
            points = gltf.accessor(primitive["attributes"]["POSITION"])
            positions.append(points)
            faces.append(local + offset)
            offset += len(points)
            normal = primitive["attributes"].get("NORMAL")
            if normal is None:  # flat: the face normal at every corner, cos φ = 1
                corner_normals.append(None)
            else:
                normals = gltf.accessor(normal)
                if gltf.json["accessors"][normal]["componentType"] != 5126:
                    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
                corner_normals.append(normals[local])
        if faces:
            meshes.append({"positions": np.concatenate(positions), "faces": np.concatenate(faces),
                           "corner_normals": corner_normals, "gltf": gltf, "index": mesh_index,
                           "triangles": triangles, "tag": mesh.get("extras", {}).get("meshprep")})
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
    normals = np.concatenate([np.asarray(p["vertex_normals"], dtype=np.float64) for p in parts]) \
        if stored else None  # (trimesh keeps float32 data float32: the dots must not round)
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


def pose_cos_phi(mesh: dict) -> Iterator[tuple[str, float]]:
    """(pose, min cos φ) of ``mesh`` as written, in every pose its tag covers: mesh space
    (the stored normals' own dot products), and for glTF the poses of the tag's
    ``poses.mode`` as :func:`gltf_reference.drawn_normals` evaluates them."""
    low = 1.0
    for corners in mesh["corner_normals"]:
        if corners is not None:
            a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
            low = min(low, float(np.stack([(a * b).sum(1), (b * c).sum(1),
                                           (c * a).sum(1)]).min(initial=1.0)))
    yield "mesh space", low
    if "gltf" not in mesh:
        return
    mode = (mesh["tag"].get("poses") or {}).get("mode", "rest")
    for label, normals in drawn_normals(mesh["gltf"], mesh["index"], mode):
        yield label, min((min_cos_phi(n, t) for n, t in zip(normals, mesh["triangles"])
                          if n is not None and t is not None), default=1.0)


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
    for theta, triangles in RUNS:
        for suffix in outputs_for(source):
            out = tmp_path / f"{source.stem}-{theta}-{triangles}{suffix}"
            result = runner.invoke(main, ["refine", str(source), str(out), "--theta", repr(theta),
                                          "--triangles", triangles])
            expected = EXPECTED_REFUSALS.get((source.name, theta))
            if expected is not None:
                assert result.exit_code == 1 and result.output.strip() == expected
                continue
            assert result.exit_code == 0, result.output
            outputs.append((theta, out))
            assert runner.invoke(main, ["inspect", str(out), "--json"]).exit_code == 0
    check_outputs(source, outputs)


#: Every (input, output format) pair that :func:`outputs_for` leaves to this test.
OTHER_PAIRS = [(source, suffix) for source in CORPUS for suffix in MESH_SUFFIXES
               if suffix not in outputs_for(source)]


@pytest.mark.parametrize("source, suffix", OTHER_PAIRS,
                         ids=[f"{p.name}-{s[1:]}" for p, s in OTHER_PAIRS])
def test_every_format_pair(source, suffix, tmp_path):
    """Every input written as every other format at Θ = 7/8: the promises as above, or,
    for STL and OFF (no vertex normals to carry the tag), a one-line refusal and no file."""
    out = tmp_path / f"{source.stem}{suffix}"
    result = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.875"])
    if suffix in (".stl", ".off"):
        assert result.exit_code == 1 and result.output.count("\n") == 1, result.output
        assert "stores no vertex normals" in result.output and not list(tmp_path.iterdir())
        return
    assert result.exit_code == 0, result.output
    assert "../" not in (out.read_bytes()[:100_000].decode("latin-1") if suffix != ".ply" else "")
    check_outputs(source, [(THETAS[0], out)])


def check_outputs(source: Path, outputs: list[tuple[float, Path]]) -> None:
    """The promises of every ``(Θ, output)`` of ``source``, by readers not meshprep's."""
    inputs_closed = [watertight(m) for m in read_meshes(source)]
    for theta, out in outputs:
        meshes = read_meshes(out)
        closed_in = inputs_closed
        if out.suffix in (".obj", ".ply") and len(inputs_closed) > 1:  # one mesh of them all
            closed_in = [all(inputs_closed)]
        assert len(meshes) == len(closed_in)
        for mesh, closed in zip(meshes, closed_in):
            assert watertight(mesh) or not closed, f"{out.name} cracked"
        for mesh in meshes:
            tag = mesh["tag"]
            assert tag is not None and tag["theta"] >= theta, out.name
            if out.suffix in (".obj", ".ply"):
                assert mesh["corner_normals"][0] is not None, f"{out.name} lost its normals"
            for pose, low in pose_cos_phi(mesh):
                assert low >= tag["theta"], (out.name, pose, low, tag["theta"])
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


def test_the_tag_is_below_cos_phi_summed_in_any_order(shared_meshes, tmp_path):
    """export.achieved_theta is a safe bound: at 31/32 spot.obj's min cos φ, summed as the
    corpus check sums it, came out 1 ulp below the tag before the tag was rounded down."""
    out = tmp_path / "spot.obj"
    result = CliRunner().invoke(main, ["refine", str(shared_meshes / "spot.obj"), str(out),
                                       "--theta", repr(31 / 32)])
    assert result.exit_code == 0, result.output
    (mesh,) = other_meshes(out)
    corners = mesh["corner_normals"][0]
    theta = mesh["tag"]["theta"]
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = corners[:, i], corners[:, j]
        for dots in ((a * b).sum(1), (a * b)[:, ::-1].sum(1), np.einsum("ij,ij->i", a, b),
                     a[:, 0] * b[:, 0] + (a[:, 2] * b[:, 2] + a[:, 1] * b[:, 1])):
            assert dots.min() >= theta
    assert theta >= 31 / 32


@pytest.mark.parametrize("name", ["MeshPrimitiveModes.gltf", "NegativeScaleTest.glb"])
@pytest.mark.parametrize("suffix", [".ply", ".obj"])
def test_a_scene_of_several_meshes_written_as_one_keeps_its_tag(tmp_path, name, suffix):
    """PLY and OBJ hold one mesh: the glTF meshes become one, and the one tag that covers
    them all is written with it (PLY lost it)."""
    (source,) = [p for p in CORPUS if p.name == name]
    out = tmp_path / f"out{suffix}"
    result = CliRunner().invoke(main, ["refine", str(source), str(out), "--theta", "0.96875"])
    assert result.exit_code == 0, result.output
    assert len(Gltf(source).json["meshes"]) > 1
    (mesh,) = read_meshes(out)
    assert mesh["tag"] is not None and mesh["tag"]["theta"] >= 0.96875
    assert min(low for _, low in pose_cos_phi(mesh)) >= mesh["tag"]["theta"]
