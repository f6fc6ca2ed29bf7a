"""``write_sequence`` writes into a hidden folder beside OUT and moves it onto OUT when complete:
an interrupted or failed run leaves nothing in OUT, and a killed run's hidden folder blocks no
re-run (tiny sizes)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import OutputError
from tcstereo_cli.io.atomic import is_temporary
from tcstereo_cli.synth.sequence import SequenceConfig, write_sequence

CONFIG = SequenceConfig(frames=3, width=32, height=24, seed=5, texture_ids=(0, 1))

#: what a complete run of CONFIG writes (as before the hidden folder)
LAYOUT = sorted(
    [f"{view}/{i:06d}.png" for view in ("left", "right", "occ", "oov", "dynamic") for i in range(3)]
    + [f"disp/{i:06d}.{ext}" for i in range(3) for ext in ("png", "npy")]
    + [f"depth/{i:06d}.npy" for i in range(3)]
    + [f"flow/{i:06d}.npy" for i in range(2)] + [f"flow_valid/{i:06d}.png" for i in range(2)]
    + ["calib.json", "poses_tum.txt", "poses_kitti.txt", "left.mp4", "right.mp4"]
)


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def _interrupt_after_frame_1(done: int, total: int) -> None:
    if done == 2:  # frames 0 and 1 written, the videos open
        raise KeyboardInterrupt


@pytest.mark.parametrize("existing", [False, True])
def test_an_interrupted_run_leaves_nothing_in_out(tmp_path: Path, existing: bool) -> None:
    """Ctrl-C after two of three frames left them in OUT (no calib.json), which the same command
    then refused as not empty."""
    out = tmp_path / "seq"
    if existing:
        out.mkdir()
    with pytest.raises(KeyboardInterrupt):
        write_sequence(out, CONFIG, progress=_interrupt_after_frame_1)
    assert sorted(p.name for p in tmp_path.iterdir()) == (["seq"] if existing else [])
    assert not existing or list(out.iterdir()) == []


def test_a_fault_names_out_and_removes_the_hidden_folder(tmp_path: Path, monkeypatch) -> None:
    def full(tum, kitti, traj):
        raise OutputError(f"cannot write {kitti}: No space left on device")

    monkeypatch.setattr("tcstereo_cli.io.poses.write_pose_files", full)
    out = tmp_path / "seq"
    with pytest.raises(OutputError) as caught:
        write_sequence(out, CONFIG, video=False)
    assert str(caught.value) == f"cannot write {out / 'poses_kitti.txt'}: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_a_complete_run_gives_the_same_files_into_a_new_or_an_empty_folder(tmp_path: Path) -> None:
    new, empty = tmp_path / "new", tmp_path / "empty"
    empty.mkdir()
    empty.chmod(0o750)
    write_sequence(new, CONFIG)
    write_sequence(empty, CONFIG)
    assert _files(new) == _files(empty) == LAYOUT
    assert all((new / f).read_bytes() == (empty / f).read_bytes() for f in LAYOUT)
    assert (empty.stat().st_mode & 0o777) == 0o750  # the folder replaced keeps its permissions
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "new"]


def test_the_current_folder_is_written_in_place(tmp_path: Path, monkeypatch) -> None:
    """A rename onto the current folder would leave a shell in it looking at a deleted folder."""
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    write_sequence(".", CONFIG, video=False)
    assert "calib.json" in os.listdir(".") and sorted(os.listdir(tmp_path)) == ["here"]
    assert not any(name.startswith(".") for name in os.listdir("."))


def test_a_fault_while_moving_into_the_current_folder_leaves_it_as_it_was(tmp_path: Path, monkeypatch) -> None:
    """Written in place (the current folder), the entries are moved up one by one: a fault at the
    third left the first two, half a sequence."""
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    real, calls, top = os.replace, [], os.path.realpath(here)

    def failing(src, dst):
        if os.path.dirname(os.fspath(dst)) == top:  # an entry moved up, not a file's atomic write
            calls.append(dst)
            if len(calls) == 3:
                raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OutputError, match=r"cannot write \.: No space left on device"):
        write_sequence(".", CONFIG, video=False)
    assert len(calls) == 3 and os.listdir(".") == []


def test_a_killed_run_s_hidden_folder_blocks_no_rerun(tmp_path: Path) -> None:
    """What a SIGKILL leaves: the hidden folder beside OUT (or, where OUT could not be replaced,
    in it); the command still writes OUT (and removes it: tests/test_synth_leftovers.py)."""
    beside = tmp_path / ".seq.tmp-0123abcd"
    (beside / "left").mkdir(parents=True)
    (beside / "left" / "000000.png").write_bytes(b"partial")
    assert is_temporary(beside.name)
    args = ["--frames", "2", "--size", "32x24", "--no-video", "--quiet"]
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "seq"), *args])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "seq" / "calib.json").is_file()

    other = tmp_path / "other"
    (other / ".other.tmp-89abcdef").mkdir(parents=True)
    res = CliRunner().invoke(cli, ["synth", str(other), *args])
    assert res.exit_code == 0, res.output
    assert (other / "calib.json").is_file()
    res = CliRunner().invoke(cli, ["synth", str(other), *args])
    assert res.exit_code == 2 and "is not empty; a sequence needs a new or empty folder" in res.output
