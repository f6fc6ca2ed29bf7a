"""A run folder's record and report agree at every moment: a ``--resume`` of a complete run with work
left rewrites both as it starts, and an error the report cannot be rendered for is still recorded."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import pytest
from click.testing import CliRunner

from tcstereo_cli import pipeline, run_folder
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import OutputError
from tcstereo_cli.pipeline import run_sequence
from test_run_lifecycle import _config, _failing_sgbm_step


def _said(out: Path) -> tuple[bool, str, bool]:
    """What the folder says now: run.json's ``complete``, report.md's ``complete`` row, and whether
    the report lists the video."""
    record = json.loads((out / "run.json").read_text())
    report = (out / "report.md").read_text()
    row = next(line for line in report.splitlines() if line.startswith("| complete |"))
    return record["complete"], row, "`disparity.mp4`" in report


def test_a_resume_that_adds_the_video_of_a_complete_run_never_leaves_its_report_saying_complete(
        stereo_sequence, tmp_path, monkeypatch):
    """``--resume --video`` of a complete run rewrote run.json as incomplete at its start and left the
    report saying complete until its end: a kill while the video rendered left the two disagreeing."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out))  # complete, without a video
    assert _said(out) == (True, "| complete | yes |", False)
    real = pipeline.render_disparity_video
    at_render: list[tuple[bool, str, bool]] = []

    def render(*args: Any, **kwargs: Any):
        at_render.append(_said(out))  # what a kill now would leave
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "render_disparity_video", render)
    result = run_sequence(_config(seq, out, resume=True, video=True))
    assert result.video is not None and result.written == []
    assert at_render == [(False, "| complete | no (in progress) |", False)]
    assert _said(out) == (True, "| complete | yes |", True)


def test_a_resume_that_removes_a_stale_video_takes_it_out_of_the_report_too(stereo_sequence, tmp_path,
                                                                            monkeypatch):
    """A resume that writes a frame removes the earlier video: the report of the complete run went on
    listing it (and saying complete) while the frame was written."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out, video=True))
    (out / "disp" / "000002.png").unlink()
    assert _said(out) == (True, "| complete | yes |", True)
    real = pipeline._write_frame
    at_frame: list[tuple[bool, str, bool]] = []

    def write_frame(*args: Any, **kwargs: Any) -> None:
        at_frame.append(_said(out))
        real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "_write_frame", write_frame)
    result = run_sequence(_config(seq, out, resume=True, video=False))
    assert result.written == [2] and not (out / "disparity.mp4").exists()
    assert at_frame == [(False, "| complete | no (in progress) |", False)]
    assert _said(out) == (True, "| complete | yes |", False)


def _unrenderable(monkeypatch) -> None:
    """The report cannot be rendered: its renderer raises, as a fault of its own would."""
    def render(doc: dict[str, Any]) -> str:
        raise KeyError("fx")

    monkeypatch.setattr(run_folder, "render_run_report", render)


def test_an_error_the_report_cannot_be_rendered_for_is_recorded_in_run_json_and_said(stereo_sequence, tmp_path,
                                                                                    monkeypatch):
    """A fault of the report's renderer on the error path escaped it: run.json never got the error
    that stopped the run (it said "error": null), and the renderer's KeyError hid the run's own fault."""
    seq, out = stereo_sequence, tmp_path / "o"
    _failing_sgbm_step(monkeypatch, cv2.error("OpenCV(4.10.0) error: (-215:Assertion failed) in function 'compute'"),
                       at=2)
    _unrenderable(monkeypatch)
    warned: list[str] = []
    with pytest.raises(Exception, match="frame 2: sgbm on 64x48 frames failed") as caught:
        run_sequence(_config(seq, out), warn=warned.append)
    assert type(caught.value).__name__ == "InputError"
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["frames_done"] == [0, 1]
    assert doc["error"].startswith("InputError: frame 2: sgbm on 64x48 frames failed")
    said = f"cannot render {out / 'report.md'}: KeyError: 'fx'; run.json alone records why the run stopped"
    assert warned[-1] == said and doc["warnings"][-1] == said
    assert not (out / "report.md").exists()  # none was written, and none is there saying otherwise


def test_a_run_whose_report_cannot_be_rendered_says_so_in_one_line_and_records_it(stereo_sequence, tmp_path,
                                                                                  monkeypatch):
    """The completing write's render failing was a traceback, and the record kept "error": null."""
    seq, out = stereo_sequence, tmp_path / "o"
    _unrenderable(monkeypatch)
    command = ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm", "--max-disp", "16",
               "--no-video", "--calib", str(seq.calib)]
    result = CliRunner().invoke(cli, command)
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error")]
    assert errors == [f"Error: cannot render {out / 'report.md'}: KeyError: 'fx'"]
    assert "warning: cannot render" not in result.output  # the error line says it: not twice
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["frames_done"] == [0, 1, 2, 3]
    assert doc["error"] == f"ReportNotRendered: cannot render {out / 'report.md'}: KeyError: 'fx'"
    monkeypatch.undo()
    resumed = CliRunner().invoke(cli, [*command, "--resume"])  # the renderer mended: --resume completes
    assert resumed.exit_code == 0, resumed.output
    assert _said(out) == (True, "| complete | yes |", False)


def test_a_report_that_cannot_be_rendered_at_a_resume_s_start_leaves_both_as_they_were(stereo_sequence, tmp_path,
                                                                                       monkeypatch):
    """The report is rewritten with the first record of a resume, as one set: failing to render it,
    neither is written, so that the complete run's record and report still agree."""
    seq, out = stereo_sequence, tmp_path / "o"
    run_sequence(_config(seq, out))
    before = ((out / "run.json").read_bytes(), (out / "report.md").read_bytes())
    _unrenderable(monkeypatch)
    with pytest.raises(OutputError, match=r"cannot render .*report.md: KeyError: 'fx'"):
        run_sequence(_config(seq, out, resume=True, video=True))
    assert ((out / "run.json").read_bytes(), (out / "report.md").read_bytes()) == before
