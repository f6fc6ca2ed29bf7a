"""Turn library faults into one-line CLI errors.

:func:`handle_errors` wraps a command callback:

* :class:`tcstereo_cli.errors.TcstereoError` -> ``click.ClickException``
  (``Error: <one line>``, exit 1);
* ``OSError`` escaping the library (e.g. a disk filling up) -> the same, naming the file;
* ``KeyboardInterrupt`` -> ``interrupted`` on stderr and exit 130 (128 + SIGINT),
  without click's ``Aborted!`` or a traceback; SIGTERM (``kill``, ``timeout``, a job
  scheduler) is taken as Ctrl-C, so a command records where it stopped before it exits
  (143, 128 + SIGTERM);
* ``BrokenPipeError`` of stdout (its reader went away, as in ``tcstereo eval ... | head``)
  -> exit 141 (128 + SIGPIPE) without a message, as command-line tools do; of another
  pipe -> an error line like any ``OSError``.
"""

from __future__ import annotations

import functools
import os
import select
import signal
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import click

from tcstereo_cli.errors import TcstereoError

__all__ = ["EXIT_BROKEN_PIPE", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "handle_errors", "interrupted", "one_line"]

EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141
EXIT_TERMINATED = 143
F = TypeVar("F", bound=Callable[..., Any])


def one_line(text: str) -> str:
    """``text`` with its line breaks and runs of spaces collapsed to single spaces."""
    return " ".join(str(text).split())


def interrupted() -> click.exceptions.Exit:
    """Say ``interrupted`` on stderr; returns the exit (130) to raise, as :func:`handle_errors` does
    for Ctrl-C (for the moments before a command's own handler is in place)."""
    click.echo("interrupted", err=True)
    return click.exceptions.Exit(EXIT_INTERRUPTED)


def _stdout_is_broken() -> bool:
    """Whether stdout's reader has gone away: its pipe polls as an error (POSIX), or, for a
    stdout that is no file descriptor, a flush fails."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, ValueError, OSError):
        fd = None
    if fd is not None and hasattr(select, "poll"):
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(events & select.POLLERR for _, events in poller.poll(0))
    try:
        sys.stdout.flush()
    except (BrokenPipeError, ValueError):
        return True
    return False


def handle_errors(f: F) -> F:
    """Decorator for click command callbacks (put it below ``@click.command``)."""

    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        terminated: list[int] = []

        def on_term(signum: int, frame: Any) -> None:
            terminated.append(signum)
            raise KeyboardInterrupt

        try:
            previous = signal.signal(signal.SIGTERM, on_term)
        except ValueError:  # not the main thread: leave signals alone
            previous = None
        try:
            return f(*args, **kwargs)
        except KeyboardInterrupt:
            click.echo("terminated" if terminated else "interrupted", err=True)
            raise click.exceptions.Exit(EXIT_TERMINATED if terminated else EXIT_INTERRUPTED) from None
        except TcstereoError as err:
            raise click.ClickException(one_line(str(err))) from None
        except OSError as err:
            if isinstance(err, BrokenPipeError) and _stdout_is_broken():  # another pipe: an error below
                try:  # Python's own flush of stdout at exit would fail on the closed pipe again
                    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
                except (OSError, ValueError, AttributeError):
                    pass  # not a file descriptor (click's test runner)
                raise click.exceptions.Exit(EXIT_BROKEN_PIPE) from None
            where = f"{err.filename}: " if err.filename else ""
            raise click.ClickException(one_line(f"{where}{err.strerror or err}")) from None
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)

    return wrapper  # type: ignore[return-value]
