"""io/calib.py: every supported calibration layout, hand-worked baselines, error messages."""

import json
import re

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.calib import (
    calibration_facts, kitti_pair, named_note, read_calibration, write_calibration_json,
)

P0 = "7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 0.000000000000e+00 0 7.188560000000e+02 1.852157000000e+02 0 0 0 1 0"
P1 = "7.188560000000e+02 0 6.071928000000e+02 -3.861448000000e+02 0 7.188560000000e+02 1.852157000000e+02 0 0 0 1 0"
P2 = "7.188560000000e+02 0 6.071928000000e+02 4.538225000000e+01 0 7.188560000000e+02 1.852157000000e+02 -1.130887e-01 0 0 1 3.779761e-03"
P3 = "7.188560000000e+02 0 6.071928000000e+02 -3.372877000000e+02 0 7.188560000000e+02 1.852157000000e+02 2.369057e+00 0 0 1 4.915215e-03"


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def _assert_kitti_odometry(c: StereoCalibration):
    assert (c.fx, c.fy, c.cx, c.cy) == (718.856, 718.856, 607.1928, 185.2157)
    # 386.1448 / 718.856 = 0.53716572 m
    assert c.baseline_m == pytest.approx(0.5371657, abs=1e-7)
    assert c.baseline_m == pytest.approx(386.1448 / 718.856, rel=1e-12)


def test_kitti_odometry_with_labels(tmp_path):
    text = f"P0: {P0}\nP1: {P1}\nP2: {P2}\nP3: {P3}\nTr: 1 0 0 0 0 1 0 0 0 0 1 0\n"
    _assert_kitti_odometry(read_calibration(_write(tmp_path, "calib.txt", text)))


def test_kitti_odometry_without_labels(tmp_path):
    text = f"{P0}\n{P1}\n{P2}\n{P3}\n"
    _assert_kitti_odometry(read_calibration(_write(tmp_path, "calib.txt", text)))


def test_kitti_odometry_malformed_number_names_line(tmp_path):
    bad = P1.replace("-3.861448000000e+02", "-3.86x1448")
    p = _write(tmp_path, "calib.txt", f"P0: {P0}\nP1: {bad}\n")
    with pytest.raises(InputError, match=r"calib\.txt line 2: P1: malformed number '-3\.86x1448'"):
        read_calibration(p)


def test_kitti_odometry_short_unlabelled_row_names_line(tmp_path):
    short = " ".join(P1.split()[:11])
    p = _write(tmp_path, "calib.txt", f"{P0}\n\n{short}\n")
    with pytest.raises(InputError, match=r"calib\.txt line 3: P1: expected 12 numbers, got 11"):
        read_calibration(p)


def test_kitti_odometry_missing_row(tmp_path):
    with pytest.raises(InputError, match="no row P1"):
        read_calibration(_write(tmp_path, "calib.txt", f"P0: {P0}\nP2: {P2}\n"))


def test_kitti_raw_cam_to_cam_relative_to_cam2(tmp_path):
    text = (
        "calib_time: 09-Jan-2012 13:57:47\n"
        "corner_dist: 9.950000e-02\n"
        "S_02: 1.392000e+03 5.120000e+02\n"
        "P_rect_00: 7.215377e+02 0 6.095593e+02 0 0 7.215377e+02 1.728540e+02 0 0 0 1 0\n"
        "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0 7.215377e+02 1.728540e+02 2.163791e-01 0 0 1 2.745884e-03\n"
        "P_rect_03: 7.215377e+02 0 6.095593e+02 -3.395242e+02 0 7.215377e+02 1.728540e+02 2.199936e+00 0 0 1 2.729905e-03\n"
    )
    c = read_calibration(_write(tmp_path, "calib_cam_to_cam.txt", text))
    assert (c.fx, c.fy, c.cx, c.cy) == (721.5377, 721.5377, 609.5593, 172.854)
    # -(P3[0,3] - P2[0,3]) / fx = (339.5242 + 44.85728) / 721.5377 = 384.38148 / 721.5377 = 0.5327254 m
    assert c.baseline_m == pytest.approx(384.38148 / 721.5377, rel=1e-12)
    assert c.baseline_m == pytest.approx(0.5327254, abs=1e-7)


def test_kitti_pair_is_the_one_whose_folder_holds_the_frames(tmp_path):
    """Odometry / stereo 2012 files hold the grey pair P0, P1 and the colour pair P2, P3, whose
    baseline differs: (337.2877 + 45.38225) / 718.856 = 382.66995 / 718.856 = 0.5323319 m, not
    0.5371657 m. The frames' KITTI folder picks the pair; any other folder keeps P0, P1."""
    for text in (f"P0: {P0}\nP1: {P1}\nP2: {P2}\nP3: {P3}\n", f"{P0}\n{P1}\n{P2}\n{P3}\n"):
        path = _write(tmp_path, "calib.txt", text)
        for frames in ("dataset/sequences/00/image_2", "training/colored_0/*_10.png", "image_3/000000.png"):
            c = read_calibration(path, frames=frames)
            assert c.baseline_m == pytest.approx(382.66995 / 718.856, rel=1e-12), frames
            assert c.baseline_m == pytest.approx(0.5323319, abs=1e-7)
            assert (c.fx, c.cx, c.cy) == (718.856, 607.1928, 185.2157)
        for frames in (None, "dataset/sequences/00/image_0", "my_left"):
            _assert_kitti_odometry(read_calibration(path, frames=frames))
    with pytest.raises(InputError, match="no row P3"):
        read_calibration(_write(tmp_path, "calib.txt", f"P0: {P0}\nP1: {P1}\nP2: {P2}\n"), frames="image_2")
    assert [kitti_pair(f) for f in ("image_02/data", "a/image_00/data/*.png", "image_2_extra", None)] == [2, 0, None, None]


def test_kitti_raw_grey_pair_for_frames_of_image_00(tmp_path):
    """calib_cam_to_cam.txt: frames under image_00/ take P_rect_00 and P_rect_01, 386.1448 / 721.5377 m."""
    text = (
        "P_rect_00: 7.215377e+02 0 6.095593e+02 0 0 7.215377e+02 1.728540e+02 0 0 0 1 0\n"
        "P_rect_01: 7.215377e+02 0 6.095593e+02 -3.861448e+02 0 7.215377e+02 1.728540e+02 0 0 0 1 0\n"
        "P_rect_02: 7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.728540e+02 2.163791e-01 0 0 1 2.745884e-03\n"
        "P_rect_03: 7.215377e+02 0 6.095593e+02 -3.395242e+02 0 7.215377e+02 1.728540e+02 2.199936e+00 0 0 1 2.729905e-03\n"
    )
    path = _write(tmp_path, "calib_cam_to_cam.txt", text)
    grey = read_calibration(path, frames="2011_09_26_drive_0001_sync/image_00/data")
    assert grey.baseline_m == pytest.approx(386.1448 / 721.5377, rel=1e-12)
    for frames in (None, "2011_09_26_drive_0001_sync/image_02/data"):
        assert read_calibration(path, frames=frames).baseline_m == pytest.approx(384.38148 / 721.5377, rel=1e-12)


def test_kitti_raw_malformed_line(tmp_path):
    text = "calib_time: 09-Jan-2012\nP_rect_02: 1 0 1 0 0 1 1 0 0 0 1\nP_rect_03: 1 0 1 -1 0 1 1 0 0 0 1 0\n"
    with pytest.raises(InputError, match=r"line 2: P_rect_02: expected 12 numbers, got 11"):
        read_calibration(_write(tmp_path, "calib_cam_to_cam.txt", text))


MIDDLEBURY = (
    "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n"
    "cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n"
    "doffs=131.111\n"
    "baseline=193.001\n"
    "width=2964\nheight=1988\nndisp=280\nisint=0\nvmin=31\nvmax=257\n"
)


def test_middlebury_baseline_mm_and_doffs(tmp_path):
    p = _write(tmp_path, "calib.txt", MIDDLEBURY)
    c = read_calibration(p)
    assert (c.fx, c.fy, c.cx, c.cy) == (3997.684, 3997.684, 1176.728, 1011.728)
    assert c.baseline_m == pytest.approx(0.193001, rel=1e-12)
    assert calibration_facts(p).disparity_offset == 131.111


def _offset(path) -> float:
    """The disparity offset tcstereo run reads of ``path`` (:func:`calibration_facts`)."""
    return calibration_facts(path).disparity_offset


def test_disparity_offset_is_middlebury_doffs_and_zero_elsewhere(tmp_path):
    assert _offset(_write(tmp_path, "calib.txt", MIDDLEBURY)) == 131.111
    assert _offset(_write(tmp_path, "zero.txt", MIDDLEBURY.replace("doffs=131.111", "doffs=0"))) == 0.0
    assert _offset(_write(tmp_path, "c.json", json.dumps({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "baseline": 1}))) == 0.0
    assert _offset(tmp_path / "missing.txt") == 0.0 and _offset("flags") == 0.0
    without = _write(tmp_path, "none.txt", MIDDLEBURY.replace("doffs=131.111\n", ""))
    with pytest.raises(InputError, match=r"none\.txt: Middlebury calibration has no doffs= line"):
        _offset(without)


def test_middlebury_malformed_matrix_names_line(tmp_path):
    p = _write(tmp_path, "calib.txt", MIDDLEBURY.replace("0 3997.684 1011.728; 0 0 1]\ncam1", "0 3997.684; 0 0 1]\ncam1"))
    with pytest.raises(InputError, match=r"calib\.txt line 1: cam0: expected 3 numbers, got 2"):
        read_calibration(p)


def test_json_and_yaml(tmp_path):
    d = {"fx": 500.0, "fy": 501.0, "cx": 320.0, "cy": 240.0, "baseline": 0.12}
    cj = read_calibration(_write(tmp_path, "calib.json", json.dumps(d)))
    assert cj == StereoCalibration(500.0, 501.0, 320.0, 240.0, 0.12)
    cy = read_calibration(_write(tmp_path, "calib.yaml", "fx: 500\nfy: 501\ncx: 320\ncy: 240\nbaseline_m: 0.12\n"))
    assert cy == cj
    # a YAML directive does not make it an OpenCV file
    assert read_calibration(_write(tmp_path, "calib.yml", "%YAML 1.2\n---\nfx: 500\nfy: 501\ncx: 320\ncy: 240\nbaseline: 0.12\n")) == cj
    # no suffix: sniffed
    assert read_calibration(_write(tmp_path, "calibration", json.dumps(d))) == cj


def test_json_missing_key_and_bad_value(tmp_path):
    with pytest.raises(InputError, match=r"c\.json: calibration has no key 'baseline'"):
        read_calibration(_write(tmp_path, "c.json", '{"fx": 1, "fy": 1, "cx": 0, "cy": 0}'))
    with pytest.raises(InputError, match=r"key 'fy' must be a number, got 'abc'"):
        read_calibration(_write(tmp_path, "c.json", '{"fx": 1, "fy": "abc", "cx": 0, "cy": 0, "baseline": 1}'))
    with pytest.raises(InputError, match=r"c\.json line 3: invalid JSON"):
        read_calibration(_write(tmp_path, "c.json", '{"fx": 1,\n "fy": 1,\n "cx" 0}'))
    with pytest.raises(InputError, match=r"c\.yaml line 2: invalid YAML"):
        read_calibration(_write(tmp_path, "c.yaml", "fx: 1\n\tfy: 1\ncx: 2\n"))
    with pytest.raises(InputError, match="baseline must be positive"):
        read_calibration(_write(tmp_path, "c.json", '{"fx": 1, "fy": 1, "cx": 0, "cy": 0, "baseline": -1}'))


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"nope\.txt: calibration file not found"):
        read_calibration(tmp_path / "nope.txt")


def test_write_calibration_json_round_trip(tmp_path):
    c = StereoCalibration(718.856, 718.856, 607.1928, 185.2157, 386.1448 / 718.856)
    p = tmp_path / "out" / "calib.json"
    write_calibration_json(p, c)
    assert json.loads(p.read_text()) == {"fx": 718.856, "fy": 718.856, "cx": 607.1928, "cy": 185.2157, "baseline": c.baseline_m}
    assert read_calibration(p) == c
    assert [f.name for f in p.parent.iterdir()] == ["calib.json"]


OPENCV_YAML = """%YAML:1.0
---
K1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 690., 0., 318., 0., 690., 242., 0., 0., 1. ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 700., 0., 320.5, 0., 0., 700., 240.25, 0., 0., 0., 1., 0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 700., 0., 320.5, -175., 0., 700., 240.25, 0., 0., 0., 1., 0. ]
"""


def test_opencv_yaml_by_hand(tmp_path):
    # Tx = -fx * baseline = -175 with fx = 700: baseline 0.25 (in the rig's units)
    c = read_calibration(_write(tmp_path, "stereo.yml", OPENCV_YAML))
    assert c == StereoCalibration(700.0, 700.0, 320.5, 240.25, 0.25)
    # the header, not the suffix, marks the format
    assert read_calibration(_write(tmp_path, "stereo.yaml", OPENCV_YAML)) == c
    assert read_calibration(_write(tmp_path, "stereo", OPENCV_YAML)) == c


def test_opencv_malformed_matrices_are_one_line_errors(tmp_path):
    """cv2 asserts on a matrix node that is a number, a list or short of data; each is an InputError."""
    bad_p2 = OPENCV_YAML[OPENCV_YAML.index("P2:"):]
    head = OPENCV_YAML[: OPENCV_YAML.index("P2:")]
    for name, text in (
        ("number.yml", head + "P2: 5\n"),
        ("list.yml", head + "P2: [1, 2, 3]\n"),
        ("eleven.yml", head + bad_p2.replace("0., 0., 0., 1., 0. ]", "0., 0., 1., 0. ]")),
        ("no-dt.yml", head + bad_p2.replace("   dt: d\n", "")),
    ):
        with pytest.raises(InputError, match=rf"{re.escape(name)}: P2 must be a 3x4 matrix, got not a matrix"):
            read_calibration(_write(tmp_path, name, text))


def _rectified_rig(zero_disparity: bool = True):
    """``cv2.stereoRectify`` of a rig 0.12 m wide, slightly rotated and offset."""
    import cv2
    import numpy as np

    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    D = np.zeros((1, 5))
    R = cv2.Rodrigues(np.array([[0.0], [0.02], [0.01]]))[0]
    T = np.array([[-0.12], [0.001], [0.002]])
    flags = cv2.CALIB_ZERO_DISPARITY if zero_disparity else 0
    _, _, P1, P2, Q, _, _ = cv2.stereoRectify(K, D, K, D, (640, 480), R, T, flags=flags, alpha=0)
    return K, D, R, T, P1, P2, Q


def _file_storage(path, **mats):
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, mat in mats.items():
        fs.write(name, mat)
    fs.release()
    return path


def test_opencv_stereo_rectify_output_yaml_and_xml(tmp_path):
    import numpy as np

    K, D, R, T, P1, P2, Q = _rectified_rig()
    expected = StereoCalibration(P1[0, 0], P1[1, 1], P1[0, 2], P1[1, 2], float(np.linalg.norm(T)))
    for name in ("rect.yml", "rect.xml"):
        c = read_calibration(_file_storage(tmp_path / name, K1=K, D1=D, R=R, T=T, P1=P1, P2=P2, Q=Q))
        # rectification turns the baseline onto the x axis: its length is the rig's |T|
        assert (c.fx, c.fy, c.cx, c.cy) == (expected.fx, expected.fy, expected.cx, expected.cy)
        assert c.baseline_m == pytest.approx(expected.baseline_m, rel=1e-9)
    # Q alone gives the same camera
    cq = read_calibration(_file_storage(tmp_path / "q.xml", Q=Q))
    assert (cq.fx, cq.fy, cq.cx, cq.cy) == pytest.approx((P1[0, 0], P1[0, 0], P1[0, 2], P1[1, 2]), rel=1e-12)
    assert cq.baseline_m == pytest.approx(expected.baseline_m, rel=1e-9)


def test_opencv_refuses_unrectified_and_offset_principal_points(tmp_path):
    K, D, R, T, P1, P2, Q = _rectified_rig(zero_disparity=False)
    with pytest.raises(InputError, match=r"raw\.yml: an unrectified calibration \(R, T\) needs K1 D1 K2 D2 R T; "
                                         r"missing K2 D2$"):
        read_calibration(_file_storage(tmp_path / "raw.yml", K1=K, D1=D, R=R, T=T))
    with pytest.raises(InputError, match=r"none\.yml: OpenCV calibration needs P1 and P2, or Q, from cv2\.stereoRectify, "
                                         r"or the unrectified K1 D1 K2 D2 R T of cv2\.stereoCalibrate; found K1, D1; "
                                         r"the rig lacks K2 D2 R T$"):
        read_calibration(_file_storage(tmp_path / "none.yml", K1=K, D1=D))
    assert abs(P1[0, 2] - P2[0, 2]) > 1  # the rig's two rectified principal points are apart
    message = rf"the rectified principal points differ \(cx {P1[0, 2]:g} and {P2[0, 2]:g}\)"
    with pytest.raises(InputError, match=message):
        read_calibration(_file_storage(tmp_path / "off.yml", P1=P1, P2=P2))
    with pytest.raises(InputError, match=rf"the rectified principal points differ \(cx {P1[0, 2]:g} and "):
        read_calibration(_file_storage(tmp_path / "offq.yml", Q=Q))
    with pytest.raises(InputError, match=r"bad\.yml: P1 must be a 3x4 matrix, got 3x3"):
        read_calibration(_file_storage(tmp_path / "bad.yml", P1=K, P2=P2))
    with pytest.raises(InputError, match=r"broken\.yml line (9|10): cannot parse OpenCV calibration file \(.+\)$"):
        read_calibration(_write(tmp_path, "broken.yml", OPENCV_YAML.replace("rows: 3\n   cols: 4", "rows: [3")))


def test_opencv_unrectified_rig_is_read_for_run_and_refused_elsewhere(tmp_path):
    import cv2
    import numpy as np

    from tcstereo_cli.geometry.rectify import StereoRig
    from tcstereo_cli.io.calib import read_calibration_or_rig

    K, D, R, T, *_ = _rectified_rig()
    K2 = K + np.array([[4.0, 0, 2], [0, 3, -1], [0, 0, 0]])
    raw = _file_storage(tmp_path / "raw.yml", K1=K, D1=D, K2=K2, D2=0.5 * D, R=R, T=T)
    rig = read_calibration_or_rig(raw)
    assert isinstance(rig, StereoRig) and rig.image_size is None
    for got, want in ((rig.K1, K), (rig.K2, K2), (rig.R, R), (rig.T, T.ravel()), (rig.D1, D.ravel())):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(InputError, match=r"raw\.yml: an unrectified calibration \(K1 D1 K2 D2 R T\); tcstereo run "
                                         r"rectifies the frames with it"):
        read_calibration(raw)
    # OpenCV's stereo sample names the intrinsics M1, M2; the calibration size as two ints, or a pair
    fs = cv2.FileStorage(str(tmp_path / "sample.xml"), cv2.FILE_STORAGE_WRITE)
    for name, value in (("M1", K), ("D1", D), ("M2", K2), ("D2", D), ("R", R), ("T", T)):
        fs.write(name, value)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.release()
    assert read_calibration_or_rig(tmp_path / "sample.xml").image_size == (640, 480)
    sized = _file_storage(tmp_path / "sized.yml", K1=K, D1=D, K2=K2, D2=D, R=R, T=T,
                          image_size=np.array([[1280.0, 720.0]]))
    assert read_calibration_or_rig(sized).image_size == (1280, 720)
    with pytest.raises(InputError, match=r"bad\.yml: R is not a rotation matrix"):
        read_calibration_or_rig(_file_storage(tmp_path / "bad.yml", K1=K, D1=D, K2=K2, D2=D, R=2 * R, T=T))


def test_opencv_rig_names_its_fisheye_lenses(tmp_path):
    """Four coefficients are k1 k2 p1 p2 to OpenCV's standard model and k1 k2 k3 k4 to its fisheye
    one: the file's ``distortion_model`` decides, and a standard model is the default."""
    import cv2
    import numpy as np

    from tcstereo_cli.io.calib import read_calibration_or_rig

    K, _, R, T, *_ = _rectified_rig()
    D = np.array([[0.01, -0.002, 0.0005, -0.0001]])

    def storage(name, model):
        fs = cv2.FileStorage(str(tmp_path / name), cv2.FILE_STORAGE_WRITE)
        for key, value in (("K1", K), ("D1", D), ("K2", K), ("D2", D), ("R", R), ("T", T)):
            fs.write(key, value)
        if model is not None:
            fs.write("distortion_model", model)
        fs.release()
        return tmp_path / name

    assert read_calibration_or_rig(storage("plain.yml", None)).lens_model == "pinhole"
    for model in ("fisheye", "equidistant"):
        rig = read_calibration_or_rig(storage(f"{model}.yml", model))
        assert rig.lens_model == "fisheye" and rig.D2.tolist() == D.ravel().tolist()
    assert read_calibration_or_rig(storage("plumb.yml", "plumb_bob")).lens_model == "pinhole"
    with pytest.raises(InputError, match=r"omni\.yml: distortion_model 'omni' is not supported"):
        read_calibration_or_rig(storage("omni.yml", "omni"))
    five = _file_storage(tmp_path / "five.yml", K1=K, D1=np.zeros((1, 5)), K2=K, D2=np.zeros((1, 5)), R=R, T=T)
    five.write_text(five.read_text() + "distortion_model: fisheye\n")
    with pytest.raises(InputError, match=r"five\.yml: D1 of a fisheye lens must hold 4 coefficients, got 5"):
        read_calibration_or_rig(five)


ROS_RIGHT = """image_width: 640
image_height: 480
camera_name: right
camera_matrix:
  rows: 3
  cols: 3
  data: [701.2, 0.0, 319.0, 0.0, 701.2, 241.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [700.0, 0.0, 320.0, {tx}, 0.0, 700.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def test_ros_camera_info_of_the_right_camera(tmp_path):
    # Tx = -fx * baseline = -84 with fx = 700: baseline 0.12 m
    c = read_calibration(_write(tmp_path, "right.yaml", ROS_RIGHT.format(tx="-84.0")))
    assert c == StereoCalibration(700.0, 700.0, 320.0, 240.0, 0.12)
    with pytest.raises(InputError, match=r"left\.yaml: projection_matrix has Tx = 0, as the left camera's "
                                         r"camera_info does; pass the right camera's"):
        read_calibration(_write(tmp_path, "left.yaml", ROS_RIGHT.format(tx="0.0")))
    with pytest.raises(InputError, match=r"short\.yaml: projection_matrix must hold data: \[12 numbers\]"):
        read_calibration(_write(tmp_path, "short.yaml", ROS_RIGHT.format(tx="-84.0").replace("1.0, 0.0]\n", "1.0]\n")))


KALIBR = """cam0:
  camera_model: pinhole
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  distortion_model: radtan
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
cam1:
  T_cn_cnm1:
  - [0.9999972, -0.0023171, -0.0002347, -0.1100741]
  - [0.0023131, 0.9998725, -0.0157317, 0.0003991]
  - [0.0002712, 0.0157311, 0.9998762, -0.0008539]
  - [0.0, 0.0, 0.0, 1.0]
  camera_model: pinhole
  intrinsics: [457.587, 456.134, 379.999, 255.238]
  distortion_model: radtan
  distortion_coeffs: [-0.28368365, 0.07451284, -0.00010473, -3.555907e-05]
  resolution: [752, 480]
"""


def test_kalibr_camchain_is_an_unrectified_rig(tmp_path):
    import numpy as np

    from tcstereo_cli.geometry.rectify import StereoRig, rectify_rig
    from tcstereo_cli.io.calib import read_calibration_or_rig

    path = _write(tmp_path, "camchain.yaml", KALIBR)
    rig = read_calibration_or_rig(path)
    assert isinstance(rig, StereoRig) and rig.image_size == (752, 480)
    np.testing.assert_array_equal(rig.K1, [[458.654, 0, 367.215], [0, 457.296, 248.375], [0, 0, 1]])
    np.testing.assert_array_equal(rig.D2, [-0.28368365, 0.07451284, -0.00010473, -3.555907e-05])
    np.testing.assert_array_equal(rig.T, [-0.1100741, 0.0003991, -0.0008539])  # cam0 -> cam1, as OpenCV's T
    assert rig.R[1, 2] == -0.0157317
    # rectified, the baseline is the length of T
    assert rectify_rig(rig, (480, 752)).calibration.baseline_m == pytest.approx(np.linalg.norm(rig.T), rel=1e-9)
    with pytest.raises(InputError, match=r"camchain\.yaml: an unrectified calibration"):
        read_calibration(path)
    assert rig.lens_model == "pinhole"
    fisheye = read_calibration_or_rig(_write(tmp_path, "fisheye.yaml", KALIBR.replace("radtan", "equidistant")))
    assert fisheye.lens_model == "fisheye" and fisheye.D1.tolist() == [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    for old, new, message in (
        ("distortion_model: radtan\n  distortion_coeffs: [-0.28340811", "distortion_model: fov\n  distortion_coeffs: [-0.28340811",
         r"cam0: distortion_model 'fov' is not supported"),
        ("distortion_model: radtan\n  distortion_coeffs: [-0.28340811", "distortion_model: equidistant\n  distortion_coeffs: [-0.28340811",
         r"camchain-bad\.yaml: cam0 is a fisheye lens and cam1 a pinhole one"),
        ("  camera_model: pinhole\n  intrinsics: [457", "  camera_model: omni\n  intrinsics: [457", r"cam1: camera_model 'omni'"),
        ("  - [0.0, 0.0, 0.0, 1.0]\n", "", r"cam1\.T_cn_cnm1 must be a 4x4 matrix"),
        ("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [458.654, 457.296]", r"cam0\.intrinsics must be a list of 4"),
        ("distortion_model: radtan\n  distortion_coeffs: [-0.28340811", "distortion_model: [radtan]\n  distortion_coeffs: [-0.28340811",
         r"cam0: distortion_model \['radtan'\] is not supported"),
    ):
        assert old in KALIBR
        with pytest.raises(InputError, match=message):
            read_calibration_or_rig(_write(tmp_path, "camchain-bad.yaml", KALIBR.replace(old, new)))


def _asl_sensor(path, T_BS, fu=458.0, model="radial-tangential"):
    rows = ", ".join(f"{v:.10g}" for v in np.asarray(T_BS).ravel())
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "sensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n  data: [" + rows + "]\nrate_hz: 20\n"
        f"resolution: [752, 480]\ncamera_model: pinhole\nintrinsics: [{fu}, 457.0, 367.0, 248.0]\n"
        f"distortion_model: {model}\ndistortion_coefficients: [-0.28, 0.07, 0.0002, 1.8e-05]\n"
    )


def test_asl_folder_gives_the_rig_from_the_cameras_body_poses(tmp_path):
    """By hand: both cameras turned 90 deg about the body z axis, cam1 0.11 m along body y,
    which is cam0's x axis; so cam1 sees cam0's points 0.11 m to the left, R = I."""
    from tcstereo_cli.geometry.rectify import StereoRig
    from tcstereo_cli.io.calib import read_calibration_or_rig

    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    T0, T1 = np.eye(4), np.eye(4)
    T0[:3, :3] = T1[:3, :3] = Rz
    T1[:3, 3] = [0.0, 0.11, 0.0]
    _asl_sensor(tmp_path / "mav0" / "cam0" / "sensor.yaml", T0)
    _asl_sensor(tmp_path / "mav0" / "cam1" / "sensor.yaml", T1, fu=457.5)
    rig = read_calibration_or_rig(tmp_path / "mav0")
    assert isinstance(rig, StereoRig) and rig.image_size == (752, 480)
    np.testing.assert_allclose(rig.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rig.T, [-0.11, 0.0, 0.0], atol=1e-12)
    assert rig.K2[0, 0] == 457.5 and rig.D1.tolist() == [-0.28, 0.07, 0.0002, 1.8e-05]
    with pytest.raises(InputError, match=r"mav0: an unrectified calibration"):
        read_calibration(tmp_path / "mav0")
    _asl_sensor(tmp_path / "mav0" / "cam1" / "sensor.yaml", T1, model="equidistant")
    with pytest.raises(InputError, match=r"mav0: cam0 is a pinhole lens and cam1 a fisheye one"):
        read_calibration_or_rig(tmp_path / "mav0")
    _asl_sensor(tmp_path / "mav0" / "cam0" / "sensor.yaml", T0, model="equidistant")
    assert read_calibration_or_rig(tmp_path / "mav0").lens_model == "fisheye"
    _asl_sensor(tmp_path / "mav0" / "cam0" / "sensor.yaml", T0, model="double-sphere")
    with pytest.raises(InputError, match=r"cam0/sensor\.yaml: cam0: distortion_model 'double-sphere' is not supported"):
        read_calibration_or_rig(tmp_path / "mav0")


def test_stated_image_size_reads_the_size_each_format_states(tmp_path):
    P = "1 0 2 0 0 1 2 0 0 0 1 0"
    (tmp_path / "raw.txt").write_text(f"S_rect_02: 3.200000e+02 2.400000e+02\nP_rect_02: {P}\nP_rect_03: {P}\n")
    (tmp_path / "ros.yaml").write_text("image_width: 640\nimage_height: 480\nprojection_matrix: {data: [1]}\n")
    (tmp_path / "mb.txt").write_text("cam0=[1 0 2; 0 1 2; 0 0 1]\ndoffs=0\nbaseline=100\nwidth=1500\nheight=1000\n")
    import cv2

    fs = cv2.FileStorage(str(tmp_path / "cv.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 720)
    fs.write("P1", np.eye(3, 4))
    fs.release()
    (tmp_path / "plain.json").write_text('{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "baseline": 0.1}')
    names = ("raw.txt", "ros.yaml", "mb.txt", "cv.yml", "plain.json")
    assert [calibration_facts(tmp_path / n).image_size for n in names] == [
        (240, 320), (480, 640), (1000, 1500), (720, 1280), None]
    assert calibration_facts(tmp_path / "missing.txt").image_size is None


def test_files_as_real_tools_write_them(tmp_path):
    """Numbers YAML 1.2 reads (1e-5, 2e-1: strings to PyYAML), OpenCV 3/4's %YAML:1.0 header over
    plain keys, and a Q matrix at another scale (ROS's image_geometry scales it by fy * Tx)."""
    import cv2

    want = StereoCalibration(114.25, 114.25, 79.5, 59.5, 0.2)
    sci = _write(tmp_path, "sci.yaml", "fx: 1.1425e2\nfy: 11425e-2\ncx: 7.95e1\ncy: 59.5\nbaseline: 2e-1\n")
    assert read_calibration(sci) == want
    old = _write(tmp_path, "old.yml", "%YAML:1.0\n---\nfx: 114.25\nfy: 114.25\ncx: 79.5\ncy: 59.5\nbaseline: 0.2\n")
    assert read_calibration(old) == want
    Q = np.array([[1, 0, 0, -79.5], [0, 1, 0, -59.5], [0, 0, 0, 114.25], [0, 0, 1 / 0.2, 0]])
    for scale in (1.0, 2.0, -114.25 * -22.85):
        fs = cv2.FileStorage(str(tmp_path / "q.yml"), cv2.FILE_STORAGE_WRITE)
        fs.write("Q", Q * scale)
        fs.release()
        got = read_calibration(tmp_path / "q.yml")
        for key in ("fx", "fy", "cx", "cy", "baseline_m"):
            assert getattr(got, key) == pytest.approx(getattr(want, key)), (scale, key)


def test_mistakes_in_real_tools_files_are_named(tmp_path):
    K = "[114.25 0 79.5; 0 114.25 59.5; 0 0 1]"
    with pytest.raises(InputError, match=r"mb\.txt: Middlebury calibration has no baseline= line"):
        read_calibration(_write(tmp_path, "mb.txt", f"cam0={K}\ncam1={K}\ndoffs=0\nwidth=160\n"))
    P0 = "114.25 0 79.5 0 0 114.25 59.5 0 0 0 1 0"
    P1 = "114.25 0 79.5 22.85 0 114.25 59.5 0 0 0 1 0"  # +fx * B: the right camera to the left
    with pytest.raises(InputError, match=r"odo\.txt: the projection matrices give a baseline of -0\.2 m: the right "
                                         r"camera lies to the left of the left one .* are the two swapped\?"):
        read_calibration(_write(tmp_path, "odo.txt", f"P0: {P0}\nP1: {P1}\n"))
    with pytest.raises(InputError, match=r"ros\.yaml: projection_matrix has Tx = 22\.85 > 0"):
        read_calibration(_write(tmp_path, "ros.yaml", f"projection_matrix:\n  data: [{', '.join(P1.split())}]\n"))
    with pytest.raises(InputError, match=r"noP\.yaml: a ROS camera_info without projection_matrix"):
        read_calibration(_write(tmp_path, "noP.yaml", "image_width: 160\ncamera_matrix:\n  data: [1, 0, 0]\n"))
    with pytest.raises(InputError, match=r"mono\.yaml: a Kalibr camchain with cam0 only"):
        read_calibration(_write(tmp_path, "mono.yaml", "cam0:\n  intrinsics: [1, 1, 1, 1]\n"))


def test_a_transposed_intrinsic_matrix_is_refused():
    from tcstereo_cli.geometry.rectify import StereoRig

    K = np.array([[114.25, 0, 79.5], [0, 114.25, 59.5], [0, 0, 1]])
    with pytest.raises(InputError, match=r"K1's last row must be 0 0 1, got \[79\.5, 59\.5, 1\.0\] \(is it transposed"):
        StereoRig(K.T, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([-0.2, 0.0, 0.0]))


def test_an_opencv_file_with_the_rig_and_its_rectification_is_named(tmp_path):
    """Saved as people save all that cv2.stereoCalibrate and cv2.stereoRectify return: read as the
    rectification, which is wrong for raw frames, so the run warns."""
    import cv2

    K = np.array([[114.25, 0, 79.5], [0, 114.25, 59.5], [0, 0, 1]])
    P1 = np.hstack([K, np.zeros((3, 1))])
    P2 = np.hstack([K, [[-22.85], [0], [0]]])
    both, rectified = tmp_path / "both.yml", tmp_path / "rectified.yml"
    for path, entries in ((both, {"K1": K, "D1": np.zeros(5), "K2": K, "D2": np.zeros(5), "R": np.eye(3),
                                  "T": np.array([-0.2, 0, 0]), "P1": P1, "P2": P2}),
                          (rectified, {"P1": P1, "P2": P2})):
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        for name, value in entries.items():
            fs.write(name, value)
        fs.release()
    assert read_calibration(both) == read_calibration(rectified)  # the same calibration, read from P1 P2
    (note,) = calibration_facts(both).notes
    assert named_note(both, note).startswith(
        f"{both} holds the unrectified rig (K1 D1 K2 D2 R T) and its rectification (P1 P2)")
    assert calibration_facts(rectified).notes == () and calibration_facts(tmp_path / "none.yml").notes == ()


def test_a_kitti_file_short_of_rows_counts_them_in_the_singular(tmp_path):
    with pytest.raises(InputError, match=r"calib\.txt: KITTI calibration needs rows P0 and P1, found 1 row$"):
        read_calibration(_write(tmp_path, "calib.txt", f"{P0}\n"))


def test_read_calibration_file_gives_what_the_readers_one_by_one_give(tmp_path):
    """One read gives the calibration and the facts that read_calibration and calibration_facts read
    on their own: a Middlebury file's doffs and size, an OpenCV file's size and its note on holding
    the rig too (without the file's name, which named_note adds), nothing for a plain JSON."""
    from tcstereo_cli.io.calib import CalibrationFacts, read_calibration_file

    K, D, R, T, P1, P2, _ = _rectified_rig()
    both = _file_storage(tmp_path / "both.yml", K1=K, D1=D, K2=K, D2=D, R=R, T=T, P1=P1, P2=P2, image_width=640,
                         image_height=480)
    middlebury = _write(tmp_path, "calib.txt", MIDDLEBURY)
    plain = _write(tmp_path, "c.json", json.dumps({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "baseline": 1}))
    for path in (middlebury, both, plain):
        calib, facts = read_calibration_file(path)
        assert calib == read_calibration(path)
        assert facts == calibration_facts(path)
    assert read_calibration_file(middlebury)[1].disparity_offset == 131.111
    assert read_calibration_file(both)[1].image_size == (480, 640) and len(read_calibration_file(both)[1].notes) == 1
    assert read_calibration_file(both)[1].notes[0].startswith("holds the unrectified rig (K1 D1 K2 D2 R T)")
    assert read_calibration_file(plain)[1] == CalibrationFacts()


def _notes(path) -> tuple[str, ...]:
    """The warnings ``tcstereo run`` prints on how ``path`` is read (its CalibrationFacts' notes,
    each naming the file as the run names it: named_note)."""
    from tcstereo_cli.io.calib import read_calibration_file

    return tuple(named_note(path, note) for note in read_calibration_file(path)[1].notes)


def test_a_ros_camera_info_of_raw_images_is_read_as_rectified_with_a_warning(tmp_path):
    """The right camera's camera_info of a calibrated rig has its lens distortion and rectification
    rotation too, which reading projection_matrix leaves out: right for image_rect frames only."""
    identity = "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n"
    rectified = ROS_RIGHT.format(tx="-84.0") + identity
    turned = rectified.replace("data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0", "data: [0.9998, -0.02, 0.0, 0.02, 0.9998, 0.0")
    distorted = rectified.replace("data: [0.0, 0.0, 0.0, 0.0, 0.0]", "data: [-0.18, 0.04, -0.0008, 0.001, 0.0]")
    both = turned.replace("data: [0.0, 0.0, 0.0, 0.0, 0.0]", "data: [-0.18, 0.04, -0.0008, 0.001, 0.0]")
    assert turned != rectified and distorted != rectified and both not in (turned, distorted)
    tail = (": it is read through its projection_matrix as the rectification, right only for frames already rectified "
            "(image_rect topics); for raw frames (image_raw) give --calib the bag, whose camera_info topics beside the "
            "image topics give the rig, or the rig as an OpenCV file (K1 D1 K2 D2 R T) or a Kalibr camchain, and "
            "tcstereo run rectifies them")
    for name, text, what in (
        ("distorted.yaml", distorted, "non-zero distortion_coefficients"),
        ("turned.yaml", turned, "a rectification_matrix other than the identity"),
        ("both.yaml", both, "non-zero distortion_coefficients and a rectification_matrix other than the identity"),
    ):
        path = _write(tmp_path, name, text)
        assert read_calibration(path) == StereoCalibration(700.0, 700.0, 320.0, 240.0, 0.12)
        assert _notes(path) == (f"{path} is a camera_info with {what}{tail}",)
    for name, text in (("rectified.yaml", rectified), ("plain.yaml", ROS_RIGHT.format(tx="-84.0"))):
        assert _notes(_write(tmp_path, name, text)) == ()


def test_opencv_stereo_sample_files_extrinsics_warned_intrinsics_names_what_it_lacks(tmp_path):
    """OpenCV's stereo sample writes intrinsics.yml (M1 D1 M2 D2) and extrinsics.yml (R T R1 R2 P1 P2
    Q): the second alone reads as rectified, with a warning; the first alone lacks R and T; the two
    in one file are the rig."""
    import cv2

    from tcstereo_cli.geometry.rectify import StereoRig
    from tcstereo_cli.io.calib import read_calibration_or_rig

    K, D, R, T, P1, P2, Q = _rectified_rig()
    R1, R2, *_ = cv2.stereoRectify(K, D, K, D, (640, 480), R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    intrinsics = {"M1": K, "D1": D, "M2": K, "D2": D}
    extrinsics = {"R": R, "T": T, "R1": R1, "R2": R2, "P1": P1, "P2": P2, "Q": Q}
    ext = _file_storage(tmp_path / "extrinsics.yml", **extrinsics)
    assert read_calibration(ext) == read_calibration(_file_storage(tmp_path / "p.yml", P1=P1, P2=P2))
    assert _notes(ext) == (
        f"{ext} holds R T R1 R2 beside P1 P2, as cv2.stereoRectify's output is saved (OpenCV's stereo sample's "
        "extrinsics.yml), without the rig's K1 D1 K2 D2: it is read as the rectification (P1 P2), right only for "
        "frames already rectified; for raw frames give one file with the rig K1 D1 K2 D2 R T (the stereo sample's "
        "M1 D1 M2 D2 of intrinsics.yml and R T of extrinsics.yml, without R1 R2 P1 P2 Q), and tcstereo run "
        "rectifies them with it",)
    (rotations,) = _notes(_file_storage(tmp_path / "r1r2.yml", R1=R1, R2=R2, Q=Q))
    assert "holds R1 R2 beside Q," in rotations and "it is read as the rectification (Q)" in rotations
    with pytest.raises(InputError, match=r"intrinsics\.yml: OpenCV calibration needs .*; found M1, D1, M2, D2; the rig "
                                         r"lacks R T \(OpenCV's stereo sample writes R and T to extrinsics\.yml: copy "
                                         r"them into this file, without R1 R2 P1 P2 Q\)$"):
        read_calibration_or_rig(_file_storage(tmp_path / "intrinsics.yml", **intrinsics))
    merged = _file_storage(tmp_path / "merged.yml", **intrinsics, R=R, T=T)
    assert isinstance(read_calibration_or_rig(merged), StereoRig) and _notes(merged) == ()
    (everything,) = _notes(_file_storage(tmp_path / "all.yml", **intrinsics, **extrinsics))
    assert everything.startswith(f"{tmp_path / 'all.yml'} holds the unrectified rig (K1 D1 K2 D2 R T) and its "
                                 "rectification (P1 P2)")
    (q_only,) = _notes(_file_storage(tmp_path / "q.yml", **intrinsics, R=R, T=T, Q=Q))
    assert "holds the unrectified rig (K1 D1 K2 D2 R T) and its rectification (Q)" in q_only


def test_an_opencv_rig_of_four_coefficients_and_no_model_is_warned_it_reads_as_pinhole(tmp_path):
    """Four coefficients are k1 k2 p1 p2 and k1 k2 k3 k4 alike: unsaid, the file is read as pinhole,
    with a warning to name the fisheye model."""
    from tcstereo_cli.io.calib import read_calibration_or_rig

    K, _, R, T, *_ = _rectified_rig()
    four, five = np.array([[0.05, -0.01, 0.002, 0.0]]), np.array([[0.05, -0.01, 0.002, 0.0, 0.001]])
    unsaid = _file_storage(tmp_path / "unsaid.yml", K1=K, D1=four, K2=K, D2=four, R=R, T=T)
    assert read_calibration_or_rig(unsaid).lens_model == "pinhole"
    assert _notes(unsaid) == (
        f"{unsaid} holds D1 and D2 of 4 coefficients and states no distortion_model: they are read as the "
        "standard (pinhole) model's k1 k2 p1 p2; if the lenses are fisheyes (cv2.fisheye's k1 k2 k3 k4), add "
        "distortion_model: fisheye to the file",)
    for model in ("fisheye", "plumb_bob"):
        said = _file_storage(tmp_path / f"{model}.yml", K1=K, D1=four, K2=K, D2=four, R=R, T=T, distortion_model=model)
        assert _notes(said) == ()
    assert _notes(_file_storage(tmp_path / "five.yml", K1=K, D1=five, K2=K, D2=five, R=R, T=T)) == ()


_MB = "cam0=[700 0 320; 0 700 240; 0 0 1]\ncam1=[700 0 320; 0 700 240; 0 0 1]\ndoffs=0\nbaseline=120\n"
_CV_P = "   rows: 3\n   cols: 4\n   dt: d\n   data: [ 700., 0., 320., {tx}, 0., 700., 240., 0., 0., 0., 1., 0. ]\n"
_XML_P = ('<{name} type_id="opencv-matrix"><rows>3</rows><cols>4</cols><dt>d</dt>\n'
          '<data>700. 0. 320. {tx} 0. 700. 240. 0. 0. 0. 1. 0.</data></{name}>\n')


@pytest.mark.parametrize(("name", "text", "key", "where"), [
    ("one_line.json", '{"fx": 114.25, "fx": 500, "fy": 114.25, "cx": 79.5, "cy": 59.5, "baseline": 0.2}',
     "fx", "both on line 1"),
    ("lines.json", '{\n  "fx": 700,\n  "fy": 700,\n  "lens": {"fx": 1, "fy": 2},\n  "cx": 320, "cy": 240,\n'
     '  "baseline": 0.12,\n  "baseline": 1.2\n}\n', "baseline", "lines 6 and 7"),
    ("nested.json", '{"fx": 700, "fy": 700, "cx": 320, "cy": 240, "baseline": 0.12,\n "extra": {"a": 1,\n "a": 2}}',
     "a", "lines 2 and 3"),
    ("block.yaml", "fx: 700\nfy: 700\ncx: 320\ncy: 240\nbaseline: 0.12\nbaseline: 1.2\n", "baseline", "lines 5 and 6"),
    ("flow.yaml", "{fx: 1, fx: 2, fy: 1, cx: 1, cy: 1, baseline: 1}\n", "fx", "both on line 1"),
    ("calib.txt", _MB.replace("baseline=120\n", "baseline=200\nbaseline=20\n"), "baseline", "lines 4 and 5"),
    ("kitti.txt", f"P0: {P0}\nP1: {P1}\nP1: {P0}\n", "P1", "lines 2 and 3"),
    ("calib_cam_to_cam.txt", "P_rect_02: 700 0 320 0 0 700 240 0 0 0 1 0\n"
     "P_rect_03: 700 0 320 -84 0 700 240 0 0 0 1 0\nP_rect_03: 700 0 320 -8.4 0 700 240 0 0 0 1 0\n", "P_rect_03",
     "lines 2 and 3"),
    ("stereo.yml", "%YAML:1.0\n---\nP1: !!opencv-matrix\n" + _CV_P.format(tx="0.") + "P2: !!opencv-matrix\n"
     + _CV_P.format(tx="-84.") + "P2: !!opencv-matrix\n" + _CV_P.format(tx="-8.4"), "P2", "lines 8 and 13"),
    ("stereo.xml", '<?xml version="1.0"?>\n<opencv_storage>\n' + _XML_P.format(name="P1", tx="0.")
     + _XML_P.format(name="P2", tx="-84.") + _XML_P.format(name="P1", tx="0.") + "</opencv_storage>\n", "P1",
     "lines 3 and 7"),
])
def test_a_key_given_twice_is_refused_naming_it_and_its_lines(tmp_path, name, text, key, where):
    """JSON and YAML kept the last of a key given twice, Middlebury, KITTI and OpenCV the first: a
    file read one way by one tool and the other by the next. Now it is refused."""
    path = _write(tmp_path, name, text)
    with pytest.raises(InputError) as err:
        read_calibration(path)
    assert str(err.value) == f"{path}: {key!r} given twice ({where}); which one is meant is unclear, give it once"


def test_keys_repeated_by_design_are_still_read(tmp_path):
    """A YAML merge key (<<) whose keys the mapping overrides, and the same key in two mappings."""
    merged = _write(tmp_path, "merged.yaml", "base: &b\n  fx: 1\n  fy: 1\nlens:\n  <<: *b\n  fx: 2\n"
                                               "fx: 700\nfy: 700\ncx: 320\ncy: 240\nbaseline: 0.12\n")
    assert read_calibration(merged) == StereoCalibration(700.0, 700.0, 320.0, 240.0, 0.12)
    nested = _write(tmp_path, "nested.json", '{"fx": 700, "fy": 700, "cx": 320, "cy": 240, "baseline": 0.12, '
                                             '"lens": {"fx": 1, "cx": 2}}')
    assert read_calibration(nested) == StereoCalibration(700.0, 700.0, 320.0, 240.0, 0.12)
    assert calibration_facts(_write(tmp_path, "calib.txt", _MB)).disparity_offset == 0.0


@pytest.mark.parametrize(("name", "text", "message"), [
    ("huge.json", '{"fx": 1e308, "fy": 114.25, "cx": 79.5, "cy": 59.5, "baseline": 0.2}',
     "calibration: fx 1e+308 px is beyond any camera"),
    ("tiny.json", '{"fx": 114.25, "fy": 114.25, "cx": 79.5, "cy": 59.5, "baseline": 1e-300}',
     "calibration: baseline 1e-300 m is beyond any stereo rig"),
    ("calib.txt", _MB.replace("baseline=120", "baseline=1e300"),
     "calibration: baseline 1e+297 m is beyond any stereo rig"),
    ("kitti.txt", "P0: 1e200 0 1 0 0 1e200 1 0 0 0 1 0\nP1: 1e200 0 1 -1e200 0 1e200 1 0 0 0 1 0\n",
     "calibration: fx 1e+200 px is beyond any camera"),
])
def test_a_calibration_beyond_any_camera_is_refused_naming_the_value(tmp_path, name, text, message):
    """fx = 1e308 ran with exit 0 and an empty depth (every pixel 0) and a numpy overflow warning."""
    path = _write(tmp_path, name, text)
    with pytest.raises(InputError) as err:
        read_calibration(path)
    assert str(err.value).startswith(f"{path}: {message}") and "\n" not in str(err.value)


def test_a_file_s_facts_have_one_reader():
    """The disparity offset, stated frame size and notes of a file are read by calibration_facts (and
    read_calibration_file) alone: no reader of one fact that could read it otherwise than a run does
    (one gave 0 for a file it could not read, where a run refuses it)."""
    import tcstereo_cli.io.calib as calib

    separate = ("disparity_offset", "read_middlebury_doffs", "stated_image_size", "rectified_and_rig_notes")
    assert [name for name in separate if hasattr(calib, name)] == []
    assert not set(separate) & set(calib.__all__)
