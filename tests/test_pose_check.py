"""PoseFileCheck on constructed motions: the images' estimate is the true motion (a stub visual
odometry), the file is the true trajectory written in some world frame, as it is or misread."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.pose import invert_pose, make_pose, matrix_to_quat, quat_to_matrix, relative_pose
from tcstereo_cli.geometry.pose_check import PoseFileCheck
from tcstereo_cli.geometry.visual_odometry import PoseEstimate

CALIB = StereoCalibration(fx=200.0, fy=200.0, cx=79.5, cy=59.5, baseline_m=0.1)
IMAGE = np.zeros((2, 2, 3), np.uint8)  # the stub estimate does not look at the images


def _trajectory(n: int = 6) -> np.ndarray:
    """``[n, 4, 4]`` camera-to-world poses of a camera walking 15 mm a frame (a little right and up)
    and turning faster each frame: 0.1, 0.6, 1.1, ... degrees about y, 0.1 about x."""
    poses = [np.eye(4)]
    for k in range(n - 1):
        turn = Rotation.from_euler("yx", [0.1 + 0.5 * k, 0.1], degrees=True).as_matrix()
        poses.append(poses[-1] @ make_pose(turn, np.array([0.004, -0.002, 0.015])))
    return np.stack(poses)


def _world(euler_xyz_deg: tuple[float, float, float]) -> np.ndarray:
    """The file's world frame: turned by ``euler_xyz_deg``, its origin 5, -3, 12 m away."""
    return make_pose(Rotation.from_euler("xyz", euler_xyz_deg, degrees=True).as_matrix(), np.array([5.0, -3.0, 12.0]))


def _written_wxyz(poses: np.ndarray) -> np.ndarray:
    """The poses a reader taking ``x y z w`` gets from a file whose quaternions are written ``w x y z``."""
    out = []
    for T in poses:
        x, y, z, w = matrix_to_quat(T[:3, :3])
        out.append(make_pose(quat_to_matrix(np.array([w, x, y, z])), T[:3, 3]))
    return np.stack(out)


class _TrueMotion:
    """A visual odometry whose estimates are given motions ``T_cur_prev``, in order."""

    def __init__(self, motions: list[np.ndarray]) -> None:
        self.motions = list(motions)

    def estimate(self, *args: object, **kwargs: object) -> PoseEstimate:
        return PoseEstimate(self.motions.pop(0), 100, 100, 100, 0.1, True)


def _check(file_poses: np.ndarray, seen: list[np.ndarray]) -> tuple[list[str], list[int | None], PoseFileCheck]:
    """Feed the check frame by frame as a run does: the warnings it gave, its ``doubted_from``
    after each frame's check, and the check."""
    chk = PoseFileCheck(CALIB)
    chk.vo = _TrueMotion(seen)  # type: ignore[assignment]
    warnings, doubted = [], []
    for i, pose in enumerate(file_poses):
        if chk.done:
            break
        warning = chk.check(i, IMAGE, IMAGE, pose)
        doubted.append(chk.doubted_from)
        if warning is not None:
            warnings.append(warning)
            break
        chk.remember(i, IMAGE, IMAGE, np.zeros((2, 2)), pose)
    return warnings, doubted, chk


def _share_of_fit(motion: np.ndarray, seen: np.ndarray) -> float:
    """How far ``motion`` is from ``seen`` as a share of what fits (PoseFileCheck._score's rule):
    the larger of the translation error over 0.8 x step + 2 mm and the rotation error over turn + 0.5 deg."""
    step = np.linalg.norm(seen[:3, 3])
    turn = np.degrees(Rotation.from_matrix(seen[:3, :3]).magnitude())
    err_t = np.linalg.norm(motion[:3, 3] - seen[:3, 3])
    err_r = np.degrees(Rotation.from_matrix(motion[:3, :3].T @ seen[:3, :3]).magnitude())
    return float(max(err_t / (0.8 * step + 0.002), err_r / (turn + 0.5)))


TRUTH = _trajectory()
SEEN = [relative_pose(TRUTH[k - 1], TRUTH[k]) for k in range(1, len(TRUTH))]
NAMED = "read as quaternions in w x y z order, the file agrees with them: is that how it was written?"


def test_quaternions_written_w_x_y_z_that_roughly_fit_are_named() -> None:
    """In this world frame the misread file's motions are 0.38 and 0.89 of what fits off the true
    ones (6.1 and 13.2 mm on 15.6 mm steps): the earlier rule let the first pair agree and cleared
    the file after it. The ``w x y z`` reading explains the images exactly, so both pairs disagree."""
    P = _written_wxyz(_world((-83, -70, -166)) @ TRUTH)
    scores = [_share_of_fit(relative_pose(P[k - 1], P[k]), SEEN[k - 1]) for k in (1, 2)]
    assert scores == pytest.approx([0.384, 0.892], abs=1e-3)
    warnings, doubted, chk = _check(P, SEEN)
    assert warnings == [
        "the pose file moves the camera from frame 0 to 1 by (+0, +0, +16) mm, turning 0.14 deg (about x -0.06, "
        "y -0.04, z +0.12), but the images show (+4, -2, +15) mm, turning 0.14 deg (about x +0.10, y +0.10, z +0.00) "
        f"(and the next pair disagrees too); {NAMED}"]
    assert doubted == [None, 1, 1] and chk.done


def test_a_misread_file_that_agrees_on_one_pair_by_chance_is_named_on_the_next_two() -> None:
    """Here the first pair's misread motion is off by only 0.18 of what fits (2.3 mm), as close as
    noise: it agrees, and the earlier rule stopped there. One pair does not clear a file; the next
    two, where the ``w x y z`` reading fits clearly better, name it, from frame 2 on."""
    P = _written_wxyz(_world((-105, 139, -102)) @ TRUTH)
    assert _share_of_fit(relative_pose(P[0], P[1]), SEEN[0]) == pytest.approx(0.179, abs=1e-3)
    warnings, doubted, chk = _check(P, SEEN)
    assert len(warnings) == 1 and warnings[0].startswith("the pose file moves the camera from frame 1 to 2 by ")
    assert warnings[0].endswith(f"(and the next pair disagrees too); {NAMED}")
    assert doubted == [None, None, 2, 2] and chk.doubted_from == 2


@pytest.mark.parametrize("euler", [(-83, -70, -166), (-105, 139, -102), (0, 0, 0), (40, -70, 120)])
def test_true_noisy_and_rounded_files_pass_after_two_agreeing_pairs(euler: tuple[float, float, float]) -> None:
    """The same trajectory written as it is, with 2 mm and 0.1 deg of noise per axis (a file of a
    motion capture), or rounded to 4 decimals (KITTI text): the check ends with nothing in doubt
    (after two agreeing pairs)."""
    rng = np.random.default_rng(3)
    true = _world(euler) @ TRUTH
    noisy = np.stack([make_pose(T[:3, :3] @ Rotation.from_rotvec(np.radians(rng.normal(0, 0.1, 3))).as_matrix(),
                                T[:3, 3] + rng.normal(0, 0.002, 3)) for T in true])
    rounded = np.round(true, 4)
    for poses in (true, noisy, rounded):
        warnings, doubted, chk = _check(poses, SEEN)
        assert warnings == [] and doubted == [None] * len(doubted) and chk.done


def test_inverted_file_is_named_world_to_camera() -> None:
    warnings, doubted, _ = _check(np.stack([invert_pose(T) for T in _world((40, -70, 120)) @ TRUTH]), SEEN)
    assert len(warnings) == 1 and warnings[0].endswith(
        "read as world-to-camera (T_cam_world), the file agrees with them: is that how it was written?")
    assert doubted == [None, 1, 1]


def test_after_an_agreement_only_a_better_reading_counts_against_the_file() -> None:
    """A true file whose second and third pairs the estimate gets wrong (a motion no reading of
    the file fits, 10 cm sideways): the file agreed on the first, so they do not count; the fourth
    agrees again and clears it."""
    wrong = make_pose(np.eye(3), np.array([0.1, 0.0, 0.0]))
    warnings, doubted, chk = _check(_world((40, -70, 120)) @ TRUTH, [SEEN[0], wrong, wrong, SEEN[3], SEEN[4]])
    assert warnings == [] and doubted == [None] * len(doubted) and chk.done


def test_readings_outdone_by_one_that_fits_clearly_better() -> None:
    """A reading that fits is outdone by one scoring at most half as much, unless it scores under 0.2."""
    assert PoseFileCheck._fitting({"as given": 0.62, "w x y z": 0.07, "inverted": 3.1}) == ["w x y z"]
    assert PoseFileCheck._fitting({"as given": 0.15, "w x y z": 0.0}) == ["as given", "w x y z"]
    assert PoseFileCheck._fitting({"as given": 0.5, "w x y z": 0.3}) == ["as given", "w x y z"]
    assert PoseFileCheck._fitting({"as given": 1.2, "w x y z": 0.0}) == ["w x y z"]
