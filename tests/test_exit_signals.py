"""How a command ends when Ctrl-C (SIGINT) or SIGTERM comes at the wrong moment: once its
outcome is decided (its work completed, or it is ending on an interrupt) a further signal
prints no traceback and changes nothing it reports.

The process tests run ``python -m tcstereo_cli`` (the real entry point) through a small
wrapper that sends the process its own signals at exact moments, so nothing depends on timing.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.errors import EXIT_INTERRUPTED, EXIT_TERMINATED, handle_errors

#: ``python signals_at.py SPEC ARGS...`` is ``python -m tcstereo_cli ARGS...`` that sends itself
#: the signals of SPEC (``SIGINT@MOMENT,SIGTERM@MOMENT``), each once and in that order, at its moment
_SIGNALS_AT = '''
import atexit, os, runpy, shutil, signal, sys
import click, click.core

pending = [tuple(item.split("@", 1)) for item in sys.argv.pop(1).split(",")]


def at(moment):
    """Send the next signal of SPEC if ``moment`` is its moment (noted in ``sent`` beside this file)."""
    if pending and pending[0][1] == moment:
        name = pending.pop(0)[0]
        with open(os.path.join(os.path.dirname(__file__), "sent"), "a") as note:
            note.write(f"{name}@{moment}\\n")
        os.kill(os.getpid(), getattr(signal, name))


echo = click.echo
def echo_then(message=None, *args, **kwargs):  # "echo=TEXT": a line starting with TEXT was echoed
    echo(message, *args, **kwargs)
    if isinstance(message, str):
        for _, moment in pending[:1]:
            if moment.startswith("echo=") and message.lstrip("\\r").startswith(moment[5:]):
                at(moment)
click.echo = echo_then

rmtree = shutil.rmtree
def rmtree_after(*args, **kwargs):  # "cleanup": a temporary folder is about to be removed
    at("cleanup")
    return rmtree(*args, **kwargs)
shutil.rmtree = rmtree_after

invoke = click.core.Command.invoke
def invoke_then(self, ctx):  # "returned": the command's callback returned
    result = invoke(self, ctx)
    if not isinstance(self, click.Group):
        at("returned")
    return result
click.core.Command.invoke = invoke_then

import torch  # noqa: F401  torch's atexit hooks are in place: "exit" comes before them
atexit.register(at, "exit")
sys.argv[0] = "tcstereo"
runpy.run_module("tcstereo_cli", run_name="__main__", alter_sys=True)
'''


def _tcstereo(work: Path, spec: str, *args: str, sigint: object = signal.SIG_DFL) -> subprocess.CompletedProcess[str]:
    """``tcstereo ARGS`` run in the new folder ``work``, in a process of its own that sends itself
    each signal of ``spec`` (checked: at its moment); started with ``sigint`` for SIGINT (default:
    as from a terminal, whatever this process has) and SIGTERM's default."""

    def dispositions() -> None:
        signal.signal(signal.SIGINT, sigint)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    helper = work.with_name(work.name + "-helper")
    helper.mkdir()
    work.mkdir()
    (helper / "signals_at.py").write_text(_SIGNALS_AT)
    done = subprocess.run([sys.executable, str(helper / "signals_at.py"), spec, *args], capture_output=True,
                          text=True, timeout=300, cwd=work, preexec_fn=dispositions)
    sent = (helper / "sent").read_text().splitlines() if (helper / "sent").exists() else []
    assert sent == spec.split(","), (sent, done.returncode, done.stderr)
    return done


def _quiet(done: subprocess.CompletedProcess[str]) -> None:
    """No traceback and no note of an exception ignored at exit."""
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr


@pytest.mark.parametrize(("signame", "moment"), [("SIGINT", "returned"), ("SIGINT", "exit")])
def test_a_signal_after_a_complete_run_leaves_it_complete_and_exit_0(stereo_sequence, tmp_path, moment, signame):
    """A run that wrote everything and printed its summary exited 130 ``interrupted`` on a Ctrl-C
    right after, and printed a traceback (from an atexit hook, torch's) on one while the process
    exited; it is complete, and exits 0 as such."""
    out = tmp_path / "run"
    done = _tcstereo(tmp_path / "work", f"{signame}@{moment}", "run", str(stereo_sequence.left), str(stereo_sequence.right),
                     "--calib", str(stereo_sequence.calib), "-o", str(out), "--method", "sgbm", "--max-disp", "16",
                     "-q", "--no-video")
    assert done.returncode == 0, (done.returncode, done.stderr)
    _quiet(done)
    assert "interrupted" not in done.stderr and "terminated" not in done.stderr
    assert done.stdout.splitlines()[-1].startswith("report:")
    assert json.loads((out / "run.json").read_text())["complete"] is True


@pytest.mark.parametrize(("first", "second", "said", "code"), [
    ("SIGINT", "SIGINT@cleanup", "interrupted", EXIT_INTERRUPTED),
    ("SIGTERM", "SIGTERM@exit", "terminated", EXIT_TERMINATED),
])
def test_a_second_signal_while_an_interrupted_command_ends_changes_nothing(tmp_path, first, second, said, code):
    """A Ctrl-C pressed twice: the second, while synth removed its hidden folder, cut that short
    and left the folder; a second SIGTERM while the process exited killed it (no exit 143)."""
    done = _tcstereo(tmp_path / "work", f"{first}@echo=rendered 1/,{second}", "synth", "seq", "--frames", "2",
                     "--size", "64x48", "--no-video")
    assert done.returncode == code, (done.returncode, done.stderr)
    _quiet(done)
    assert done.stderr.count(said) == 1 and done.stderr.rstrip().endswith(said), done.stderr
    assert "interrupted" not in done.stderr.replace(said, "") and "terminated" not in done.stderr.replace(said, "")
    assert list((tmp_path / "work").iterdir()) == []  # no sequence, no hidden folder


def test_a_ctrl_c_the_process_was_started_ignoring_stays_ignored(tmp_path):
    """A background job of a script starts with SIGINT ignored (a Ctrl-C at the terminal is not
    for it): tcstereo keeps it so, as it did before it handled SIGINT itself."""
    done = _tcstereo(tmp_path / "work", "SIGINT@echo=rendered 1/", "synth", "seq", "--frames", "2", "--size",
                     "64x48", "--no-video", sigint=signal.SIG_IGN)
    assert done.returncode == 0 and "interrupted" not in done.stderr, (done.returncode, done.stderr)
    assert done.stdout.startswith("wrote 2 frames")


def test_in_process_a_second_signal_while_a_command_unwinds_is_ignored_and_the_handlers_are_put_back() -> None:
    """Under click's test runner (the caller's process): a second Ctrl-C, or a SIGTERM, while the
    first Ctrl-C unwinds cut the clean-up short; now the clean-up runs, the first signal is the
    one said, and both handlers are the caller's again."""
    cleaned: list[str] = []

    @click.command()
    @handle_errors
    def command() -> None:
        try:
            signal.raise_signal(signal.SIGINT)
        finally:
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGTERM)
            cleaned.append("yes")

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    res = CliRunner().invoke(command, [])
    assert res.exit_code == EXIT_INTERRUPTED and res.output.strip() == "interrupted" and cleaned == ["yes"]
    assert {s: signal.getsignal(s) for s in before} == before


def test_in_process_a_signal_while_an_interrupt_from_elsewhere_is_handled_is_ignored() -> None:
    """train's own handler raises ``KeyboardInterrupt`` on a second Ctrl-C; a SIGTERM during the
    clean-up after it was taken as one more interrupt (``terminated``, the clean-up cut short)."""
    cleaned: list[str] = []

    @click.command()
    @handle_errors
    def command() -> None:
        try:
            raise KeyboardInterrupt
        finally:
            os.kill(os.getpid(), signal.SIGTERM)
            signal.raise_signal(signal.SIGINT)
            cleaned.append("yes")

    res = CliRunner().invoke(command, [])
    assert res.exit_code == EXIT_INTERRUPTED and res.output.strip() == "interrupted" and cleaned == ["yes"]


def test_a_sigterm_while_an_interrupted_command_stops_ends_it_at_once(tmp_path):
    """Once interrupted, both signals were ignored to the end: a clean-up that hung (a stalled file
    system) could be stopped by nothing but kill -9. A SIGTERM while the command stops (or a third
    Ctrl-C) now ends the process by the signal's default action."""
    done = _tcstereo(tmp_path / "work", "SIGINT@echo=rendered 1/,SIGTERM@cleanup", "synth", "seq", "--frames", "2",
                     "--size", "64x48", "--no-video")
    assert done.returncode == -signal.SIGTERM, (done.returncode, done.stderr)
    assert done.stderr.rstrip().endswith("stopped at once, its clean-up cut short"), done.stderr


def test_cli_called_in_a_process_of_its_own_leaves_its_signal_handlers_alone() -> None:
    """cli() called from a script or a notebook set SIGINT and SIGTERM to be ignored for the rest of
    that process (and the programs it starts): only the tcstereo program (main) takes them over."""
    from tcstereo_cli.cli.main import cli

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with pytest.raises(SystemExit) as ended:
            cli(["info"])
        assert ended.value.code == 0
        assert {s: signal.getsignal(s) for s in before} == before
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def test_main_in_a_process_of_its_own_leaves_no_handler_of_its_program_behind() -> None:
    """main() called by a launcher or a notebook left its decided handler in place, which every later
    in-process cli() call then took as its own (already decided, so never interrupted)."""
    from tcstereo_cli.cli import errors
    from tcstereo_cli.cli.main import main

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with pytest.raises(SystemExit) as ended:
            main(["info"], "tcstereo")
        assert ended.value.code == 0 and errors._program is None
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
