"""MSFT_lod levels as the extension's readers draw them (Babylon.js, three.js with
three-gltf-extensions): every level where and how level 0 is in every pose, each level's
tag true in those poses, and `meshprep check` posing a level node in level 0's place."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main
from test_export import JS_TOOLS, validate_gltf

from meshprep import io, poses
from meshprep.check import check_file, check_scene
from meshprep.io import gltf, gltf_lod
from meshprep.pipeline import RefineSettings
from meshprep.simplify import simplify_file

SAMPLES = {"morph": "gltf-samples/AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb",
           "skin": "gltf-samples/RiggedSimple/glTF-Binary/RiggedSimple.glb"}
TRS = ("translation", "rotation", "scale")


def animated_spot(shared_meshes, path, squash: float = 0.25, pointer: bool = False):
    """spot as a GLB whose mesh node has a child (a marker) and an animation "squash" of
    its scale from 1 to (1, 1, ``squash``) and back (a pose no refinement in mesh space
    covers; none with ``squash`` 1), with ``pointer`` as a KHR_animation_pointer."""
    plain = path.with_name(f"{path.stem}-plain.glb")
    io.save(io.load(shared_meshes / "spot.obj"), plain)
    document, blob = gltf_lod.unpack_glb(plain.read_bytes())
    document["nodes"].append({"name": "marker", "translation": [0.0, 1.0, 0.0]})
    document["nodes"][0]["children"] = [len(document["nodes"]) - 1]
    blob += b"\0" * (-len(blob) % 4)
    times = np.array([0, 1, 2], np.float32)
    scales = np.array([[1, 1, 1], [1, 1, squash], [1, 1, 1]], np.float32)
    for data, kind in ((times, "SCALAR"), (scales, "VEC3")):
        document["bufferViews"].append({"buffer": 0, "byteOffset": len(blob),
                                        "byteLength": data.nbytes})
        document["accessors"].append({"bufferView": len(document["bufferViews"]) - 1,
                                      "componentType": 5126, "count": len(data), "type": kind,
                                      **({"min": [0.0], "max": [2.0]} if kind == "SCALAR" else {})})
        blob += data.tobytes()
    document["buffers"][0]["byteLength"] = len(blob)
    count = len(document["accessors"])
    target = {"path": "pointer", "extensions": {"KHR_animation_pointer": {
        "pointer": "/nodes/0/scale"}}} if pointer else {"node": 0, "path": "scale"}
    document["animations"] = [{"name": "squash", "samplers": [
        {"input": count - 2, "output": count - 1}], "channels": [{"sampler": 0, "target": target}]}]
    if pointer:
        document["extensionsUsed"] = ["KHR_animation_pointer"]
    path.write_bytes(gltf.serialized(document, blob, path))
    return path


def as_pointers(source, path):
    """``source`` with every channel a KHR_animation_pointer at ``/nodes/N/PATH``."""
    document, blob = gltf_lod.unpack_glb(source.read_bytes())
    for animation in document["animations"]:
        for channel in animation["channels"]:
            target = channel["target"]
            channel["target"] = {"path": "pointer", "extensions": {"KHR_animation_pointer": {
                "pointer": f"/nodes/{target['node']}/{target['path']}"}}}
    document["extensionsUsed"] = [*document.get("extensionsUsed", []), "KHR_animation_pointer"]
    path.write_bytes(gltf.serialized(document, blob, path))
    return path


def aimed(channel) -> tuple[int, str]:
    """(node, path) of a channel, by its pointer if it has one."""
    pointer = channel["target"].get("extensions", {}).get("KHR_animation_pointer")
    if pointer:
        node, path = pointer["pointer"].split("/")[2:]
        return int(node), path
    return channel["target"]["node"], channel["target"]["path"]


def drawn(path) -> dict[int, list[tuple]]:
    """Per glTF mesh, its poses as the readers draw them: (animation, time, linear map or
    joint matrices, morph weights), rounded, sorted."""
    scene = io.load(path)
    view = gltf_lod.reader_view(scene.document)
    found = poses.document_poses(view["gltf"], scene.document["buffers"], "keyframes", path,
                                 view["json"])
    return {mesh: sorted((str(p.label["animation"]), p.label["time"] or 0.0, p.linear.round(9).tobytes(),
                          p.morph_weights.round(9).tobytes()) for p in listed)
            for mesh, listed in found.items()}


def chains_of(document) -> list[list[int]]:
    chains = gltf_lod.chain_nodes(document)
    assert chains
    return chains


@pytest.mark.parametrize("name", ["generated", "pointer", "morph", "morph pointer", "skin"])
def test_every_level_is_drawn_where_and_as_level_0_in_every_pose(shared_meshes, tmp_path, name):
    source = shared_meshes / SAMPLES[name] if name in SAMPLES else \
        as_pointers(shared_meshes / SAMPLES["morph"], tmp_path / "in.glb") if name == "morph pointer" \
        else animated_spot(shared_meshes, tmp_path / "in.glb", pointer=name == "pointer")
    target = tmp_path / "out.glb"
    result = CliRunner().invoke(main, ["simplify", str(source), str(target), "--theta", "0.875",
                                       "--lod", "0.5%,2%", "--json"])
    assert result.exit_code == 0, result.output
    issues = validate_gltf(target, source)  # the Khronos validator: nothing the input lacks
    severe = [{(m["code"], m.get("pointer")) for m in i["messages"] if m["severity"] <= 1}
              for i in issues]
    assert severe[0] <= severe[1] and issues[0]["numErrors"] == 0
    document = gltf_lod.unpack_glb(target.read_bytes())[0]
    nodes = document["nodes"]
    channels = [c for a in document.get("animations", []) for c in a["channels"]]
    for chain in chains_of(document):
        top = nodes[chain[0]]
        # no reader moves a level by level 0's transform channels or draws level 0's
        # children with a level: the chain's node has neither
        assert not top.get("children")
        assert not [c for c in channels if aimed(c)[0] in chain and aimed(c)[1] in TRS]
        weights = [[c["sampler"] for c in channels if aimed(c) == (n, "weights")] for n in chain]
        assert all(w == weights[0] for w in weights)  # each level morphs as level 0
        assert name.startswith("morph") == bool(weights[0])
    levels = drawn(target)
    for chain in chains_of(document):
        meshes = [nodes[n]["mesh"] for n in chain]
        assert levels[meshes[0]] and all(levels[m] == levels[meshes[0]] for m in meshes)
    checked = check_file(target)
    assert checked["ok"]
    report = json.loads(result.output)
    for entry in checked["meshes"]:  # each level's tag names the poses check measures
        level = report["levels"][entry["lod"]["level"]]
        assert entry["poses"]["count"] == level["poses"]["count"] > 1
    if name in ("generated", "pointer"):  # level 0's mesh on a node of its own, under the animated one
        moved = chains_of(document)[0][0]
        assert moved in nodes[0]["children"] and "mesh" not in nodes[0]
        assert nodes[moved]["name"] == "spot LOD0" and not set(TRS) & set(nodes[moved])


def test_mesh_weights_pointers_morph_every_level_as_level_0(shared_meshes, tmp_path):
    """AnimatedMorphSphere's weights animated by ``KHR_animation_pointer`` at
    ``/meshes/M/weights``: the chain repeats those channels for each level mesh (before,
    only level 0's mesh morphed), so every level is drawn in level 0's poses, and check
    measures each level's tag in them."""
    source = tmp_path / "in.glb"
    document, blob = gltf_lod.unpack_glb((shared_meshes / SAMPLES["morph"]).read_bytes())
    for animation in document["animations"]:
        for channel in animation["channels"]:
            mesh = document["nodes"][channel["target"]["node"]]["mesh"]
            channel["target"] = {"path": "pointer", "extensions": {"KHR_animation_pointer": {
                "pointer": f"/meshes/{mesh}/weights"}}}
    document["extensionsUsed"] = [*document.get("extensionsUsed", []), "KHR_animation_pointer"]
    source.write_bytes(gltf.serialized(document, blob, source))
    target = tmp_path / "out.glb"
    result = CliRunner().invoke(main, ["simplify", str(source), str(target), "--theta", "0.875",
                                       "--lod", "0.5%,2%"])
    assert result.exit_code == 0, result.output
    issues = validate_gltf(target, source)
    assert issues[0]["numErrors"] == 0
    document = gltf_lod.unpack_glb(target.read_bytes())[0]
    pointers = {}
    for animation in document["animations"]:
        for channel in animation["channels"]:
            pointer = channel["target"]["extensions"]["KHR_animation_pointer"]["pointer"]
            pointers.setdefault(pointer, []).append(channel["sampler"])
    levels = drawn(target)
    for chain in chains_of(document):
        meshes = [document["nodes"][n]["mesh"] for n in chain]
        assert len(set(meshes)) == len(meshes) == 2  # (two budgets: two levels)
        samplers = [pointers.get(f"/meshes/{m}/weights") for m in meshes]
        assert samplers[0] and all(s == samplers[0] for s in samplers)
        assert len({p.morph_weights.tobytes() for p in poses.document_poses(
            *_view(target), "keyframes", target)[meshes[0]]}) > 1  # level 0 does morph
        assert all(levels[m] == levels[meshes[0]] for m in meshes)
    assert check_file(target)["ok"]


def test_a_skinned_mesh_node_with_children_gets_its_chain_on_a_root(shared_meshes, tmp_path):
    """RiggedSimple with a child under its skinned mesh node: the mesh moves to a node of
    its own at the scene's root (a skinned mesh's node transform and parents are ignored),
    the child stays where it was, and every level is drawn as level 0 in every pose."""
    document, blob = gltf_lod.unpack_glb((shared_meshes / SAMPLES["skin"]).read_bytes())
    skinned = next(i for i, n in enumerate(document["nodes"]) if "skin" in n)
    document["nodes"].append({"name": "marker", "translation": [0.0, 0.0, 1.0]})
    document["nodes"][skinned]["children"] = [len(document["nodes"]) - 1]
    source = tmp_path / "in.glb"
    source.write_bytes(gltf.serialized(document, blob, source))
    target = tmp_path / "out.glb"
    result = CliRunner().invoke(main, ["simplify", str(source), str(target), "--theta", "0.875",
                                       "--lod", "0.5%,2%"])
    assert result.exit_code == 0, result.output
    assert validate_gltf(target, source)[0]["numErrors"] == 0
    out = gltf_lod.unpack_glb(target.read_bytes())[0]
    nodes = out["nodes"]
    (chain,) = chains_of(out)
    assert "mesh" not in nodes[skinned] and nodes[skinned]["children"] == [len(document["nodes"]) - 1]
    assert chain[0] in out["scenes"][0]["nodes"]  # a root: its parents would be ignored anyway
    assert all(nodes[n]["skin"] == nodes[chain[0]]["skin"] for n in chain)
    levels = drawn(target)
    meshes = [nodes[n]["mesh"] for n in chain]
    assert len(levels[meshes[0]]) > 1 and all(levels[m] == levels[meshes[0]] for m in meshes)
    assert check_file(target)["ok"]


def _view(path):
    scene = io.load(path)
    view = gltf_lod.reader_view(scene.document)
    return view["gltf"], scene.document["buffers"]


def test_a_level_true_alone_but_false_where_the_readers_draw_it_fails_check(shared_meshes,
                                                                             tmp_path):
    """A level simplified where its animation does not squash (its tag, for the keyframes
    of "squash", true there) put under a node that "squash" does squash: check poses it
    there and finds it false; level 0 true."""
    settings = RefineSettings(theta=0.875)
    moving = animated_spot(shared_meshes, tmp_path / "moving.glb")
    still = animated_spot(shared_meshes, tmp_path / "still.glb", squash=1.0)
    parts = []
    for source, budget in ((moving, "0.5%"), (still, "2%")):
        out = tmp_path / f"{source.stem}-out.glb"
        report = simplify_file(source, out, settings, budget, unwritten=True)
        parts.append(gltf_lod.unpack_glb(report["files"][out]))
    alone = tmp_path / "alone.glb"
    alone.write_bytes(gltf.serialized(*parts[1], alone))
    assert check_file(alone)["ok"]  # the level's tag is true as the level stands alone
    merged = tmp_path / "merged.glb"
    merged.write_bytes(gltf.serialized(*gltf_lod.add_levels(parts[0], parts[1:]), merged))
    entries = check_scene(io.load(merged))
    assert [(e["lod"]["level"], e["status"]) for e in entries] == [(0, "true"), (1, "false")]
    assert entries[1]["below"] > 0 and entries[1]["poses"]["count"] > 1
    result = CliRunner().invoke(main, ["check", str(merged)])
    assert result.exit_code == 1 and "'spot LOD1' (LOD level 1): tag Θ" in result.output


def test_check_poses_a_foreign_chain_as_both_readers_draw_it(shared_meshes, tmp_path):
    """A chain on a node whose scale is animated, its level a copy of the node (as three.js
    draws it: the LOD moved by the channel on top of the level's own transform; as
    Babylon.js draws it: the level alone at its own transform): check measures both."""
    source = animated_spot(shared_meshes, tmp_path / "in.glb")
    document, blob = gltf_lod.unpack_glb(source.read_bytes())
    document["nodes"][0].pop("children")
    document["nodes"][0]["scale"] = [1.0, 1.0, 0.5]
    document["nodes"].append({"name": "spot LOD1", "mesh": 0, "scale": [1.0, 1.0, 0.5]})
    document["nodes"][0]["extensions"] = {"MSFT_lod": {"ids": [len(document["nodes"]) - 1]}}
    document["extensionsUsed"] = ["MSFT_lod"]
    path = tmp_path / "foreign.glb"
    path.write_bytes(gltf.serialized(document, blob, path))
    scene = io.load(path)
    view = gltf_lod.reader_view(scene.document)
    found = poses.document_poses(view["gltf"], scene.document["buffers"], "keyframes", path,
                                 view["json"])[0]
    scales = {tuple(np.round(np.diag(p.linear), 6)) for p in found}
    assert (1.0, 1.0, 0.5) in scales  # the level at its own transform (Babylon.js)
    assert (1.0, 1.0, 0.125) in scales  # the squash on top of it (three.js): 0.25 · 0.5
    alone = poses.scene_poses(scene)[0]
    assert (1.0, 1.0, 0.125) not in {tuple(np.round(np.diag(p.linear), 6)) for p in alone}


def three_js(path) -> dict:
    """What three.js with three-gltf-extensions' MSFT_lod loader draws (tests/js/three_lod.mjs)."""
    node = shutil.which("node")
    assert node and (JS_TOOLS / "node_modules" / "three-gltf-extensions").is_dir(), \
        "run `npm ci --prefix tests/js` first (.ci/run does)"
    result = subprocess.run([node, str(JS_TOOLS / "three_lod.mjs"), str(path)],
                            capture_output=True, text=True, check=True, timeout=120)
    return json.loads(result.stdout)


@pytest.mark.parametrize("name", ["generated", "morph"])
def test_three_js_draws_each_level_in_poses_its_tag_covers(shared_meshes, tmp_path, name):
    """Loaded by three.js's MSFT_lod loader and animated: every level's mesh is where level
    0's is in every pose, and every level's transform and morph weights are ones `check`
    (and the level's tag) measured for it."""
    source = shared_meshes / SAMPLES[name] if name in SAMPLES else \
        animated_spot(shared_meshes, tmp_path / "in.glb")
    target = tmp_path / "out.glb"
    assert CliRunner().invoke(main, ["simplify", str(source), str(target), "--theta", "0.875",
                                     "--lod", "0.5%,2%"]).exit_code == 0
    drawn_by_three = three_js(target)
    assert drawn_by_three["lods"] == len(chains_of(gltf_lod.unpack_glb(target.read_bytes())[0]))
    scene = io.load(target)
    view = gltf_lod.reader_view(scene.document)
    measured = poses.document_poses(view["gltf"], scene.document["buffers"], "keyframes", target,
                                    view["json"])
    rest = {m.info["source_mesh"]: np.asarray(
        scene.document["json"]["meshes"][m.info["source_mesh"]].get("weights", []))
        for m in scene.meshes}
    seen_linear, seen_weights = set(), set()
    for pose in drawn_by_three["poses"]:
        for levels in pose["lods"]:
            first = [m["world"] for m in levels[0]]
            for level in levels:
                assert np.allclose([m["world"] for m in level], first, atol=1e-6)
                for drawn_mesh in level:
                    mesh, linear = drawn_mesh["mesh"], np.reshape(drawn_mesh["world"], (4, 4)).T[:3, :3]
                    size = np.abs(linear).max()  # (three.js computes in float32)
                    gram = linear @ linear.T / size**2
                    if not np.allclose(gram, gram[0, 0] * np.eye(3), atol=1e-5):  # not rigid
                        assert any(np.allclose(linear, p.linear, atol=1e-5 * size)
                                   for p in measured[mesh])
                        seen_linear.add(mesh)
                    weights = np.asarray(drawn_mesh["influences"])
                    if weights.size and not np.allclose(weights, 0):
                        assert any(np.allclose(weights, p.morph_weights, atol=1e-6)
                                   for p in measured[mesh]) or np.allclose(weights, rest[mesh])
                        seen_weights.add(mesh)
    # the poses were there to see: the squash on every level, the morphs on a level
    assert (len(seen_linear) == 2, len(seen_weights) >= 1) == (name == "generated", name == "morph")
