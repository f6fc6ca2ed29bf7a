"""A folder refused as in use names what holds it: a ``tcstereo run`` refused by a ``tcstereo train``
said "in use by another tcstereo run", and a train refused by a run "another tcstereo train or run"."""

from __future__ import annotations

import errno
import os
import sys
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from tcstereo_cli import run_folder
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import OutputError
from tcstereo_cli.methods import sgbm
from tcstereo_cli.pipeline import run_sequence
from tcstereo_cli.run_folder import FolderLock
from test_run_lifecycle import _config

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="no folder lock without fcntl")


def holder_said(folder: Path, command: str) -> str:
    """The holder a refusal names for the existing ``folder`` that ``command`` locked: ``command``
    where its file system keeps user extended attributes, else the neutral ``tcstereo command``
    (macOS, NFSv3, an older tmpfs: the name cannot be recorded)."""
    try:
        os.setxattr(folder, "user.tcstereo.probe", b"1")
        os.removexattr(folder, "user.tcstereo.probe")
    except (AttributeError, OSError):
        return "tcstereo command"
    return command


def _needs_attributes(folder: Path) -> None:
    """Skip where the file system of ``folder`` keeps no user extended attributes (the holder's name
    is not recorded there: the refusal says the neutral wording, tested below)."""
    if holder_said(folder, "x") != "x":
        pytest.skip("no user extended attributes here")


def _run_cli(seq, out: Path):
    return CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm",
                                    "--max-disp", "16", "--no-video"])


def test_a_run_into_a_folder_a_train_holds_names_the_train(stereo_sequence, tmp_path):
    seq, out = stereo_sequence, tmp_path / "runs"
    out.mkdir()
    _needs_attributes(out)
    with FolderLock(out, option="--out", command="tcstereo train"):  # as tcstereo train takes it
        result = _run_cli(seq, out)
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert result.output.splitlines()[-1] == (f"Error: {out} is in use by another tcstereo train; wait for it to "
                                              "finish, or choose another -o")
    assert sorted(out.iterdir()) == []
    assert run_folder.HOLDER_ATTRIBUTE not in os.listxattr(out)  # let go: the folder no longer names a holder
    assert _run_cli(seq, out).exit_code == 0


def test_a_train_into_a_folder_a_run_holds_names_the_run(stereo_sequence, tmp_path, monkeypatch):
    """While a run writes its frames, ``tcstereo train --out`` the same folder."""
    from test_train_data import _fake_sequence
    from test_train_loop import _config as train_config
    from tcstereo_cli.train.loop import train

    seq, out = stereo_sequence, tmp_path / "o"
    out.mkdir()
    _needs_attributes(out)
    _fake_sequence(tmp_path / "s0", 4)
    refused: list[str] = []
    real = sgbm.SGBMMethod.step

    def step(self, *args: Any, **kwargs: Any):
        if not refused:
            with pytest.raises(OutputError) as caught:
                train(train_config(tmp_path / "s0", steps=2), out, quiet=True)
            refused.append(str(caught.value))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(sgbm.SGBMMethod, "step", step)
    run_sequence(_config(seq, out))
    assert refused == [f"{out} is in use by another tcstereo run; wait for it to finish, or choose another --out"]
    assert run_folder.HOLDER_ATTRIBUTE not in os.listxattr(out)


def test_a_holder_that_cannot_be_read_is_said_neutrally(stereo_sequence, tmp_path, monkeypatch):
    """A file system without extended attributes (or a holder that records none): the refusal does not
    guess that a run holds the folder."""
    seq, out = stereo_sequence, tmp_path / "o"
    out.mkdir()

    def no_attributes(*args: Any, **kwargs: Any):
        raise OSError(errno.ENOTSUP, "Operation not supported")

    for name in ("getxattr", "setxattr", "removexattr"):
        monkeypatch.setattr(os, name, no_attributes, raising=False)
    with FolderLock(out, option="--out", command="tcstereo train"):
        with pytest.raises(OutputError, match=rf"^{out} is in use by another tcstereo command; wait for it to "
                                              r"finish, or choose another -o$"):
            run_sequence(_config(seq, out))
    assert sorted(out.iterdir()) == []


def test_a_name_left_by_a_holder_killed_outright_is_not_taken_for_the_next_holder_s(stereo_sequence, tmp_path):
    """A train killed outright leaves its name on the folder; a holder that records none takes the folder
    next: a run refused then names no train."""
    seq, out = stereo_sequence, tmp_path / "o"
    out.mkdir()
    _needs_attributes(out)
    os.setxattr(out, run_folder.HOLDER_ATTRIBUTE, b"tcstereo train")  # as the killed train left it
    with FolderLock(out):
        with pytest.raises(OutputError, match=rf"^{out} is in use by another tcstereo command; wait"):
            run_sequence(_config(seq, out))
