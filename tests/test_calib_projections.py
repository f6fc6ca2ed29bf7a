"""io/calib.py: two projection matrices are read as a calibration only when they are a rectified
horizontal pair's (the same fx, fy, cx, cy, no skew, the right camera on the left one's x axis)."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.calib import read_calibration
from test_calib import P2 as KITTI_P2, P3 as KITTI_P3, _file_storage, _write

LEFT = "114.25 0 79.5 0 0 114.25 59.5 0 0 0 1 0"
NOT_RECTIFIED = ("the views are not rectified; rectify them first, or give the unrectified rig (an OpenCV file with "
                 "the K1 D1 K2 D2 R T of cv2.stereoCalibrate, or a Kalibr camchain) and tcstereo run rectifies them")


def _refusal(path) -> str:
    with pytest.raises(InputError) as err:
        read_calibration(path)
    return str(err.value)


@pytest.mark.parametrize(("right", "differs"), [
    # the audit's file: another fx (and fy, cy, a y and a z term), read with exit 0 and the left fx
    ("228.5 0 79.5 -45.7 0 200 70 3 0 0 1 0.01", "fx (P[0,0]: 114.25 and 228.5)"),
    ("114.25 0 79.5 -22.85 0 120 59.5 0 0 0 1 0", "fy (P[1,1]: 114.25 and 120)"),
    ("114.25 0 79.5 -22.85 0 114.25 70 0 0 0 1 0", "cy (P[1,2]: 59.5 and 70)"),  # rows 10.5 px apart
    ("114.25 2 79.5 -22.85 0 114.25 59.5 0 0 0 1 0", "skew (P[0,1]: 0 and 2)"),
    ("114.25 0 79.5 -22.85 0 114.25 59.5 0 0.01 0 1 0", "P[2,0] (0 and 0.01)"),
])
def test_projections_that_differ_in_k_are_refused_naming_the_entry(tmp_path, right, differs):
    path = _write(tmp_path, "calib.txt", f"P0: {LEFT}\nP1: {right}\n")
    assert _refusal(path) == (f"{path}: P0 and P1 (lines 1 and 2) differ in {differs}, which a rectified pair's "
                              f"projections share: {NOT_RECTIFIED}")


def test_a_skew_both_projections_share_is_refused(tmp_path):
    skewed = "114.25 2 79.5 0 0 114.25 59.5 0 0 0 1 0"
    path = _write(tmp_path, "calib.txt", f"P0: {skewed}\nP1: {skewed.replace(' 0 0 114.25', ' -22.85 0 114.25', 1)}\n")
    assert _refusal(path) == (f"{path}: P0 and P1 (lines 1 and 2) both have skew (P[0,1]) 2 where a rectified "
                              f"camera's is 0: {NOT_RECTIFIED}")


@pytest.mark.parametrize(("right", "row", "values", "share", "axis"), [
    ("114.25 0 79.5 -22.85 0 114.25 59.5 3 0 0 1 0", 1, "0 and 3", "13.1", "y"),  # 3 / 114.25 m of 0.2 m
    ("114.25 0 79.5 -22.85 0 114.25 59.5 0 0 0 1 0.01", 2, "0 and 0.01", "5", "z"),
])
def test_a_right_camera_off_the_x_axis_is_refused(tmp_path, right, row, values, share, axis):
    path = _write(tmp_path, "calib.txt", f"P0: {LEFT}\nP1: {right}\n")
    assert _refusal(path) == (f"{path}: P0 and P1 (lines 1 and 2) differ in P[{row},3] ({values}): the right camera "
                              f"lies {share} % of the baseline along {axis} off the left one's x axis (a rectified "
                              f"pair's lies on it, within 2 %): {NOT_RECTIFIED}")


def test_unlabelled_kitti_rows_and_kitti_raw_name_their_lines(tmp_path):
    cy = "114.25 0 79.5 -22.85 0 114.25 70 0 0 0 1 0"
    rows = _write(tmp_path, "calib.txt", f"# KITTI\n{LEFT}\n\n{cy}\n")
    assert _refusal(rows).startswith(f"{rows}: P0 and P1 (lines 2 and 4) differ in cy (P[1,2]: 59.5 and 70), ")
    raw = _write(tmp_path, "calib_cam_to_cam.txt", f"calib_time: 09-Jan-2012\nP_rect_02: {LEFT}\nP_rect_03: {cy}\n")
    assert _refusal(raw).startswith(f"{raw}: P_rect_02 and P_rect_03 (lines 2 and 3) differ in cy (P[1,2]: 59.5 and 70), ")


K = np.array([[114.25, 0, 79.5], [0, 114.25, 59.5], [0, 0, 1]])
P_LEFT = np.hstack([K, np.zeros((3, 1))])


def test_opencv_p1_p2_that_differ_are_refused(tmp_path):
    other = _file_storage(tmp_path / "fy.yml", P1=P_LEFT, P2=np.hstack([K * [[1], [1.1], [1]], [[-22.85], [0], [0]]]))
    assert _refusal(other) == (f"{other}: P1 and P2 differ in fy (P[1,1]: 114.25 and 125.675), which a rectified "
                               f"pair's projections share: {NOT_RECTIFIED}")


def test_a_vertical_rig_s_projections_are_refused_as_the_rig_reader_refuses_it(tmp_path):
    """A vertical rig's P2 = [f 0 cx 0; 0 f cy -f * B; 0 0 1 0] said 'baseline must be positive
    (metres), got -0.0'; it says what the rig reader says of a vertical rig."""
    vertical = _file_storage(tmp_path / "vertical.yml", P1=P_LEFT, P2=np.hstack([K, [[0], [-22.85], [0]]]))
    assert _refusal(vertical) == (f"{vertical}: P1 and P2 put the right camera 0.2 m along y and 0 m along x from "
                                  "the left one (P[1,3] 0 and -22.85): the stereo rig is vertical; tcstereo needs a "
                                  "left-right rig")


def test_the_same_projection_twice_is_refused_for_its_zero_baseline(tmp_path):
    same = _file_storage(tmp_path / "same.yml", P1=P_LEFT, P2=P_LEFT)
    assert _refusal(same) == f"{same}: calibration: baseline must be positive (metres), got 0.0"  # not -0.0


def test_a_bag_s_rectified_projections_that_differ_are_refused_naming_the_topics(tmp_path):
    pytest.importorskip("rosbags", reason="the rosbags package (pip install 'tcstereo[ros]') is not installed")
    from rosbags.typesys import Stores, get_typestore

    from test_rosbag import _camera_info, _image, write_bag

    ts = get_typestore(Stores.ROS1_NOETIC)
    img = np.zeros((8, 8, 3), np.uint8)
    topics: dict[str, list] = {}
    for cam, fy, tx in (("/cam0", 230.0, 0.0), ("/cam1", 240.0, -46.0)):
        P = np.array([[230.0, 0, 160.0, tx], [0, fy, 120.0, 0], [0, 0, 1, 0]])
        topics[f"{cam}/camera_info"] = [(0.0, _camera_info(ts, P[:, :3], np.zeros(5), np.eye(3), P, "plumb_bob",
                                                           (320, 240)))]
        topics[f"{cam}/image_rect"] = [(0.0, _image(ts, img, "rgb8", 0.0))]
    bag = write_bag(tmp_path / "fy.bag", topics)
    assert _refusal(bag) == (f"{bag}: /cam0/camera_info's P and /cam1/camera_info's P differ in fy (P[1,1]: 230 and "
                             f"240), which a rectified pair's projections share: {NOT_RECTIFIED}")


def test_projections_printed_with_few_decimals_are_read_with_the_left_fx(tmp_path):
    """114.3 for 114.25 (4e-4 of fx), cy 59.52 and a y term of 1e-4 are rounding, not another
    camera; the baseline is divided by the fx the calibration records (22.85 / 114.25 = 0.2 m, where
    the right one's fx gave 22.85 / 114.3 = 0.19991 m beside fx 114.25)."""
    path = _write(tmp_path, "calib.txt", f"P0: {LEFT}\nP1: 114.3 0 79.5 -22.85 0 114.2 59.52 0.0001 0 0 1 0\n")
    assert read_calibration(path) == StereoCalibration(114.25, 114.25, 79.5, 59.5, 0.2)


def test_kitti_colour_cameras_slightly_off_the_axis_are_read(tmp_path):
    """KITTI's P2, P3 put the right colour camera 0.65 % of the baseline along y (2.4821457 / 382.66995)
    and 0.21 % along z off the left one's axis: a rectified pair all the same (as is P_rect_02, P_rect_03
    of KITTI raw, 0.52 % along y: test_calib's test_kitti_raw_cam_to_cam_relative_to_cam2)."""
    path = _write(tmp_path, "calib.txt", f"P2: {KITTI_P2}\nP3: {KITTI_P3}\nP0: {LEFT}\nP1: {LEFT}\n")
    assert read_calibration(path, frames="image_2").baseline_m == pytest.approx(382.66995 / 718.856, rel=1e-12)


def test_tcstereo_run_refuses_unrectified_projections_in_one_line(stereo_sequence, tmp_path):
    seq = stereo_sequence
    calib = _write(tmp_path, "unrect.txt", f"P0: {LEFT}\nP1: 228.5 0 79.5 -45.7 0 200 70 3 0 0 1 0.01\n")
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "--calib", str(calib), "--method", "sgbm",
                                      "-o", str(tmp_path / "o"), "-q"])
    assert result.exit_code == 1 and isinstance(result.exception, SystemExit), result.output
    assert result.output.strip().splitlines() == [f"Error: {calib.resolve()}: P0 and P1 (lines 1 and 2) differ in fx "
                                                  f"(P[0,0]: 114.25 and 228.5), which a rectified pair's projections "
                                                  f"share: {NOT_RECTIFIED}"]
    assert not (tmp_path / "o" / "run.json").exists()
