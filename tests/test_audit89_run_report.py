"""report.md: the weights' hash labelled, short method times in ms, the method's time told from the
run's wall time (run.json timing), and the preview video's colour map and range (run.json video)."""

from __future__ import annotations

from typing import Any

from tcstereo_cli.run_report import render_run_report


def _doc(**changes: Any) -> dict[str, Any]:
    """A run.json document of 3 frames of 0.4 ms each, run from 09:49:37 to 09:49:52."""
    doc: dict[str, Any] = {
        "complete": True, "error": None,
        "timing": {"started": "2026-12-18T09:49:37+00:00", "finished": "2026-12-18T09:49:52+00:00"},
        "settings": {
            "inputs": {"left": {"path": "l", "frames": 3, "size": [24, 32]}, "right": {"path": "r"}},
            "frames": {"start": 0, "end": 3, "stride": 1, "count": 3}, "size": [24, 32], "calibration": None,
            "poses": None,
            "method": {"name": "tcstereo", "description": {
                "weights": {"preset": "fast", "sha256": "410951244793" + "ab" * 26}, "iters": 5}},
            "outputs": {"formats": ["npy"]},
        },
        "per_frame": [{"index": i, "ms": 0.4} for i in range(3)],
        "video": {"path": "disparity.mp4", "frames": 3, "range": [2.625, 47.375], "colormap": "inferno"},
    }
    doc.update(changes)
    return doc


def test_the_weights_hash_is_labelled() -> None:
    text = render_run_report(_doc())
    assert "| method | tcstereo, fast weights (tensors' sha256 410951244793…), 5 iterations |" in text
    assert "fast weights 410951244793" not in text


def test_a_short_run_s_method_time_is_given_in_ms_and_told_from_its_wall_time() -> None:
    text = render_run_report(_doc())
    assert ("Method time per frame (the stereo method alone; reading the frames, writing the files and the video "
            "are not counted): median 0.4 ms (2500.00 frames/s), 90th percentile 0.4 ms, 1.2 ms in all.") in text
    assert "0.0 s in all" not in text
    assert ("Wall time of the run: 15 s (0.20 frames/s) from its start to its finish (run.json timing, to the "
            "second; a run resumed with --resume counts from its first start).") in text
    same_second = _doc(timing={"started": "2026-12-18T09:49:37+00:00", "finished": "2026-12-18T09:49:37+00:00"})
    assert "Wall time of the run: under 1 s from its start" in render_run_report(same_second)
    for timing in ({"started": "2026-12-18T09:49:37+00:00", "finished": None}, {"started": "t0"}):
        assert "Wall time" not in render_run_report(_doc(timing=timing))  # not finished, or no time on record


def test_the_preview_video_s_colour_map_and_range_are_shown() -> None:
    assert "| video | `disparity.mp4`, inferno colour map, range 2.6..47.4 px, 3 frames |" in render_run_report(_doc())
    exported = {"path": "disparity.mp4", "frames": 3, "range": [0.0, 0.01], "colormap": "kitti", "by": "export-video"}
    assert ("| video | `disparity.mp4`, kitti colour map, range 0.000..0.010 px, 3 frames, by export-video |"
            in render_run_report(_doc(video=exported)))
    assert "| video |" not in render_run_report(_doc(video=None))
