"""Entry point: the command group with every command module registered on it."""

from meshprep_cli import inspect_cmd  # noqa: F401  (registers its commands)
from meshprep_cli.app import main

__all__ = ["main"]
