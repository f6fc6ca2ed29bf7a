"""Audit 99: two ``tcstereo train`` into one run folder: the second is refused while the first holds it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from test_train_data import _fake_sequence
from test_train_loop import _config
from tcstereo_cli.errors import OutputError
from tcstereo_cli.run_folder import FolderLock
from tcstereo_cli.train.loop import train
from test_run_lock_holder import holder_said  # the holder a refusal names on this file system

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="no folder lock without fcntl")


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>")
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("seqs") / "s0"
    _fake_sequence(d, 4)
    return d


def test_train_into_a_folder_in_use_is_refused_and_runs_once_it_is_free(tmp_path: Path, seq_dir: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    with FolderLock(out, command="tcstereo train"):  # as another tcstereo train writing it holds it
        with pytest.raises(OutputError, match=rf"^{out} is in use by another {holder_said(out, 'tcstereo train')}; wait for it to finish, or choose another --out$"):
            train(_config(seq_dir, steps=2), out, quiet=True)
        assert _snapshot(out) == {}
    done = train(_config(seq_dir, steps=2), out, quiet=True)
    assert done.step == 2 and (out / "checkpoints" / "last.pt").is_file()


def test_resume_of_a_run_in_use_is_refused_and_nothing_changes(tmp_path: Path, seq_dir: Path) -> None:
    out = tmp_path / "run"
    first = train(_config(seq_dir, steps=2, ckpt_every=1), out, quiet=True)
    assert first.step == 2
    before = _snapshot(out)
    with FolderLock(out, command="tcstereo train"):
        with pytest.raises(OutputError, match=rf"^{out} is in use by another {holder_said(out, 'tcstereo train')}; wait"):
            train(_config(seq_dir, steps=4, ckpt_every=1), out, resume=True, quiet=True)
        assert _snapshot(out) == before
    resumed = train(_config(seq_dir, steps=4, ckpt_every=1), out, resume=True, quiet=True)
    assert resumed.step == 4


def test_a_run_killed_while_writing_its_first_checkpoint_is_trained_into_afresh(tmp_path: Path, seq_dir: Path) -> None:
    """Killed while checkpoints/last.pt was written, a run left the hidden temporary beside its start
    files; neither --resume (no state) nor a fresh run ('holds checkpoints and no training state') took
    the folder, so the user had to delete files by hand. The temporary is a write that never finished."""
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    for name in ("config.json", "train.csv", "log.jsonl"):
        (out / name).write_text("from the killed run\n")
    (out / "checkpoints" / ".last.tmp-a7683a99.pt").write_bytes(b"PK\x03\x04 cut short")
    done = train(_config(seq_dir, steps=2), out, quiet=True)
    assert done.step == 2 and (out / "checkpoints" / "last.pt").is_file()
