"""The shader-cost microbenchmark: every variant compiles and draws what its
single-normalization twin draws; SPIR-V counting; the WebGL2 harness. Nothing is timed
against a target here (benchmarks/bench_shading.py does the timing)."""

from __future__ import annotations

import numpy as np
import pytest
from test_render import require_context

from meshprep import approx, render, shader_cost, shaders
from meshprep.errors import MeshprepError

SIZE = (48, 40)
METHODS = shader_cost.methods()


@pytest.fixture(autouse=True)
def gl() -> None:
    require_context()


def test_methods_are_the_emitted_snippets_and_the_builtins() -> None:
    assert list(METHODS) == ["exact", "none", "poly-0", "poly-1", "poly-2", "poly-3", "newton",
                             "fast_rsqrt"]
    for degree in shader_cost.DEGREES:
        fit = approx.fit(shader_cost.COST_THETA, degree, "minimax", shader_cost.COST_DOMAIN)
        assert METHODS[f"poly-{degree}"] == shaders.glsl(fit)
    for name in ("exact", "none", "newton", "fast_rsqrt"):
        assert METHODS[name] == render.NORMALIZE_GLSL[name]


@pytest.mark.parametrize("label", list(METHODS))
def test_every_variant_draws_its_single_normalization_twin(label: str) -> None:
    """K = 1 is the render path's shader; with u_step = 0 every one of K chained
    normalizations equals the first, so K = 37 draws the same image bit for bit; with the
    benchmark's step the chain is really computed (the image moves)."""
    source = METHODS[label]
    twin, twin_mask = render.render(shader_cost.quad(), source, SIZE)
    assert twin_mask.mean() > 0.7 and twin[twin_mask].min() > 0.5
    for count in (1, 37):
        image, mask = shader_cost.render_cost(source, count, SIZE)
        np.testing.assert_array_equal(mask, twin_mask)
        np.testing.assert_array_equal(image, twin)
    stepped, _ = shader_cost.render_cost(source, 37, SIZE, step=shader_cost.DEFAULT_STEP)
    assert np.abs(stepped - twin)[twin_mask].max() > 1e-4


def test_the_quad_keeps_d_in_the_polynomials_domain() -> None:
    """Every interpolated normal of the quad has d = N·N in [d_min(Θ), 1]."""
    mesh = shader_cost.quad()
    corners = mesh.normals[mesh.faces]
    weights = np.random.default_rng(1).dirichlet(np.ones(3), size=(2000,))
    d = np.concatenate([np.sum((weights @ corner) ** 2, axis=1) for corner in corners])
    fit = approx.fit(shader_cost.COST_THETA, 1, "minimax", shader_cost.COST_DOMAIN)
    assert d.min() >= fit.d_min and d.max() <= 1.0 + 1e-12


def test_count_must_be_positive() -> None:
    with pytest.raises(MeshprepError, match="positive integer"):
        shader_cost.render_cost(METHODS["exact"], 0, SIZE)


def test_egl_timing_gives_every_method_every_round() -> None:
    timing = shader_cost.egl_times(METHODS, count=2, size=(16, 16), frames=1, repeats=2)
    assert set(timing["frame_ms"]) == set(METHODS)
    assert all(len(t) == 2 and min(t) > 0 for t in timing["frame_ms"].values())
    _, mask = shader_cost.render_cost(METHODS["none"], 1, (16, 16))
    assert timing["pixels"] == mask.sum() > 0


def test_per_normalization_subtracts_the_baseline_per_round() -> None:
    timing = {"count": 4, "pixels": 500_000,  # 2e6 normalizations: 1 ms is 0.5 ns each
              "frame_ms": {"none": [1.0, 2.0, 1.0], "exact": [3.0, 4.0, 5.0],
                           "poly-1": [2.0, 2.5, 3.0]}}
    cost = shader_cost.per_normalization(timing)
    assert cost["none"]["ns"] == 0.0
    assert cost["exact"] == pytest.approx({"frame_ms": 4.0, "ns": 1.0, "ns_low": 1.0,
                                           "ns_high": 2.0, "ratio": 1.0, "ratio_low": 1.0,
                                           "ratio_high": 1.0})
    assert cost["poly-1"]["ns"] == pytest.approx(0.5)
    assert cost["poly-1"]["ratio"] == pytest.approx(0.5)  # rounds: 0.5, 0.25, 0.5
    assert cost["poly-1"]["ratio_low"] == pytest.approx(0.25)


def test_spirv_counts_by_kind() -> None:
    counts = {label: shader_cost.spirv_counts(source) for label, source in METHODS.items()}
    assert counts["none"]["total"] == 0 and counts["poly-0"]["total"] == 0
    assert counts["exact"]["extended"] == {"Normalize": 1}
    totals = [counts[f"poly-{d}"]["total"] for d in (1, 2, 3)]
    assert totals[0] < totals[1] < totals[2]
    for label in ("poly-1", "poly-2", "poly-3", "newton", "fast_rsqrt"):
        assert not {"InverseSqrt", "Normalize", "Sqrt"} & set(counts[label]["extended"])
    assert counts["fast_rsqrt"]["arithmetic"] > counts["newton"]["arithmetic"]
    explicit = shader_cost.spirv_counts(
        "vec3 fastNormalize(vec3 n) { return n * inversesqrt(dot(n, n)); }\n")
    assert explicit["extended"] == {"InverseSqrt": 1} and explicit["arithmetic"] == 2


def test_spirv_counts_refuse_glsl_that_does_not_compile() -> None:
    with pytest.raises(MeshprepError, match="glslangValidator failed"):
        shader_cost.spirv_counts("vec3 fastNormalize(vec3 n) { return m; }\n")


def test_webgl2_harness_runs_every_variant_in_headless_chromium() -> None:
    """Chromium's SwiftShader compiles every variant as GLSL ES 3.00, covers the same
    pixels as llvmpipe, and its inversesqrt probe reads back within GLSL's 2 ulp."""
    timing = shader_cost.webgl_times(METHODS, count=2, size=(32, 32), frames=1, repeats=1)
    assert "SwiftShader" in timing["renderer"]
    assert set(timing["frame_ms"]) == set(METHODS)
    _, mask = shader_cost.render_cost(METHODS["none"], 1, (32, 32))
    assert timing["pixels"] == mask.sum()
    probe = timing["inversesqrt"]
    assert probe["samples"] == mask.sum() and probe["max_ulp"] <= 2.0


def test_inversesqrt_probe_on_egl_reads_one_d_per_pixel() -> None:
    probe = shader_cost.egl_inversesqrt((40, 30))
    _, mask = shader_cost.render_cost(METHODS["none"], 1, (40, 30))
    assert probe["samples"] == mask.sum()
    assert 0.25 <= probe["d_range"][0] < 0.5 and 3.0 < probe["d_range"][1] < 4.0
    assert probe["max_ulp"] <= 2.0  # GLSL's precision for inversesqrt


def test_inversesqrt_summary_tells_sqrt_then_divide_from_an_estimate() -> None:
    d = np.linspace(0.25, 4.0, 1001, dtype=np.float32)
    divided = np.float32(1.0) / np.sqrt(d)
    summary = shader_cost.inversesqrt_summary(d, divided)
    assert summary["sqrt_then_divide"] == 1.0 and summary["reading"].startswith("a square root")
    assert summary["max_ulp"] < 1.5  # two correctly rounded steps
    estimate = divided.copy()
    estimate[::10] = np.nextafter(estimate[::10], np.float32(np.inf))
    other = shader_cost.inversesqrt_summary(d, estimate)
    assert other["sqrt_then_divide"] == pytest.approx(0.9, abs=0.01)
    assert other["reading"].startswith("not float32") and other["max_ulp"] > summary["max_ulp"]
