"""TartanAir pose files (``pose_left.txt``: ``tx ty tz qx qy qz qw``, the body's pose in NED) read by
``tcstereo run --poses``: detection by name, the camera-frame motion, and the 7-column refusal."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.options import pose_options, resolve_poses
from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import relative_pose, transform_points
from tcstereo_cli.io.poses import detect_pose_format, read_poses, read_tartanair_poses
from tcstereo_cli.run_poses import match_poses

S = float(np.sqrt(0.5))

#: by hand, in NED (x north, y east, z down), the body facing north at first:
#: 0 at the origin; 1 m north; then 1 m east; then 0.5 m down, turned +90 deg about down (facing east)
NED_LINES = [
    "0 0 0 0 0 0 1",
    "1 0 0 0 0 0 1",
    "1 1 0 0 0 0 1",
    f"1 1 0.5 0 0 {S} {S}",
]


def _pose_file(folder: Path, name: str = "pose_left.txt", lines: list[str] = NED_LINES) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_a_ned_trajectory_moves_the_camera_as_derived_by_hand(tmp_path: Path) -> None:
    """Camera axes are x = east (right), y = down, z = north (forward) while the body faces north:
    1 m north is 1 m forward (+z), 1 m east 1 m right (+x), 0.5 m down +y; turned to face east, the
    camera's forward axis is camera 0's right axis, and its right axis is camera 0's back (south)."""
    p = _pose_file(tmp_path / "P000")
    assert detect_pose_format(p) == "tartanair"
    traj = read_poses(p)
    assert traj.timestamps is None and len(traj) == 4  # one pose per frame, by index
    T0 = traj[0]
    np.testing.assert_allclose(np.linalg.inv(T0) @ traj[1], _pose(np.eye(3), [0, 0, 1]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(T0) @ traj[2], _pose(np.eye(3), [1, 0, 1]), atol=1e-12)
    turned = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # columns: cam x -> -z, y -> y, z -> +x
    np.testing.assert_allclose(np.linalg.inv(T0) @ traj[3], _pose(turned, [1, 0.5, 1]), atol=1e-12)
    # the motion a run warps frame 1 into frame 2 with: a point 5 m ahead of camera 1 is 1 m left of camera 2's axis
    np.testing.assert_allclose(transform_points(relative_pose(traj[1], traj[2]), np.array([0.0, 0, 5])), [-1, 0, 5],
                               atol=1e-12)
    np.testing.assert_array_equal(read_tartanair_poses(p), traj.T_world_cam)
    assert detect_pose_format(_pose_file(tmp_path / "R", "pose_right.txt")) == "tartanair"


def _pose(R: np.ndarray, t: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_tartanair_poses_belong_to_frames_by_index(tmp_path: Path) -> None:
    traj = read_poses(_pose_file(tmp_path))
    poses = match_poses(traj, 4, [0, 2], times=np.array([0.0, 0.2]))  # frame times, none in the poses
    np.testing.assert_array_equal(poses, traj.T_world_cam)
    poses = match_poses(traj, 6, [1, 3])  # a pose for each frame up to the last processed
    np.testing.assert_array_equal(poses[[1, 3]], traj.T_world_cam[[1, 3]])


def test_seven_numbers_in_a_file_of_another_name_name_tartanair(tmp_path: Path) -> None:
    p = _pose_file(tmp_path, "traj.txt")
    (tmp_path / "image_left").mkdir()  # beside a TartanAir trajectory's images: it could be TartanAir's
    hint = (r"; 7 numbers is TartanAir's layout \(tx ty tz qx qy qz qw, the body's pose in NED, one per frame\): "
            r"--pose-format tartanair reads it$")
    with pytest.raises(InputError, match=r"traj\.txt line 1: expected 8 numbers \(TUM\) or 12 \(KITTI\), got 7" + hint):
        detect_pose_format(p)
    with pytest.raises(InputError, match=r"line 1: expected 8 numbers \(TUM\), got 7" + hint):
        read_poses(p, "tum")
    by_name = read_poses(_pose_file(tmp_path / "t")).T_world_cam
    np.testing.assert_array_equal(read_poses(p, "tartanair").T_world_cam, by_name)
    # a TUM line that lost a number further down is no TartanAir file: no hint
    tum = _pose_file(tmp_path, "tum.txt", ["0 0 0 0 0 0 0 1", "0.1 0 0 0 0 0 1"])
    with pytest.raises(InputError, match=r"tum\.txt line 2: expected 8 numbers \(TUM\), got 7$"):
        read_poses(tum)
    # a pose_left.txt of 8 numbers a line is read by its count (TUM), not by its name
    assert detect_pose_format(_pose_file(tmp_path / "u", lines=["0 0 0 0 0 0 0 1"])) == "tum"


def test_tartanair_faults_name_the_line(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"pose_left\.txt line 2: expected 7 numbers \(TartanAir\), got 8$"):
        read_poses(_pose_file(tmp_path / "a", lines=["0 0 0 0 0 0 1", "1 0 0 0 0 0 1 9"]))
    with pytest.raises(InputError, match=r"pose_left\.txt line 1: quaternion \(qx qy qz qw\) has norm 0, expected 1"):
        read_poses(_pose_file(tmp_path / "b", lines=["0 0 0 0 0 0 0"]))


def test_run_options_take_and_detect_the_tartanair_format(tmp_path: Path) -> None:
    p = _pose_file(tmp_path)
    traj, fmt = resolve_poses(p, None)
    assert fmt == "tartanair" and len(traj) == 4
    assert resolve_poses(_pose_file(tmp_path / "x", "x.txt"), "tartanair")[1] == "tartanair"

    @click.command()
    @pose_options(auto=True)
    def cmd(poses_path: Path, pose_format: str | None) -> None:
        click.echo(resolve_poses(poses_path, pose_format)[1])

    result = CliRunner().invoke(cmd, ["--poses", str(p), "--pose-format", "tartanair"])
    assert result.exit_code == 0 and result.output == "tartanair\n", result.output
