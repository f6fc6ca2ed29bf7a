"""Exceptions a user can act on.

Library code raises :class:`TcstereoError` (or a subclass) for bad input and
faults the user can fix; its message is one line that names what is wrong and
where (file, line, frame). The CLI turns it into a one-line error and a
non-zero exit, without a traceback.
"""


class TcstereoError(Exception):
    """A fault the user can act on; ``str(err)`` is a single line."""


class InputError(TcstereoError, ValueError):
    """Malformed, missing or inconsistent input (files, poses, calibration, frames).

    Also a :class:`ValueError`, the type Python code raises for a bad argument, so a library
    caller that catches ``ValueError`` catches it.
    """


class OutputError(TcstereoError):
    """An output that cannot be written (permissions, full disk, ...)."""


class CheckpointError(TcstereoError):
    """A checkpoint that does not fit the model (missing, unexpected or mis-shaped keys)."""
