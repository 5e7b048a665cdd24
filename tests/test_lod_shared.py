"""A level-of-detail chain loads and refines its input once (meshprep.simplify.simplify_levels)
and gives every level exactly what simplifying the input alone within its budget gives."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main

from meshprep.lod import lod_path, simplify_chain
from meshprep.pipeline import RefineSettings
from meshprep.simplify import simplify_file, simplify_levels

SOURCES = {"spot": "spot.obj",
           "rigged": "gltf-samples/RiggedSimple/glTF-Binary/RiggedSimple.glb"}


@pytest.mark.parametrize("name,suffix", [("spot", ".ply"), ("rigged", ".glb")])
def test_each_level_is_what_simplify_alone_gives_it(shared_meshes, tmp_path, name, suffix):
    source, settings = shared_meshes / SOURCES[name], RefineSettings(theta=0.875)
    budgets = ["0.1%", "0.5%", "2%"]
    target = tmp_path / f"chain{suffix}"
    chain = simplify_chain(source, target, settings, budgets, separate=True)
    assert chain["layout"] == "files"
    for level, budget in enumerate(budgets):
        alone = tmp_path / f"alone{level}{suffix}"
        report = simplify_file(source, alone, settings, budget)
        assert lod_path(target, level).read_bytes() == alone.read_bytes()
        mine = chain["levels"][level]
        for key in ("faces_out", "vertices_out", "refined", "theta_achieved", "max_distance",
                    "distance_bound", "poses"):
            assert mine[key] == report[key], key
    # the MSFT_lod file holds the same levels (each level's GLB in memory, merged)
    merged = simplify_chain(source, tmp_path / "chain.glb", settings, budgets)
    assert [r["faces_out"] for r in merged["levels"]] == [r["faces_out"] for r in chain["levels"]]


def test_levels_in_memory_match_and_the_refinement_is_shared(shared_meshes, tmp_path,
                                                             monkeypatch):
    import meshprep.simplify as simplify

    calls = []
    refiner = simplify.scene_refiner

    def counted(*args, **kwargs):
        calls.append(1)
        return refiner(*args, **kwargs)

    source, settings = shared_meshes / "spot.obj", RefineSettings(theta=0.875)
    targets = [tmp_path / f"l{k}.glb" for k in range(3)]
    monkeypatch.setattr(simplify, "scene_refiner", counted)
    reports = simplify_levels(source, [(t, b, None) for t, b in zip(targets, ["0.1%", "1%", "3%"])],
                              settings, unwritten=True)
    assert len(calls) == 1 and not any(t.exists() for t in targets)
    monkeypatch.setattr(simplify, "scene_refiner", refiner)
    for target, budget, report in zip(targets, ["0.1%", "1%", "3%"], reports):
        alone = simplify_file(source, target, settings, budget, unwritten=True)
        assert report["files"] == alone["files"]


def test_a_chain_names_its_error_in_one_line_and_writes_nothing(shared_meshes, tmp_path):
    target = tmp_path / "spot.glb"
    result = CliRunner().invoke(main, ["simplify", str(shared_meshes / "spot.obj"), str(target),
                                       "--theta", "auto", "--lod", "0.1%,1%"])
    assert result.exit_code == 1 and "a number for Θ" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not list(tmp_path.iterdir())
