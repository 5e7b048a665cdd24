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


def out_of_memory(path: object | None) -> MeshprepError:
    """The one line for an allocation refused while working on ``path`` (a file whose
    data, decompressed, is larger than the memory left), with the memory available now."""
    from meshprep.refine.limits import available_memory  # (errors is imported by everything)

    message = f"ran out of memory ({available_memory() / 2**30:.2f} GiB available now)"
    return MeshprepError(f"{path}: {message}" if path else message)
