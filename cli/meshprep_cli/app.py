"""The ``meshprep`` command group and the one place errors become one-line messages."""

from __future__ import annotations

import _thread
import contextlib
import functools
import logging
import os
import signal
import sys
import traceback
import warnings
from collections.abc import Callable
from typing import Any

import click

from meshprep import __version__
from meshprep.errors import MeshprepError, about, out_of_memory


class OneLineErrors(click.Group):
    """The command group, with usage errors as one line: ``meshprep: error: ...`` and exit 2.

    Exit status 2 for a usage error (a bad option or argument) is click's convention; 1
    is for a command that ran and failed.
    """

    def main(self, *args: Any, **kwargs: Any) -> Any:
        kwargs["standalone_mode"] = False
        try:
            code = super().main(*args, **kwargs)
        except click.UsageError as error:
            if type(error).__name__ == "NoArgsIsHelpError":  # no arguments: click shows the help
                error.show()
                sys.exit(error.exit_code)
            command = error.ctx.command_path if error.ctx else "meshprep"
            click.echo(f"meshprep: error: {' '.join(error.format_message().split())} "
                       f"(see '{command} --help')", err=True)
            sys.exit(error.exit_code)
        except click.ClickException as error:
            click.echo(f"meshprep: error: {error.format_message()}", err=True)
            sys.exit(error.exit_code)
        except click.Abort:
            click.echo("meshprep: interrupted", err=True)
            sys.exit(130)
        sys.exit(code if isinstance(code, int) else 0)


def run() -> None:
    """The ``meshprep`` command: :func:`main`, then a quiet way out.

    Once the command has returned its temporaries are gone, but Python still shuts down
    (a batch's pool, ``atexit``). A SIGINT or SIGTERM landing there would print a traceback
    from wherever it landed; it now ends the process as the signal's default does.
    """
    sys.unraisablehook = _deliver_again
    try:
        main()
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_DFL)


def _deliver_again(unraisable: Any) -> None:
    """A Ctrl-C or SIGTERM that lands in a finalizer or a weakref callback, where Python can
    only print a traceback and drop it, is delivered again, to the code that runs next;
    any other exception there is Python's to report."""
    error = unraisable.exc_value
    if isinstance(error, KeyboardInterrupt):
        signum = signal.SIGINT
    elif isinstance(error, SystemExit) and error.code == 128 + signal.SIGTERM:  # (_interrupted)
        signum = signal.SIGTERM
    else:
        sys.__unraisablehook__(unraisable)
        return
    if signal.getsignal(signum) == signal.SIG_DFL:  # shutting down (run): as the default does
        os.kill(os.getpid(), signum)
    # Raised in this hook, it would be dropped again: another thread raises it in the main
    # thread, which holds the GIL until it has left the finalizer.
    _thread.start_new_thread(_thread.interrupt_main, (signum,))


def _interrupted(signum: int, frame: object) -> None:
    """SIGTERM unwinds like Ctrl-C, so that every temporary file is removed on the way out."""
    raise SystemExit(128 + signum)


@click.group(cls=OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="meshprep")
@click.option("--debug", is_flag=True, help="Show a traceback when a command fails.")
@click.option("--allow-outside-uris", is_flag=True,
              help="Let an input read buffers and images outside its own folder tree "
                   "(refused by default: a hostile file could name any file).")
@click.pass_context
def main(ctx: click.Context, debug: bool, allow_outside_uris: bool) -> None:
    """Make cheap polynomial normalization of interpolated normals safe.

    \b
    Example:
      meshprep inspect examples/spot.obj --theta 0.96875
    """
    ctx.obj = {"debug": debug}
    for stream in (sys.stdout, sys.stderr):  # a file name's undecodable bytes print as they are
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="surrogateescape")
    if allow_outside_uris or "meshprep.io.common" in sys.modules:  # --help imports no numpy
        from meshprep.io.common import allow_outside_uris as allow

        allow(allow_outside_uris)
    if not debug:  # a library's own warnings and log lines are not meshprep's one line
        warnings.simplefilter("ignore")
        logging.getLogger("trimesh").setLevel(logging.CRITICAL + 1)
    signal.signal(signal.SIGTERM, _interrupted)
    # Past RLIMIT_FSIZE a write fails with EFBIG (reported like a full disk), not a signal.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def reports_errors(command: Callable[..., Any]) -> Callable[..., Any]:
    """Turn any failure inside ``command`` into ``meshprep: error: ...`` and exit 1.

    A :class:`MeshprepError` is the user's problem and is printed as it is, prefixed with
    the command's file argument when it names none of them; an OS error names its file;
    anything else is a bug and is printed with its type. ``meshprep --debug`` shows the
    traceback.
    """

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except (click.exceptions.Exit, click.Abort, click.UsageError):
            raise
        except KeyboardInterrupt:  # temporary files are gone already; say so in one line
            click.echo("meshprep: interrupted", err=True)
            sys.exit(130)
        except Exception as error:  # noqa: BLE001 - every failure becomes one line
            ctx = click.get_current_context(silent=True)
            if ctx is not None and (ctx.find_root().obj or {}).get("debug"):
                traceback.print_exc()
            files = _file_arguments(ctx) if ctx is not None else []
            if isinstance(error, MeshprepError):
                message = str(about(files[0], error, *files)) if files else str(error)
            elif isinstance(error, OSError):
                name = error.filename or (files[0] if files else "")
                message = f"{name}: {error.strerror or error}"
            elif isinstance(error, MemoryError):
                message = str(out_of_memory(files[0] if files else None))
            else:
                message = f"internal error: {type(error).__name__}: {error}"
                if files:
                    message = f"{files[0]}: {message}"
            click.echo(f"meshprep: error: {' '.join(message.split())}", err=True)
            sys.exit(1)

    return wrapper


def _file_arguments(ctx: click.Context) -> list[str]:
    """The command's path arguments (IN first), as the user wrote them."""
    names = []
    for param in ctx.command.params:
        if isinstance(param, click.Argument):
            values = ctx.params.get(param.name)
            for value in values if isinstance(values, tuple | list) else [values]:
                if isinstance(value, str | os.PathLike):
                    names.append(str(value))
    return names
