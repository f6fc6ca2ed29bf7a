"""Audit 97: what a library caller gives the run, read as ``tcstereo run`` reads it.

* ``read_calibration`` returns a file's calibration as written; :func:`calibration_for_frames` is
  what ``tcstereo run --calib`` makes of it for the frames: scaled from the frame size the file
  states, refused for another aspect ratio, warned of (a baseline in millimetres, a Middlebury
  ``doffs``).
* ``RunConfig(poses_path=...)`` without ``trajectory`` ran single-frame without a word.
* ``open_stereo``'s ``start``, ``end`` and ``scale`` neither select nor resize frames
  (``iter_pairs`` selects, resizing is the caller's): its docstring now says so, and this pins it.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.frames import iter_pairs, open_stereo
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.pipeline import RunConfig, run_sequence


def _calib_json(path: Path, width: int, height: int, fx: float, baseline: float) -> Path:
    """A JSON calibration stating the frame size it was made for, its principal point central."""
    path.write_text(json.dumps({"fx": fx, "fy": fx, "cx": (width - 1) / 2, "cy": (height - 1) / 2,
                                "baseline": baseline, "image_width": width, "image_height": height}))
    return path


def test_calibration_for_frames_is_the_calibration_and_the_warnings_tcstereo_run_takes(make_sequence, tmp_path):
    """The camera of the 64x48 frames (fx 50) calibrated at 128x96 (fx 100), its baseline in
    millimetres (200): read_calibration gave fx 100 without a word, 2x the depth. The function
    gives what the run hands the method (settings.calibration) and the run's warnings, word for word."""
    from tcstereo_cli.calibration_fit import calibration_for_frames  # new in audit 97

    seq = make_sequence(tmp_path / "seq")
    path = _calib_json(tmp_path / "calib_128.json", 128, 96, 2 * seq.fx, 200.0)
    left, _ = open_stereo(seq.left, seq.right)

    calib, warnings = calibration_for_frames(path, left.size, frames=seq.left)

    assert calib == StereoCalibration(seq.fx, seq.fx, seq.cx, seq.cy, 200.0)
    assert warnings[0] == f"{path}: the calibration is for 128x96 frames; it is scaled to these 64x48 ones"
    assert warnings[1].startswith(f"{path}: the baseline is 200 m; if the calibration is in millimetres")
    assert len(warnings) == 2
    heard: list[str] = []
    result = run_sequence(RunConfig(left=seq.left, right=seq.right, out_dir=tmp_path / "out", end=1, video=False,
                                    calib=read_calibration(path), calib_source=str(path)), warn=heard.append)
    assert json.loads(result.run_json.read_text())["settings"]["calibration"] == calib.to_dict()
    assert [w for w in heard if w.startswith(str(path))] == warnings


def test_calibration_for_frames_refuses_another_aspect_ratio_and_warns_of_a_doffs(tmp_path):
    """A file for 128x48 frames is not scaled onto 64x48 ones; a Middlebury doffs, which the run
    refuses with depth and poses, is warned of; a file for these frames is taken as written."""
    from tcstereo_cli.calibration_fit import calibration_for_frames  # new in audit 97

    with pytest.raises(InputError, match=r"calib_wide\.json: the calibration is for 128x48 frames, these are "
                                         r"64x48 \(another aspect ratio\)"):
        calibration_for_frames(_calib_json(tmp_path / "calib_wide.json", 128, 48, 50.0, 0.1), (48, 64))
    same = _calib_json(tmp_path / "calib_64.json", 64, 48, 50.0, 0.1)
    assert calibration_for_frames(same, (48, 64)) == (read_calibration(same), [])
    mb = tmp_path / "calib.txt"
    mb.write_text("cam0=[50 0 31.5; 0 50 23.5; 0 0 1]\ncam1=[50 0 33.5; 0 50 23.5; 0 0 1]\ndoffs=2\nbaseline=100\n"
                  "width=64\nheight=48\n")
    calib, warnings = calibration_for_frames(mb, (48, 64))
    assert calib.baseline_m == pytest.approx(0.1)
    assert warnings == [f"{mb}: Middlebury doffs 2 px: depth is fx * baseline / (d + doffs), which "
                        "depth_from_disparity, point clouds and a method given poses get wrong with this "
                        "calibration; the disparity alone comes out right"]
    with pytest.raises(ValueError, match=r"size_hw must be the frames' \(H, W\), two positive integers, "
                                         r"got \(48, 64, 3\)"):
        calibration_for_frames(same, (48, 64, 3))  # type: ignore[arg-type]  # an image's shape


def test_runconfig_refuses_a_pose_file_without_its_trajectory(stereo_sequence, tmp_path):
    """``poses_path`` is what run.json records; the run's poses are ``trajectory``. Without it the
    run went single-frame (settings.poses null, every frame temporal false) and said nothing."""
    seq = stereo_sequence
    calib = read_calibration(seq.calib)
    with pytest.raises(ValueError, match=r"RunConfig\.poses_path .*poses_tum\.txt is only recorded in run\.json, "
                                         r"and trajectory is None: .*pass trajectory=read_poses\("):
        RunConfig(left=seq.left, right=seq.right, out_dir=tmp_path / "out", calib=calib,
                  poses_path=str(seq.poses_tum))
    config = RunConfig(left=seq.left, right=seq.right, out_dir=tmp_path / "out", calib=calib,
                       trajectory=read_poses(seq.poses_tum), poses_path=seq.poses_tum)
    assert config.poses_path == seq.poses_tum


def test_open_stereo_start_end_scale_select_and_resize_nothing_iter_pairs_selects(make_sequence, tmp_path):
    """What open_stereo's docstring now says (it said start/end select frames and scale resizes
    them): the views keep all 6 frames at 64x48; iter_pairs reads range(start, stop), indexed so."""
    seq = make_sequence(tmp_path / "seq", n_frames=6)
    left, right = open_stereo(seq.left, seq.right, start=2, end=4, scale=0.5)
    assert (len(left), len(right), left.size) == (6, 6, (48, 64))
    assert [(i, l.shape, r.shape) for i, l, r in iter_pairs(left, right, 2, 4)] == [
        (2, (48, 64, 3), (48, 64, 3)), (3, (48, 64, 3), (48, 64, 3))]
