"""How long a large report takes to build, how big it is, and how soon Chromium shows it.

Builds the report of a noisy geodesic sphere (icosphere subdivision 7: 327,680 faces;
8: 1,310,720 faces, past ``PREVIEW_FACES``, so the view draws a preview), writes it, and
opens it in headless Chromium (Debian's, SwiftShader WebGL) from file:// until the page's
script has drawn the first frame. Medians over ``--repeat`` runs in one process; the
machine is shared, so read the ratio between sizes rather than the seconds.

Run:  python benchmarks/bench_report.py [--subdivisions 7 8] [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import numpy as np
import trimesh
from playwright.sync_api import sync_playwright
from timing import median_seconds

from meshprep.mesh import Mesh, Scene
from meshprep.normals import computed_normals
from meshprep.report import build_report

ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def noisy_sphere(subdivisions: int) -> Mesh:
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    rng = np.random.default_rng(1)
    positions = np.asarray(sphere.vertices) * (1 + 0.002 * rng.standard_normal((len(sphere.vertices), 1)))
    faces = np.asarray(sphere.faces)
    return Mesh(positions=positions, faces=faces, normals=computed_normals(positions, faces),
                name=f"icosphere-{subdivisions}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subdivisions", type=int, nargs="+", default=[7, 8])
    parser.add_argument("--repeat", type=int, default=3)
    options = parser.parse_args()
    work = Path(tempfile.mkdtemp())
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=shutil.which("chromium"), args=ARGS)
        print(f"{'faces':>10} {'shown':>10} {'MB':>6} {'build s':>8} {'open s':>7}")
        for subdivisions in options.subdivisions:
            scene = Scene(meshes=[noisy_sphere(subdivisions)])
            built = {}

            def build(scene=scene, built=built):
                built["page"], built["facts"] = build_report(scene, [0.999])

            build_s = median_seconds(build, options.repeat)
            path = work / f"sphere-{subdivisions}.html"
            path.write_text(built["page"], encoding="utf-8")

            def open_page(path=path):
                page = browser.new_page(viewport={"width": 1200, "height": 700})
                page.goto(path.as_uri())
                page.wait_for_function("window.meshprepReport && window.meshprepReport.ready",
                                       timeout=120_000)
                page.close()

            open_s = median_seconds(open_page, options.repeat)
            facts = built["facts"]
            print(f"{facts['faces']:>10,} {facts['faces_shown']:>10,} "
                  f"{path.stat().st_size / 1e6:>6.1f} {build_s:>8.2f} {open_s:>7.2f}")
        browser.close()
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
