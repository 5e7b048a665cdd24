"""The one exception type the command line turns into a one-line error."""


class MeshprepError(Exception):
    """A problem with the user's input or request, stated in one line.

    Raised by every stage for bad input; the CLI prints ``str(error)`` and exits
    non-zero without a traceback (``--debug`` shows one).
    """
