"""meshprep.measure: rendered error against the tagged bounds, on real meshes through EGL."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_render import require_context

from meshprep import approx, io, measure, render, shaders
from meshprep.errors import MeshprepError

SIZE = (128, 128)
THETAS = (0.5, 0.875, 0.96875)


@pytest.fixture(autouse=True)
def gl() -> None:
    require_context()


@pytest.fixture(scope="module")
def results(shared_meshes: Path) -> dict[str, dict]:
    """compare() without timing for smooth, creased, mixed hard-edged and hard-edged meshes."""
    return {name: measure.compare(io.load(shared_meshes / name).meshes, THETAS, SIZE, repeats=0)
            for name in ("spot.obj", "duck.glb", "block-coin.glb", "cube.obj")}


@pytest.mark.parametrize("name", ["spot.obj", "duck.glb", "block-coin.glb", "cube.obj"])
def test_measured_error_stays_within_the_bound(results: dict[str, dict], name: str) -> None:
    """max_rel_error ≤ bound + the stated float32 floor, for poly 1–3 and the classics."""
    rows = results[name]["rows"]
    assert len(rows) == len(THETAS) * 7
    assert {(r["method"], r["degree"]) for r in rows if r["method"] == "poly"} == {
        ("poly", 1), ("poly", 2), ("poly", 3)}
    floor = measure.SHADING_ROUNDING_UNITS * 2.0**-24 / measure.INTENSITY_FLOOR
    assert floor == pytest.approx(1.9073486328125e-05)
    for row in rows:
        assert row["lit_pixels"] > 1000 and row["floor"] == floor
        if row["method"] == "exact":
            assert row["bound"] is None and row["max_abs_error"] == 0.0
            continue
        assert row["bound_source"] == ("tag" if row["method"] == "poly" else "alternatives")
        assert row["within_bound"], row
        assert row["max_rel_error_net"] <= row["bound"]
        assert row["max_rel_error"] <= row["bound"] + floor, row


@pytest.mark.parametrize("name", ["spot.obj", "duck.glb", "block-coin.glb"])
def test_the_measurement_reaches_the_bound(results: dict[str, dict], name: str) -> None:
    """Degrees 1 and 2 come close to their bounds (their minimax error peaks at d = 1, the
    vertices, and near d_min), so the comparison above can see an error of that size. The
    ``none`` rows check the domain itself: I_none / I_exact = sqrt(d)."""
    for row in results[name]["rows"]:
        if row["label"] in ("poly-1", "poly-2"):
            assert row["max_rel_error"] > 0.5 * row["bound"], row


def test_poly_is_the_emitted_snippet_of_the_tag(shared_meshes: Path) -> None:
    meshes = io.load(shared_meshes / "duck.glb").meshes
    refined, tags, cost = measure.refine_scene(meshes, 0.875)
    assert tags["theta"] == cost["theta_achieved"] >= 0.875
    variants = measure.variants(tags)
    assert [v.label for v in variants] == ["exact", "none", "poly-1", "poly-2", "poly-3",
                                           "newton", "fast_rsqrt"]
    for variant, entry in zip(variants[2:5], tags["approximations"]):
        fitted = approx.fit(tags["theta"], entry["degree"], "minimax", tags["domain"])
        assert variant.glsl == shaders.glsl(fitted)
        assert variant.bound == entry["max_rel_error_f32"]
    assert variants[0].glsl == render.NORMALIZE_GLSL["exact"] and variants[0].bound is None


def test_refinement_cost_grows_with_theta(results: dict[str, dict]) -> None:
    costs = results["spot.obj"]["refinement"]
    assert [c["theta"] for c in costs] == list(THETAS)
    assert all(c["faces_in"] == 5856 for c in costs)
    faces = [c["faces"] for c in costs]
    assert faces == sorted(faces) and faces[-1] > 2 * faces[0]
    for cost in costs:
        assert cost["theta_achieved"] >= cost["theta"]
        assert cost["seconds"] > 0 and cost["peak_mib"] > 0
        assert cost["vertices"] >= cost["vertices_in"]
    # cube.obj is flat on every side: nothing to refine
    assert all(c["faces"] == 48 and c["rounds"] == 0 for c in results["cube.obj"]["refinement"])


def test_exact_matches_the_float64_reference(results: dict[str, dict]) -> None:
    """On flat faces llvmpipe's normalize() and dot() are float32-exact; on smooth ones the
    rasterizer's own float32 interpolation adds about 1e-6."""
    for entry in results["cube.obj"]["reference"]:
        assert entry["max_abs_error_flat"] == entry["max_abs_error"] <= 2 * 2.0**-24
    for entry in results["spot.obj"]["reference"]:
        assert entry["max_abs_error_flat"] is None
        assert entry["p99_abs_error"] < 1e-5 and entry["max_abs_error"] < 1e-3


def test_reference_image_is_covered_like_the_render(shared_meshes: Path) -> None:
    meshes = io.load(shared_meshes / "block-coin.glb").meshes
    reference, mask, faces = measure.reference_image(meshes, (96, 64))
    image, rendered = render.render(meshes, render.NORMALIZE_GLSL["exact"], (96, 64))
    assert reference.shape == mask.shape == faces.shape == (64, 96)
    assert reference.dtype == np.float64 and faces.dtype == np.int64
    assert (mask == rendered).all()
    assert (faces[~mask] == -1).all() and faces[mask].min() >= 0
    assert faces[mask].max() < meshes[0].face_count
    assert np.abs(reference - image)[mask].max() < 1e-4


def test_image_errors_follow_their_definition() -> None:
    exact = np.array([[0.5, 0.04, 0.0], [1.0, 0.2, 0.9]], dtype=np.float32)
    mask = np.array([[True, True, True], [True, True, False]])
    floor = measure.SHADING_ROUNDING_UNITS * 2.0**-24
    image = exact * np.float32(1.0 + 1e-3)
    image[1, 0] = np.float32(1.0 + floor)  # an error the float32 floor explains exactly
    image[0, 1] = 0.5  # dark: counts in the absolute error only
    errors = measure.image_errors(image, mask, exact, mask)
    assert errors["covered_pixels"] == 5 and errors["lit_pixels"] == 3
    assert errors["max_abs_error"] == pytest.approx(0.46)
    assert errors["max_error_8bit_levels"] == pytest.approx(255 * 0.46)
    assert errors["max_rel_error"] == pytest.approx(1e-3, rel=1e-4)
    # the worst net error is the 0.5 pixel: the least floor among those off by 1e-3
    assert errors["max_rel_error_net"] == pytest.approx(1e-3 - floor / 0.5, rel=1e-3)
    only_floor = np.where(exact == 1.0, image, exact)
    assert measure.image_errors(only_floor, mask, exact, mask)["max_rel_error_net"] == 0.0
    none_lit = measure.image_errors(image, mask, exact * 0.01, mask)
    assert none_lit["lit_pixels"] == 0 and none_lit["max_rel_error"] is None
    with pytest.raises(MeshprepError, match="covers no pixel"):
        measure.image_errors(image, ~mask & False, exact, mask)


def test_pareto_front() -> None:
    costs, errors = [1.0, 2.0, 2.0, 3.0, 0.5], [0.1, 0.01, 0.02, 0.01, 0.5]
    assert measure.pareto_front(costs, errors) == [True, True, False, False, True]


def test_timing_gives_ratios_against_exact(shared_meshes: Path) -> None:
    result = measure.compare(io.load(shared_meshes / "cube.obj").meshes, (0.5,), (64, 64),
                             frames=2, repeats=2, images_theta=0.5)
    rows = result["rows"]
    assert all(r["frame_ms"] > 0 for r in rows)
    assert rows[0]["label"] == "exact" and rows[0]["frame_ratio"] == 1.0
    assert set(result["shader_cost"]) == {r["label"] for r in rows}
    assert isinstance(result["settings"]["renderer"], str) and result["settings"]["renderer"]
    images = result["images"]
    assert images["theta"] == 0.5 and images["mask"].shape == (64, 64)
    assert set(images["labels"]) == set(result["shader_cost"])


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"thetas": ()}, "no Θ"),
    ({"thetas": (0.5,), "images_theta": 0.75}, "not one of"),
    ({"thetas": (1.5,)}, "theta"),
    ({"thetas": (0.5,), "size": (0, 5)}, "size"),
    ({"thetas": (0.5,), "repeats": -1}, "repeats"),
])
def test_bad_arguments_are_refused(shared_meshes: Path, kwargs: dict, message: str) -> None:
    meshes = io.load(shared_meshes / "cube.obj").meshes
    with pytest.raises(MeshprepError, match=message):
        measure.compare(meshes, **kwargs)
