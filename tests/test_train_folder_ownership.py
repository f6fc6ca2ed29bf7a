"""``tcstereo train``'s run folder: a ``--resume`` reads nothing there before it holds the folder's
lock (a run still writing it is refused by the lock's one line), and the hidden temporaries a run
killed mid-write (SIGKILL, the OOM killer) left are removed once the folder is held."""

from __future__ import annotations

import errno
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from click.testing import CliRunner

from test_train_data import _fake_sequence
from test_train_loop import _config
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.run_folder import FolderLock
from tcstereo_cli.train import loop
from tcstereo_cli.train.loop import train
from test_run_lock_holder import holder_said  # the holder a refusal names on this file system

pytestmark = [pytest.mark.skipif(sys.platform == "win32", reason="no folder lock without fcntl"),
              pytest.mark.usefixtures("one_torch_thread")]

#: what a run killed mid-write leaves, one in each folder a run writes into (names as atomic writes make them)
LEFTOVERS = (".model.tmp-0123abcd.pt", ".curves.tmp-89abcdef.png", "checkpoints/.last.tmp-a7683a99.pt",
             "ema/.model_fp16.tmp-deadbeef.pt")


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("seqs") / "s0"
    _fake_sequence(d, 4)
    return d


@pytest.fixture()
def stopped_run(tmp_path: Path, seq_dir: Path) -> Path:
    """A run of the tiny network stopped at step 2 of 3 (checkpoint written), its folder ``run``."""
    out = tmp_path / "run"
    first = train(_config(seq_dir, steps=2, ckpt_every=1), out, quiet=True)
    assert first.step == 2
    return out


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>")
            for p in sorted(folder.rglob("*"))}


def _leave_leftovers(out: Path) -> list[Path]:
    paths = [out / name for name in LEFTOVERS]
    for path in paths:
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(b"cut short")
    return paths


def _reads(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """The run folders whose training state is read from now on."""
    read: list[Path] = []
    real = loop._read_state
    monkeypatch.setattr(loop, "_read_state", lambda out: read.append(out) or real(out))
    return read


# ----------------------------------------------------------------------------- 1. the lock before any read


def test_a_cli_resume_of_a_folder_in_use_reads_nothing_and_says_the_lock_s_line(stopped_run: Path, monkeypatch) -> None:
    """The CLI read OUT/checkpoints/last.pt (load_run_config) before train took the folder's lock: a
    state that the run holding the folder was replacing was read, and said as unreadable (or its
    settings refused) instead of the folder being in use."""
    out = stopped_run
    state = out / "checkpoints" / "last.pt"
    state.write_bytes(b"PK\x03\x04 half of a checkpoint being written")  # as the other run rewrites it
    before = _snapshot(out)
    read = _reads(monkeypatch)
    lock_line = f"Error: {out} is in use by another {holder_said(out, 'tcstereo train')}; wait for it to finish, or choose another --out\n"
    with FolderLock(out, command="tcstereo train"):  # as another tcstereo train still writing it holds it
        res = CliRunner().invoke(cli, ["train", "--out", str(out), "--resume", "-q"])
        assert (res.exit_code, res.output) == (1, lock_line)
        res = CliRunner().invoke(cli, ["train", "--out", str(out), "--resume", "--crop", "32x32", "-q"])
        assert (res.exit_code, res.output) == (1, lock_line)  # not judged on a state read under another run
    assert read == [] and _snapshot(out) == before


def test_a_library_resume_given_a_function_of_the_settings_calls_it_only_under_the_lock(stopped_run: Path,
                                                                                         monkeypatch) -> None:
    out = stopped_run
    read = _reads(monkeypatch)
    asked: list[int] = []

    def settings(saved: loop.TrainConfig) -> loop.TrainConfig:
        asked.append(saved.steps)
        return replace(saved, steps=3)

    with FolderLock(out, command="tcstereo train"):
        with pytest.raises(OutputError, match=rf"^{out} is in use by another {holder_said(out, 'tcstereo train')}; wait"):
            train(settings, out, resume=True, quiet=True)
    assert read == [] and asked == []
    done = train(settings, out, resume=True, quiet=True)
    assert (done.step, done.config.steps, asked, read) == (3, 3, [2], [out])
    with pytest.raises(TypeError, match="a new run needs its TrainConfig"):
        train(settings, out.parent / "new", quiet=True)
    assert not (out.parent / "new").exists()


def test_a_cli_resume_still_takes_the_saved_settings_with_the_options_given_anew(stopped_run: Path) -> None:
    res = CliRunner().invoke(cli, ["train", "--out", str(stopped_run), "--resume", "--steps", "3", "-q"])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("step 3/3  (")
    res = CliRunner().invoke(cli, ["train", "--out", str(stopped_run / "nothing"), "--resume", "-q"])
    assert res.exit_code == 1 and res.output == (f"Error: {stopped_run / 'nothing' / 'checkpoints' / 'last.pt'}: no "
                                                 "training state to resume (run without --resume first)\n")


def test_a_state_whose_settings_are_bad_is_one_line_under_the_lock_too(stopped_run: Path) -> None:
    import torch

    state = stopped_run / "checkpoints" / "last.pt"
    obj = torch.load(state, weights_only=True)
    obj["config"]["no_such_field"] = 1
    torch.save(obj, state)
    with pytest.raises(InputError, match=r"last\.pt: bad saved config \(unknown TrainConfig fields"):
        train(lambda saved: saved, stopped_run, resume=True, quiet=True)
    res = CliRunner().invoke(cli, ["train", "--out", str(stopped_run), "--resume", "-q"])
    assert res.exit_code == 1 and "last.pt: bad saved config (unknown TrainConfig fields" in res.output


# ----------------------------------------------------------------------------- 2. what a killed run left


def test_a_resume_removes_the_temporaries_a_killed_run_left(stopped_run: Path, seq_dir: Path) -> None:
    leftovers = _leave_leftovers(stopped_run)
    done = train(_config(seq_dir, steps=3, ckpt_every=1), stopped_run, resume=True, quiet=True)
    assert done.step == 3
    assert [p for p in leftovers if p.exists()] == []
    assert (stopped_run / "model.pt").is_file() and (stopped_run / "checkpoints" / "last.pt").is_file()


def test_a_refused_resume_leaves_the_folder_as_it_was(stopped_run: Path, seq_dir: Path) -> None:
    _leave_leftovers(stopped_run)
    before = _snapshot(stopped_run)
    with pytest.raises(InputError, match="--resume: --batch 2, but the run was trained with 1"):
        train(_config(seq_dir, steps=3, batch=2), stopped_run, resume=True, quiet=True)
    assert _snapshot(stopped_run) == before


def test_a_fresh_run_into_a_folder_killed_before_its_first_checkpoint_removes_the_temporary(tmp_path: Path,
                                                                                          seq_dir: Path) -> None:
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "config.json").write_text("from the killed run\n")
    stale = out / "checkpoints" / ".last.tmp-a7683a99.pt"
    stale.write_bytes(b"PK\x03\x04 cut short")
    assert train(_config(seq_dir, steps=1), out, quiet=True).step == 1
    assert not stale.exists() and [p.name for p in (out / "checkpoints").iterdir()] == ["last.pt"]


def test_without_a_lock_the_temporaries_stay_and_a_line_says_so(stopped_run: Path, seq_dir: Path,
                                                                monkeypatch) -> None:
    """A file system that takes no locks cannot tell a killed run's temporaries from another run's."""
    import fcntl

    def no_locks(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    leftovers = _leave_leftovers(stopped_run)
    said: list[str] = []
    done = train(_config(seq_dir, steps=3, ckpt_every=1), stopped_run, resume=True, quiet=True, warn=said.append)
    assert done.step == 3 and all(p.exists() for p in leftovers)
    assert said == [f"{stopped_run} holds hidden temporaries that a killed tcstereo train may have left "
                    "(.curves.tmp-89abcdef.png, .model.tmp-0123abcd.pt, checkpoints/.last.tmp-a7683a99.pt, ...); this "
                    "file system takes no locks, so whether another tcstereo train still writes them cannot be told: "
                    "they are left as they are (delete them once no tcstereo train writes there)"]
