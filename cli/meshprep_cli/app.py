"""The ``meshprep`` command group and the one place errors become one-line messages."""

from __future__ import annotations

import functools
import sys
import traceback
from collections.abc import Callable
from typing import Any

import click

from meshprep import __version__
from meshprep.errors import MeshprepError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="meshprep")
@click.option("--debug", is_flag=True, help="Show a traceback when a command fails.")
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """Make cheap polynomial normalization of interpolated normals safe.

    \b
    Example:
      meshprep inspect examples/spot.obj --theta 0.96875
    """
    ctx.obj = {"debug": debug}


def reports_errors(command: Callable[..., Any]) -> Callable[..., Any]:
    """Turn any failure inside ``command`` into ``meshprep: error: ...`` and exit 1.

    A :class:`MeshprepError` is the user's problem and is printed as it is; anything
    else is a bug and is printed with its type. ``meshprep --debug`` re-raises.
    """

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except (click.exceptions.Exit, click.Abort, click.UsageError):
            raise
        except Exception as error:  # noqa: BLE001 - every failure becomes one line
            ctx = click.get_current_context(silent=True)
            if ctx is not None and (ctx.find_root().obj or {}).get("debug"):
                traceback.print_exc()
            message = str(error) if isinstance(error, MeshprepError) else (
                f"internal error: {type(error).__name__}: {error}"
            )
            click.echo(f"meshprep: error: {' '.join(message.split())}", err=True)
            sys.exit(1)

    return wrapper
