"""run_report.py: per-frame disparity statistics worked by hand, and the report of a real run."""

from __future__ import annotations

import json
import statistics

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.run_report import disparity_stats, render_run_report, unfinished_run_note


def test_disparity_stats_by_hand() -> None:
    disp = np.array([[0.0, np.nan, 2.0, 4.0]])
    # two valid pixels of four; numpy's linear percentiles: 2 + 0.01 * 2 and 2 + 0.99 * 2
    assert disparity_stats(disp) == {"valid_pct": 50.0, "median": 3.0, "p1": 2.02, "p99": 3.98}
    assert disparity_stats(np.zeros((2, 3))) == {"valid_pct": 0.0, "median": None, "p1": None, "p99": None}
    # a large map: percentiles of every k-th valid pixel, the valid share of all of them
    big = np.tile(np.arange(1, 1001, dtype=np.float32), (300, 1))  # 300 000 pixels, 1..1000 px
    big[:, :100] = 0
    stats = disparity_stats(big)
    assert stats["valid_pct"] == 90.0
    assert stats["median"] == pytest.approx(550.5, abs=3.0) and stats["p99"] == pytest.approx(991.0, abs=3.0)


def test_report_of_a_run_sums_up_its_run_json(stereo_sequence, tmp_path) -> None:
    seq = stereo_sequence
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--calib", str(seq.calib),
                                      "--method", "sgbm", "--max-disp", "16", "--format", "npy", "-q"])
    assert result.exit_code == 0, result.output
    assert f"report:    {out / 'report.md'}" in result.output
    doc = json.loads((out / "run.json").read_text())
    for rec in doc["per_frame"]:  # the recorded statistics are those of the written maps
        assert rec["disparity"] == disparity_stats(np.load(out / "disp" / f"{rec['index']:06d}.npy"))
    text = (out / "report.md").read_text()
    assert text == render_run_report(doc)
    median = statistics.median(r["ms"] for r in doc["per_frame"])
    assert text.startswith("# tcstereo run, 4 of 4 frames\n")
    assert f"| left | {seq.left.resolve()} (4 frames, 64x48) |" in text
    assert "| method | sgbm |" in text and "| poses | none: every frame on its own |" in text
    assert f"median {median:.1f} ms" in text
    medians = [r["disparity"]["median"] for r in doc["per_frame"]]
    assert f"Median disparity of the frames: {min(medians):.2f} to {max(medians):.2f} px" in text
    assert "`disp/` (npy), `disparity.mp4`, `run.json`" in text
    assert "Frames without a temporal state" not in text  # no poses asked for
    assert "Warnings" not in text and "| samples |" not in text  # none here; 8-bit frames


def test_report_of_an_incomplete_document_with_no_valid_pixel() -> None:
    doc = {
        "complete": False, "error": "interrupted", "timing": {"started": "t0", "finished": None},
        "settings": {
            "inputs": {"left": {"path": "both.mp4", "frames": 3, "size": [10, 20]}, "right": {"path": "both.mp4"},
                       "stereo_layout": "sbs"},
            "frames": {"start": 0, "end": 3, "stride": 1, "count": 3}, "size": [10, 20], "calibration": None,
            "poses": {"source": "auto"}, "method": {"name": "sgbm"}, "outputs": {"formats": ["png"]},
        },
        "poses": {"fallbacks": [{"frame": 1}], "direct": []},
        "per_frame": [{"index": 0, "ms": 5.0, "info": {"temporal": False}, "disparity": disparity_stats(np.zeros(4))}],
    }
    doc["settings"]["inputs"]["bit_depth"] = 12
    doc["warnings"] = ["the baseline is 100 m; ...", "1 image(s), the first a.png (frame 2), hold samples ..."]
    text = render_run_report(doc)
    assert "| samples | 16-bit, read as 12-bit (4095 is white) |" in text
    assert "## Warnings\n\n- the baseline is 100 m; ...\n- 1 image(s), the first a.png (frame 2)" in text
    assert "| complete | no (interrupted) |" in text and "# tcstereo run, 1 of 3 frames" in text
    assert "| right | the right half of LEFT (sbs) |" in text
    assert "1 single-frame fallback, 0 frames by direct alignment" in text
    assert "Valid pixels: 0.00 % on average" in text and "Median disparity" not in text
    assert "## Frames without a temporal state\n\n1 of 1:\n\n- the first frame: 0\n" in text
    # the same frames run in single-frame mode on purpose are not listed as a loss of state
    doc["settings"]["method"]["options"] = {"single_frame": True}
    assert "Frames without a temporal state" not in render_run_report(doc)


def test_counts_of_one_take_the_singular_in_the_report_and_its_notes(tmp_path) -> None:
    """Not "1 of 1 frames", "(1 frames, ...)", "1 poses", "1 iterations" or "1 of its 1 frames are done"."""
    doc = {
        "complete": True, "timing": {"started": "t0", "finished": "t1"},
        "settings": {
            "inputs": {"left": {"path": "l", "frames": 1, "size": [10, 20]}, "right": {"path": "r"}},
            "frames": {"start": 0, "end": 1, "stride": 1, "count": 1}, "size": [10, 20], "calibration": None,
            "poses": {"path": "p.txt", "format": "tum", "count": 1},
            "method": {"name": "tcstereo", "description": {"iters": 1}}, "outputs": {"formats": ["png"]},
        },
        "per_frame": [{"index": 0, "ms": 5.0, "info": {}, "disparity": disparity_stats(np.ones(4))}],
    }
    text = render_run_report(doc)
    assert text.startswith("# tcstereo run, 1 of 1 frame\n")
    assert "| left | l (1 frame, 20x10) |" in text and "| poses | p.txt (tum, 1 pose) |" in text
    assert "| method | tcstereo, 1 iteration |" in text
    record = {"tool": "tcstereo", "complete": False, "error": "interrupted", "frames_done": [0], "settings": {"frames": {"count": 1}}}
    (tmp_path / "run.json").write_text(json.dumps(record))
    assert unfinished_run_note(tmp_path, "it is scored") == (f"the run in {tmp_path} did not finish (interrupted): "
                                                             "1 of its 1 frame is done, and it is scored")


def test_the_run_readers_share_one_parse_and_see_a_rewritten_record(tmp_path) -> None:
    """The readers parse run.json once per version of the file; a record rewritten (atomically,
    as runs do) is read anew, and a caller changing the settings it got changes nothing shared."""
    import json

    from tcstereo_cli.io.atomic import atomic_write
    from tcstereo_cli.run_report import read_run_frames_done, read_run_settings

    def record(done: list[int]) -> None:
        with atomic_write(tmp_path / "run.json", "w") as f:
            json.dump({"tool": "tcstereo", "settings": {"frames": {"count": 3}}, "frames_done": done}, f)

    record([0])
    assert read_run_frames_done(tmp_path) == {0}
    read_run_settings(tmp_path)["frames"]["count"] = 99
    assert read_run_settings(tmp_path) == {"frames": {"count": 3}}
    record([0, 1])
    assert read_run_frames_done(tmp_path) == {0, 1}
    (tmp_path / "run.json").unlink()
    assert read_run_frames_done(tmp_path) is None and read_run_settings(tmp_path) is None


def test_the_fallback_summary_names_each_reason() -> None:
    """Frames that fell back on their own, restarted by a failed pose estimate, ran without a pose
    file found contradicting the images, or from a fresh state while it was in doubt; none that fell
    back: nothing to say."""
    from tcstereo_cli.run_report import fallback_summary

    frames = [{"index": 0, "info": {"fallback": False}},
              {"index": 1, "info": {"fallback": True, "coverage": 0.1}},
              {"index": 2, "info": {"fallback": True, "coverage": 0.3}},
              {"index": 3, "info": {"fallback": True}, "pose_restart": True},
              {"index": 4, "info": {"fallback": True}, "pose_dropped": True},
              {"index": 5, "info": {"fallback": True}, "pose_doubted": True}]
    assert fallback_summary({"per_frame": frames}) == (
        "5 of 6 frames ran single-frame (2 as the warped previous frame covered too little of the view, median "
        "coverage 0.20; 1 restarted by a failed pose estimate; 1 without the pose file's poses, which contradict "
        "the images; 1 from a fresh state, as the pose file's motion to it disagreed with the images (the file "
        "was kept))")
    assert fallback_summary({"per_frame": frames[:1]}) is None


def test_another_tools_run_json_is_read_as_no_run(tmp_path) -> None:
    """eval, export-video and fuse read a run's settings through run_report; a run.json another tool
    wrote (no "tool": "tcstereo") was taken as a run's, as --overwrite once took it."""
    import json

    from tcstereo_cli.run_report import read_run_settings

    (tmp_path / "run.json").write_text(json.dumps({"experiment": "x", "settings": {"frames": {"count": 3}}}))
    assert read_run_settings(tmp_path) is None
    (tmp_path / "run.json").write_text(json.dumps({"tool": "tcstereo", "settings": {"frames": {"count": 3}}}))
    assert read_run_settings(tmp_path) == {"frames": {"count": 3}}
