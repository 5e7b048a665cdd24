"""``meshprep render``: PNG output for every method, --force, and one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main
from PIL import Image
from test_render import require_context

from meshprep import render


@pytest.fixture(autouse=True)
def gl() -> None:
    require_context()


def run(*args: object) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, ["render", *map(str, args)])
    return result.exit_code, result.stdout, result.stderr


@pytest.mark.parametrize("method", ["exact", "none", "newton", "fast_rsqrt", "poly"])
def test_render_writes_a_grey_png(shared_meshes: Path, tmp_path: Path, method: str) -> None:
    target = tmp_path / "spot.png"
    code, out, err = run(shared_meshes / "spot.obj", target, "--method", method,
                         "--size", 64, 48)
    assert code == 0, err
    assert f"method {method}" in out and "pixels covered" in out
    with Image.open(target) as image:
        assert image.format == "PNG" and image.mode == "L" and image.size == (64, 48)
        pixels = np.asarray(image)
    assert pixels.max() > 200 and (pixels[0] == 0).all() and (pixels[:, 0] == 0).all()


def test_poly_is_fitted_for_the_meshes_min_cos_phi(shared_meshes: Path, tmp_path: Path) -> None:
    code, out, err = run(shared_meshes / "duck.glb", tmp_path / "duck.png", "--method", "poly",
                         "--degree", 1, "--size", 32, 32)
    assert code == 0, err
    assert "degree 1 fitted for Θ = " in out and "clamped" not in out


def test_poly_clamps_theta_above_the_domain_limit(tmp_path: Path) -> None:
    """Normals 120° apart give cos φ = -1/2, where no polynomial exists: Θ is clamped."""
    normals = [[np.cos(a), np.sin(a), 0.0] for a in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)]
    lines = [f"v {x} {y} 0\nvn {x} {y} {z}" for x, y, z in normals]
    source = tmp_path / "fan.obj"
    source.write_text("\n".join(lines) + "\nf 1//1 2//2 3//3\n")
    code, out, err = run(source, tmp_path / "fan.png", "--method", "poly", "--size", 16, 16)
    assert code == 0, err
    assert "its min cos φ -0.500000, clamped" in out


def test_poly_uses_the_tagged_theta(shared_meshes: Path, tmp_path: Path) -> None:
    from meshprep import io
    from meshprep.pipeline import RefineSettings, refine_file

    tagged = tmp_path / "spot.glb"
    refine_file(shared_meshes / "spot.obj", tagged, RefineSettings(theta=0.9))
    theta = io.load(tagged).meshes[0].tags["theta"]
    code, out, err = run(tagged, tmp_path / "spot.png", "--method", "poly", "--degree", 2,
                         "--size", 32, 32)
    assert code == 0, err
    assert f"Θ = {theta:.6f} (from the mesh's meshprep tag" in out


def test_existing_output_needs_force(shared_meshes: Path, tmp_path: Path) -> None:
    target = tmp_path / "cube.png"
    target.write_bytes(b"keep")
    code, _, err = run(shared_meshes / "cube.obj", target, "--size", 16, 16)
    assert code == 1 and "already exists" in err and target.read_bytes() == b"keep"
    code, _, err = run(shared_meshes / "cube.obj", target, "--size", 16, 16, "--force")
    assert code == 0, err
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("args", "message"), [
    (["missing.obj", "out.png"], "no such file"),
    (["{mesh}", "out.png", "--size", 0, 16], "out of range"),
    (["{mesh}", "out.png", "--size", 16, render.MAX_SIZE + 1], "out of range"),
    (["{mesh}", "out.png", "--size", "a", 16], "must be integers"),
    (["{mesh}", "out.png", "--degree", 2], "only to --method poly"),
    (["{mesh}", "out.png", "--method", "poly", "--degree", 99], "degree"),
    (["{mesh}", "out.jpg"], ".png"),
    (["{mesh}", "nowhere/out.png"], "does not exist"),
])
def test_bad_input_is_a_one_line_error(shared_meshes: Path, tmp_path: Path, args: list,
                                       message: str) -> None:
    mesh = shared_meshes / "cube.obj"
    args = [str(a).format(mesh=mesh) for a in args]
    args[1] = tmp_path / args[1]
    code, out, err = run(*args)
    assert code == 1 and out == ""
    assert err.startswith("meshprep: error: ") and err.count("\n") == 1 and message in err
    assert not list(tmp_path.iterdir())


def test_missing_egl_is_a_one_line_error(shared_meshes: Path, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import moderngl

    def no_egl(**kwargs: object) -> None:
        raise Exception("libEGL.so.1 not loaded")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    monkeypatch.setattr(render, "context", render.create_context)
    code, _, err = run(shared_meshes / "cube.obj", tmp_path / "cube.png", "--size", 16, 16)
    assert code == 1 and err.count("\n") == 1
    assert "libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri" in err
    assert not list(tmp_path.iterdir())
