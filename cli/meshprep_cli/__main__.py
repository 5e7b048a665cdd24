"""``python -m meshprep_cli``: the same as the ``meshprep`` command."""

from meshprep_cli.commands import main

main()
