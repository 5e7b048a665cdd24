"""examples/threejs: three.js reads extras.meshprep and shades with the tagged polynomial.

Headless Chromium (SwiftShader) renders a refined shared mesh once with three.js's exact
``normalize`` and once with the tag's ``fastNormalize``; both framebuffers are read back.

What the tagged bound ε allows: the fast normal is ``N̂ (1 + e)`` with ``|e| <= ε``, in
the exact normal's direction. The page lights with one directional light from the eye
and no ambient light, on a rough dielectric (roughness 1, so the GGX lobe is flat): the
diffuse term is proportional to ``N·L`` and changes by the factor ``1 + e``; in the
specular term ``F`` (light from the eye: ``V·H = 1``), ``D`` (flat) and
``N·L / (N·L + N·V)`` do not change, and its multiple-scattering compensation, a lookup in
``N·V`` weighted by ``F0 = 0.04``, changes by a small fraction of ``e``. So each pixel's linear
intensity changes by at most ``ε`` of itself; the sRGB encoding (a power 1/2.4 above its
linear toe) shrinks a relative change, so the encoded value changes by at most ``ε`` of
itself too. With both images rounded to 8 bits, a pixel of level ``x`` in the exact
image may differ by ``ε (x + 1/2) + 1`` levels.
"""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from test_report_browser import PageLog, browser  # noqa: F401 (the browser fixture)

from meshprep import approx
from meshprep.pipeline import RefineSettings, refine_file

ROOT = Path(__file__).resolve().parents[1]
ORIGIN = "http://meshprep.test/"
#: Refined to this Θ with degrees 0 and 1, the tag recommends degree 1 (degree 0 misses 4 %).
THETA = 0.75


@pytest.fixture(scope="module")
def refined_glb(tmp_path_factory, shared_meshes) -> Path:
    target = tmp_path_factory.mktemp("threejs") / "spot.glb"
    refine_file(shared_meshes / "spot.obj", target, RefineSettings(theta=THETA, degrees=(0, 1)))
    return target


def tampered(source: Path, target: Path) -> Path:
    """``source`` with a lying tag: the degree-0 polynomial (P = 1) and the bound it has
    only at Θ = 31/32, a level the mesh does not meet. Written past meshprep (which
    never writes a false tag), as another tool would."""
    document = pygltflib.GLTF2().load(str(source))
    claimed = approx.fit(0.96875, 0)
    for mesh in document.meshes:
        tags = mesh.extras["meshprep"]
        mesh.extras["meshprep"] = {
            **tags, "theta": claimed.theta, "recommended_degree": 0,
            "approximations": [{"degree": 0, "method": claimed.method,
                                "coefficients": list(claimed.coefficients_f32),
                                "max_rel_error": claimed.max_rel_error,
                                "max_rel_error_f32": claimed.max_rel_error_f32}]}
    document.save_binary(str(target))
    return target


def open_example(browser, model: Path):  # noqa: F811
    """The example served from a fake origin (nothing else is reachable) with ``model``
    loaded: (browser context, page log)."""
    context = browser.new_context(offline=False)

    def serve(route):
        url = route.request.url
        if not url.startswith(ORIGIN):
            return route.abort()
        relative = url[len(ORIGIN):].split("?")[0]
        route.fulfill(path=str(model if relative == "model.glb" else ROOT / relative))

    context.route("**/*", serve)
    log = PageLog(context.new_page())
    log.page.goto(ORIGIN + "examples/threejs/index.html?model=/model.glb")
    log.page.wait_for_function("window.meshprepExample.ready || document.querySelector('.error')",
                               timeout=60_000)
    return context, log


def render_both(browser, model: Path) -> tuple[np.ndarray, np.ndarray, dict, PageLog]:  # noqa: F811
    """Open the example with ``model`` and read back the exact and the fast rendering as
    (H, W, 3) int."""
    context, log = open_example(browser, model)
    width, height = log.page.evaluate("meshprepExample.size()")

    def read(mode: str) -> np.ndarray:
        raw = base64.b64decode(log.page.evaluate(f"meshprepExample.pixels('{mode}')"))
        return np.frombuffer(raw, np.uint8).reshape(height, width, 4)[..., :3].astype(int)

    exact, fast = read("exact"), read("fast")
    tags = log.page.evaluate("meshprepExample.tags()")
    log.page.check("input[value=difference]")
    status = log.page.text_content("#status")
    context.close()
    assert status.startswith(f"largest difference fast − exact: {np.abs(fast - exact).max()} ")
    return exact, fast, tags, log


def excess(exact: np.ndarray, fast: np.ndarray, tags: dict) -> float:
    """How far the largest difference goes past what the tag's bound allows (<= 0: within)."""
    entry = next(a for a in tags["approximations"] if a["degree"] == tags["recommended_degree"])
    allowed = entry["max_rel_error_f32"] * (exact + 0.5) + 1.0
    return float((np.abs(fast - exact) - allowed).max())


def test_fast_normalize_stays_within_the_tagged_bound(browser, refined_glb, tmp_path):  # noqa: F811
    exact, fast, tags, log = render_both(browser, refined_glb)
    assert tags["recommended_degree"] == 1 and tags["theta"] >= THETA
    lit = exact.max(axis=2) > 0
    assert lit.mean() > 0.1 and exact.max() > 200  # the mesh fills the view, brightly lit
    assert excess(exact, fast, tags) <= 0
    assert log.errors == [] and all(url.startswith(ORIGIN) for url in log.requests)


def test_tampered_coefficients_exceed_the_bound(browser, refined_glb, tmp_path):  # noqa: F811
    model = tampered(refined_glb, tmp_path / "tampered.glb")
    exact, fast, tags, log = render_both(browser, model)
    assert tags["theta"] == 0.96875 and tags["approximations"][0]["coefficients"] == [1.0]
    assert excess(exact, fast, tags) > 0
    assert log.errors == []


def test_example_works_offline_from_file(browser, refined_glb):  # noqa: F811
    context = browser.new_context(offline=True)
    log = PageLog(context.new_page())
    page = ROOT / "examples/threejs/index.html"
    log.page.goto(page.as_uri())
    log.page.set_input_files("#file", refined_glb)
    log.page.wait_for_function("window.meshprepExample.ready", timeout=60_000)
    log.page.check("input[value=fast]")
    assert "recommended degree 1" in log.page.text_content("#tag")
    context.close()
    assert log.errors == []
    assert log.requests == [page.as_uri(), (ROOT / "meshprep/data/vendor/three.min.js").as_uri(),
                            (ROOT / "examples/threejs/vendor/meshopt_decoder.js").as_uri(),
                            (ROOT / "examples/threejs/fast-normalize.js").as_uri()]


def test_compressed_files_load_and_their_tags_are_checked(browser, refined_glb, tmp_path):  # noqa: F811
    """glTF-Transform's meshopt (8-bit normals) and Draco outputs of the refined mesh: both
    decode offline, and the page's check agrees with ``meshprep check`` (both false)."""
    from test_shipping import shipped

    from meshprep.check import check_file

    for step in ("meshopt", "draco"):
        model = shipped(step, refined_glb, tmp_path / f"{step}.glb")
        context, log = open_example(browser, model)
        check = log.page.evaluate("meshprepExample.check()")
        verdict = log.page.text_content("#check")
        context.close()
        assert log.errors == [] and all(url.startswith(ORIGIN) for url in log.requests), step
        (entry,) = check_file(model)["meshes"]
        assert (check["low"] >= check["theta"]) == (entry["status"] == "true") == False  # noqa: E712
        assert entry["measured"] <= check["low"] + 1e-12  # check sees at least what the page does
        assert verdict.startswith("tag FALSE") and f"({check['below']} triangles below)" in verdict


def test_an_animated_file_plays_and_checks_true(browser, shared_meshes, tmp_path):  # noqa: F811
    model = tmp_path / "sphere.glb"
    refine_file(shared_meshes / "gltf-samples/AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb",
                model, RefineSettings(theta=0.875))
    context, log = open_example(browser, model)
    assert log.page.evaluate("meshprepExample.animations()")
    start = log.page.evaluate("meshprepExample.time()")
    log.page.wait_for_function(f"meshprepExample.time() > {start} + 0.05", timeout=30_000)
    verdict = log.page.text_content("#check")
    status = log.page.text_content("#status")
    context.close()
    assert log.errors == []
    assert verdict.startswith("tag true") and "playing 1 animation(s)" in status
