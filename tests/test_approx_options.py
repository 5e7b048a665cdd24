"""One way to write a number across the CLI, and every fixed set of values a choice."""

from __future__ import annotations

import click
import pytest
import trimesh
from click.testing import CliRunner
from meshprep_cli import options
from meshprep_cli.commands import main

#: Parameter names that take a Θ, and those that take an error budget.
THETA_PARAMS = {"theta", "thetas", "render_theta"}
ERROR_PARAMS = {"max_error"}


def all_params():
    for name, command in sorted(main.commands.items()):
        for param in command.params:
            yield name, param


@pytest.mark.parametrize(
    "text, percent, value",
    [
        ("0.96875", False, 0.96875),
        ("31/32", False, 0.96875),
        (" 31 / 32 ", False, 0.96875),
        ("-1/2", False, -0.5),
        ("1e-3", False, 0.001),
        ("0.5/255", True, 0.5 / 255),
        ("4%", True, 0.04),
        ("1/2%", True, 0.005),
        ("0.5 %", True, 0.005),
    ],
)
def test_parse_number(text, percent, value):
    assert options.parse_number(text, percent=percent) == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize("text, percent", [("4%", False), ("abc", True), ("1/0", True),
                                           ("1/2/3", False), ("", False)])
def test_parse_number_refuses(text, percent):
    with pytest.raises((ValueError, ZeroDivisionError)):
        options.parse_number(text, percent=percent)


def test_every_theta_and_error_option_uses_the_one_parser():
    seen = set()
    for command, param in all_params():
        if param.name in THETA_PARAMS:
            # refine and batch also take 'auto', then the one parser
            inner = getattr(param.type, "inner", param.type)
            assert inner is options.THETA, (command, param.name)
            seen.add(command)
        if param.name in ERROR_PARAMS:
            assert param.type is options.ERROR, (command, param.name)
    assert {"coeffs", "refine", "batch", "inspect", "compare"} <= seen


def test_every_fixed_set_of_values_is_a_choice_shown_in_help():
    """Options whose values are names (method, domain, format, ...) are click.Choice."""
    named = {"method", "domain", "fmt", "suffix", "position", "shader"}
    found = 0
    for command, param in all_params():
        if param.name in named:
            assert isinstance(param.type, click.Choice), (command, param.name)
            help_text = CliRunner().invoke(main, [command, "--help"]).output
            listed = "[" + "|".join(param.type.choices) + "]"
            assert listed in " ".join(help_text.split()), (command, param.name)
            found += 1
    assert found >= 10


@pytest.mark.parametrize("command", ["inspect", "refine"])
def test_theta_fractions_reach_other_commands(command, tmp_path):
    source = tmp_path / "box.ply"
    trimesh.creation.icosphere(subdivisions=1).export(source)
    args = [command, str(source), "--theta", "7/8", "--json"]
    if command == "refine":
        args[2:2] = [str(tmp_path / "out.ply")]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert "0.875" in result.output
