"""A run's two trajectory files, ``poses_tum.txt`` and ``poses_kitti.txt``, are written as one set:
a refusal of either (a frame without a pose, which only KITTI refuses) or a fault leaves neither."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.geometry import visual_odometry
from tcstereo_cli.io import atomic
from tcstereo_cli.io import poses
from tcstereo_cli.io.poses import Trajectory, read_poses, write_kitti, write_tum
from tcstereo_cli.pipeline import run_sequence
from test_run_lifecycle import _config


def _trajectory(missing: int | None = None, y: float = 0.0) -> Trajectory:
    """Three poses 0.1 m apart along x, at height ``y``, at 0, 0.1, 0.2 s; frame ``missing`` without
    one (NaN)."""
    T = np.stack([np.eye(4)] * 3)
    T[:, 0, 3], T[:, 1, 3] = [0.0, 0.1, 0.2], y
    if missing is not None:
        T[missing] = np.nan
    return Trajectory(T, np.array([0.0, 0.1, 0.2]))


def test_the_two_files_are_those_write_tum_and_write_kitti_write(tmp_path):
    traj = _trajectory()
    write_tum(tmp_path / "one_tum.txt", traj)
    write_kitti(tmp_path / "one_kitti.txt", traj)
    got = poses.write_pose_files(tmp_path / "tum.txt", tmp_path / "kitti.txt", traj)
    assert got == (tmp_path / "tum.txt", tmp_path / "kitti.txt")
    assert (tmp_path / "tum.txt").read_bytes() == (tmp_path / "one_tum.txt").read_bytes()
    assert (tmp_path / "kitti.txt").read_bytes() == (tmp_path / "one_kitti.txt").read_bytes()
    np.testing.assert_allclose(read_poses(tmp_path / "tum.txt", "tum").T_world_cam, traj.T_world_cam)


def test_a_frame_without_a_pose_leaves_both_files_as_they_were(tmp_path):
    tum, kitti = tmp_path / "poses_tum.txt", tmp_path / "poses_kitti.txt"
    with pytest.raises(InputError, match=r"poses_kitti.txt: frame 1 has no pose"):
        poses.write_pose_files(tum, kitti, _trajectory(missing=1))
    assert sorted(tmp_path.iterdir()) == []  # no TUM file without its KITTI partner
    poses.write_pose_files(tum, kitti, _trajectory())
    before = (tum.read_bytes(), kitti.read_bytes())
    with pytest.raises(InputError, match=r"frame 1 has no pose"):
        poses.write_pose_files(tum, kitti, _trajectory(missing=1))
    assert (tum.read_bytes(), kitti.read_bytes()) == before  # not a new TUM file beside the old KITTI one


def test_a_full_disk_on_the_second_file_leaves_the_first_as_it_was(tmp_path, monkeypatch):
    tum, kitti = tmp_path / "poses_tum.txt", tmp_path / "poses_kitti.txt"
    poses.write_pose_files(tum, kitti, _trajectory())
    before = (tum.read_bytes(), kitti.read_bytes())
    real = atomic._create

    def create(tmp: Path) -> int:
        if "poses_kitti" in tmp.name:
            raise OSError(28, "No space left on device")
        return real(tmp)

    monkeypatch.setattr(atomic, "_create", create)
    with pytest.raises(OutputError, match="poses_kitti.txt: No space left on device"):
        poses.write_pose_files(tum, kitti, _trajectory(y=1.0))
    assert (tum.read_bytes(), kitti.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["poses_kitti.txt", "poses_tum.txt"]  # no temporaries


def test_a_run_whose_trajectory_kitti_refuses_writes_neither_pose_file(stereo_sequence, tmp_path, monkeypatch):
    """``--poses auto`` wrote poses_tum.txt, then write_kitti refused a frame without a pose: the TUM file
    stood alone in the run's folder, unrecorded."""
    seq, out = stereo_sequence, tmp_path / "o"
    real = visual_odometry.OnlineTrajectory.as_trajectory

    def with_a_frame_unposed(self, *args: Any, **kwargs: Any) -> Trajectory:
        traj = real(self, *args, **kwargs)
        T = traj.T_world_cam.copy()
        T[2] = np.nan
        return Trajectory(T, traj.timestamps)

    monkeypatch.setattr(visual_odometry.OnlineTrajectory, "as_trajectory", with_a_frame_unposed)
    with pytest.raises(InputError, match=r"poses_kitti.txt: frame 2 has no pose"):
        run_sequence(_config(seq, out, auto_poses=True))
    assert not (out / "poses_tum.txt").exists() and not (out / "poses_kitti.txt").exists()
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["poses"]["files"] is None
    assert doc["error"].startswith(f"InputError: {out / 'poses_kitti.txt'}: frame 2 has no pose")
