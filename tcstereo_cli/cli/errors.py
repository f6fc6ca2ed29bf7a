"""Turn library faults into one-line CLI errors.

:func:`handle_errors` wraps a command callback:

* :class:`tcstereo_cli.errors.TcstereoError` -> ``click.ClickException``
  (``Error: <one line>``, exit 1);
* ``OSError`` escaping the library (e.g. a disk filling up) -> the same, naming the file;
* ``KeyboardInterrupt`` -> ``interrupted`` on stderr and exit 130 (128 + SIGINT),
  without click's ``Aborted!`` or a traceback; SIGTERM (``kill``, ``timeout``, a job
  scheduler) is taken as Ctrl-C, so a command records where it stopped before it exits
  (143, 128 + SIGTERM, said ``terminated``);
* ``BrokenPipeError`` of stdout (its reader went away, as in ``tcstereo eval ... | head``)
  -> exit 141 (128 + SIGPIPE) without a message, as command-line tools do; of another
  pipe -> an error line like any ``OSError``.

While a command stops after the first signal, a second Ctrl-C is ignored, so that a double
press does not cut its clean-up short; a third, or a SIGTERM, ends the ``tcstereo`` process at
once (a clean-up that hangs can be stopped). Once its outcome is decided -- its callback
returned or raised -- a further Ctrl-C or SIGTERM changes nothing: one that comes while the
process exits prints no traceback (from torch's atexit hooks) and leaves the exit status that
of the work. In the ``tcstereo`` process itself (:func:`program_signals`, entered by
:func:`tcstereo_cli.cli.main.main`) both signals are then ignored up to its end; under click's
test runner the handlers are put back when the command returns.
"""

from __future__ import annotations

import contextlib
import functools
import os
import select
import signal
import sys
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import click

from tcstereo_cli.errors import TcstereoError

__all__ = ["EXIT_BROKEN_PIPE", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "handle_errors", "interrupted", "one_line",
           "program_signals"]

EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141
EXIT_TERMINATED = 143
F = TypeVar("F", bound=Callable[..., Any])


def one_line(text: str) -> str:
    """``text`` with its line breaks and runs of spaces collapsed to single spaces."""
    return " ".join(str(text).split())


_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _set_handlers(handler: Any, signums: tuple[int, ...] = _SIGNALS) -> dict[int, Any] | None:
    """Handle ``signums`` (SIGINT and SIGTERM) with ``handler``; returns the handlers it replaced,
    or None off the main thread, where Python sets no handler (signals are then left alone)."""
    try:
        return {signum: signal.signal(signum, handler) for signum in signums}
    except ValueError:
        return None


class _Interrupts:
    """The SIGINT / SIGTERM handler of a command: the first signal interrupts it (a
    ``KeyboardInterrupt``; SIGTERM is taken as Ctrl-C). While it stops (that interrupt, or one
    being handled already, as train's second Ctrl-C, unwinds through the clean-up) a second
    Ctrl-C is ignored, so that a double press does not cut the clean-up short; in the program
    itself a third Ctrl-C, or a SIGTERM, ends it at once, by the signal's own default action
    (a clean-up that hangs, on a stalled file system, can still be stopped without ``kill -9``).
    Once its outcome is decided (:meth:`decide`) later ones do nothing."""

    def __init__(self, program: bool) -> None:
        #: the tcstereo process itself (:func:`program_signals`): a decided outcome ignores both
        #: signals up to the exit (SIG_IGN, which holds through all of the interpreter's shutdown)
        self.program = program
        #: the signal that interrupted the command (``signal.SIGINT`` / ``SIGTERM``), None if none did
        self.signum: int | None = None
        self.decided = False
        self._ignored = 0  # Ctrl-Cs ignored while the command stops

    def __call__(self, signum: int, frame: Any) -> None:
        if self.decided:
            return
        if self.signum is None and not isinstance(sys.exc_info()[1], KeyboardInterrupt):
            self.signum = signum
            raise KeyboardInterrupt
        if self.program and (signum != signal.SIGINT or self._ignored >= 1):
            try:  # on a line of its own, and the cursor a progress bar hid shown again
                os.write(2, (b"\x1b[?25h" if os.isatty(2) else b"") + b"\nstopped at once, its clean-up cut short\n")
            except OSError:
                pass
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        self._ignored += 1

    def decide(self) -> None:
        """The command's outcome is decided (it returned, or has raised what ends it): from now on
        SIGINT and SIGTERM change nothing."""
        self.decided = True
        if self.program:
            _set_handlers(signal.SIG_IGN)

    def stopped(self) -> click.exceptions.Exit:
        """Say ``interrupted`` (``terminated`` for a SIGTERM) on stderr; returns the exit (130, 143) to raise."""
        self.decide()
        terminated = self.signum == signal.SIGTERM
        click.echo("terminated" if terminated else "interrupted", err=True)
        return click.exceptions.Exit(EXIT_TERMINATED if terminated else EXIT_INTERRUPTED)


#: the handler of the tcstereo process (:func:`program_signals`), None outside it (click's test runner)
_program: _Interrupts | None = None


@contextlib.contextmanager
def program_signals() -> Iterator[None]:
    """Run the block as the ``tcstereo`` process itself (its entry point, never click's test
    runner, which runs commands in its caller's process): SIGINT and SIGTERM interrupt the
    command once, and are ignored once its outcome is decided, up to the process's end; they
    are not put back. One that the process was started ignoring (a background job of a
    script) stays ignored."""
    global _program
    _program = _Interrupts(program=True)
    _set_handlers(_program, tuple(s for s in _SIGNALS if signal.getsignal(s) != signal.SIG_IGN))
    try:
        yield
    finally:
        _program.decide()  # both ignored to the exit
        _program = None


def interrupted() -> click.exceptions.Exit:
    """Say ``interrupted`` (``terminated`` for a SIGTERM) on stderr; returns the exit (130, 143)
    to raise, as :func:`handle_errors` does for Ctrl-C (for the moments before a command's own
    handler is in place)."""
    return (_program or _Interrupts(program=False)).stopped()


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
        if _program is not None:  # the process's own handler is in place
            interrupts, previous = _program, None
        else:
            interrupts = _Interrupts(program=False)
            previous = _set_handlers(interrupts)
        try:
            try:
                return f(*args, **kwargs)
            finally:
                interrupts.decide()  # done or ending: what is said below is said whatever comes now
        except KeyboardInterrupt:
            raise interrupts.stopped() from None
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
                for signum, handler in previous.items():
                    signal.signal(signum, signal.SIG_DFL if handler is None else handler)

    return wrapper  # type: ignore[return-value]
