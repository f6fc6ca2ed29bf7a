"""Ctrl-C at the end of a stopped training run: once its checkpoint is saved, the last small
files (curves.png, summary.json) are written whatever Ctrl-C comes; and once a second Ctrl-C
aborts, a third does not raise again while the abort unwinds."""

from __future__ import annotations

import json
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from tcstereo_cli.train import loop
from tcstereo_cli.train.loop import StopFlag, _stop_on_signals, train
from test_train_loop import _config, seq_dir  # noqa: F401  (the tiny settings and the sequence fixture)


class _ReachedTheCaller(Exception):
    """A Ctrl-C that the training loop let through to the handler of its caller."""


@pytest.fixture
def caller_handler() -> Iterator[list[int]]:
    """The test's own SIGINT handler in place of pytest's, so that a Ctrl-C reaching it fails the
    test (rather than stopping the session); the signals it saw."""
    seen: list[int] = []

    def handler(signum: int, frame: object) -> None:
        seen.append(signum)
        raise _ReachedTheCaller

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, old)


def test_a_ctrl_c_while_a_stopped_run_writes_its_last_files_changes_nothing(
        tmp_path: Path, seq_dir: Path, caller_handler: list[int], monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: F811
    real_plot = loop.plot_curves
    plots: list[Path] = []

    def plot_then_ctrl_c(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, after the loop stopped and saved
        plots.append(args[2])
        return real_plot(*args, **kwargs)

    monkeypatch.setattr(loop, "plot_curves", plot_then_ctrl_c)
    out = tmp_path / "run"
    result = train(_config(seq_dir, steps=4), out, quiet=True,
                   on_step=lambda step, rec: os.kill(os.getpid(), signal.SIGINT) if step == 1 else None)
    assert result.interrupted and result.step == 1
    assert plots == [out / "curves.png"] and (out / "curves.png").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["step"] == 1 and summary["interrupted"] is True
    assert caller_handler == []
    with pytest.raises(_ReachedTheCaller):  # and the caller's handler is back in place
        os.kill(os.getpid(), signal.SIGINT)


def test_a_third_ctrl_c_while_the_abort_unwinds_is_ignored(caller_handler: list[int]) -> None:
    flag = StopFlag()
    with _stop_on_signals(flag):
        os.kill(os.getpid(), signal.SIGINT)  # the first: stop after the step
        assert flag.requested and flag.signum == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)  # the second: abort
        try:
            os.kill(os.getpid(), signal.SIGINT)  # the third, while the abort unwinds: nothing
            os.kill(os.getpid(), signal.SIGTERM)  # nor a SIGTERM
        except KeyboardInterrupt:
            pytest.fail("a Ctrl-C after the one that aborted raised again")
    assert caller_handler == []


def test_a_ctrl_c_the_process_was_started_ignoring_stays_ignored_by_the_loop() -> None:
    """A train started in the background of a script (SIGINT ignored) stopped on the Ctrl-C meant
    for the script's foreground step."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        flag = StopFlag()
        with _stop_on_signals(flag):
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            assert not flag.requested
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)
