"""Make docs/report.png and docs/report-threejs.png (the README's and docs' screenshots).

    python docs/report_screenshots.py

It runs the two commands the README shows, then opens each page in headless Chromium
(Debian's ``chromium``) from file://, the example picking the GLB through its file input.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image
from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def meshprep(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "meshprep_cli", *args], check=True, cwd=ROOT)


def small_png(source: Path, target: Path, width: int) -> None:
    """Shrink and quantize: the README's screenshots stay a few hundred kB."""
    image = Image.open(source).convert("RGB")
    image = image.resize((width, round(image.height * width / image.width)), Image.LANCZOS)
    image.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(target, optimize=True)


def main() -> None:
    work = Path(tempfile.mkdtemp())
    report, glb = work / "spot.html", work / "spot.glb"
    meshprep("report", "examples/spot.obj", str(report), "--refine", "0.875")
    meshprep("refine", "examples/spot.obj", str(glb), "--theta", "0.75", "--degree", "0,1")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=shutil.which("chromium"), args=ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 720})
        page.goto(report.as_uri())
        page.wait_for_function("window.meshprepReport && window.meshprepReport.ready")
        page.select_option("#theta", label="0.875")
        page.screenshot(path=work / "report.png")
        page = browser.new_page(viewport={"width": 1280, "height": 760})
        page.goto((ROOT / "examples/threejs/index.html").as_uri())
        page.set_input_files("#file", glb)
        page.wait_for_function("window.meshprepExample.ready")
        page.check("input[value=difference]")
        page.screenshot(path=work / "threejs.png")
        browser.close()
    small_png(work / "report.png", ROOT / "docs/report.png", 960)
    small_png(work / "threejs.png", ROOT / "docs/report-threejs.png", 960)
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
