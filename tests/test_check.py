"""meshprep check: every tag re-measured as a reader of the file sees it; no stale tag written."""

from __future__ import annotations

import importlib
import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main

from meshprep import approx, export, io, pipeline, poses
from meshprep.analysis import face_cos_phi
from meshprep.normals import as_float32, unit_length
from meshprep.pipeline import RefineSettings, refine_file

# the module (meshprep.check is the API's function of that name)
check = importlib.import_module("meshprep.check")

SPHERE = Path("gltf-samples/AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb")


def run(*args):
    return CliRunner().invoke(main, list(map(str, args)))


@pytest.fixture(scope="module")
def spot_tagged(shared_meshes, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("spot") / "spot875.glb"
    refine_file(shared_meshes / "spot.obj", out, RefineSettings(theta=0.875))
    return out


def with_tag(source: Path, tag: dict, out: Path) -> Path:
    """``source`` (GLB) with ``tag`` put at every mesh's extras.meshprep, bytes otherwise kept."""
    document = pygltflib.GLTF2().load(str(source))
    for mesh in document.meshes:
        mesh.extras = {**(mesh.extras or {}), "meshprep": tag}
    document.save_binary(str(out))
    return out


# --- the command ------------------------------------------------------------------------


def test_a_fresh_output_checks_true_and_a_copied_tag_is_caught(shared_meshes, spot_tagged, tmp_path):
    tag = io.load(spot_tagged).meshes[0].tags
    assert run("check", spot_tagged).exit_code == 0
    # the case: a 0.875 tag on data that no longer meets it
    false = tmp_path / "false.obj"
    false.write_bytes((shared_meshes / "spot.obj").read_bytes())
    io.sidecar_path(false).write_text(json.dumps(tag))
    result = run("check", false)
    assert result.exit_code == 1
    (line,) = [x for x in result.output.splitlines() if "tag Θ" in x]
    mesh = io.load(shared_meshes / "spot.obj").meshes[0]
    cos = face_cos_phi(mesh.normals, mesh.faces)[0]
    prefix = f"{false}: mesh 'false': tag Θ = "
    assert line.startswith(prefix) and line.endswith(" triangles below)")
    claimed, rest = line[len(prefix):-len(" triangles below)")].split(", measured ")
    measured, below = rest.split(" (")
    assert abs(float(claimed) - tag["theta"]) < 5e-7 * tag["theta"]
    assert float(measured) <= cos.min() + 5e-8  # printed to 7 digits
    assert int(below.replace(",", "")) >= np.count_nonzero(cos < tag["theta"]) > 0
    warning = run("inspect", false).output.splitlines()[1]
    assert "warning:" in warning and f"tag Θ = {claimed}, measured" in warning
    assert "warning: mesh" not in run("inspect", spot_tagged).output


def test_folders_globs_json_and_untagged_meshes(shared_meshes, spot_tagged, tmp_path):
    folder = tmp_path / "assets"
    folder.mkdir()
    (folder / "a.glb").write_bytes(spot_tagged.read_bytes())
    (folder / "raw.obj").write_bytes((shared_meshes / "spot.obj").read_bytes())
    result = run("check", folder, "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["summary"] == {"files": 2, "ok": 2, "false_tags": 0, "true_tags": 1,
                                 "untagged": 1}
    statuses = {Path(f["file"]).name: [m["status"] for m in f["meshes"]] for f in report["files"]}
    assert statuses == {"a.glb": ["true"], "raw.obj": ["untagged"]}
    assert run("check", folder, "--require-tag").exit_code == 1
    assert run("check", str(folder / "*.glb"), "--require-tag").exit_code == 0
    missing = run("check", tmp_path / "nothing.glb")
    assert missing.exit_code == 1 and missing.output.startswith("meshprep: error: ")


def test_an_unreadable_file_fails_the_check_but_the_others_are_checked(spot_tagged, tmp_path):
    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"glTF" + b"\0" * 20)
    result = run("check", broken, spot_tagged)
    assert result.exit_code == 1
    assert "meshprep: error: " in result.output and "1 tag(s) true" in result.output


def test_coefficients_bounds_and_d_min_are_checked_against_the_fit(spot_tagged, tmp_path):
    tag = io.load(spot_tagged).meshes[0].tags
    fit = approx.fit(tag["theta"], tag["approximations"][0]["degree"], "minimax", "triangle")
    assert tag["approximations"][0]["coefficients"] == list(fit.coefficients_f32)
    edits = {
        "coefficients": lambda t: t["approximations"][0]["coefficients"].__setitem__(
            0, t["approximations"][0]["coefficients"][0] * 1.01),
        "bound": lambda t: t["approximations"][0].__setitem__(
            "max_rel_error_f32", fit.max_rel_error_f32 / 2),
        "d_min": lambda t: t.__setitem__("d_min", min(1.0, t["d_min"] * 1.01)),
    }
    for name, edit in edits.items():
        changed = json.loads(json.dumps(tag))
        edit(changed)
        result = run("check", with_tag(spot_tagged, changed, tmp_path / f"{name}.glb"))
        assert result.exit_code == 1, name
        assert "d_min" in result.output if name == "d_min" else "tag bound" in result.output
    # a looser bound for the true coefficients is still true
    loose = json.loads(json.dumps(tag))
    loose["approximations"][0]["max_rel_error_f32"] = fit.max_rel_error_f32 * 2
    assert run("check", with_tag(spot_tagged, loose, tmp_path / "loose.glb")).exit_code == 0


def test_every_pose_the_tag_names_is_measured(shared_meshes, tmp_path):
    out = tmp_path / "sphere.glb"
    refine_file(shared_meshes / SPHERE, out, RefineSettings(theta=0.875))
    scene = io.load(out)
    (entry,) = check.check_scene(scene)
    assert entry["status"] == "true" and entry["poses"]["count"] > 1
    # morph normals that break Θ in the animation but not in mesh space
    mesh = scene.meshes[0]
    rng = np.random.default_rng(0)
    for key in [k for k in mesh.attributes if k.endswith(":NORMAL")]:
        mesh.attributes[key] = 0.3 * rng.normal(size=mesh.attributes[key].shape)
    found = poses.scene_poses(scene, "keyframes")[0]
    worst = poses.worst_pose(mesh, found)["cos_phi"]
    assert worst < mesh.tags["theta"]
    (entry,) = check.check_scene(scene, as_written=True)
    assert entry["status"] == "false" and entry["measured"] <= worst
    unposed = check.check_tag({k: v for k, v in mesh.tags.items() if k != "poses"}, [mesh])
    assert unposed["status"] == "true"  # mesh space alone still meets it


# --- reader models ----------------------------------------------------------------------


def float32_reader(stored: np.ndarray) -> np.ndarray:
    """int8 -> float32 (the spec's c / 127) -> normalize in float32: a vertex shader."""
    values = np.maximum(stored.astype(np.float32) / np.float32(127), np.float32(-1))
    length = np.sqrt(np.sum(values * values, axis=1, dtype=np.float32))
    return (values / length[:, None]).astype(np.float64)


def old_tag_theta(decoded: np.ndarray, faces: np.ndarray) -> float:
    """The tag's Θ before reader models: float64 and float32 scaled to unit in float64."""
    return min(float(face_cos_phi(unit_length(n), faces)[0].min())
               for n in (decoded, as_float32(decoded))) - 4 * 2.0**-53


def int8_pair_the_old_tag_overstates(rng) -> np.ndarray:
    """int8 normals a, b, a of one triangle near cos φ = 0.875 whose old Θ is above what a
    float32 reader measures (the issue's gltfpack case: 0.8750050662 vs 0.8750050039)."""
    faces = np.array([[0, 1, 2]])
    while True:
        a, b = rng.integers(-127, 128, (2, 3))
        stored = np.array([a, b, a], dtype=np.int8)
        decoded = np.maximum(stored / 127.0, -1.0)
        reader = float(face_cos_phi(float32_reader(stored), faces)[0][0])
        if 0.87 < reader < 0.88 and old_tag_theta(decoded, faces) > reader:
            return stored


def test_the_tag_is_true_for_a_float32_reader_of_int8_normals(tmp_path):
    from test_gltf import build_glb

    stored = int8_pair_the_old_tag_overstates(np.random.default_rng(7))
    faces = np.array([[0, 1, 2]])
    decoded = np.maximum(stored / 127.0, -1.0)
    reader = float(face_cos_phi(float32_reader(stored), faces)[0][0])
    low, margin, _ = export.reader_cos_phi(decoded, faces, snorm=True)
    assert low - margin <= reader < old_tag_theta(decoded, faces)
    source = tmp_path / "int8.glb"
    build_glb(source, {"POSITION": (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), False),
                       "NORMAL": (stored, True)}, extensions=["KHR_mesh_quantization"])
    fit = approx.fit(0.5, 1)
    tag = {"version": 1, "theta_requested": 0.5, "domain": "triangle", "d_min": fit.d_min,
           "max_error": 0.04, "recommended_degree": 1, "generator": {"name": "x", "version": "0"},
           "approximations": [{"degree": 1, "method": "minimax",
                               "coefficients": list(fit.coefficients_f32),
                               "max_rel_error": fit.max_rel_error,
                               "max_rel_error_f32": fit.max_rel_error_f32}]}
    for theta, code in ((old_tag_theta(decoded, faces), 1), (low - margin, 0)):
        f = approx.fit(theta, 1)
        tag.update(theta=theta, d_min=f.d_min)
        tag["approximations"][0].update(coefficients=list(f.coefficients_f32),
                                        max_rel_error=f.max_rel_error,
                                        max_rel_error_f32=f.max_rel_error_f32)
        result = run("check", with_tag(source, tag, tmp_path / f"tagged{code}.glb"))
        assert result.exit_code == code, result.output


def brute_force(values: np.ndarray, faces: np.ndarray, snorm: bool,
                theta: float) -> tuple[float, np.ndarray]:
    """Every reader model on every face."""
    per_face = np.min([face_cos_phi(n, faces)[0] for _, n in export.reader_normals(values, snorm)],
                      axis=0)
    return float(per_face.min()), per_face < theta


@pytest.mark.parametrize("seed", range(6))
def test_the_face_filter_finds_what_every_model_on_every_face_finds(seed):
    rng = np.random.default_rng(seed)
    count = 3000
    base = unit_length(rng.normal(size=(1, 3)))
    spread = 10.0 ** rng.uniform(-7, -1)  # from float32-close normals to far apart ones
    values = unit_length(base + spread * rng.normal(size=(count, 3)))
    snorm = bool(seed % 2)
    if snorm:
        values = np.maximum(np.rint(values * 127) / 127.0, -1.0)
    faces = rng.integers(0, count, (4000, 3))
    theta = float(np.quantile(face_cos_phi(unit_length(values), faces)[0], 0.01))
    low, _, below = export.reader_cos_phi(values, faces, snorm, theta)
    expected_low, expected_below = brute_force(values, faces, snorm, theta)
    assert low == expected_low and np.array_equal(below, expected_below)


def test_fma32_rounds_once():
    rng = np.random.default_rng(3)
    a = (rng.normal(size=4000) * 2.0 ** rng.integers(-30, 30, 4000)).astype(np.float32)
    b = (rng.normal(size=4000) * 2.0 ** rng.integers(-30, 30, 4000)).astype(np.float32)
    c = (-(a.astype(np.float64) * b) * (1 + rng.normal(size=4000) * 2.0**-20)).astype(np.float32)
    c[::3] = rng.normal(size=len(c[::3])).astype(np.float32)
    fused = approx.fma32(a, b, c)
    for x, y, z, got in zip(a, b, c, fused):
        exact = Fraction(float(x)) * Fraction(float(y)) + Fraction(float(z))
        below = np.float32(float(exact))
        candidates = [below, np.nextafter(below, np.float32(np.inf)),
                      np.nextafter(below, np.float32(-np.inf))]
        best = min(candidates, key=lambda v: (abs(Fraction(float(v)) - exact),
                                              int(np.array(v).view(np.int32)) & 1))
        assert got == best


def test_a_mesh_refined_exactly_to_theta_still_gets_a_tag(shared_meshes):
    """The float32 models can land below Θ by a few float32 units; the tag says so."""
    mesh = io.load(shared_meshes / "spot.obj").meshes[0]
    refined, _ = pipeline.refine_meshes([mesh], 0.9)
    tags = export.make_tags(refined, 0.9)
    low, margin, _ = export.reader_cos_phi(refined[0].normals, refined[0].faces)
    assert tags["theta"] == low - margin >= 0.9 - 2.0**-19


# --- no stale tag -----------------------------------------------------------------------


def test_refine_meshes_drops_the_inputs_tag_and_save_never_writes_a_false_one(
        shared_meshes, spot_tagged, tmp_path):
    tag = io.load(spot_tagged).meshes[0].tags
    scene = io.load(shared_meshes / "spot.obj")
    scene.meshes[0].tags = tag  # as read with an input
    meshes, _ = pipeline.refine_meshes(scene.meshes, 0.5)
    assert meshes[0].tags is None
    meshes[0].tags = tag  # carried by hand: the 0.5 run with a 0.8752 tag
    for suffix in (".glb", ".ply", ".obj"):
        out = tmp_path / f"stale{suffix}"
        io.save(scene.with_meshes(meshes), out)
        assert io.load(out).meshes[0].tags is None, suffix
    assert meshes[0].tags == tag  # the caller's scene is left alone


def test_a_true_tag_survives_load_and_save_and_an_edit_that_breaks_it_does_not(spot_tagged, tmp_path):
    scene = io.load(spot_tagged)
    same = tmp_path / "same.glb"
    io.save(scene, same)
    assert io.load(same).meshes[0].tags == scene.meshes[0].tags
    assert run("check", same).exit_code == 0
    mesh = scene.meshes[0].copy()
    mesh.normals[mesh.faces[0]] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]  # breaks Θ at one face
    edited = tmp_path / "edited.glb"
    io.save(scene.with_meshes([mesh]), edited)
    assert io.load(edited).meshes[0].tags is None


@pytest.mark.parametrize("suffix", [".glb", ".ply", ".obj"])
def test_refining_a_tagged_file_replaces_its_tag(spot_tagged, tmp_path, suffix):
    """refine (and batch, the same job) on a tagged input: the new tag is measured on the output."""
    out = tmp_path / f"again{suffix}"
    result = run("refine", spot_tagged, out, "--theta", "0.96875")
    assert result.exit_code == 0, result.output
    tag = io.load(out).meshes[0].tags
    assert tag["theta_requested"] == 0.96875 and tag["theta"] >= 0.96875 - 2.0**-19
    assert run("check", out).exit_code == 0
    batch = run("batch", spot_tagged, "--out", tmp_path / "batch", "--theta", "0.5",
                "--format", suffix)
    assert batch.exit_code == 0, batch.output
    assert run("check", tmp_path / "batch", "--require-tag").exit_code == 0


def test_a_sealed_tag_is_kept_only_while_its_data_is_unchanged(spot_tagged):
    scene = io.load(spot_tagged)
    mesh = scene.meshes[0]
    export.seal(mesh)
    assert export.is_sealed(mesh)
    mesh.normals[0] = -mesh.normals[0]
    assert not export.is_sealed(mesh)
    (entry,) = check.check_scene(check.true_tags_only(scene), as_written=True)
    assert entry["status"] == "untagged"
