"""report.md says the truth about what a run read and how long it ran: a view's image files beside the
frames that paired with the other view's (run.json ``settings.inputs.<view>.frames`` counts those, as
``--resume`` and eval compare them), and the frames/s of the time the run ran, summed over its starts
(run.json ``timing.running_s``), not of the time since its first start, which holds the time a resumed
run stood stopped."""

from __future__ import annotations

import copy
import json
import re
import time
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.methods import sgbm
from tcstereo_cli.pipeline import RunConfig, run_sequence
from tcstereo_cli.run_report import render_run_report


def _config(seq, out: Path, **kw: Any) -> RunConfig:
    base: dict[str, Any] = dict(left=seq.left, right=seq.right, out_dir=out, calib=read_calibration(seq.calib),
                                method="sgbm", max_disp=16, video=False, formats=("npy",))
    base.update(kw)
    return RunConfig(**base)


def _row(text: str, name: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(f"| {name} |"))


# ---------------------------------------------------------------- frames of each view


def test_a_view_with_a_frame_the_other_lacks_is_reported_with_its_images_and_its_pairs(stereo_sequence, tmp_path):
    """right/000002.png removed from a 4-frame folder pair: the report said "left (3 frames)", though the
    left folder holds 4 images; now it says both, and which view each lacks a frame of."""
    seq = stereo_sequence
    (seq.right / "000002.png").unlink()
    out = tmp_path / "out"
    run_sequence(_config(seq, out))
    doc = json.loads((out / "run.json").read_text())
    left = doc["settings"]["inputs"]["left"]
    assert left["frames"] == 3 and left["fingerprint"]["files"] == 4  # the record is as before
    text = (out / "report.md").read_text()
    assert _row(text, "left") == f"| left | {seq.left.resolve()} (4 images, 3 paired with the right view's, 64x48) |"
    assert _row(text, "right") == f"| right | {seq.right.resolve()} |"  # its 3 images all pair
    assert run_sequence(_config(seq, out, resume=True)).unchanged  # --resume takes the run as recorded


def test_the_right_view_s_unpaired_images_are_said_too(stereo_sequence, tmp_path):
    seq = stereo_sequence
    (seq.left / "000001.png").unlink()
    out = tmp_path / "out"
    run_sequence(_config(seq, out))
    text = (out / "report.md").read_text()
    assert _row(text, "left") == f"| left | {seq.left.resolve()} (3 frames, 64x48) |"
    assert _row(text, "right") == f"| right | {seq.right.resolve()} (4 images, 3 paired with the left view's) |"


def _doc(**changes: Any) -> dict[str, Any]:
    """A run.json document of 4 frames of 2 ms each, started at 10:00:00 and finished at 11:00:00."""
    doc: dict[str, Any] = {
        "complete": True, "error": None,
        "timing": {"started": "2026-01-05T10:00:00+00:00", "finished": "2026-01-05T11:00:00+00:00"},
        "settings": {
            "inputs": {"left": {"path": "l", "frames": 4, "size": [48, 64], "fingerprint": {"files": 4}},
                       "right": {"path": "r", "frames": 4, "fingerprint": {"files": 4}}, "stereo_layout": "pair",
                       "bag": None},
            "frames": {"start": 0, "end": 4, "stride": 1, "count": 4}, "size": [48, 64], "calibration": None,
            "poses": None, "method": {"name": "sgbm"}, "outputs": {"formats": ["npy"]},
        },
        "per_frame": [{"index": i, "ms": 2.0} for i in range(4)],
    }
    doc.update(changes)
    return doc


def test_records_that_count_no_image_files_keep_the_frame_count():
    """A bag folder's fingerprint counts its files, not its frames; a video's and an older record's
    count none: the frames as recorded."""
    assert _row(render_run_report(_doc()), "left") == "| left | l (4 frames, 64x48) |"
    bag = _doc()
    bag["settings"]["inputs"]["bag"] = {"topics": ["/a", "/b"], "messages": [4, 4]}
    bag["settings"]["inputs"]["left"]["fingerprint"] = {"files": 2}
    assert _row(render_run_report(bag), "left") == "| left | l (4 frames, 64x48) |"
    older = _doc()
    for view in ("left", "right"):
        del older["settings"]["inputs"][view]["fingerprint"]
    older["settings"]["inputs"]["right"] = {"path": "r"}
    assert _row(render_run_report(older), "left") == "| left | l (4 frames, 64x48) |"
    assert _row(render_run_report(older), "right") == "| right | r |"
    video = _doc()
    video["settings"]["inputs"]["left"]["fingerprint"] = {"size": 1000, "mtime_ns": 1}
    assert _row(render_run_report(video), "left") == "| left | l (4 frames, 64x48) |"


# ---------------------------------------------------------------- the time a run ran


def test_the_report_gives_the_frames_per_second_of_the_time_the_run_ran():
    one = _doc(timing={**_doc()["timing"], "running_s": 2.0, "starts": 1})
    assert ("Wall time of the run: 2.0 s (2.00 frames/s) from its start to its finish (run.json timing running_s)."
            in render_run_report(one))
    two = _doc(timing={**_doc()["timing"], "running_s": 8.0, "starts": 2})
    assert ("Wall time of the run: 8.0 s (0.50 frames/s) in its 2 starts (it was resumed with --resume), the time "
            "it ran in each summed, not the time it stood stopped between them (run.json timing running_s)."
            in render_run_report(two))
    assert "Wall time of the run: under 0.1 s from its start" in render_run_report(
        _doc(timing={**_doc()["timing"], "running_s": 0.01, "starts": 1}))
    # a record without it (a run before it was recorded) keeps counting from its first start
    assert ("Wall time of the run: 3600 s (0.00 frames/s) from its start to its finish (run.json timing, to the "
            "second; a run resumed with --resume counts from its first start).") in render_run_report(_doc())
    for odd in ({"running_s": "2"}, {"running_s": True}, {"running_s": -1.0}, {"running_s": 2.0, "starts": "2"}):
        assert "counts from its first start" in render_run_report(_doc(timing={**_doc()["timing"], **odd}))
    unfinished = _doc(complete=False, timing={"started": "2026-01-05T10:00:00+00:00", "finished": None,
                                              "running_s": 2.0, "starts": 1})
    assert "Wall time" not in render_run_report(unfinished)


def _interrupted(monkeypatch: pytest.MonkeyPatch, at: int) -> None:
    """SGBM's step raises KeyboardInterrupt at its ``at``-th call (from 0), once."""
    real = sgbm.SGBMMethod.step
    calls = [0]

    def step(self, *args, **kwargs):
        calls[0] += 1
        if calls[0] - 1 == at:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(sgbm.SGBMMethod, "step", step)


def _stopped_an_hour(run_json: Path, **timing: Any) -> dict[str, Any]:
    """The record of a run stopped, as if it had started an hour ago (it stood stopped since), with
    ``timing`` entries set (None: removed)."""
    doc = json.loads(run_json.read_text())
    started = datetime.fromisoformat(doc["timing"]["started"]) - timedelta(hours=1)
    doc["timing"]["started"] = started.isoformat()
    for key, value in timing.items():
        if value is None:
            doc["timing"].pop(key, None)
        else:
            doc["timing"][key] = value
    run_json.write_text(json.dumps(doc))
    return doc


def test_a_resumed_run_adds_the_time_it_ran_to_its_first_start_s(stereo_sequence, tmp_path, monkeypatch):
    """Stopped after 2 frames, resumed an hour later: report.md gave 4 frames in 3600 s. run.json now
    records the seconds each start ran, summed, and the report gives frames/s of those."""
    seq, out = stereo_sequence, tmp_path / "out"
    _interrupted(monkeypatch, at=2)
    began = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out))
    first = time.monotonic() - began
    monkeypatch.undo()
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["timing"]["starts"] == 1
    assert 0 <= doc["timing"]["running_s"] <= first
    _stopped_an_hour(out / "run.json", running_s=100.0)  # as if the first start had run 100 s
    began = time.monotonic()
    result = run_sequence(_config(seq, out, resume=True))
    second = time.monotonic() - began
    assert result.written == [2, 3]
    doc = json.loads((out / "run.json").read_text())
    timing = doc["timing"]
    assert timing["starts"] == 2 and 100.0 <= timing["running_s"] <= 100.0 + second
    text = (out / "report.md").read_text()
    assert text == render_run_report(doc)  # the report is of the record as last written
    said = re.search(r"Wall time of the run: ([\d.]+) s \(([\d.]+) frames/s\) in its 2 starts", text)
    assert said is not None, text
    assert float(said.group(1)) == pytest.approx(timing["running_s"], abs=0.05)
    assert float(said.group(2)) == pytest.approx(4 / timing["running_s"], abs=0.01)
    assert "3600" not in text and "counts from its first start" not in text


def test_a_run_recorded_without_its_running_time_keeps_the_wording_of_its_first_start(
        stereo_sequence, tmp_path, monkeypatch):
    """A run stopped by a tcstereo that did not record running_s: a resume cannot know how long it
    ran, so records none, and the report counts from the first start, as it says."""
    seq, out = stereo_sequence, tmp_path / "out"
    _interrupted(monkeypatch, at=1)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(_config(seq, out))
    monkeypatch.undo()
    _stopped_an_hour(out / "run.json", running_s=None, starts=None)
    run_sequence(_config(seq, out, resume=True))
    doc = json.loads((out / "run.json").read_text())
    assert "running_s" not in doc["timing"] and "starts" not in doc["timing"]
    assert "a run resumed with --resume counts from its first start" in (out / "report.md").read_text()


def test_one_start_records_the_time_it_ran(stereo_sequence, tmp_path):
    out = tmp_path / "out"
    began = time.monotonic()
    run_sequence(_config(stereo_sequence, out))
    took = time.monotonic() - began
    doc = json.loads((out / "run.json").read_text())
    assert doc["timing"]["starts"] == 1 and 0 <= doc["timing"]["running_s"] <= took
    text = (out / "report.md").read_text()
    assert text == render_run_report(copy.deepcopy(doc))
    assert "from its start to its finish (run.json timing running_s)." in text
