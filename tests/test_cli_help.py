"""Every command has --help with an example."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from meshprep_cli.commands import main


@pytest.mark.parametrize("command", sorted(main.commands))
def test_help_shows_an_example(command):
    result = CliRunner().invoke(main, [command, "--help"])
    assert result.exit_code == 0
    assert "Example:" in result.output and f"meshprep {command}" in result.output


def test_all_commands_are_registered():
    assert set(main.commands) == {"inspect", "refine", "batch", "coeffs", "tables", "plan",
                                  "render", "compare", "report", "check", "simplify"}
