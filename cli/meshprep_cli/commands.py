"""Entry point: the command group with every command module registered on it."""

from meshprep_cli import (  # noqa: F401  (each module registers its commands)
    approx_cmd,
    batch_cmd,
    check_cmd,
    compare_cmd,
    inspect_cmd,
    plan_cmd,
    refine_cmd,
    render_cmd,
    report_cmd,
    simplify_cmd,
)
from meshprep_cli.app import main, run

__all__ = ["main", "run"]
