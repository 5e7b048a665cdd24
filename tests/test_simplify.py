"""meshprep.simplify: Θ as stored in every pose, the distance budget, topology and attributes
kept, on generated meshes (hypothesis) and on the shared scans and Khronos samples."""

from __future__ import annotations

import importlib
import json
import math
import subprocess
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner
from gltf_reference import Gltf
from hypothesis import example, given, settings
from hypothesis import strategies as st
from meshprep_cli.commands import main
from test_export import error_codes, validate_gltf
from test_refine import is_watertight, unit

import meshprep
from meshprep import export, io, shaders
from meshprep import hausdorff as certified
from meshprep.analysis import face_cos_phi
from meshprep.errors import MeshprepError
from meshprep.export import achieved_theta
from meshprep.hausdorff import point_triangle_distance
from meshprep.lod import lod_path
from meshprep.mesh import Mesh, Scene, position_ids
from meshprep.pipeline import RefineSettings, refine_file
from meshprep.refine import refine
from meshprep.refine.shape import smallest_angles
from meshprep.simplify import (
    MEASURE_ROUNDING,
    _apart,
    _fan_distance,
    _near,
    _Rings,
    distance_budget,
    hausdorff,
    removable,
    simplify,
    simplify_file,
)


def scan_like(base: str, seed: int, charts: int, noise: float) -> Mesh:
    """A fine closed shape (or an open bumpy sheet) with noisy smooth normals, split into
    ``charts`` UV charts (seams), with colours and a generic attribute per vertex."""
    rng = np.random.default_rng(seed)
    if base == "sheet":
        grid = trimesh.creation.box().subdivide().subdivide().subdivide()
        shape = trimesh.Trimesh(grid.vertices, grid.faces[grid.triangles_center[:, 2] > 0.49])
        shape.remove_unreferenced_vertices()
        shape.vertices[:, 2] += 0.02 * np.sin(6 * shape.vertices[:, 0])
    elif base == "torus":
        shape = trimesh.creation.torus(1.0, 0.4, major_sections=40, minor_sections=20)
    else:
        shape = trimesh.creation.icosphere(3)
    shape.vertices += 0.002 * rng.normal(size=shape.vertices.shape)
    chart = (shape.triangles_center[:, 0] > 0).astype(int) if charts == 2 else np.zeros(
        len(shape.faces), dtype=int)
    keys, faces = np.unique(shape.faces * 2 + chart[:, None], return_inverse=True)
    original = keys // 2
    normals = unit(shape.vertex_normals + noise * rng.normal(size=shape.vertices.shape))[original]
    return Mesh(positions=shape.vertices[original], faces=faces.reshape(-1, 3), normals=normals,
                attributes={"uv": rng.random((len(keys), 2)), "color": rng.random((len(keys), 4)),
                            "weight": rng.normal(size=(len(keys), 1))})


def rows(mesh: Mesh) -> set[tuple]:
    """Every vertex's data but its normal (position, attributes) as a hashable row."""
    data = np.concatenate([mesh.positions] + [mesh.attributes[k] for k in sorted(mesh.attributes)],
                          axis=1)
    return {tuple(r) for r in data}


def shared_positions(mesh: Mesh) -> set[tuple]:
    """The positions held by more than one vertex (seams, hard edges)."""
    ids = position_ids(mesh.positions)
    many = np.bincount(ids)[ids] > 1
    return {tuple(p) for p in mesh.positions[many]}


@settings(max_examples=8, deadline=None)
@given(base=st.sampled_from(["icosphere", "torus", "sheet"]), seed=st.integers(0, 2**32 - 1),
       charts=st.sampled_from([1, 2]), noise=st.floats(0.0, 0.05),
       theta=st.sampled_from([0.875, 0.96875, 0.99]), share=st.sampled_from([5e-4, 2e-3, 1e-2]))
# two blended collapses onto one v hid a third's clash with it: two new normals met in a face
@example(base="icosphere", seed=95, charts=1, noise=0.0, theta=0.96875, share=2e-3)
def test_simplified_meshes_keep_theta_distance_topology_and_attributes(base, seed, charts, noise,
                                                                       theta, share):
    mesh = scan_like(base, seed, charts, noise)
    mesh, _ = refine(mesh, theta)
    budget = distance_budget(f"{share * 100}%", [mesh])
    out, report = simplify(mesh, theta, budget)
    assert achieved_theta([out]) >= theta - 4 * 2.0**-53  # as stored: float32, unit, both
    assert report["distance_bound"] <= budget
    assert hausdorff(mesh, out) <= budget
    assert report["faces_out"] == out.face_count <= mesh.face_count
    assert rows(out) <= rows(mesh)  # kept vertices keep every attribute exactly
    kept = {tuple(r) for r in np.c_[mesh.positions, mesh.normals]}
    changed = [tuple(r) not in kept for r in np.c_[out.positions, out.normals]]
    assert sum(changed) <= report["normals_blended"]  # only blended normals differ
    assert np.allclose(np.linalg.norm(out.normals, axis=1), 1.0)
    assert shared_positions(mesh) <= {tuple(p) for p in out.positions}  # seams kept
    assert is_watertight(out) == is_watertight(mesh)
    assert trimesh.Trimesh(out.positions, out.faces, process=False).euler_number == \
        trimesh.Trimesh(mesh.positions, mesh.faces, process=False).euler_number


def test_a_fine_sphere_loses_most_faces_and_each_collapse_is_proven():
    sphere = trimesh.creation.icosphere(5)
    mesh = Mesh(sphere.vertices, sphere.faces, sphere.vertex_normals)
    out, report = simplify(mesh, 0.96875, 0.01)
    assert out.face_count < mesh.face_count / 3
    assert report["binds"] in ("theta", "distance")
    assert hausdorff(mesh, out) <= report["distance_bound"] <= 0.01


def test_no_sliver_is_made():
    """A collapse may not make a face thinner than 1° (nor than the face it replaces): on a
    slightly noisy fine sphere, whose own faces are far from that, none of the output is."""
    sphere = trimesh.creation.icosphere(5)
    rng = np.random.default_rng(0)
    shape = trimesh.Trimesh(sphere.vertices * (1 + 0.003 * rng.normal(size=(len(sphere.vertices), 1))),
                            sphere.faces)
    mesh = Mesh(shape.vertices, shape.faces, shape.vertex_normals)
    assert smallest_angles(mesh.positions, mesh.faces).min() > 20
    out, report = simplify(mesh, 0.96875, 0.01)
    assert out.face_count < mesh.face_count / 2
    assert smallest_angles(out.positions, out.faces).min() >= 1.0


def triangle_samples(triangles: np.ndarray, steps: int = 24) -> np.ndarray:
    """(T, S, 3): points on a barycentric grid of each triangle (T, 3, 3), corners and edges
    included."""
    i, j = np.triu_indices(steps + 1)
    weights = np.stack([(steps - j) / steps, (j - i) / steps, i / steps], axis=1)
    return np.einsum("sk,tkd->tsd", weights, triangles)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), valence=st.integers(4, 9), bump=st.floats(0.0, 0.5),
       wobble=st.floats(0.0, 0.5), to=st.integers(0, 8))
@example(seed=189, valence=7, bump=0.0, wobble=0.25, to=5)  # two ring points 0.1° apart
def test_the_fan_distance_bound_is_never_beaten_by_sampled_points(seed, valence, bump, wobble, to):
    """Each (new face, old face under it) gap bounds their distance both ways: every point
    of new face k is within gap[k, j] of one of the old faces j under it, and every point
    of an old face j within gap[k, j] of one of the new faces k over it (what a face's
    bound, the largest e_j + gap[k, j], rests on)."""
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, valence))
    if np.diff(np.concatenate([angles, [angles[0] + 2 * np.pi]])).max() > np.pi * 0.9:
        angles = np.linspace(0, 2 * np.pi, valence, endpoint=False)
    ring = np.c_[np.cos(angles), np.sin(angles), bump * rng.normal(size=valence)]
    u = np.r_[wobble * rng.uniform(-0.5, 0.5, 2), bump * rng.normal()]
    v = to % valence
    old = np.array([[u, ring[i], ring[(i + 1) % valence]] for i in range(valence)])
    stay = np.array([v not in (i, (i + 1) % valence) for i in range(valence)])
    with np.errstate(divide="ignore", invalid="ignore"):
        corners = np.array([[valence, i, (i + 1) % valence] for i in range(valence)])
        gap, overlap = _fan_distance(np.concatenate([ring, [u]]), corners[None],
                                     np.ones((1, valence), bool), stay[None], np.array([v]))
    gap, overlap = gap[0], overlap[0]
    if not np.isfinite(gap[stay]).all():
        return  # not proven: the collapse is rejected
    new = old.copy()
    new[:, 0] = ring[v]
    old_points, new_points = triangle_samples(old), triangle_samples(new)
    slack = 1e-12
    # (the exact distance, also to slivers: two ring points can be nearly one, and the
    # distance to a sliver's edges alone, an upper bound, would fail the check falsely)
    with mock.patch.object(certified, "SLIVER", 0.0):
        for k in np.flatnonzero(stay):
            under = np.flatnonzero(overlap[k])
            assert len(under)
            excess = point_triangle_distance(new_points[k][:, None], old[under][None]) - gap[k, under]
            assert excess.min(axis=1).max() <= slack
        for j in range(valence):
            over = np.flatnonzero(overlap[:, j])
            assert len(over)  # the new faces cover the old ones
            excess = point_triangle_distance(old_points[j][:, None], new[over][None]) - gap[over, j]
            assert excess.min(axis=1).max() <= slack
    assert not overlap[~stay].any()


def test_removable_leaves_borders_seams_and_non_manifold_vertices():
    # two closed tetrahedra sharing a vertex (a bow tie: non-manifold there)
    tetra = trimesh.creation.icosphere(1)
    other = tetra.vertices + [2.0 * tetra.vertices[:, 0].max(), 0, 0]
    join = np.argmax(tetra.vertices[:, 0])
    touching = np.argmin(other[:, 0])
    other += tetra.vertices[join] - other[touching]
    positions = np.concatenate([tetra.vertices, other])
    faces = np.concatenate([tetra.faces, tetra.faces + len(tetra.vertices)])
    faces[faces == touching + len(tetra.vertices)] = join
    mesh = Mesh(positions, faces, unit(positions))
    ok = removable(mesh)
    assert not ok[join]
    assert ok[: len(tetra.vertices)][np.arange(len(tetra.vertices)) != join].all()
    sheet = scan_like("sheet", 1, 2, 0.0)
    ok = removable(sheet)
    outline = trimesh.Trimesh(sheet.positions, sheet.faces, process=False).outline()
    border = np.unique(np.concatenate([e.points for e in outline.entities]))
    assert not ok[border].any()
    ids = position_ids(sheet.positions)
    assert not ok[np.bincount(ids)[ids] > 1].any()  # seam copies stay


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "0%", "-0.1%"])
def test_bad_budgets_are_refused(bad):
    with pytest.raises(MeshprepError, match="distance budget"):
        distance_budget(bad, [])


def test_a_theta_no_collapse_reaches_is_returned_refined(tmp_path):
    sphere = trimesh.creation.icosphere(2)
    source = tmp_path / "sphere.ply"
    io.save(Scene([Mesh(sphere.vertices, sphere.faces, sphere.vertex_normals)]), source)
    target = tmp_path / "out.ply"
    report = simplify_file(source, target, RefineSettings(theta=0.9995), "0.001%")
    assert io.load(target).meshes[0].tags["theta"] >= 0.9995
    assert report["refined"] > report["faces_in"]  # refined to reach Θ
    assert report["faces_out"] <= report["refined"]
    assert report["meshes"][0]["binds"] in ("theta", "distance")


def test_a_mesh_split_at_every_vertex_keeps_its_faces(shared_meshes, tmp_path):
    # wuson.ply is flat-shaded: every face has its own three vertices (hard edges everywhere)
    report = simplify_file(shared_meshes / "wuson.ply", tmp_path / "w.ply",
                           RefineSettings(theta=0.96875), "0.5%")
    assert report["meshes"][0]["removable"] == 0
    assert report["faces_out"] == report["faces_in"]
    assert report["meshes"][0]["binds"] == "topology"


@pytest.mark.parametrize("name,theta", [("spot.obj", 0.96875), ("spot.ply", 0.875)])
def test_shared_scans_simplify_within_budget(shared_meshes, tmp_path, name, theta):
    source = shared_meshes / name
    target = tmp_path / f"out{source.suffix}"
    report = simplify_file(source, target, RefineSettings(theta=theta), "0.1%")
    before, after = io.load(source).meshes[0], io.load(target).meshes[0]
    assert after.tags["theta"] >= theta and achieved_theta([after]) >= theta - 4 * 2.0**-53
    assert report["faces_out"] == after.face_count < report["refined"]
    assert hausdorff(before, after) <= report["max_distance"]
    # what the line prints: the measurement within the proven bound, up to its own rounding
    assert 0 < report["hausdorff_rounding"] < report["max_distance"] * 1e-3
    assert report["hausdorff"] <= report["distance_bound"] + report["hausdorff_rounding"]
    assert is_watertight(after) == is_watertight(before)
    assert shared_positions(before) <= {tuple(p) for p in after.positions}


@pytest.mark.parametrize("sample", ["RiggedSimple", "AnimatedMorphSphere"])
def test_skins_and_morph_targets_are_kept_in_every_pose(shared_meshes, tmp_path, sample):
    source = next((shared_meshes / "gltf-samples" / sample).glob("*/*.glb"))
    settings = RefineSettings(theta=0.875)
    refine_file(source, tmp_path / "refined.glb", settings)
    report = simplify_file(source, tmp_path / "out.glb", settings, "0.5%")
    assert report["poses"]["count"] >= 1
    assert not error_codes(validate_gltf(tmp_path / "out.glb")[0])  # the Khronos validator
    refined, simplified = io.load(tmp_path / "refined.glb"), io.load(tmp_path / "out.glb")
    # RiggedSimple's cylinder coarsens; AnimatedMorphSphere is faceted (every vertex split
    # by normal, none removable) and comes back as refined
    removable_left = sum(m["removable"] for m in report["meshes"])
    assert (report["faces_out"] < report["refined"]) == (removable_left > 0)
    assert removable_left > 0 or sample == "AnimatedMorphSphere"
    for before, after in zip(refined.meshes, simplified.meshes):
        assert after.tags["theta"] >= 0.875 and after.tags["poses"] == before.tags["poses"]
        assert set(after.attributes) == set(before.attributes)
        keys = sorted(k for k in before.attributes if k.startswith(("JOINTS", "WEIGHTS", "target")))
        assert keys
        old, new = ({tuple(r) for r in np.concatenate([m.positions] + [m.attributes[k] for k in keys],
                                                      axis=1)} for m in (before, after))
        assert new <= old  # every kept vertex keeps its weights and targets as stored


def test_cli_reports_and_refuses_bad_input(shared_meshes, tmp_path):
    runner = CliRunner()
    target = tmp_path / "s.ply"
    args = ["simplify", str(shared_meshes / "spot.ply"), str(target), "--theta", "31/32"]
    result = runner.invoke(main, [*args, "--max-distance", "0.5%", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["faces_out"] < report["refined"] and report["hausdorff"] <= report["max_distance"]
    result = runner.invoke(main, [*args, "--max-distance", "0.5%"])
    assert result.exit_code == 1 and "exists" in result.output
    for bad in ("0", "-1", "nan", "abc%"):
        other = tmp_path / f"bad{bad}.ply"
        result = runner.invoke(main, [*args[:2], str(other), "--theta", "31/32",
                                      "--max-distance", bad])
        assert result.exit_code == 1
        assert result.output.count("\n") == 1 and "distance budget" in result.output
        assert not other.exists()


def test_a_lod_chain_writes_one_tagged_level_per_budget_or_nothing(shared_meshes, tmp_path):
    runner = CliRunner()
    target = tmp_path / "spot.ply"
    args = ["simplify", str(shared_meshes / "spot.ply"), str(target), "--theta", "0.875"]
    result = runner.invoke(main, [*args, "--lod", "0.1%,1%", "--json"])
    assert result.exit_code == 0, result.output
    levels = json.loads(result.output)["levels"]
    written = [io.load(lod_path(target, i)).meshes[0] for i in range(2)]
    assert [m.face_count for m in written] == [r["faces_out"] for r in levels]
    assert written[1].face_count < written[0].face_count
    for mesh, report in zip(written, levels):
        assert mesh.tags["theta"] >= 0.875 and report["hausdorff"] <= report["max_distance"]
    other = tmp_path / "other.ply"
    result = runner.invoke(main, ["simplify", str(shared_meshes / "spot.ply"), str(other),
                                  "--theta", "0.875", "--lod", "1%,-1"])
    assert result.exit_code == 1 and "distance budget" in result.output
    assert not list(tmp_path.glob("other*"))  # the first level is not written either


def test_cli_simplify_honours_normals_and_shader(shared_meshes, tmp_path):
    """--normals and --shader (in simplify's --help) reach the output, as for refine."""
    target = tmp_path / "spot.glb"
    result = CliRunner().invoke(main, [
        "simplify", str(shared_meshes / "spot.obj"), str(target), "--theta", "31/32",
        "--max-distance", "0.1%", "--normals", "smooth", "--shader", "glsl"])
    assert result.exit_code == 0, result.output
    tags = io.load(target).meshes[0].tags
    assert tags["normals_source"] == "computed (smooth)"
    snippet = target.with_name("spot.glb.glsl").read_text()
    assert snippet == shaders.snippet(export.recommended(tags), "glsl")


@pytest.mark.parametrize("option", [["--compress", "meshopt"], ["--normal-bits", "8"]])
def test_cli_simplify_refuses_encodings_it_does_not_write(shared_meshes, tmp_path, option):
    """simplify measures float normals: an encoding it would not write is refused, not ignored."""
    out = tmp_path / "s.glb"
    result = CliRunner().invoke(main, ["simplify", str(shared_meshes / "spot.ply"), str(out),
                                       "--theta", "31/32", "--max-distance", "0.1%", *option])
    assert result.exit_code == 1
    assert "not supported by simplify" in result.stderr and len(result.stderr.splitlines()) == 1
    assert not out.exists()


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), share=st.floats(0.05, 1.0))
def test_collapses_applied_together_leave_each_other_as_checked(seed, share):
    # 1-ring independent u, each with a neighbour v: no applied u may be at or next to
    # another applied collapse's v (else it would change the fan, link or target checked)
    sphere = trimesh.creation.icosphere(3)
    faces = np.asarray(sphere.faces, dtype=np.int64)
    count = len(sphere.vertices)
    rng = np.random.default_rng(seed)
    neighbours = [set(n) for n in sphere.vertex_neighbors]
    us = []
    for w in rng.permutation(count)[: max(1, int(share * count))]:
        if all(w not in neighbours[x] and w != x for x in us):
            us.append(int(w))
    u = np.array(us)
    v = np.array([rng.choice(sorted(neighbours[w])) for w in us])
    kept = _apart(_Rings(faces, count), u, v)
    assert kept[0]  # the cheapest always goes
    for i in np.flatnonzero(kept):
        for j in np.flatnonzero(kept):
            if i != j:
                assert u[j] != v[i] and u[j] not in neighbours[v[i]]


def test_a_pass_reads_only_faces_near_its_candidates():
    sphere = trimesh.creation.icosphere(3)
    faces = np.asarray(sphere.faces, dtype=np.int64)
    candidates = np.zeros(len(sphere.vertices), dtype=bool)
    candidates[[0, 100]] = True
    near = _near(faces, np.arange(len(candidates)), candidates)
    ring = {0, 100} | set(sphere.vertex_neighbors[0]) | set(sphere.vertex_neighbors[100])
    assert np.array_equal(near, np.isin(faces, list(ring)).any(axis=1))


def test_recertifying_goes_on_within_the_budget_and_theta():
    mesh, _ = refine(scan_like("icosphere", 3, 1, 0.02), 0.875)
    budget = distance_budget("1%", [mesh])
    once, first = simplify(mesh, 0.875, budget)
    again, second = simplify(mesh, 0.875, budget, recertify=1)
    assert second["recertified"] == 1 and first["recertified"] == 0
    assert again.face_count < once.face_count  # the re-based bounds let more collapses through
    assert achieved_theta([again]) >= 0.875 - 4 * 2.0**-53
    assert hausdorff(mesh, again) <= second["distance_bound"] + MEASURE_ROUNDING * 4
    assert second["distance_bound"] <= budget
    assert is_watertight(again) == is_watertight(mesh)


def test_the_report_gives_the_sha256_of_every_file_written(shared_meshes, tmp_path):
    import hashlib

    from meshprep.simplify import simplify_file

    out = tmp_path / "spot.glb"
    report = simplify_file(shared_meshes / "spot.obj", out, RefineSettings(theta=0.875, shader="glsl"),
                           "0.5%")
    written = {out, out.with_name("spot.glb.glsl")}
    assert {Path(p) for p in report["outputs"]} == written
    for path in written:
        assert report["outputs"][str(path)] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_simplified_face_below_theta_is_an_error_and_nothing_is_written(tmp_path, monkeypatch):
    """The tag's own measurement is the last guard before writing: were a collapse ever to
    let a face below Θ, the file is refused (one line, calling it meshprep's bug, not the
    input's), not tagged with the lower Θ."""
    simplifier = importlib.import_module("meshprep.simplify")  # (meshprep.simplify: the API function)

    sphere = trimesh.creation.icosphere(3)
    source = tmp_path / "sphere.ply"
    io.save(Scene([Mesh(sphere.vertices, sphere.faces, sphere.vertex_normals)]), source)
    honest = simplifier.simplify

    def tilted(mesh, *args, **kwargs):
        out, report = honest(mesh, *args, **kwargs)
        normals = out.normals.copy()
        normals[out.faces[0, 0]] = unit(normals[out.faces[0, 0]] + [0.5, 0.0, 0.0])
        return Mesh(out.positions, out.faces, normals, out.attributes), report

    monkeypatch.setattr(simplifier, "simplify", tilted)
    target = tmp_path / "out.ply"
    with pytest.raises(MeshprepError, match="below the requested .*a bug in meshprep") as raised:
        simplify_file(source, target, RefineSettings(theta=0.96875), "0.5%")
    assert "refine it first" not in str(raised.value)  # the input met Θ: not the user's fault
    assert not target.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sphere.ply"]


def test_hausdorff_measures_surfaces_pymeshlab_cannot():
    """pymeshlab measures in float32 and crashed the process on a surface of no area there:
    such surfaces (a point, a segment, a mesh scaled to 1e-150) are measured all the same,
    and the measurement scales with the meshes."""
    sphere = trimesh.creation.icosphere(2)
    mesh = Mesh(sphere.vertices, sphere.faces, sphere.vertex_normals)
    farther = Mesh(sphere.vertices * 1.25, sphere.faces, sphere.vertex_normals)
    distance = hausdorff(mesh, farther)
    assert 0.24 < distance <= 0.25 + 1e-6
    for scale in (1e-150, 1e150):  # float32 underflows and overflows there
        small = [Mesh(m.positions * scale, m.faces, m.normals) for m in (mesh, farther)]
        assert hausdorff(*small) == pytest.approx(distance * scale, rel=1e-6)
    point = Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), unit(np.ones((3, 3))))
    assert hausdorff(point, point) == 0.0
    assert hausdorff(point, mesh) == pytest.approx(1.0)  # the centre to the sphere, and back
    segment = Mesh(np.array([[0.0, 0, 0], [2, 0, 0], [1, 0, 0]]), np.array([[0, 1, 2]]),
                   unit(np.ones((3, 3))))
    assert hausdorff(segment, Mesh(segment.positions + [0, 0.5, 0], segment.faces,
                                   segment.normals)) == pytest.approx(0.5)


def test_a_gltf_whose_positions_read_as_zeros_simplifies_without_a_crash(shared_meshes, tmp_path):
    """The fuzz's find: an accessor without a bufferView reads as zeros, so every vertex of
    SimpleMorph sits at the origin; simplify measured it with pymeshlab and the process died
    (SIGSEGV). Now it is written, its surface unchanged, or refused in one line."""
    import shutil
    import subprocess
    import sys

    folder = shutil.copytree(shared_meshes / "gltf-samples" / "SimpleMorph" / "glTF", tmp_path / "in")
    document = json.loads((folder / "SimpleMorph.gltf").read_text())
    position = document["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    del document["accessors"][position]["bufferView"]
    (folder / "SimpleMorph.gltf").write_text(json.dumps(document))
    target = tmp_path / "out.glb"
    done = subprocess.run([sys.executable, "-m", "meshprep_cli", "simplify",
                           str(folder / "SimpleMorph.gltf"), str(target), "--theta", "0.9",
                           "--max-distance", "0.5%"], capture_output=True, text=True)
    assert done.returncode in (0, 1), done.stderr[-500:]
    if done.returncode:
        assert len(done.stderr.strip().splitlines()) == 1 and not target.exists()
    else:
        out = io.load(target).meshes[0]
        assert np.all(out.positions == 0) and out.face_count == 1


COMPRESSED = Path(__file__).parent / "data" / "compressed"


def _decoded_meshes(path: Path, work: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per glTF mesh of ``path``: corner positions and corner normals, decoded by
    glTF-Transform (``gltf-transform copy`` writes the data plain) and read by the tests'
    own reader."""
    from test_corpus import gltf_meshes
    from test_shipping import tool

    plain = work / f"{path.stem}.plain.glb"
    subprocess.run([tool("gltf-transform"), "copy", str(path), str(plain)], check=True,
                   capture_output=True, timeout=300)
    return [(mesh["positions"][mesh["faces"]], np.concatenate(mesh["corner_normals"]))
            for mesh in gltf_meshes(Gltf(plain))]


@pytest.mark.parametrize("name", ["spot_draco.glb", "spot_meshopt.glb", "spot_gltfpack_khr.glb",
                                  "rigged_gltfpack_cc.glb"])
def test_a_compressed_inputs_lod_chain_in_one_file_keeps_its_compression(tmp_path, name):
    """A Draco or meshopt input's MSFT_lod chain in one glTF keeps the input's compression:
    each level's compressed bytes are copied from the level written alone, so a reader
    decodes the very data each tag was measured on. (The merge used to fail, with an
    internal IndexError or a Draco error naming the output, then was refused in one line.)
    Checked with the readers' tools: the Khronos validator, and glTF-Transform's decoders
    giving each level mesh of the chain the data of that level's own file."""
    source = COMPRESSED / name
    merged, files = tmp_path / "chain.glb", tmp_path / "files" / "chain.glb"
    files.parent.mkdir()
    for target, extra in ((merged, []), (files, ["--lod-files"])):
        result = CliRunner().invoke(main, ["simplify", str(source), str(target), "--theta",
                                           "0.9", "--lod", "0.1%,1%", *extra])
        assert result.exit_code == 0, result.stderr

    def used(path: Path) -> set[str]:
        data = path.read_bytes()
        return set(json.loads(data[20:20 + int.from_bytes(data[12:16], "little")])["extensionsUsed"])

    for path in (merged, lod_path(files, 0), lod_path(files, 1)):
        for family in ({"EXT_meshopt_compression", "KHR_meshopt_compression"},
                       {"KHR_draco_mesh_compression"}):  # (meshopt is written as EXT_)
            assert bool(used(source) & family) == bool(used(path) & family), (path, family)
    assert "MSFT_lod" in used(merged)
    assert not error_codes(validate_gltf(merged)[0]) - error_codes(validate_gltf(source)[0])
    chain = _decoded_meshes(merged, tmp_path)
    alone = [meshes for level in (0, 1) for meshes in _decoded_meshes(lod_path(files, level), tmp_path)]
    assert len(chain) == len(alone) == 2
    for (positions, normals), (level_positions, level_normals) in zip(chain, alone):
        assert np.array_equal(positions, level_positions) and np.array_equal(normals, level_normals)
    assert not np.array_equal(chain[0][0].shape, chain[1][0].shape)  # two levels, not one twice
    checked = CliRunner().invoke(main, ["check", str(merged), "--json"])
    assert checked.exit_code == 0, checked.stderr
    entries = json.loads(checked.stdout)["files"][0]["meshes"]
    assert [entry["status"] for entry in entries] == ["true", "true"]


def test_simplify_refuses_to_ignore_compress_none_on_a_compressed_input(tmp_path, shared_meshes):
    """simplify writes the input's own compression: --compress none on a compressed input was
    silently ignored; it is refused. On an uncompressed input it is what happens anyway."""
    out = tmp_path / "s.glb"
    result = CliRunner().invoke(main, ["simplify", str(COMPRESSED / "spot_draco.glb"), str(out),
                                       "--theta", "0.9", "--max-distance", "0.5%",
                                       "--compress", "none"])
    assert result.exit_code == 1 and "not supported by simplify" in result.stderr
    assert not out.exists()
    result = CliRunner().invoke(main, ["simplify", str(shared_meshes / "duck.glb"), str(out),
                                       "--theta", "0.9", "--max-distance", "0.5%",
                                       "--compress", "none"])
    assert result.exit_code == 0, result.stderr


EXAMPLE_SPOT = Path(__file__).resolve().parents[1] / "examples" / "spot.obj"


def test_simplify_is_what_the_simplify_command_writes(tmp_path):
    """``meshprep.simplify`` in memory, saved, gives the bytes ``meshprep simplify`` writes,
    and the report the command prints, less its file keys and times."""
    import json

    by_cli = tmp_path / "cli.glb"
    result = CliRunner().invoke(main, ["simplify", str(EXAMPLE_SPOT), str(by_cli), "--theta", "0.875",
                                       "--max-distance", "0.5%", "--shader", "glsl", "--json"])
    assert result.exit_code == 0, result.output
    simplified, report = meshprep.simplify(meshprep.load(EXAMPLE_SPOT), "0.5%", theta=0.875)
    by_api = tmp_path / "api.glb"
    meshprep.save(simplified, by_api)
    assert by_api.read_bytes() == by_cli.read_bytes()
    assert meshprep.snippet(simplified.meshes[0].tags, "glsl") == Path(f"{by_cli}.glsl").read_text()
    printed = json.loads(result.output)
    for key in ("faces_in", "refined", "faces_out", "theta_achieved", "distance_bound"):
        assert report[key] == printed[key], key
    assert report["faces_out"] < report["faces_in"] < report["refined"]
    assert report["hausdorff"] <= report["max_distance"] and meshprep.check(simplified)["ok"]
    assert not {"file", "output", "outputs", "seconds"} & set(report)


def test_simplify_takes_a_trimesh_and_refuses_bad_budgets_in_one_line():
    """A trimesh comes back a trimesh, simplified, its tag true for its normals; a budget of
    0, a negative one or a bad share is the command line's one-line error."""
    sphere = trimesh.creation.icosphere(subdivisions=4)
    simplified, report = meshprep.simplify(sphere, 0.05, theta=0.96875, target_format="ply")
    assert isinstance(simplified, trimesh.Trimesh)
    assert report["faces_out"] == len(simplified.faces) < len(sphere.faces)
    tag = simplified.metadata["meshprep"]
    assert tag["theta"] >= 0.96875
    low = face_cos_phi(np.asarray(simplified.vertex_normals, dtype=np.float64), simplified.faces)[0]
    assert low.min() >= tag["theta"]
    for budget in (0, -1.0, "x%"):
        with pytest.raises(MeshprepError) as error:
            meshprep.simplify(sphere, budget, theta=0.96875)
        assert "\n" not in str(error.value)
    with pytest.raises(MeshprepError, match="flat positions"):
        meshprep.simplify(sphere, 0.05, theta=0.96875, position="pn")
