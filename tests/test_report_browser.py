"""The report page in a real browser: headless Chromium (Debian's), driven by Playwright.

WebGL runs on SwiftShader, Chromium's software rasterizer (there is no GPU). These
tests need ``chromium`` on PATH and the ``playwright`` package; ``.ci/run`` installs both.
"""

from __future__ import annotations

import base64
import io as bytes_io
import shutil
from collections.abc import Iterator

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Browser, Page, sync_playwright

from meshprep import io
from meshprep.analysis import face_cos_phi
from meshprep.report import COLORMAP, HIGHLIGHT, build_report

#: SwiftShader through ANGLE: what headless Chromium renders WebGL with without a GPU.
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
REFINE_THETA = 0.875
THETAS = (0.75, 0.875, 0.96875)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    """Debian's Chromium, never a downloaded one (one per module: Playwright's sync API
    runs one instance at a time, and a module that imports this fixture gets its own)."""
    executable = shutil.which("chromium")
    assert executable, "chromium is missing: apt-get install chromium (see .ci/run)"
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        yield browser
        browser.close()


class PageLog:
    """A page with everything it requested and every console error or uncaught exception."""

    def __init__(self, page: Page) -> None:
        self.page, self.requests, self.errors = page, [], []
        page.on("request", lambda request: self.requests.append(request.url))
        page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        page.on("pageerror", lambda error: self.errors.append(str(error)))


@pytest.fixture(scope="module")
def report_file(tmp_path_factory, shared_meshes):
    scene = io.load(shared_meshes / "spot.obj")
    page, _ = build_report(scene, THETAS, refine_theta=REFINE_THETA, title="spot.obj")
    path = tmp_path_factory.mktemp("report") / "spot.html"
    path.write_text(page, encoding="utf-8")
    return path, scene.meshes[0]


@pytest.fixture
def opened(browser, report_file) -> Iterator[PageLog]:
    """The report opened from file:// in a context with the network off."""
    context = browser.new_context(viewport={"width": 1200, "height": 760}, offline=True)
    log = PageLog(context.new_page())
    log.page.goto(report_file[0].as_uri())
    log.page.wait_for_function("window.meshprepReport && window.meshprepReport.ready",
                               timeout=60_000)
    yield log
    context.close()


def canvas_pixels(page: Page) -> np.ndarray:
    """(H, W, 3) int: what the 3D view's canvas holds (without the overlaid controls)."""
    url = page.evaluate("document.getElementById('view').toDataURL('image/png')")
    png = base64.b64decode(url.split(",", 1)[1])
    return np.asarray(Image.open(bytes_io.BytesIO(png)).convert("RGB")).astype(int)


def scale_colours(samples: int = 256) -> np.ndarray:
    """(samples, 3) float: the legend's colour scale, sRGB 0..255, end to end."""
    stops = np.array(COLORMAP, dtype=float)
    t = np.linspace(0, len(stops) - 1, samples)
    i = np.minimum(t.astype(int), len(stops) - 2)
    return stops[i] + (t - i)[:, None] * (stops[i + 1] - stops[i])


def lit_match(pixels: np.ndarray, colours: np.ndarray, tolerance: float = 10.0) -> np.ndarray:
    """For each pixel, the index of the colour it is a lit version of (k·colour, k in
    [0.45, 1.05]: the page's light lies between 0.55 and 1), or -1."""
    flat = pixels.reshape(-1, 3).astype(float)
    k = flat @ colours.T / np.einsum("ij,ij->i", colours, colours)
    residual = np.linalg.norm(flat[:, None, :] - k[:, :, None] * colours[None], axis=2)
    residual[(k < 0.45) | (k > 1.05)] = np.inf
    best = residual.argmin(axis=1)
    return np.where(residual[np.arange(len(flat)), best] <= tolerance, best, -1)


def test_report_opens_offline_and_draws_the_legend_colours(opened, report_file, tmp_path):
    page = opened.page
    page.evaluate("meshprepReport.select(-1)")  # no highlight: every triangle by cos φ
    page.screenshot(path=tmp_path / "report.png")  # the artifact
    pixels = canvas_pixels(page)
    background = np.abs(pixels - 245).max(axis=2) <= 3
    mesh = pixels[~background][::5]
    assert len(mesh) > 0.05 * background.size / 5, "the canvas is (almost) blank"
    matched = lit_match(mesh, scale_colours())
    assert np.mean(matched >= 0) > 0.9, "the mesh is not drawn in the legend's colours"
    # spot's cos φ spans the scale: both the low and the high half of the legend show
    assert (matched[matched >= 0] < 128).sum() > 20 and (matched >= 128).sum() > 20
    assert opened.errors == []
    assert opened.requests == [report_file[0].as_uri()]


def test_switching_theta_changes_the_highlighted_count(opened, report_file):
    page = opened.page
    normals, faces = report_file[1].normals, report_file[1].faces
    shown = []
    for index, theta in enumerate(THETAS):
        page.evaluate(f"meshprepReport.select({index})")
        count = int(page.get_attribute("#highlight-count", "data-count"))
        assert count == int(np.count_nonzero(face_cos_phi(normals, faces)[0] < theta))
        assert f"{count:,} of 5,856 faces" in page.text_content("#highlight-count")
        table = page.text_content(f'#failing tr[data-theta="{theta!r}"] .count')
        assert table == f"{count:,}"
        magenta = lit_match(canvas_pixels(page)[::3, ::3], np.array([HIGHLIGHT], float))
        shown.append((count, int(np.count_nonzero(magenta >= 0))))
    counts = [c for c, _ in shown]
    assert counts == sorted(counts) and len(set(counts)) == len(counts), counts
    # more failing triangles, more highlighted pixels
    assert [p for _, p in shown] == sorted(p for _, p in shown) and shown[-1][1] > shown[0][1]
    assert opened.errors == []


def test_refined_view_meets_its_theta_and_outlines_new_triangles(opened):
    page = opened.page
    page.evaluate(f"meshprepReport.select({THETAS.index(REFINE_THETA)})")
    assert int(page.get_attribute("#highlight-count", "data-count")) > 0
    page.check("input[name=view][value=refined]")
    assert int(page.get_attribute("#highlight-count", "data-count")) == 0
    outlined = canvas_pixels(page)
    black = (outlined.max(axis=2) < 40).sum()
    page.uncheck("#mark-new")
    assert (canvas_pixels(page).max(axis=2) < 40).sum() < black / 2
    page.click("#fit")
    assert opened.errors == []
