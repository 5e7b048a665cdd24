"""``python -m meshprep_cli``: the same as the ``meshprep`` command."""

import sys

try:
    from meshprep_cli.commands import run

    run()
except KeyboardInterrupt:  # Ctrl-C while starting up: nothing was written yet
    print("meshprep: interrupted", file=sys.stderr)
    sys.exit(130)
