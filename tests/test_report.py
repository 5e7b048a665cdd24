"""meshprep.report and ``meshprep report``: what the page carries (the browser tests draw it)."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main

from meshprep import io
from meshprep.analysis import face_cos_phi
from meshprep.pipeline import refine_meshes
from meshprep.report import build_report, new_faces, plan_rows, view_payload

SPOT = str(Path(__file__).resolve().parents[1] / "examples" / "spot.obj")


def page_data(page: str) -> dict:
    """The JSON the page's script reads."""
    blob = re.search(r'<script type="application/json" id="meshprep-data">(.*?)</script>', page, re.S)
    return json.loads(blob[1])


def decoded(payload: dict, key: str, dtype: type) -> np.ndarray:
    return np.frombuffer(base64.b64decode(payload[key]), dtype=np.dtype(dtype).newbyteorder("<"))


@pytest.fixture(scope="module")
def spot(shared_meshes):
    return io.load(shared_meshes / "spot.obj")


def test_payload_round_trips_the_mesh_and_levels_give_the_failing_faces(spot):
    mesh, thetas = spot.meshes[0], [0.5, 0.875, 0.96875]
    payload = view_payload(mesh, thetas)
    positions = decoded(payload, "positions", np.float32).reshape(-1, 3)
    indices = decoded(payload, "indices", np.uint32).reshape(-1, 3)
    np.testing.assert_array_equal(positions[indices], mesh.positions[mesh.faces].astype(np.float32))
    cos_phi = face_cos_phi(mesh.normals, mesh.faces)[0]
    levels = decoded(payload, "levels", np.uint8)
    for i, theta in enumerate(thetas):
        np.testing.assert_array_equal(levels <= i, cos_phi < theta)
        assert payload["failing"][i] == np.count_nonzero(cos_phi < theta)
    assert payload["failing"][1] > 0  # spot fails 7/8 before refinement


def test_new_faces_are_exactly_those_refinement_made(spot):
    mesh = spot.meshes[0]
    assert not new_faces(mesh.faces, mesh.faces).any()
    assert not new_faces(mesh.faces, np.roll(mesh.faces, 1, axis=1)).any()  # winding start
    (refined,), (report,) = refine_meshes([mesh], 0.875)
    fresh = new_faces(mesh.faces, refined.faces)
    kept = refined.faces[~fresh]
    # the faces not marked new are input faces; the new ones meet Θ
    assert len(kept) + fresh.sum() == report["faces_out"] and 0 < fresh.sum() < report["faces_out"]
    input_rows = {tuple(sorted(f)) for f in mesh.faces.tolist()}
    assert all(tuple(sorted(f)) in input_rows for f in kept.tolist())
    assert face_cos_phi(refined.normals, refined.faces[fresh])[0].min() >= 0.875


def test_preview_draws_every_kth_face_and_counts_all(spot):
    page, facts = build_report(spot, [0.875], preview_faces=1000)
    data = page_data(page)
    mesh = data["views"]["input"][0]
    assert data["stride"] == 6 and mesh["faces"] == len(range(0, 5856, 6)) == facts["faces_shown"]
    assert mesh["facesTotal"] == 5856 and len(decoded(mesh, "cos", np.float32)) == mesh["faces"]
    cos_phi = face_cos_phi(spot.meshes[0].normals, spot.meshes[0].faces)[0]
    assert mesh["failing"] == [int(np.count_nonzero(cos_phi < 0.875))]
    assert 'id="preview"' in page and "every 6th face" in page
    assert 'id="preview"' not in build_report(spot, [0.875])[0]


def test_plan_rows_trade_faces_for_degree(spot):
    rows = plan_rows(spot.meshes, 0.04, degrees=range(3))
    thetas = [row["theta"] for row in rows]
    faces = [row["faces"] for row in rows]
    assert thetas == sorted(thetas, reverse=True) and all(r["max_rel_error_f32"] <= 0.04 for r in rows)
    assert faces == sorted(faces, reverse=True) and faces[0] > faces[-1]


def test_scene_report_lists_every_mesh(shared_meshes):
    scene = io.load(shared_meshes / "gltf-samples/NegativeScaleTest/glTF-Binary/NegativeScaleTest.glb")
    page, facts = build_report(scene, [0.99], refine_theta=0.995)
    data = page_data(page)
    assert [m["name"] for m in data["views"]["input"]] == [m.name for m in scene.meshes]
    assert len(data["views"]["refined"]) == len(scene.meshes) > 1
    assert facts["refine"]["faces_out"] > facts["faces"]
    assert page.count("<details") == 2 * len(scene.meshes)  # tags read back, and refined tags


def test_well_shaped_report_refines_with_more_faces(spot):
    """``--triangles`` reaches the report's refinement and its plan table."""
    _, fewest = build_report(spot, [0.99], refine_theta=0.99)
    page, well = build_report(spot, [0.99], refine_theta=0.99, triangles="well-shaped")
    assert well["refine"]["faces_out"] > fewest["refine"]["faces_out"]
    assert well["refine"]["min_cos_phi_out"] >= 0.99
    faces = [row["faces"] for row in plan_rows(spot.meshes, 0.04, (0, 1))]
    shaped = [row["faces"] for row in plan_rows(spot.meshes, 0.04, (0, 1), "well-shaped")]
    assert shaped[0] > faces[0] and shaped[1] >= faces[1]
    assert f"{well['refine']['faces_out']:,}" in page


def test_cli_writes_a_self_contained_page(tmp_path, spot):
    target = tmp_path / "spot.html"
    result = CliRunner().invoke(main, ["report", SPOT, str(target), "--refine", "0.875"])
    assert result.exit_code == 0, result.output
    assert result.output.startswith(f"{target}: report of 5,856 faces")
    page = target.read_text(encoding="utf-8")
    # nothing to fetch: no script or link points anywhere, and the page's policy forbids it
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=", page)
    assert "default-src 'none'" in page
    assert all(k in page for k in ('id="failing"', 'id="refine"', 'id="plan"', "Tags read back"))
    data = page_data(page)
    assert data["refineTheta"] == 0.875 and 0.875 in data["thetas"] and len(data["thetas"]) == 5


@pytest.mark.parametrize(("args", "message"), [
    ([SPOT, "{out}"], "already exists (use --force to overwrite)"),
    ([SPOT, "{tmp}/spot.png"], "the report is HTML"),
    (["{tmp}/missing.obj", "{tmp}/new.html"], "missing.obj"),
    ([SPOT, "{tmp}/new.html", "--theta", "2"], "'2' is not a number in [-1, 1]"),
])
def test_cli_errors_are_one_line(tmp_path, args, message):
    out = tmp_path / "exists.html"
    out.write_text("keep me")
    args = [a.format(out=out, tmp=tmp_path) for a in args]
    result = CliRunner().invoke(main, ["report", *args])
    usage = "--theta" in args  # a value out of range: exit 2
    assert result.exit_code == (2 if usage else 1) and "Traceback" not in result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("meshprep: error: ") and message in lines[0]
    assert out.read_text() == "keep me" and not (tmp_path / "new.html").exists()
