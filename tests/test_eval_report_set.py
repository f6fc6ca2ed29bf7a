"""``tcstereo eval -o DIR``: the report's files are written as one set (a Ctrl-C or SIGTERM during
the final renames leaves all the earlier evaluation's files or all the new one's, never a report
beside the other's metrics), under the folder's lock, which makes the temporaries an evaluation
killed outright (SIGKILL) left there certainly stale: the next evaluation removes them."""

from __future__ import annotations

import errno
import json
import os
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import OutputError
from tcstereo_cli.eval_report import write_report
from tcstereo_cli.evaluation import EvalResult, evaluate
from tcstereo_cli.io import atomic
from tcstereo_cli.run_folder import FolderLock
from test_evaluation import make_sequence
from test_run_lock_holder import holder_said  # the holder a refusal names on this file system

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="no folder lock without fcntl")

#: what an evaluation killed while writing its report leaves (named as atomic writes name them)
OWN_LEFTOVERS = (".metrics.tmp-0123abcd.json", ".report.tmp-89abcdef.md", ".per_frame_epe.tmp-deadbeef.png")
#: another command's temporary in the same folder (an export-video writing DIR/v.mp4): not eval's
OTHERS = ".v.tmp-01234567.mp4"


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture()
def two_results(tmp_path: Path) -> tuple[EvalResult, EvalResult]:
    """Two evaluations of other plots: against ground truth (EPE, histogram and temporal plots), and
    the self-consistency of the predictions alone (the temporal plot)."""
    seq, pred = make_sequence(tmp_path)
    return evaluate(pred, seq), evaluate(pred, poses=seq / "poses_tum.txt", calib=seq / "calib.json")


@pytest.mark.parametrize("at", range(3))
@pytest.mark.parametrize("renamed", [True, False], ids=["after-its-rename", "before-its-rename"])
def test_an_interruption_during_the_renames_leaves_one_evaluation(tmp_path: Path, two_results, monkeypatch,
                                                                  at: int, renamed: bool) -> None:
    """SIGTERM (taken as Ctrl-C) while the report's files were renamed: metrics.json was renamed last,
    outside the set, so an interruption that came during the others' renames left the new report.md
    and plots beside the earlier evaluation's metrics.json."""
    first, second = two_results
    out, fresh = tmp_path / "report", tmp_path / "fresh"
    write_report(first, out)
    write_report(second, fresh)
    old, new = _files(out), _files(fresh)
    assert set(old) == {"metrics.json", "report.md", "per_frame_epe.png", "per_frame_temporal.png", "error_hist.png"}
    assert set(new) == {"metrics.json", "report.md", "per_frame_temporal.png"}
    real, calls = os.replace, []

    def replace(src: str, dst: str) -> None:
        calls.append(Path(dst).name)
        if len(calls) == at + 1:
            if renamed:
                real(src, dst)
            raise KeyboardInterrupt  # the signal, as the CLI's handler raises it
        real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        write_report(second, out)
    assert _files(out) == new  # once a rename began, every file is the new evaluation's, and the old plots are gone
    assert list(dict.fromkeys(calls)) == ["metrics.json", "report.md", "per_frame_temporal.png"]


def test_an_interruption_before_the_renames_leaves_the_earlier_evaluation(tmp_path: Path, two_results,
                                                                          monkeypatch) -> None:
    first, second = two_results
    out = tmp_path / "report"
    write_report(first, out)
    old = _files(out)
    real, calls = os.fsync, []

    def fsync(fd: int) -> None:
        calls.append(fd)
        if len(calls) == 2:  # metrics.json on disk, report.md being written
            raise KeyboardInterrupt
        real(fd)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    with pytest.raises(KeyboardInterrupt):
        write_report(second, out)
    assert _files(out) == old


def test_the_temporaries_of_a_killed_evaluation_are_removed_by_the_next(tmp_path: Path) -> None:
    """kill -9 while eval wrote its report left .metrics.tmp-*.json and the like in -o for good."""
    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "report"
    assert CliRunner().invoke(cli, ["eval", str(pred), "--gt", str(seq), "-o", str(out)]).exit_code == 0
    for name in (*OWN_LEFTOVERS, OTHERS):
        (out / name).write_bytes(b"cut short")
    res = CliRunner().invoke(cli, ["eval", str(pred), "--gt", str(seq), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [OTHERS]
    assert json.loads((out / "metrics.json").read_text())["tool"] == "tcstereo eval"


def test_a_folder_another_evaluation_writes_is_refused_in_one_line(tmp_path: Path, two_results) -> None:
    first, second = two_results
    out = tmp_path / "report"
    write_report(first, out)
    (out / OWN_LEFTOVERS[0]).write_bytes(b"the other evaluation's, being written")
    before = _files(out)
    with FolderLock(out, command="tcstereo eval"):  # as another tcstereo eval writing its report there holds it
        with pytest.raises(OutputError, match=rf"^{out} is in use by another {holder_said(out, 'tcstereo eval')}; wait for it "
                                              r"to finish, or choose another -o$"):
            write_report(second, out)
    assert _files(out) == before


def test_without_a_lock_the_temporaries_stay_and_a_note_says_so(tmp_path: Path, monkeypatch) -> None:
    import fcntl

    def no_locks(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    seq, pred = make_sequence(tmp_path)
    out = tmp_path / "report"
    out.mkdir()
    (out / OWN_LEFTOVERS[1]).write_bytes(b"cut short")
    note = (f"{out} holds hidden temporaries that a killed tcstereo eval may have left ({OWN_LEFTOVERS[1]}); this "
            "file system takes no locks, so whether another tcstereo eval still writes them cannot be told: they are "
            "left as they are (delete them once no tcstereo eval writes there)")
    res = CliRunner().invoke(cli, ["eval", str(pred), "--gt", str(seq), "-o", str(out), "--json"])
    assert res.exit_code == 0 and res.stderr == ""
    assert json.loads(res.stdout)["notes"][-1] == note and (out / OWN_LEFTOVERS[1]).exists()
    res = CliRunner().invoke(cli, ["eval", str(pred), "--gt", str(seq), "-o", str(out)])
    assert res.exit_code == 0 and f"note: {note}" in res.stderr.splitlines()


def test_an_eval_the_lock_refuses_leaves_the_folder_the_holder_just_made(two_results, tmp_path: Path,
                                                                         monkeypatch) -> None:
    """Another eval made the new -o folder and locked it in the instant before this one's own
    make: this one, refused by the lock, removed the (still empty) folder the other was about to
    write into."""
    from tcstereo_cli import eval_report

    first, _ = two_results
    out = tmp_path / "new" / "report"
    real_make = eval_report.make_output_folder
    held: list[FolderLock] = []

    def made_and_locked_by_another(folder: Path) -> None:
        real_make(folder)
        held.append(FolderLock(folder, command="tcstereo eval"))  # the other eval, now holding it
        real_make(folder)

    monkeypatch.setattr(eval_report, "make_output_folder", made_and_locked_by_another)
    try:
        with pytest.raises(OutputError, match="is in use by another"):
            write_report(first, out)
        assert out.is_dir()
    finally:
        for lock in held:
            lock.close()


def test_an_eval_interrupted_before_it_holds_its_new_folder_removes_it(two_results, tmp_path: Path,
                                                                      monkeypatch) -> None:
    """A Ctrl-C between making the new -o folder and holding it left the folders eval made."""
    from tcstereo_cli import eval_report

    def interrupted(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        raise KeyboardInterrupt

    monkeypatch.setattr(eval_report, "FolderLock", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_report(two_results[0], tmp_path / "new" / "report")
    assert not (tmp_path / "new").exists()
