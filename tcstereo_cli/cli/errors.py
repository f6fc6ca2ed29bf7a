"""Turn library faults into one-line CLI errors.

:func:`handle_errors` wraps a command callback:

* :class:`tcstereo_cli.errors.TcstereoError` -> ``click.ClickException``
  (``Error: <one line>``, exit 1);
* ``OSError`` escaping the library (e.g. a disk filling up) -> the same, naming the file;
* ``KeyboardInterrupt`` -> ``interrupted`` on stderr and exit 130 (128 + SIGINT),
  without click's ``Aborted!`` or a traceback.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import click

from tcstereo_cli.errors import TcstereoError

__all__ = ["EXIT_INTERRUPTED", "handle_errors", "one_line"]

EXIT_INTERRUPTED = 130
F = TypeVar("F", bound=Callable[..., Any])


def one_line(text: str) -> str:
    """``text`` with its line breaks and runs of spaces collapsed to single spaces."""
    return " ".join(str(text).split())


def handle_errors(f: F) -> F:
    """Decorator for click command callbacks (put it below ``@click.command``)."""

    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return f(*args, **kwargs)
        except TcstereoError as err:
            raise click.ClickException(one_line(str(err))) from None
        except OSError as err:
            where = f"{err.filename}: " if err.filename else ""
            raise click.ClickException(one_line(f"{where}{err.strerror or err}")) from None
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            raise click.exceptions.Exit(EXIT_INTERRUPTED) from None

    return wrapper  # type: ignore[return-value]
