"""Levels of detail (meshprep.lod): one MSFT_lod glTF or separate files, each level meeting
Θ with its own tag, all or none; `meshprep check` over every level."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from meshprep_cli.commands import main
from test_export import validate_gltf
from test_report import decoded, page_data

from meshprep import io
from meshprep.check import check_file
from meshprep.io import gltf, gltf_lod
from meshprep.lod import lod_path, screen_coverage
from meshprep.mesh import Mesh, Scene
from meshprep.simplify import MEASURE_ROUNDING, hausdorff

SOURCES = {"spot": "spot.obj", "duck": "duck.glb",
           "rigged": "gltf-samples/RiggedSimple/glTF-Binary/RiggedSimple.glb",
           "instanced": "gltf-samples/SimpleInstancing/glTF-Binary/SimpleInstancing.glb"}


def simplify(*args: str):
    return CliRunner().invoke(main, ["simplify", *map(str, args)])


def document_of(path):
    """The JSON of a .glb or .gltf file."""
    if path.suffix == ".glb":
        return gltf_lod.unpack_glb(path.read_bytes())[0]
    return json.loads(path.read_text())


def severe(issues: dict) -> set[tuple[str, str | None]]:
    """The validator's errors and warnings, as (code, pointer)."""
    return {(m["code"], m.get("pointer")) for m in issues["messages"] if m["severity"] <= 1}


@pytest.mark.parametrize("name,suffix,budgets", [("spot", ".glb", "0.1%,1%"),
                                                 ("duck", ".gltf", "0.2%,1%"),
                                                 ("rigged", ".glb", "0.5%,2%"),
                                                 ("instanced", ".glb", "0.5%,2%")])
def test_a_gltf_chain_is_one_msft_lod_file_every_level_tagged(shared_meshes, tmp_path, name,
                                                              suffix, budgets):
    source = shared_meshes / SOURCES[name]
    target = tmp_path / f"{name}{suffix}"
    result = simplify(source, target, "--theta", "0.875", "--lod", budgets, "--json")
    assert result.exit_code == 0, result.output
    chain = json.loads(result.output)
    assert chain["layout"] == "MSFT_lod"
    assert not list(tmp_path.glob("*.lod*"))  # one file (and a .gltf's .bin)
    issues = validate_gltf(target, *[source] * (source.suffix == ".glb"))
    given = severe(issues[1]) if len(issues) > 1 else set()
    assert severe(issues[0]) <= given  # the Khronos validator: nothing the input does not have
    document = document_of(target)
    assert "MSFT_lod" in document["extensionsUsed"]
    assert "MSFT_lod" not in document.get("extensionsRequired", [])
    levels = chain["levels"]
    lengths = [r["max_distance"] for r in levels]
    scene = io.load(target)
    by_index = {m.info["source_mesh"]: m for m in scene.meshes}
    tops = [n for n in document["nodes"] if "MSFT_lod" in n.get("extensions", {})]
    assert tops and len(tops) == sum(1 for n in document["nodes"] if "mesh" in n) / len(levels)
    reached = set()  # what a reader that ignores the extension draws: level 0 only
    stack = list(document["scenes"][document.get("scene", 0)]["nodes"])
    while stack:
        node = document["nodes"][stack.pop()]
        reached.add(node.get("mesh"))
        stack += node.get("children", [])
    assert reached - {None} == {n["mesh"] for n in tops}
    before = io.load(source).meshes
    for top in tops:
        ids = top["extensions"]["MSFT_lod"]["ids"]
        chain_meshes = [by_index[top["mesh"]]] + [by_index[document["nodes"][i]["mesh"]] for i in ids]
        assert [m.face_count for m in chain_meshes] == [r["faces_out"] for r in levels]
        for level, (mesh, report) in enumerate(zip(chain_meshes, levels)):
            assert mesh.tags["theta"] >= 0.875 and mesh.tags["theta"] == report["theta_achieved"]
            slack = MEASURE_ROUNDING * float(np.abs(before[0].positions).max())  # float32 measuring
            assert hausdorff(before[0], mesh) <= report["max_distance"] + slack
            if level:
                node = document["nodes"][ids[level - 1]]
                assert {k: node[k] for k in ("skin", "matrix") if k in node} == \
                    {k: top[k] for k in ("skin", "matrix") if k in top}
                assert node.get("extensions", {}).get("EXT_mesh_gpu_instancing") == \
                    top.get("extensions", {}).get("EXT_mesh_gpu_instancing")  # drawn as often
        diagonal = float(np.linalg.norm(np.ptp(chain_meshes[0].positions, axis=0)))
        hints = top["extras"]["MSFT_screencoverage"]
        assert hints == pytest.approx(screen_coverage(diagonal, lengths))
        assert len(hints) == len(levels) and hints == sorted(hints, reverse=True) and hints[-1] == 0
    checked = check_file(target)
    assert checked["ok"] and sorted(e["lod"]["level"] for e in checked["meshes"]) == \
        sorted(list(range(len(levels))) * len(tops))


def test_a_level_whose_tag_is_false_fails_check_naming_the_level(shared_meshes, tmp_path):
    target = tmp_path / "spot.glb"
    assert simplify(shared_meshes / "spot.obj", target, "--theta", "0.875",
                    "--lod", "0.1%,1%").exit_code == 0
    document, blob = gltf_lod.unpack_glb(target.read_bytes())
    level = document["nodes"][document["nodes"][0]["extensions"]["MSFT_lod"]["ids"][0]]["mesh"]
    accessor = document["accessors"][document["meshes"][level]["primitives"][0]["attributes"]["NORMAL"]]
    view = document["bufferViews"][accessor["bufferView"]]
    start = view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    normals = np.frombuffer(blob, np.float32, 3 * accessor["count"], start).reshape(-1, 3)
    rng = np.random.default_rng(0)  # normals no longer near each other: Θ = 0.875 fails
    noisy = normals + 0.5 * rng.normal(size=normals.shape).astype(np.float32)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    blob = blob[:start] + noisy.astype(np.float32).tobytes() + blob[start + noisy.nbytes:]
    broken = tmp_path / "broken.glb"
    broken.write_bytes(gltf.serialized(document, blob, broken))
    result = CliRunner().invoke(main, ["check", str(broken)])
    assert result.exit_code == 1
    false = [line for line in result.output.splitlines() if "tag Θ" in line]
    assert len(false) == 1 and "'spot LOD1' (LOD level 1)" in false[0]
    assert "1 tag(s) true, 1 false" in result.output  # level 0 is still true


def test_separate_files_on_request_and_check_over_them(shared_meshes, tmp_path):
    target = tmp_path / "spot.glb"
    result = simplify(shared_meshes / "spot.obj", target, "--theta", "0.875", "--lod", "0.1%,1%",
                      "--lod-files", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["layout"] == "files" and not target.exists()
    paths = [lod_path(target, k) for k in range(2)]
    assert all(p.exists() for p in paths)
    assert "MSFT_lod" not in document_of(paths[0]).get("extensionsUsed", [])
    result = CliRunner().invoke(main, ["check", *map(str, paths)])
    assert result.exit_code == 0 and "2 tag(s) true, 0 false" in result.output


@pytest.mark.parametrize("budgets,message", [("1%,0.1%", "must increase"),
                                             ("0.1%,0.1%", "must increase"),
                                             ("0.1%,nan", "distance budget"),
                                             ("0.1%,0", "distance budget")])
def test_a_chain_that_cannot_be_made_writes_nothing(shared_meshes, tmp_path, budgets, message):
    target = tmp_path / "spot.glb"
    result = simplify(shared_meshes / "spot.obj", target, "--theta", "0.875", "--lod", budgets)
    assert result.exit_code == 1 and message in result.output
    assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert not list(tmp_path.iterdir())


def test_a_chain_of_a_chain_is_refused(shared_meshes, tmp_path):
    first = tmp_path / "spot.glb"
    assert simplify(shared_meshes / "spot.obj", first, "--theta", "0.875",
                    "--lod", "0.1%,1%").exit_code == 0
    again = tmp_path / "again.glb"
    result = simplify(first, again, "--theta", "0.875", "--lod", "0.5%,2%")
    assert result.exit_code == 1 and "MSFT_lod levels already" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not again.exists()


def test_a_chain_does_not_overwrite_without_force(shared_meshes, tmp_path):
    target = tmp_path / "spot.glb"
    target.write_bytes(b"keep")
    result = simplify(shared_meshes / "spot.obj", target, "--theta", "0.875", "--lod", "0.1%,1%")
    assert result.exit_code == 1 and "exists" in result.output
    assert target.read_bytes() == b"keep" and len(list(tmp_path.iterdir())) == 1


def test_plan_gives_the_coarsening_side_as_simplify_reaches_it(shared_meshes, tmp_path):
    source = shared_meshes / "spot.obj"
    result = CliRunner().invoke(main, ["plan", str(source), "--max-error", "0.5/255",
                                       "--degrees", "1,2", "--max-distance", "0.1%", "--json"])
    assert result.exit_code == 0, result.output
    plan = json.loads(result.output)
    rows = [row for row in plan["degrees"] if "simplified_faces" in row]
    assert len(rows) == 2
    assert plan["cheapest_simplified"] == min(rows, key=lambda r: r["simplified_faces"])["degree"]
    for row in rows:
        assert row["simplified_faces"] <= row["faces_out"]
        assert row["hausdorff"] <= plan["max_distance"]
        assert set(row["binds"]) <= {"theta", "distance", "faces", "topology"}
    row = rows[0]  # the dry run is what simplify writes at that Θ
    out = tmp_path / "s.ply"
    written = simplify(source, out, "--theta", repr(row["theta"]), "--max-distance", "0.1%",
                       "--json")
    assert written.exit_code == 0, written.output
    assert json.loads(written.output)["faces_out"] == row["simplified_faces"]
    assert io.load(out).meshes[0].tags["theta"] >= row["theta"]


@pytest.mark.parametrize("args,message", [
    (["--max-distance", "0"], "distance budget"),
    (["--max-distance", "-1%"], "distance budget"),
    (["--max-distance", "nan"], "distance budget"),
    (["--max-distance", "0.1%", "--position", "phong"], "flat positions")])
def test_plan_refuses_a_distance_budget_simplify_would_refuse(shared_meshes, args, message):
    result = CliRunner().invoke(main, ["plan", str(shared_meshes / "spot.obj"),
                                       "--max-error", "4%", "--degrees", "1", *args])
    assert result.exit_code == 1 and message in result.output
    assert len(result.output.strip().splitlines()) == 1


@pytest.mark.parametrize("name,removes", [("spot.obj", True), ("wuson.ply", False)])
def test_report_shows_before_and_after_a_simplify(shared_meshes, tmp_path, name, removes):
    source = shared_meshes / name
    target = tmp_path / "r.html"
    result = CliRunner().invoke(main, ["report", str(source), str(target), "--refine", "0.875",
                                       "--simplify", "0.5%"])
    assert result.exit_code == 0, result.output
    page = target.read_text(encoding="utf-8")
    data = page_data(page)
    after = data["views"]["refined"]
    out = simplify(source, tmp_path / "s.glb", "--theta", "0.875", "--max-distance", "0.5%",
                   "--json")
    report = json.loads(out.output)
    assert sum(v["facesTotal"] for v in after) == report["faces_out"]  # what simplify writes
    row = re.search(r'<td class="removed">([\d,]+) faces, ([\d.]+) % of the area</td>', page)
    removed, share = int(row[1].replace(",", "")), float(row[2])
    changed = sum(int(decoded(v, "isNew", np.uint8).sum()) for v in after)
    assert (removed > 0) == (changed > 0) == (share > 0) == removes
    assert 0 <= share <= 100 and removed <= report["faces_in"]
    assert f'<td class="binds">{report["meshes"][0]["binds"]}</td>' in page
    # the measurement samples at random: its value, not its digits, is comparable
    cells = re.search(r'<td>([^<]+)</td><td>([^<]+)</td><td class="binds">', page)
    assert float(cells[1]) <= report["max_distance"]
    assert cells[2] == f'{report["meshes"][0]["distance_bound"]:.4g}'


@pytest.mark.parametrize("args,message", [(["--simplify", "0.5%"], "needs --refine"),
                                          (["--refine", "0.875", "--simplify", "0"], "distance budget"),
                                          (["--refine", "0.875", "--simplify", "nan"], "distance budget")])
def test_report_simplify_bad_input_is_one_line_and_writes_nothing(shared_meshes, tmp_path, args,
                                                                  message):
    target = tmp_path / "r.html"
    result = CliRunner().invoke(main, ["report", str(shared_meshes / "spot.obj"), str(target),
                                       *args])
    assert result.exit_code == 1 and message in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_a_theta_no_collapse_keeps_is_returned_refined_and_the_line_says_so(tmp_path):
    """Smooth normals on an icosahedron meet Θ = 0.4 (neighbours 63° apart), but every
    collapse joins vertices 116° apart: nothing can go, whatever the budget."""
    shape = trimesh.creation.icosahedron()
    source = tmp_path / "ico.ply"
    normals = shape.vertices / np.linalg.norm(shape.vertices, axis=1, keepdims=True)
    io.save(Scene([Mesh(shape.vertices, shape.faces, normals)]), source)
    target = tmp_path / "out.ply"
    result = simplify(source, target, "--theta", "0.4", "--max-distance", "100%")
    assert result.exit_code == 0, result.output
    assert "ico: theta (no triangle could be removed: the output is IN refined to Θ)" in result.output
    written = io.load(target).meshes[0]
    assert written.face_count == 20 and written.tags["theta"] >= 0.4
    assert check_file(target)["ok"]


def test_lod_options_that_contradict_are_one_line_errors(shared_meshes, tmp_path):
    source = shared_meshes / "spot.obj"
    for args, message in ((["--lod", ","], "at least one distance budget"),
                          (["--lod", "0.1%", "--max-distance", "1%"], "give one of"),
                          (["--max-distance", "1%", "--lod-files"], "--lod-files needs --lod")):
        result = simplify(source, tmp_path / "o.glb", "--theta", "0.875", *args)
        assert result.exit_code == 1 and message in result.output
        assert len(result.output.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_non_manifold_and_degenerate_spots_are_kept_as_they_are(tmp_path):
    """A fin on one edge (three faces on it) and a zero-area face: simplify keeps both
    exactly (documented), removes elsewhere, and its tag and distance hold."""
    shape = trimesh.creation.icosphere(3)
    positions = shape.vertices
    a, b = shape.faces[0][:2]
    c, d = shape.faces[100][:2]
    tip, mid = 1.3 * (positions[a] + positions[b]) / 2, (positions[c] + positions[d]) / 2
    positions = np.vstack([positions, tip, mid])
    count = len(shape.vertices)
    faces = np.vstack([shape.faces, [[a, b, count]], [[c, d, count + 1]]])
    normals = positions / np.linalg.norm(positions, axis=1, keepdims=True)
    source = tmp_path / "spots.ply"
    io.save(Scene([Mesh(positions, faces, normals)]), source)
    target = tmp_path / "out.ply"
    result = simplify(source, target, "--theta", "0.9", "--max-distance", "0.5%", "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    before, after = io.load(source).meshes[0], io.load(target).meshes[0]
    assert after.face_count < before.face_count
    corners = {tuple(p) for p in after.positions[after.faces.ravel()]}
    for keep in (a, b, c, d, count, count + 1):
        assert tuple(before.positions[keep]) in corners
    kept = {tuple(sorted(map(tuple, after.positions[f]))) for f in after.faces}
    for face in faces[-2:]:  # the fin and the zero-area face themselves
        assert tuple(sorted(map(tuple, before.positions[face]))) in kept
    assert hausdorff(before, after) <= report["max_distance"] and check_file(target)["ok"]


@pytest.mark.parametrize("extension", [[], {"ids": "1"}, {"ids": [7, -1, "x", 0]}, "MSFT_lod"])
def test_check_reads_a_malformed_msft_lod_as_no_chain(shared_meshes, tmp_path, extension):
    """Any file may carry the extension: a malformed one is no chain, never a crash."""
    document, blob = gltf_lod.unpack_glb((shared_meshes / "duck.glb").read_bytes())
    node = next(n for n in document["nodes"] if "mesh" in n)
    node["extensions"] = {"MSFT_lod": extension} if extension != "MSFT_lod" else ["MSFT_lod"]
    path = tmp_path / "odd.glb"
    path.write_bytes(gltf.serialized(document, blob, path))
    levels = gltf_lod.level_meshes(document)
    assert set(levels.values()) <= {(0, node["mesh"])}
    result = CliRunner().invoke(main, ["check", str(path)])
    assert "Traceback" not in result.output and "LOD level 1" not in result.output
