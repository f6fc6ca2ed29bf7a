"""eval checks the pose file against the ground truth, without images: frame t+1's ground truth
aligned to frame t with the poses, as the predictions are, is frame t's with poses that fit, and
not with a file written world-to-camera or in other axes (TartanAir's NED), whose temporal metrics
of a perfect prediction would be those of the poses. A run folder that dropped the same file says so.

On the tiny sequence of :mod:`test_evaluation` (a plane moving towards the camera, 32 x 48 pixels,
ground truth d_k = 50 / (5 - 0.2 k), 3 frames), predicted exactly.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.evaluation import GT_CONSISTENT_PX, POSE_CHECK_PAIRS, evaluate
from tcstereo_cli.geometry.pose import make_pose
from tcstereo_cli.io.poses import Trajectory, write_tum
from tcstereo_cli.metrics import ground_truth_consistency
from test_evaluation import CALIB, N, gt_disp, make_sequence, poses

#: TartanAir's NED axes (x forward, y right, z down) in a camera's (x right, y down, z forward)
NED = make_pose(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), np.zeros(3))


def perfect(root: Path, with_flow: bool = False) -> tuple[Path, Path]:
    """The sequence, and predictions that are its ground truth."""
    seq, pred = make_sequence(root, with_flow=with_flow)
    for f in (seq / "disp").iterdir():
        shutil.copy(f, pred / f.name)
    return seq, pred


def pose_file(path: Path, T: np.ndarray) -> Path:
    write_tum(path, Trajectory(T, np.arange(len(T), dtype=np.float64)))
    return path


def pose_notes(notes: list[str]) -> list[str]:
    return [n for n in notes if "do not fit the ground truth" in n]


@pytest.mark.parametrize("with_flow", [False, True])
def test_world_to_camera_poses_are_named_with_the_reading_that_fits(tmp_path: Path, with_flow: bool) -> None:
    """Read as camera-to-world, the inverted file moves the camera backwards: the converted
    disparity of frame 1 (4.8 m) is that of 4.6 m in frame 0, 10.87 px against 10 (0.95 px for the
    next pair); flow or projection, the alignment is the predictions'."""
    seq, pred = perfect(tmp_path, with_flow)
    wrong = pose_file(tmp_path / "inverted.txt", np.linalg.inv(poses()))
    r = evaluate(pred, seq, poses=wrong)
    assert {p["alignment"] for p in r.pairs} == {"flow" if with_flow else "projection"}
    assert r.summary["temporal"]["all"]["abs_dd"] == pytest.approx(0.908, abs=1e-3)  # of a perfect prediction
    assert r.notes == [
        f"the poses {wrong} do not fit the ground truth: aligned with them as the predictions are, frame t+1's ground "
        "truth differs from frame t's by a median |Δd| of 0.91 px in 2 of 2 pairs checked (frames 0 to 2; about 0 "
        "with poses that fit), so the temporal metrics measure the poses as much as the predictions; read as "
        "world-to-camera (T_cam_world), the ground truth is consistent (median 0.000 px): is that how it was written?"]
    assert not evaluate(pred, seq).notes  # the sequence's own poses fit


def test_poses_in_other_axes_fit_under_no_reading(tmp_path: Path) -> None:
    """TartanAir's NED poses taken as a camera's: the forward motion becomes a sideways one, and no
    reading of READINGS (inverted, quaternions reordered) makes it forward."""
    seq, pred = perfect(tmp_path)
    ned = pose_file(tmp_path / "ned_as_tum.txt", np.linalg.inv(NED) @ poses() @ NED)
    r = evaluate(pred, seq, poses=ned)
    assert r.notes == [
        f"the poses {ned} do not fit the ground truth: aligned with them as the predictions are, frame t+1's ground "
        "truth differs from frame t's by a median |Δd| of 0.43 px in 2 of 2 pairs checked (frames 0 to 2; about 0 "
        "with poses that fit), so the temporal metrics measure the poses as much as the predictions; no other "
        "reading of it (world-to-camera, quaternions in w x y z order) fits either: are they this sequence's "
        "camera-to-world poses (T_world_cam) of the left camera, in metres, in its axes (x right, y down, z forward; "
        "TartanAir's NED poses are not)?"]


def test_only_the_first_pairs_are_checked_and_most_must_disagree(tmp_path: Path) -> None:
    """A file right on its first pair and wrong on its second (0.45 px): one of two pairs is no majority."""
    seq, pred = perfect(tmp_path)
    T = poses()
    T[2, 2, 3] = 0.2  # frame 2 where frame 1 is: the second pair's camera stands still
    r = evaluate(pred, seq, poses=pose_file(tmp_path / "half.txt", T))
    assert not pose_notes(r.notes)
    assert POSE_CHECK_PAIRS == 3 and GT_CONSISTENT_PX == 0.1


def _run_of(root: Path, pred: Path, settings: dict, **record: object) -> Path:
    """A run folder ``root/run`` of the ``N`` predictions ``pred``: its run.json holds the frames,
    the calibration, ``settings`` beside them and ``record`` at its top."""
    out = root / "run"
    out.mkdir()
    shutil.copytree(pred, out / "disp")
    (out / "run.json").write_text(json.dumps({
        "tool": "tcstereo",
        "settings": {"frames": {"start": 0, "end": N, "stride": 1, "count": N}, "inputs": {"left": {"frames": N}},
                     "calibration": CALIB.to_dict(), **settings},
        **record, "frames_done": list(range(N)), "per_frame": [{"index": i} for i in range(N)]}))
    return out


def _rectified_run(root: Path, seq: Path, pred: Path, R1: np.ndarray) -> Path:
    """A run folder of ``pred`` whose frames were rectified with ``R1`` (run.json ``rectification``):
    eval takes the pose file as the physical camera's and turns it into the rectified camera's."""
    return _run_of(root, pred, {"rectification": {"R1": R1.tolist()}})


def test_a_rectified_run_s_file_is_read_otherwise_as_the_physical_camera_s(tmp_path: Path) -> None:
    """The ground truth is the rectified camera's (turned 10 degrees from the physical one): the
    inverted file of the physical camera is named as world-to-camera, which it is before the
    rectification: inverting the rectified poses instead turns the motion by 10 degrees (sideways by
    3.5 cm a frame, a median of 0.006 px on this plane)."""
    seq, pred = perfect(tmp_path)
    a = np.radians(10.0)
    R1 = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    physical = poses() @ make_pose(R1, np.zeros(3))  # the rectified camera's poses are physical @ R1^-1
    run = _rectified_run(tmp_path, seq, pred, R1)
    assert not evaluate(run, seq, poses=pose_file(tmp_path / "physical.txt", physical)).notes
    wrong = pose_file(tmp_path / "inverted.txt", np.linalg.inv(physical))
    (note,) = pose_notes(evaluate(run, seq, poses=wrong).notes)
    assert note.endswith("read as world-to-camera (T_cam_world), the ground truth is consistent (median 0.000 px): "
                         "is that how it was written?")


def _run_that_dropped(root: Path, pred: Path, poses_file: Path, sha256: str) -> Path:
    """A run folder of ``pred`` whose run.json records the pose file of ``sha256`` and that it
    dropped it from input frame 1 on, as contradicting the images."""
    return _run_of(root, pred, {"poses": {"path": str(poses_file), "format": "tum", "count": N, "sha256": sha256}},
                   poses={"source": "file", "dropped_from": 1, "warning": "the pose file moves the camera ..."})


def test_a_run_that_dropped_the_same_pose_file_says_so(tmp_path: Path) -> None:
    seq, pred = perfect(tmp_path)
    wrong = pose_file(tmp_path / "inverted.txt", np.linalg.inv(poses()))
    run = _run_that_dropped(tmp_path, pred, wrong, hashlib.sha256(wrong.read_bytes()).hexdigest())
    r = evaluate(run, seq, poses=wrong)
    assert r.notes[0] == (f"the run in {run} found this pose file ({wrong}) contradicting its images and ran without "
                          "it from input frame 1 on (run.json poses.dropped_from); eval aligns the frames with it all "
                          "the same")
    assert len(pose_notes(r.notes)) == 1  # and the ground truth agrees with the run
    # another file (the sequence's, which fits), or the same one changed since: not the one the run dropped
    assert not evaluate(run, seq).notes
    wrong.write_text(wrong.read_text() + "\n")
    assert not any("dropped_from" in n for n in evaluate(run, seq, poses=wrong).notes)


def test_ground_truth_consistency_is_about_zero_with_poses_that_fit() -> None:
    """The metric the check reads: 0 with the sequence's poses, the converted step otherwise;
    a pixel of frame 1 without ground truth leaves out the samples that touch it."""
    T = poses()
    g0, g1 = gt_disp(0), gt_disp(1)
    fit = ground_truth_consistency(g0, g1, T[0], T[1], CALIB)
    assert fit["median_abs_dd"] == pytest.approx(0.0, abs=1e-5) and fit["n_valid"] > 0
    inv = np.linalg.inv(T)
    wrong = ground_truth_consistency(g0, g1, inv[0], inv[1], CALIB)
    assert wrong["median_abs_dd"] == pytest.approx(50.0 / 4.6 - 10.0, abs=1e-4)  # 4.8 m seen as 4.6 m
    holed = g1.copy()
    holed[16, 24] = 0.0
    assert ground_truth_consistency(g0, holed, T[0], T[1], CALIB)["n_valid"] < fit["n_valid"]
    empty = ground_truth_consistency(np.zeros_like(g0), g1, T[0], T[1], CALIB)
    assert np.isnan(empty["median_abs_dd"]) and empty["n_valid"] == 0
