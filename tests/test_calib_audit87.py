"""io/calib.py, audit 87: an OpenCV rectification's ``image_size``, skew in a rig's ``K``, YAML 1.2
integers, the stated size of KITTI raw's grey pair, ROS image_geometry's ``Q`` and a ``Q`` of a
negative baseline."""

from __future__ import annotations

import re

import numpy as np
import pytest

from tcstereo_cli.calibration_fit import calibration_for_size
from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.rectify import StereoRig
from tcstereo_cli.io.calib import (
    calibration_facts, read_calibration, read_calibration_file, read_calibration_or_rig,
)
from test_calib import _file_storage, _rectified_rig, _write

# the audit's rectification for 352x264 frames: fx 276.26466157267834, baseline 37.848258635456936 / fx = 0.137
FX_352 = 276.26466157267834
P1_352 = np.array([[FX_352, 0, 175.5, 0], [0, FX_352, 131.5, 0], [0, 0, 1, 0]])
P2_352 = P1_352 + np.array([[0, 0, 0, -37.848258635456936], [0, 0, 0, 0], [0, 0, 0, 0]])
Q_352 = np.array([[1, 0, 0, -175.5], [0, 1, 0, -131.5], [0, 0, 0, FX_352], [0, 0, FX_352 / 37.848258635456936, 0]])
SCALED = "the calibration is for 352x264 frames; it is scaled to these 320x240 ones"


def _rectification(tmp_path, name: str, size_entries: str, matrices: dict[str, np.ndarray]):
    """An OpenCV YAML file of ``matrices`` (P1 P2, or Q) after ``size_entries`` (YAML lines)."""
    path = _file_storage(tmp_path / name, **matrices)
    text = path.read_text()
    head, body = text.split("---\n", 1)
    return _write(tmp_path, name, f"{head}---\n{size_entries}{body}")


@pytest.mark.parametrize("size_entries", [
    "image_size: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: i\n   data: [ 352, 264 ]\n",  # the audit's file
    "imageSize: [ 352, 264 ]\n",
    "image_width: 352\nimage_height: 264\n",  # read so before
])
@pytest.mark.parametrize("matrices", [{"P1": P1_352, "P2": P2_352}, {"Q": Q_352}], ids=["P1P2", "Q"])
def test_an_opencv_rectification_stating_its_size_as_image_size_is_scaled_to_the_frames(tmp_path, size_entries,
                                                                                         matrices):
    """Before, a rectification (P1 P2 or Q) read its size from image_width / image_height only, so one
    for 352x264 frames stating it as image_size (as a rig may) went unscaled on 320x240 frames: fx
    276.26 for 251.15, depth 10 % off. fx 276.26466157267834 * 320 / 352 = 251.14969233879847;
    cx (175.5 + 0.5) * 320 / 352 - 0.5 = 159.5, cy (131.5 + 0.5) * 240 / 264 - 0.5 = 119.5."""
    path = _rectification(tmp_path, "rect.yml", size_entries, matrices)
    calib, facts = read_calibration_file(path)
    assert facts.image_size == calibration_facts(path).image_size == (264, 352)
    scaled, notes = calibration_for_size(calib, str(path), (240, 320), facts)
    assert notes == [f"{path}: {SCALED}"]
    assert scaled.fx == pytest.approx(251.14969233879847, rel=1e-12)
    assert scaled.fy == pytest.approx(251.14969233879847, rel=1e-12)
    assert (scaled.cx, scaled.cy) == pytest.approx((159.5, 119.5), abs=1e-9)
    assert scaled.baseline_m == pytest.approx(0.137, rel=1e-12)


RIG_K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])


@pytest.mark.parametrize(("size_entries", "message"), [
    ("image_size: [ 352, 264, 1 ]\n", "image_size must hold 2 numbers (width, height), got 352, 264, 1"),
    ("imageSize: [ 352, wide ]\n", "imageSize must hold 2 numbers (width, height), got 352, a non-number"),
    ("image_width: 352\n", "image_width without image_height; give both, or neither"),
    ("image_height: 264\n", "image_height without image_width; give both, or neither"),
    ("image_width: 352.5\nimage_height: 264\n",
     "image_width and image_height must be whole positive numbers of pixels (width, height), got 352.5 and 264"),
])
def test_an_opencv_size_is_read_by_one_rule_for_the_rig_and_the_rectification(tmp_path, size_entries, message):
    """The same keys and the same checks for both: before, a rectification with a malformed or half
    size was read as stating none (so not scaled), and a rig took 352.5 for 352 and image_width
    without image_height for no size."""
    K, D, R, T, *_ = _rectified_rig()
    for name, matrices in (("rect.yml", {"P1": P1_352, "P2": P2_352}), ("q.yml", {"Q": Q_352}),
                           ("rig.yml", {"K1": K, "D1": D, "K2": K, "D2": D, "R": R, "T": T})):
        path = _rectification(tmp_path, name, size_entries, matrices)
        with pytest.raises(InputError) as err:
            read_calibration_or_rig(path)
        assert str(err.value) == f"{path}: {message}"


SKEW_REFUSAL = ("{path}: {name} has skew (K[0,1]) {skew} where OpenCV's camera model has 0 (within 1e-06 * fx): its "
                "rectification ignores the skew and would misalign the views; calibrate with the skew fixed at 0 "
                "(cv2.stereoCalibrate does), or rectify the frames yourself and give the rectified calibration (P1 "
                "and P2)")


def test_a_rig_whose_k_has_skew_is_refused_naming_the_file_the_matrix_and_the_skew(tmp_path):
    """OpenCV's rectification ignores K[0,1]: before, 8 px of skew were read and dropped (depth 5.4 %
    off, not 1.8 %). A skew within 1e-6 * fx (5e-4 px at fx 500) is a zero's rounding, kept."""
    K, D, R, T, *_ = _rectified_rig()
    skewed = K + np.array([[0, 8.0, 0], [0, 0, 0], [0, 0, 0]])
    for name, mats, named in (("k1.yml", {"K1": skewed, "K2": K}, "K1"), ("k2.yml", {"K1": K, "K2": skewed}, "K2"),
                              ("m1.xml", {"M1": skewed, "M2": K}, "M1")):
        path = _file_storage(tmp_path / name, **mats, D1=D, D2=D, R=R, T=T)
        with pytest.raises(InputError) as err:
            read_calibration_or_rig(path)
        assert str(err.value) == SKEW_REFUSAL.format(path=path, name=named, skew="8")
    path = _file_storage(tmp_path / "minus.yml", K1=K + np.array([[0, -0.0006, 0], [0, 0, 0], [0, 0, 0]]), D1=D,
                         K2=K, D2=D, R=R, T=T)
    with pytest.raises(InputError) as err:
        read_calibration_or_rig(path)
    assert str(err.value) == SKEW_REFUSAL.format(path=path, name="K1", skew="-0.0006")
    tiny = K + np.array([[0, 0.0005, 0], [0, 0, 0], [0, 0, 0]])  # 1e-6 * fx 500
    rig = read_calibration_or_rig(_file_storage(tmp_path / "tiny.yml", K1=tiny, D1=D, K2=K, D2=D, R=R, T=T))
    assert isinstance(rig, StereoRig) and rig.K1[0, 1] == 0.0005


OURS = "fx: 300.25\nfy: 310.75\ncx: {cx}\ncy: 110.7\nbaseline: 0.2345\n"


@pytest.mark.parametrize(("cx", "value"), [
    ("0150", 150.0),  # YAML 1.1 (PyYAML): octal 104
    ("+0150", 150.0),
    ("0o150", 104.0),  # YAML 1.2's octal; a string to YAML 1.1
    ("0x96", 150.0),
    ("!!int 0150", 150.0),
    ("0150.5", 150.5),
])
def test_yaml_integers_are_read_as_yaml_1_2_reads_them(tmp_path, cx, value):
    assert read_calibration(_write(tmp_path, "calib.yaml", OURS.format(cx=cx))).cx == value


@pytest.mark.parametrize("cx", ["1_000", "1_50.5", "0b10010110", "2:30"])
def test_yaml_numbers_yaml_1_2_does_not_read_are_no_numbers(tmp_path, cx):
    """YAML 1.1 (PyYAML) reads these as 1000, 150.5, 150 and 150 (sexagesimal); YAML 1.2's core
    schema, as the decimal ASCII of text files (text_number), as no number."""
    path = _write(tmp_path, "calib.yaml", OURS.format(cx=cx))
    with pytest.raises(InputError) as err:
        read_calibration(path)
    assert str(err.value) == f"{path}: key 'cx' must be a number, got {cx!r}"


def test_yaml_integers_tagged_in_another_spelling_and_sizes_with_a_leading_zero(tmp_path):
    path = _write(tmp_path, "calib.yaml", OURS.format(cx="!!int 1_000"))
    with pytest.raises(InputError, match=rf"^{re.escape(str(path))} line 3: invalid YAML \('1_000' is not a YAML 1\.2 "
                                         r"integer\)$"):
        read_calibration(path)
    sized = _write(tmp_path, "sized.yaml", OURS.format(cx=150) + "image_width: 0640\nimage_height: 0480\n")
    assert calibration_facts(sized).image_size == (480, 640)  # YAML 1.1: 416 (octal) and no number


KITTI_RAW = """calib_time: 09-Jan-2012 13:57:47
S_rect_00: 6.400000e+02 4.800000e+02
P_rect_00: 6.005000000000e+02 0 3.011000000000e+02 0 0 6.215000000000e+02 2.219000000000e+02 0 0 0 1 0
S_rect_01: 6.400000e+02 4.800000e+02
P_rect_01: 6.005000000000e+02 0 3.011000000000e+02 -1.408172500000e+02 0 6.215000000000e+02 2.219000000000e+02 0 0 0 1 0
S_rect_02: 3.200000e+02 2.400000e+02
P_rect_02: 6.005000000000e+02 0 3.011000000000e+02 3.684297000000e+01 0 6.215000000000e+02 2.219000000000e+02 7.855800000000e-01 0 0 1 2.700000000000e-03
S_rect_03: 3.200000e+02 2.400000e+02
P_rect_03: 6.005000000000e+02 0 3.011000000000e+02 -2.460525800000e+02 0 6.215000000000e+02 2.219000000000e+02 2.463630000000e+00 0 0 1 2.700000000000e-03
"""


def test_kitti_raw_grey_pair_states_its_size_by_s_rect_00(tmp_path):
    """The grey pair (P_rect_00, P_rect_01) is for S_rect_00's 640x480 frames, the colour one for
    S_rect_02's 320x240: before, both took S_rect_02. On 320x240 grey frames: fx 600.5 / 2 = 300.25,
    fy 621.5 / 2 = 310.75, cx (301.1 + 0.5) / 2 - 0.5 = 150.3, cy (221.9 + 0.5) / 2 - 0.5 = 110.7,
    baseline 140.81725 / 600.5 = 0.2345."""
    path = _write(tmp_path, "calib_cam_to_cam.txt", KITTI_RAW)
    grey = "2011_09_26_drive_0001_sync/image_00/data"
    calib, facts = read_calibration_file(path, frames=grey)  # as tcstereo run reads it
    assert facts.image_size == (480, 640)
    scaled, notes = calibration_for_size(calib, str(path), (240, 320), facts)
    assert notes == [f"{path}: the calibration is for 640x480 frames; it is scaled to these 320x240 ones"]
    assert (scaled.fx, scaled.fy, scaled.cx, scaled.cy) == pytest.approx((300.25, 310.75, 150.3, 110.7), abs=1e-9)
    assert scaled.baseline_m == pytest.approx(0.2345, rel=1e-12)
    assert calibration_facts(path, frames=grey).image_size == (480, 640)
    for frames in (None, "2011_09_26_drive_0001_sync/image_02/data"):
        assert calibration_facts(path, frames=frames).image_size == (240, 320)
        assert read_calibration_file(path, frames=frames)[1].image_size == (240, 320)


def _ros_q(fx: float, fy: float, cx: float, cy: float, baseline: float, cx_right: float) -> np.ndarray:
    """Q as ROS image_geometry's StereoCameraModel::updateQ builds it (``Tx = -baseline``)."""
    tx = -baseline
    return np.array([[fy * tx, 0, 0, -fy * cx * tx], [0, fx * tx, 0, -fx * cy * tx], [0, 0, 0, fx * fy * tx],
                     [0, 0, -fy, fy * (cx - cx_right)]])


ROS_Q_YML = """%YAML 1.2
---
Q: !!opencv-matrix
   rows: 4
   cols: 4
   dt: d
   data: [ -72.870874999999998, 0., 0., 10952.492512500001, 0.,
       -70.408625000000001, 0., 7794.2347875000005, 0., 0., 0.,
       -21879.480218749999, 0., 0., -310.75, 0. ]
"""


def test_a_ros_image_geometry_q_is_read_with_its_fx_and_fy(tmp_path):
    """ROS's Q has Q00 = fy * Tx, Q11 = fx * Tx: before, fx != fy was refused ("Q[0,0] and Q[1,1] must
    be equal"). Divided by Q00: fx = Q23, fy = fx / Q11, cx = -Q03, cy = -Q13 / Q11, B = 1 / Q32."""
    want = (300.25, 310.75, 150.3, 110.7, 0.2345)
    paths = [_write(tmp_path, "ros_q.yml", ROS_Q_YML)]  # the audit's file
    for scale in (1.0, -3.0):
        paths.append(_file_storage(tmp_path / f"ros_q_{scale:g}.yml", Q=scale * _ros_q(*want, cx_right=150.3)))
    for path in paths:
        c = read_calibration(path)
        assert (c.fx, c.fy, c.cx, c.cy, c.baseline_m) == pytest.approx(want, rel=1e-12), path
    # OpenCV's Q (Q00 = Q11 = 1) reads as before: fx = fy = Q23
    *_, P1, _, Q = _rectified_rig()
    c = read_calibration(_file_storage(tmp_path / "cv_q.yml", Q=Q))
    assert (c.fx, c.fy, c.cx, c.cy) == pytest.approx((P1[0, 0], P1[0, 0], P1[0, 2], P1[1, 2]), rel=1e-12)
    # the right principal point cx' = cx + Q33 / Q32 of ROS's Q too
    off = _file_storage(tmp_path / "off.yml", Q=_ros_q(*want, cx_right=160.3))
    with pytest.raises(InputError, match=re.escape(f"{off}: the rectified principal points differ (cx 150.3 and "
                                                   "160.3)")):
        read_calibration(off)
    flipped = _ros_q(*want, cx_right=150.3)
    flipped[1] *= -1
    bad = _file_storage(tmp_path / "bad.yml", Q=flipped)
    with pytest.raises(InputError) as err:
        read_calibration(bad)
    assert str(err.value) == (f"{bad}: Q[1,1] / Q[0,0] is -0.966211, where a Q's is fx / fy, positive (1 in "
                              "cv2.stereoRectify's Q)")


def test_a_q_with_a_negative_baseline_is_refused_as_the_p1_p2_of_one_are(tmp_path):
    """Before: "calibration: baseline must be positive (metres), got -0.2345"; now the words of P1 P2
    whose right camera lies to the left (the same check)."""
    Q = np.array([[1, 0, 0, -150.3], [0, 1, 0, -110.7], [0, 0, 0, 300.25], [0, 0, -1 / 0.2345, 0]])
    path = _file_storage(tmp_path / "q_neg.yml", Q=Q)
    with pytest.raises(InputError) as err:
        read_calibration(path)
    assert str(err.value) == (f"{path}: Q gives a baseline of -0.2345 m: the right camera lies to the left of the left "
                              "one (Q[3,2] / Q[0,0] is 1 / baseline); are the two swapped?")
    P1 = np.array([[300.25, 0, 150.3, 0], [0, 300.25, 110.7, 0], [0, 0, 1, 0]])
    P2 = P1 + np.array([[0, 0, 0, 300.25 * 0.2345], [0, 0, 0, 0], [0, 0, 0, 0]])
    p_path = _file_storage(tmp_path / "p_neg.yml", P1=P1, P2=P2)
    with pytest.raises(InputError) as err:
        read_calibration(p_path)
    assert str(err.value) == (f"{p_path}: the projection matrices give a baseline of -0.2345 m: the right camera lies "
                              "to the left of the left one (the right one's P[0,3] is -fx * baseline); are the two "
                              "swapped?")


def test_a_library_run_without_facts_reads_the_grey_pair_s_size_from_its_frames_folder(tmp_path):
    """A RunConfig given a calibration file but no facts: the pipeline reads them with the frames, whose
    KITTI folder (image_00) picks the grey pair's S_rect_00, as tcstereo run does."""
    import types

    from tcstereo_cli.pipeline import _calibration_facts

    path = _write(tmp_path, "calib_cam_to_cam.txt", KITTI_RAW)
    config = types.SimpleNamespace(calib_facts=None, calib_source=str(path),
                                   left="2011_09_26_drive_0001_sync/image_00/data")
    assert _calibration_facts(config).image_size == (480, 640)
