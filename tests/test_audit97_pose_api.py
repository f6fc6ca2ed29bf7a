"""Audit 97, the pose API: writing trajectories with frames without a pose, the processed frames
:func:`frame_poses` takes, and the hint for a pose file of 7 numbers a line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import open_stereo
from tcstereo_cli.io.poses import Trajectory, detect_pose_format, read_poses, write_kitti, write_tum
from tcstereo_cli.run_poses import frame_poses, match_poses
from test_poses_io import _random_traj  # random rigid poses, increasing times
from test_poses_tartanair import _pose_file  # a TartanAir pose_left.txt, 7 numbers a line


def test_tum_leaves_frames_without_a_pose_out_and_kitti_refuses_them(tmp_path: Path) -> None:
    full = _random_traj(3, seed=5)
    T = full.T_world_cam.copy()
    T[1] = np.nan  # frame 1 has no pose (as match_poses gives a frame a run did not process)
    traj = Trajectory(T, full.timestamps)
    write_tum(tmp_path / "t.txt", traj)
    back = read_poses(tmp_path / "t.txt")
    np.testing.assert_array_equal(back.timestamps, full.timestamps[[0, 2]])
    np.testing.assert_allclose(back.T_world_cam, full.T_world_cam[[0, 2]], atol=1e-14)
    write_tum(tmp_path / "i.txt", Trajectory(T))  # without times, each pose at its frame's index
    np.testing.assert_array_equal(read_poses(tmp_path / "i.txt").timestamps, [0.0, 2.0])
    with pytest.raises(InputError, match=r"k\.txt: frame 1 has no pose \(NaN throughout; 1 of 3 frames has none\), "
                                         r"and a KITTI file holds one pose a line for every frame"):
        write_kitti(tmp_path / "k.txt", traj)
    none = Trajectory(np.full((2, 4, 4), np.nan))
    with pytest.raises(InputError, match=r"n\.txt: no pose to write: none of the trajectory's 2 frames has one"):
        write_tum(tmp_path / "n.txt", none)
    assert not (tmp_path / "k.txt").exists() and not (tmp_path / "n.txt").exists()  # nothing read_poses refuses


def test_frame_poses_refuses_indices_out_of_order_or_range_and_gives_a_copy(stereo_sequence) -> None:
    left, _ = open_stereo(stereo_sequence.left, stereo_sequence.right)  # 4 frames named by number, no times
    traj = read_poses(stereo_sequence.poses_tum)
    three = Trajectory(traj.T_world_cam[:3], traj.timestamps[:3])  # one pose per processed frame, in order
    with pytest.raises(InputError, match=r"^frame_poses: indices must increase, each frame once: entry 1 \(1\) is "
                                         r"not after entry 0 \(2\)$"):
        frame_poses(three, "p", left, [2, 1, 0])  # was: frame 0 given pose 2
    with pytest.raises(InputError, match=r"entry 1 \(0\) is not after entry 0 \(0\)$"):
        frame_poses(three, "p", left, [0, 0, 1])
    with pytest.raises(InputError, match=r"^frame_poses: indices hold 9: not a frame of .*left, whose 4 frames are "
                                         r"0 to 3$"):
        frame_poses(traj, "p", left, [0, 9])
    with pytest.raises(InputError, match=r"^match_poses: used must increase"):
        match_poses(three, 4, [2, 1, 0])
    with pytest.raises(TypeError, match=r"^frame_poses: left must be a FrameSource \(what tcstereo_cli\.io\.frames"
                                        r"\.open_frames or open_stereo gives\), got str 'seq/left'$"):
        frame_poses(traj, "p", "seq/left", range(4))  # type: ignore[arg-type]
    poses = frame_poses(traj, "p", left, range(4))  # one pose a frame: every row, as a copy
    np.testing.assert_array_equal(poses, traj.T_world_cam)
    poses[0, 0, 0] = 2.0
    assert traj.T_world_cam[0, 0, 0] == 1.0  # the Trajectory's poses stay rigid


def test_seven_numbers_name_tartanair_only_in_a_file_that_could_be_tartanairs(tmp_path: Path) -> None:
    tum_hint = (r"; 7 numbers is a TUM line without its time \(TUM: timestamp tx ty tz qx qy qz qw\): each line "
                r"needs its pose's time in seconds first$")
    plain = _pose_file(tmp_path / "a", "traj.txt")
    with pytest.raises(InputError, match=r"traj\.txt line 1: expected 8 numbers \(TUM\) or 12 \(KITTI\), got 7"
                                         + tum_hint):
        detect_pose_format(plain)
    with pytest.raises(InputError, match=r"line 1: expected 8 numbers \(TUM\), got 7" + tum_hint):
        read_poses(plain, "tum")
    tartanair_hint = (r"; 7 numbers is TartanAir's layout \(tx ty tz qx qy qz qw, the body's pose in NED, one per "
                      r"frame\): --pose-format tartanair reads it$")
    with pytest.raises(InputError, match=r"pose_left\.txt line 1: expected 8 numbers \(TUM\), got 7" + tartanair_hint):
        read_poses(_pose_file(tmp_path / "b"), "tum")
    beside = _pose_file(tmp_path / "c", "traj.txt")
    (tmp_path / "c" / "image_left").mkdir()  # in a TartanAir trajectory's folder
    with pytest.raises(InputError, match=r"got 7" + tartanair_hint):
        detect_pose_format(beside)
