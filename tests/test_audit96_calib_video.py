"""Files of another kind given for a calibration or a video say what they are: a camera trajectory
(a TUM or KITTI pose file) given as ``--calib`` is named so, with ``--poses``, rather than refused
for a ``P0`` it does not hold; a file that holds no video container (text, or bytes that are no
MP4 box) is not a video file, while an MP4 cut off before its index keeps the explanation that the
recording was interrupted."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import make_pose, quat_to_matrix
from tcstereo_cli.io.calib import read_calibration, read_calibration_file
from tcstereo_cli.io.poses import Trajectory, write_kitti, write_tum
from tcstereo_cli.io.video import VideoWriter, probe_video

#: a rectified KITTI pair's rows, without labels (fx 114.25, baseline 0.2 m)
P0 = "114.25 0 79.5 0 0 114.25 59.5 0 0 0 1 0"
P1 = "114.25 0 79.5 -22.85 0 114.25 59.5 0 0 0 1 0"


def _trajectory(n: int) -> Trajectory:
    """``n`` poses of a camera moving forward and turning a little, the first one the identity
    (as KITTI's ground truth starts), at 10 Hz."""
    poses = [make_pose(quat_to_matrix(np.array([0.0, 0.02 * k, 0.0, 1.0]) / np.hypot(1.0, 0.02 * k)),
                       np.array([0.01 * k, 0.0, 0.5 * k])) for k in range(n)]
    return Trajectory(np.stack(poses), timestamps=0.1 * np.arange(n))


def _refusal(path: Path) -> str:
    with pytest.raises(InputError) as info:
        read_calibration_file(path)
    return str(info.value)


@pytest.mark.parametrize(("fmt", "n", "layout"), [
    ("tum", 6, "a TUM pose file: 6 lines of 8 numbers, timestamp tx ty tz qx qy qz qw"),
    ("kitti", 6, "a KITTI pose file: 6 lines of 12 numbers, each a camera pose [R | t], where a KITTI "
                 "calibration's rows P0 .. P3 are projections K [I | t]"),
    ("kitti", 2, "a KITTI pose file: 2 lines of 12 numbers, each a camera pose [R | t], where a KITTI "
                 "calibration's rows P0 .. P3 are projections K [I | t]"),
], ids=["tum", "kitti", "kitti-2-lines"])
def test_a_pose_file_given_as_calibration_is_named_a_camera_trajectory(tmp_path: Path, fmt: str, n: int,
                                                                       layout: str) -> None:
    """It said ``line 2: P0: expected 12 numbers, got 8`` (TUM) or that ``P0 and P1 ... differ in cy``
    (KITTI poses, whose rows were read as projections); a KITTI pose file as short as a calibration
    (2 rows) is told by its rotation. Unlabelled KITTI calibration rows still read."""
    path = tmp_path / f"poses_{fmt}.txt"
    (write_tum if fmt == "tum" else write_kitti)(path, _trajectory(n))
    assert _refusal(path) == (f"{path}: a camera trajectory ({layout}), not a stereo calibration; pose files go "
                              "to --poses")
    calib = tmp_path / "calib.txt"
    calib.write_text(f"{P0}\n{P1}\n{P0}\n{P1}\n")
    c = read_calibration(calib)
    assert (c.fx, c.cx, c.cy, c.baseline_m) == (114.25, 79.5, 59.5, pytest.approx(0.2))
    calib.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 -0.5 0 1 0 0 0 0 1 0\n")  # K = I: a rotation, yet projections
    assert read_calibration(calib).baseline_m == pytest.approx(0.5)


def _boxes(data: bytes) -> list[tuple[bytes, bytes]]:
    """The top-level boxes of an MP4, ``(type, whole box)``, in file order."""
    boxes, at = [], 0
    while at + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[at:at + 8])
        size = struct.unpack(">Q", data[at + 8:at + 16])[0] if size == 1 else size or len(data) - at
        boxes.append((kind, data[at:at + size]))
        at += size
    return boxes


def _video_refusal(path: Path) -> str:
    with pytest.raises(InputError) as info:
        probe_video(path)
    return str(info.value)


def test_a_file_with_no_video_container_is_not_a_video_file(tmp_path: Path) -> None:
    """A text file named .mp4 was described as an interrupted recording (imageio-ffmpeg's
    explanation of a missing ``moov``); it, and bytes that are no MP4 box, are not a video file,
    while a recording cut off before its index (``ftyp`` and ``mdat``, no ``moov``) keeps that
    explanation."""
    text = tmp_path / "fake.mp4"
    text.write_text("hi\n")
    assert _video_refusal(text) == f"{text}: cannot read video: not a video file (it holds text, beginning 'hi')"
    notes = tmp_path / "notes.avi"
    notes.write_text("  \n# take 3: left camera\nshutter 1/500\n")
    assert _video_refusal(notes) == (f"{notes}: cannot read video: not a video file (it holds text, beginning "
                                     "'# take 3: left camera')")
    noise = tmp_path / "noise.mov"
    noise.write_bytes(np.random.default_rng(0).integers(128, 256, 3000, dtype=np.uint8).tobytes())
    assert _video_refusal(noise) == (f"{noise}: cannot read video: not a video file (no MP4 / QuickTime box at its "
                                     "start, where an MP4 starts with its ftyp box)")

    whole = tmp_path / "whole.mp4"
    with VideoWriter(whole, fps=10) as writer:
        for k in range(3):
            writer.write(np.full((24, 32, 3), 40 * k, np.uint8))
    boxes = _boxes(whole.read_bytes())
    assert [kind for kind, _ in boxes][0] == b"ftyp" and b"moov" in dict(boxes)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(b"".join(box for kind, box in boxes if kind != b"moov"))
    refusal = _video_refusal(cut)
    assert refusal.startswith(f"{cut}: cannot read video (Could not load meta information: "), refusal
    assert "has no moov atom (its index). The recording was probably interrupted" in refusal
