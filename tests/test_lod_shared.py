"""A level-of-detail chain loads and refines its input once (meshprep.simplify.simplify_levels)
and gives every level exactly what simplifying the input alone within its budget gives."""

from __future__ import annotations

import importlib
import json

import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main

from meshprep.check import check_file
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


@pytest.fixture
def refinements(monkeypatch) -> list[float]:
    """The Θ of every refinement simplify makes (its scene_refiner's calls), in order."""
    simplify = importlib.import_module("meshprep.simplify")  # (meshprep.simplify: the API function)

    calls: list[float] = []
    refiner = simplify.scene_refiner

    def counted(*args, **kwargs):
        calls.append(args[1].theta)
        return refiner(*args, **kwargs)

    monkeypatch.setattr(simplify, "scene_refiner", counted)
    return calls


def test_levels_in_memory_match_and_the_refinement_is_shared(shared_meshes, tmp_path,
                                                             refinements):
    source, settings = shared_meshes / "spot.obj", RefineSettings(theta=0.875)
    targets = [tmp_path / f"l{k}.glb" for k in range(3)]
    budgets = ["0.1%", "1%", "3%"]
    reports = simplify_levels(source, [(t, b, None) for t, b in zip(targets, budgets)],
                              settings, unwritten=True)
    assert refinements == [0.875] and not any(t.exists() for t in targets)
    for target, budget, report in zip(targets, budgets, reports):
        alone = simplify_file(source, target, settings, budget, unwritten=True)  # refines anew
        assert report["files"] == alone["files"]
    assert refinements == [0.875] * 4


def test_a_chain_names_its_error_in_one_line_and_writes_nothing(shared_meshes, tmp_path):
    target = tmp_path / "spot.glb"
    result = CliRunner().invoke(main, ["simplify", str(shared_meshes / "spot.obj"), str(target),
                                       "--theta", "auto", "--lod", "0.1%,1%"])
    assert result.exit_code == 1 and "a number for Θ" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not list(tmp_path.iterdir())


def test_a_theta_per_level_tags_each_level_with_its_own(shared_meshes, tmp_path):
    source = shared_meshes / "spot.obj"
    one = simplify_chain(source, tmp_path / "one.glb", RefineSettings(theta=31 / 32),
                         ["0.1%", "2%"])
    result = CliRunner().invoke(main, ["simplify", str(source), str(tmp_path / "two.glb"),
                                       "--theta", "31/32", "--lod", "0.1%,2%",
                                       "--lod-theta", "31/32,7/8", "--json"])
    assert result.exit_code == 0, result.output
    two = json.loads(result.output)
    assert [r["theta"] for r in two["levels"]] == [31 / 32, 0.875]
    assert two["levels"][0]["faces_out"] == one["levels"][0]["faces_out"]
    assert two["levels"][1]["faces_out"] < one["levels"][1]["faces_out"]  # looser: coarser
    checked = check_file(tmp_path / "two.glb")
    assert checked["ok"]
    tags = {e["lod"]["level"]: e["theta"] for e in checked["meshes"]}
    assert tags[0] >= 31 / 32 > tags[1] >= 0.875
    for level, (budget, theta) in enumerate([("0.1%", 31 / 32), ("2%", 0.875)]):
        alone = simplify_file(source, tmp_path / f"alone{level}.glb", RefineSettings(theta=theta),
                              budget, unwritten=True)
        assert alone["faces_out"] == two["levels"][level]["faces_out"]
        assert alone["theta_achieved"] == tags[level]


@pytest.mark.parametrize("args,message", [
    (["--lod", "0.1%,2%", "--lod-theta", "0.9"], "1 Θ for 2 levels"),
    (["--lod", "0.1%,2%", "--lod-theta", "0.9,0.8,0.7"], "3 Θ for 2 levels"),
    (["--lod", "0.1%,2%", "--lod-theta", "0.9,x"], "not a list of numbers"),
    (["--lod", "0.1%,2%", "--lod-theta", "0.9,auto"], "not a list of numbers"),
    (["--lod", "0.1%,2%", "--lod-theta", "0.9,2"], "not a number in [-1, 1]"),
    (["--lod", "0.1%,2%", "--lod-theta", "0.9,nan"], "not a number in [-1, 1]"),
    (["--max-distance", "1%", "--lod-theta", "0.9"], "--lod-theta needs --lod")])
def test_a_bad_theta_list_is_a_one_line_error_and_writes_nothing(shared_meshes, tmp_path, args,
                                                                 message):
    result = CliRunner().invoke(main, ["simplify", str(shared_meshes / "spot.obj"),
                                       str(tmp_path / "o.glb"), "--theta", "0.875", *args])
    assert result.exit_code == 1 and message in result.output
    assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert not list(tmp_path.iterdir())


def test_levels_of_one_theta_share_one_refinement(shared_meshes, tmp_path, refinements):
    simplify_chain(shared_meshes / "spot.obj", tmp_path / "c.glb", RefineSettings(theta=0.9),
                   ["0.1%", "0.5%", "2%"], thetas=[31 / 32, 0.875, 0.875])
    assert refinements == [31 / 32, 0.875]


@pytest.mark.parametrize("budgets,before", [("1%,0.1%", True), ("0.01,0.001", True),
                                            ("1%,0.0001", False)])
def test_budgets_out_of_order_are_refused_before_any_work_where_they_compare(
        shared_meshes, tmp_path, monkeypatch, budgets, before):
    """Budgets of one kind compare as given; a share against a length needs the input's
    diagonal, so a mixed list is refused after the levels are made (nothing written)."""
    import meshprep.lod as lod

    made = []
    levels = lod.simplify_levels
    monkeypatch.setattr(lod, "simplify_levels", lambda *a, **k: made.append(1) or levels(*a, **k))
    result = CliRunner().invoke(main, ["simplify", str(shared_meshes / "spot.obj"),
                                       str(tmp_path / "o.glb"), "--theta", "0.875", "--lod", budgets])
    assert result.exit_code == 1 and "must increase" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not list(tmp_path.iterdir())
    assert bool(made) != before
