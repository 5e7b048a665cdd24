"""The ``meshprep`` command line: a thin click layer over the :mod:`meshprep` library."""
