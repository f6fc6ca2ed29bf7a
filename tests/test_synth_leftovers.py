"""``tcstereo synth OUT``: the hidden staging folder (``.OUT.tmp-XXXXXXXX``) that a run killed outright
(kill -9, the OOM killer) left beside OUT, or in it, is removed by the next run into OUT; a live run's
is told apart by the lock it holds on its own, and left alone (tiny sizes)."""

from __future__ import annotations

import errno
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import OutputError
from tcstereo_cli.run_folder import FolderLock
from tcstereo_cli.synth import sequence
from tcstereo_cli.synth.sequence import SequenceConfig, write_sequence

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="no folder lock without fcntl")

CONFIG = SequenceConfig(frames=2, width=32, height=24, seed=5, texture_ids=(0, 1))
ARGS = ["--frames", "2", "--size", "32x24", "--no-video", "--quiet"]


def _killed_stage(folder: Path) -> Path:
    """A staging folder as a run killed after its first frame leaves it."""
    (folder / "left").mkdir(parents=True)
    (folder / "left" / "000000.png").write_bytes(b"partial")
    return folder


def test_the_hidden_folders_killed_runs_left_are_removed_by_the_next_run(tmp_path: Path) -> None:
    """They stayed for good: nothing ever removed them (the help said they "may be deleted")."""
    beside = _killed_stage(tmp_path / ".seq.tmp-0123abcd")
    other = _killed_stage(tmp_path / ".other.tmp-0123abcd")  # another sequence's: not this run's to judge
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "seq"), *ARGS])
    assert res.exit_code == 0, res.output
    assert not beside.exists() and other.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.tmp-0123abcd", "seq"]

    inside = _killed_stage(tmp_path / "in" / ".in.tmp-89abcdef")  # where OUT could not be replaced
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "in"), *ARGS])
    assert res.exit_code == 0, res.output
    assert not inside.exists() and (tmp_path / "in" / "calib.json").is_file()
    assert not [p for p in (tmp_path / "in").iterdir() if p.name.startswith(".")]


def test_a_live_run_s_hidden_folder_is_left_alone(tmp_path: Path) -> None:
    live = _killed_stage(tmp_path / ".seq.tmp-0123abcd")
    with FolderLock(live):  # as the run writing it holds it
        write_sequence(tmp_path / "seq", CONFIG, video=False)
        assert (live / "left" / "000000.png").read_bytes() == b"partial"
    assert (tmp_path / "seq" / "calib.json").is_file()


def test_a_run_holds_the_lock_of_its_hidden_folder_while_it_writes(tmp_path: Path) -> None:
    held: list[str] = []

    def progress(done: int, total: int) -> None:
        stage, = (p for p in tmp_path.iterdir() if p.name.startswith(".seq.tmp-"))
        with pytest.raises(OutputError, match=rf"^{stage} is in use by another"):
            FolderLock(stage)  # as another run into OUT tries it
        held.append(stage.name)

    write_sequence(tmp_path / "seq", CONFIG, video=False, progress=progress)
    assert len(held) == 2 and sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_a_hidden_folder_taken_as_it_was_made_stops_the_run_in_one_line(tmp_path: Path) -> None:
    """Another run into OUT that found this run's new folder before it was locked took it for a killed
    run's and removes it: this run stops rather than write into a folder being removed."""
    stage = tmp_path / ".seq.tmp-0123abcd"
    stage.mkdir()
    line = rf"^{tmp_path / 'seq'} is being written by another tcstereo synth; wait for it to finish, or choose another OUT$"
    with FolderLock(stage):  # the other run, removing it
        with pytest.raises(OutputError, match=line):
            sequence._lock_stage(stage, tmp_path / "seq")
    stage.rmdir()
    stage.mkdir()
    real = sequence.FolderLock

    def removed_first(folder: Path, *args: str, **kwargs: str) -> FolderLock:
        folder.rmdir()  # by the other run, before this one locked it
        return real(tmp_path, *args, **kwargs)

    sequence.FolderLock = removed_first  # type: ignore[misc]
    try:
        with pytest.raises(OutputError, match=line):
            sequence._lock_stage(stage, tmp_path / "seq")
    finally:
        sequence.FolderLock = real  # type: ignore[misc]


def test_without_locks_the_hidden_folders_stay_and_a_warning_says_so(tmp_path: Path, monkeypatch) -> None:
    import fcntl

    def no_locks(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    beside = _killed_stage(tmp_path / ".seq.tmp-0123abcd")
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "seq"), *ARGS])
    assert res.exit_code == 0, res.output
    assert beside.is_dir() and (tmp_path / "seq" / "calib.json").is_file()
    assert res.stderr == (f"warning: {beside}: hidden folder of {tmp_path / 'seq'} that a killed tcstereo synth may "
                          "have left; this file system takes no locks, so whether a synth still writes it cannot be "
                          f"told: left as it is (delete it once no synth writes {tmp_path / 'seq'})\n")
