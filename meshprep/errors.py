"""The one exception type the command line turns into a one-line error."""


class MeshprepError(Exception):
    """A problem with the user's input or request, stated in one line.

    Raised by every stage for bad input; the CLI prints ``str(error)`` and exits
    non-zero without a traceback (``--debug`` shows one).
    """


def about(path: object, error: Exception, *also: object) -> MeshprepError:
    """``error`` as a :class:`MeshprepError` that names ``path``.

    Library stages that see only arrays raise messages without a file; the pipeline and
    the CLI prefix the file they were working on, unless the message already names it
    (or one of ``also``, e.g. the output it is about).
    """
    message = str(error)
    if any(str(name) in message for name in (path, *also) if name):
        return error if isinstance(error, MeshprepError) else MeshprepError(message)
    return MeshprepError(f"{path}: {message}")
