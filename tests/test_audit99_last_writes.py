"""The run's completing writes of run.json and report.md are one set: a disk that fills there left
report.md saying the run was complete beside the run.json written at start-up (``complete: false``,
no frame done)."""

from __future__ import annotations

import errno
import json
import os
import stat
from pathlib import Path

import pytest

from tcstereo_cli import pipeline, run_folder
from tcstereo_cli.errors import OutputError
from tcstereo_cli.io import atomic
from tcstereo_cli.pipeline import run_sequence
from tcstereo_cli.run_folder import RunJsonUpdates

from test_run_lifecycle import _config


def _disk_fills_before_the_last_writes(monkeypatch, room: int) -> None:
    """Once every frame is done (``empty_frame_warnings`` runs just before the last writes), the disk has
    ``room`` bytes left: a file whose temporary would pass it fails its fsync with ENOSPC, as a full
    disk does (what is written stays written; nothing is freed)."""
    full = {"on": False, "used": 0}
    real_warnings, real_fsync = pipeline.empty_frame_warnings, os.fsync

    def warnings(*args, **kwargs):
        full["on"] = True
        return real_warnings(*args, **kwargs)

    def fsync(fd: int) -> None:
        st = os.fstat(fd)
        if full["on"] and stat.S_ISREG(st.st_mode):
            if full["used"] + st.st_size > room:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            full["used"] += st.st_size
        real_fsync(fd)

    monkeypatch.setattr(pipeline, "empty_frame_warnings", warnings)
    monkeypatch.setattr(atomic.os, "fsync", fsync)


def _both(out: Path) -> tuple[dict, str]:
    return json.loads((out / "run.json").read_text()), (out / "report.md").read_text() \
        if (out / "report.md").exists() else ""


def test_a_disk_full_at_the_last_writes_leaves_run_json_and_report_md_agreeing(stereo_sequence, tmp_path,
                                                                               monkeypatch):
    """Room for the report (about 1 kB) but not the record (about 4 kB): report.md said complete
    (``4 of 4 frames``) beside the start-up run.json."""
    seq, out = stereo_sequence, tmp_path / "o"
    _disk_fills_before_the_last_writes(monkeypatch, room=1500)
    with pytest.raises(OutputError, match=r"run\.json: No space left on device"):
        run_sequence(_config(seq, out))
    doc, report = _both(out)
    assert doc["complete"] is False
    assert "| complete | yes |" not in report and "4 of 4 frames" not in report
    monkeypatch.undo()
    run_sequence(_config(seq, out, resume=True))  # the record on disk names no frame yet: it does them again
    doc, report = _both(out)
    assert doc["complete"] is True and doc["frames_done"] == [0, 1, 2, 3]
    assert "| complete | yes |" in report and "# tcstereo run, 4 of 4 frames" in report
    assert not [p for p in out.iterdir() if atomic.is_temporary(p.name)]


def test_a_report_md_that_fails_leaves_the_record_incomplete_with_every_frame(stereo_sequence, tmp_path,
                                                                               monkeypatch):
    """report.md's temporary fails (ENOSPC) in the completing set: run.json is not made complete, and
    the error path's record (alone, once the set fails again) holds every frame and the error."""
    seq, out = stereo_sequence, tmp_path / "o"
    real = atomic._create

    def create(tmp: Path) -> int:
        if tmp.name.startswith(".report.tmp-"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(tmp)

    monkeypatch.setattr(atomic, "_create", create)
    with pytest.raises(OutputError, match=r"report\.md: No space left on device"):
        run_sequence(_config(seq, out))
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["timing"]["finished"] is None
    assert doc["frames_done"] == [0, 1, 2, 3]
    assert doc["error"] == f"OutputError: cannot write {out / 'report.md'}: No space left on device"
    assert not (out / "report.md").exists()
    monkeypatch.undo()
    assert run_sequence(_config(seq, out, resume=True)).written == []
    doc, report = _both(out)
    assert doc["complete"] is True and "| complete | yes |" in report


def test_the_set_keeps_the_permissions_of_the_record_and_report_it_replaces(stereo_sequence, tmp_path):
    out = tmp_path / "o"
    run_sequence(_config(stereo_sequence, out))
    path, report = out / "run.json", out / "report.md"
    os.chmod(path, 0o640)
    os.chmod(report, 0o604)
    doc = json.loads(path.read_text())
    updates = RunJsonUpdates(path, before=None)
    assert updates.write(doc, dict(zip(doc["frames_done"], doc["per_frame"])), report=True) == report
    assert stat.S_IMODE(path.stat().st_mode) == 0o640 and stat.S_IMODE(report.stat().st_mode) == 0o604
    assert json.loads(path.read_text())["frames_done"] == [0, 1, 2, 3]
    assert updates.write(doc, {}) is None and json.loads(path.read_text())["frames_done"] == []
    assert stat.S_IMODE(path.stat().st_mode) == 0o640  # the per-frame rewrites keep them as before


def test_the_report_is_renamed_before_the_record(stereo_sequence, tmp_path, monkeypatch):
    """A kill between the set's two renames must leave a record that does not yet say complete (which
    --resume completes), never a complete record beside the report before it: report.md goes first."""
    seq, out = stereo_sequence, tmp_path / "o"
    order: list[str] = []
    real = atomic.os.replace

    def replace(src, dst, *args, **kwargs):
        order.append(Path(dst).name)
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(atomic.os, "replace", replace)
    run_sequence(_config(seq, out))
    assert order[-2:] == ["report.md", "run.json"]


def test_a_ctrl_c_held_through_the_renames_is_an_interruption_not_an_emptied_folder(stereo_sequence, tmp_path,
                                                                                     monkeypatch):
    """atomic_files holds a Ctrl-C until its renames are done, then raises it: the run took its own new
    run.json for a stranger's ('folder emptied'), recorded no interruption and kept no resume point."""
    seq, out = stereo_sequence, tmp_path / "o"
    real, hit = run_folder._write_run_json_and_report, []

    def write_then_ctrl_c(path, doc):
        written = real(path, doc)
        if doc["complete"] is True and not hit:
            hit.append(True)
            raise KeyboardInterrupt
        return written

    monkeypatch.setattr(run_folder, "_write_run_json_and_report", write_then_ctrl_c)
    emptied: list[str] = []
    real_emptied = run_folder.folder_emptied
    monkeypatch.setattr(run_folder, "folder_emptied", lambda *a: emptied.append(str(a[-1])) or real_emptied(*a))
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out))
    assert hit and emptied == []
    doc = json.loads((out / "run.json").read_text())
    assert (doc["complete"], doc["error"]) == (False, "interrupted")
    assert "| complete | no (interrupted) |" in (out / "report.md").read_text()


def test_a_file_system_without_locks_runs_unlocked(tmp_path, monkeypatch):
    """flock's ENOLCK (a file system that takes no locks) was said as 'in use by another tcstereo run'."""
    import fcntl

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    with run_folder.FolderLock(tmp_path) as lock:
        assert lock.identity is not None and lock.fd is None


def test_the_video_export_records_the_run_s_video_in_record_and_report_as_one(stereo_sequence, tmp_path,
                                                                               monkeypatch):
    """export-video's record of a run's own disparity.mp4 wrote run.json, then report.md: a full disk in
    between left the video in the record but not in the report. Now both or neither."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out))
    before = ((out / "run.json").read_bytes(), (out / "report.md").read_bytes())
    real = atomic._create

    def create(tmp: Path) -> int:
        if tmp.name.startswith(".report.tmp-"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(tmp)

    video = {"path": "disparity.mp4", "frames": 4, "range": [0.0, 16.0], "colormap": "turbo"}
    monkeypatch.setattr(atomic, "_create", create)
    with pytest.raises(OutputError, match=r"report\.md: No space left on device"):
        run_folder.record_run_video(out, video)
    assert ((out / "run.json").read_bytes(), (out / "report.md").read_bytes()) == before
    monkeypatch.undo()
    run_folder.record_run_video(out, video)
    assert json.loads((out / "run.json").read_text())["video"] == video
    assert (out / "report.md").read_bytes() != before[1]
