"""Read stereo calibration files into :class:`StereoCalibration`.

Formats, detected automatically by :func:`read_calibration`:

* **JSON / YAML** mapping ``{fx, fy, cx, cy, baseline}`` (baseline in metres;
  the key ``baseline_m`` is accepted too), with ``image_width`` and ``image_height`` where it
  is for frames of a given size. This is what ``tcstereo synth`` writes
  (:func:`write_calibration_json`). YAML numbers are read as YAML 1.2's core schema reads them
  (:func:`_read_numbers_as_yaml12`: ``0150`` is 150; ``1_000`` is no number).
* **KITTI odometry** ``calib.txt`` (and KITTI 2012 stereo ``calib/NNNNNN.txt``): rows
  ``P0 .. P3`` of 12 numbers each (row-major 3x4 projection matrices), with or without
  ``P0:`` labels. The grey cameras are ``P0`` (left) and ``P1``, the colour ones ``P2`` and
  ``P3``; ``baseline = -(P1[0,3] - P0[0,3]) / P0[0,0]`` (``P0[0,3]`` is 0 in KITTI files).
  The two must be a rectified pair's (:func:`_calib_from_projections`): the same ``fx fy cx cy``,
  no skew, the right camera on the left one's x axis; so must the two of each format below.
* **KITTI raw** ``calib_cam_to_cam.txt``: ``P_rect_02`` (left colour camera) and
  ``P_rect_03`` (right), or ``P_rect_00`` and ``P_rect_01`` (grey);
  ``baseline = -(P3[0,3] - P2[0,3]) / P2[0,0]``; the frame size is the left camera's
  ``S_rect_02`` (or ``S_rect_00``).

Which KITTI pair: the one whose folders the frames are in (``frames``; :func:`kitti_pair`:
``image_2``/``image_3``, ``colored_0``/``colored_1`` and ``image_02``/``image_03`` are the
colour cameras, ``image_0``/``image_1`` and ``image_00``/``image_01`` the grey ones). Without
such a folder the odometry file gives the grey pair and the raw file the colour one.
* **OpenCV** ``FileStorage`` (YAML or XML, as ``cv::FileStorage`` writes it after
  ``cv2.stereoRectify``): the rectified projections ``P1`` and ``P2`` (baseline as for
  KITTI), else the reprojection matrix ``Q``, cv2.stereoRectify's or ROS image_geometry's (which
  may have fx != fy; :func:`_calib_from_q`): divided by ``Q[0,0]``, ``fx = Q[2,3]``,
  ``fy = fx / Q[1,1]``, ``cx = -Q[0,3]``, ``cy = -Q[1,3] / Q[1,1]``, ``baseline = 1 / Q[3,2]``.
  The baseline is in the units of the translation the rig was calibrated with. The frame size
  the file is for is ``image_width``/``image_height`` or ``image_size``/``imageSize``, read by one
  rule for the rectification and the rig (:func:`_opencv_image_size`). An integer written with a
  leading zero is decimal, as YAML 1.2 and the other formats read it (``image_width: 0300`` is 300,
  where OpenCV's FileStorage reads octal 192: :func:`_decimal_integers`), with a warning
  (:attr:`CalibrationFacts.notes`). A file with only the
  unrectified ``K1 D1 K2 D2 R T`` (as ``cv2.stereoCalibrate`` gives it; ``M1``/``M2`` for
  ``K1``/``K2`` as OpenCV's stereo sample writes them; a ``K`` with skew is refused, as OpenCV's
  rectification ignores it: :func:`_refuse_skew`) is a :class:`~tcstereo_cli.geometry.rectify.StereoRig`:
  :func:`read_calibration_or_rig` returns it, for ``tcstereo run`` to rectify the frames
  with; :func:`read_calibration` refuses it. So is a rectification whose two principal
  points differ (disparity 0 not at infinity; ``cv2.CALIB_ZERO_DISPARITY`` avoids it).
  The lens model is OpenCV's standard one unless the file says ``distortion_model:
  fisheye`` (or ``equidistant``): then ``D1``, ``D2`` are the four ``k1 k2 k3 k4`` of
  ``cv2.fisheye.stereoCalibrate``, which a four-coefficient ``D`` alone cannot tell apart (a rig
  with four each and no model is warned about). A file with ``P1 P2`` (or ``Q``) beside the
  rig, or beside ``R T`` or ``R1 R2`` (OpenCV's stereo sample's ``extrinsics.yml``), is read as
  the rectification, with a warning (:attr:`CalibrationFacts.notes`); the sample's
  ``intrinsics.yml`` alone is refused, naming the ``R T`` it lacks.
* **Kalibr** camchain YAML (``cam0``, ``cam1`` with ``T_cn_cnm1``; pinhole cameras, ``radtan``
  distortion, which is OpenCV's ``k1 k2 p1 p2``, or ``equidistant``, which is OpenCV's fisheye
  ``k1 k2 k3 k4``): an unrectified :class:`~tcstereo_cli.geometry.rectify.StereoRig`, as for
  OpenCV's ``K1 D1 K2 D2 R T``.
* **ASL / EuRoC** ``mav0`` folder (``cam0/sensor.yaml``, ``cam1/sensor.yaml``: ``T_BS``,
  ``intrinsics``, ``radial-tangential`` or ``equidistant`` distortion): an unrectified rig too.
* **ROS bag** (:mod:`tcstereo_cli.io.rosbag`): the ``camera_info`` topics beside its two image
  topics, in the image's namespace (``/cam0/image_raw`` -> ``/cam0/camera_info``, and for
  image_transport's ``/stereo/left/image_raw/compressed`` ``/stereo/left/camera_info``:
  :func:`~tcstereo_cli.io.rosbag.image_topic_parts`). Images on ``image_rect...`` topics are
  rectified: the calibration comes from the two ``P`` (whose principal points must agree, as
  for OpenCV's ``P1 P2``), for frames of the camera_info's ``width`` x ``height`` (scaled to
  frames of another size, as a camera_info YAML's is). Others are raw: the rig is the cameras'
  ``K``, ``D`` (``distortion_model`` plumb_bob, rational_polynomial or equidistant) and the pose
  that their rectification ``R`` and ``P`` imply (``X_rect = R X_cam``, the right rectified camera
  at ``t = (P_r[:, 3] - P_l[:, 3]) / f`` from the left one, so ``R = R_r^T R_l``, ``T = R_r^T t``).
  Two image topics in one namespace, which share one camera_info, are refused.
* **ROS** ``camera_info`` YAML of the **right** camera: ``projection_matrix`` ``[fx 0 cx Tx;
  0 fy cy 0; 0 0 1 0]`` with ``Tx = -fx * baseline``. The left camera's file has ``Tx = 0``
  and no baseline; the error says so. It is the rectification: a file with lens distortion or
  a rectification rotation is read so with a warning (raw frames need the rig).
* **Middlebury** ``calib.txt``: ``cam0=[fx 0 cx; 0 fy cy; 0 0 1]``, ``cam1=...``,
  ``doffs=...``, ``baseline=...`` in millimetres (converted to metres).
  Middlebury disparities are offset: ``depth = fx * baseline / (d + doffs)``.
  :class:`StereoCalibration` has no ``doffs``; :attr:`CalibrationFacts.disparity_offset` tells a
  file that declares one, and ``tcstereo run`` refuses the outputs that need depth with it.

:func:`read_calibration_file` reads a file once for ``tcstereo run``: the calibration and what
else the file says (:class:`CalibrationFacts`: its disparity offset, the frame size it was made
for, what to warn about how it is read); :func:`calibration_facts` reads those facts alone, of a
file whose calibration the caller holds. Its notes name no file: whoever shows them names it
(:func:`named_note`), by the path it chooses.

Faults (missing file, unreadable text, missing key, malformed number, a key given twice, whose
value the formats' parsers would take differently, a value beyond any camera:
:class:`~tcstereo_cli.geometry.camera.StereoCalibration`) raise :class:`InputError` naming the
file and, where there is one, the line (both lines of a key given twice). Files of a dataset that
hold no stereo calibration say what they are: one camera's ASL / EuRoC ``sensor.yaml`` names the
``mav0`` folder to pass, a Sintel ``.cam`` (binary) the flags its intrinsics give, a TUM or KITTI pose
file (a camera trajectory: :func:`_refuse_trajectory`) ``--poses``; another binary file lists the
formats read.
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.rectify import StereoRig
from tcstereo_cli.io.atomic import atomic_write
from tcstereo_cli.io.rosbag import is_bag
from tcstereo_cli.io.text_number import text_number
from tcstereo_cli.wording import plural

__all__ = [
    "CalibrationFacts", "asl_sensor_pose", "calibration_facts", "kitti_pair", "named_note", "read_calibration",
    "read_calibration_file", "read_calibration_or_rig", "write_calibration_json",
]

_KITTI_RAW_LEFT, _KITTI_RAW_RIGHT = "P_rect_02", "P_rect_03"
#: KITTI's folders of each camera: odometry, stereo 2012 and raw names
_KITTI_FOLDERS = {"image_0": 0, "image_1": 1, "image_2": 2, "image_3": 3, "colored_0": 2, "colored_1": 3,
                  "image_00": 0, "image_01": 1, "image_02": 2, "image_03": 3}


def kitti_pair(frames: str | Path | None) -> int | None:
    """The left camera (0 grey, 2 colour) of the KITTI pair whose folder holds ``frames`` (a
    folder, file or glob: the nearest folder of a KITTI camera's name on its path), or None."""
    if frames is None:
        return None
    for part in reversed(Path(str(frames)).parts):
        if part in _KITTI_FOLDERS:
            return 2 * (_KITTI_FOLDERS[part] // 2)
    return None
_LABEL = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*[:=]\s*(.*)$")
#: the formats :func:`read_calibration_or_rig` reads, as a refusal of another file lists them
_FORMATS_READ = ("JSON/YAML {fx, fy, cx, cy, baseline}, KITTI calib.txt or calib_cam_to_cam.txt, Middlebury "
                 "calib.txt, OpenCV YAML/XML, a ROS camera_info YAML, a Kalibr camchain, an ASL / EuRoC mav0 folder "
                 "or a ROS bag")
#: the tag that starts an MPI Sintel ``.cam`` file (little-endian float32), then 9 + 12 float64
_SINTEL_CAM_TAG = struct.pack("<f", 202021.25)
_SINTEL_CAM_SIZE = 4 + 8 * (9 + 12)


def _read_text(path: Path) -> str:
    if not path.exists():
        raise InputError(f"{path}: calibration file not found")
    if not path.is_file():
        raise InputError(f"{path}: calibration path is not a file")
    try:
        return path.read_text(encoding="utf-8-sig")  # a BOM (Windows editors) is no text
    except UnicodeDecodeError as err:
        raise _binary_file_error(path, err) from err
    except OSError as err:
        raise InputError(f"{path}: cannot read calibration file ({err.strerror or err})") from err


def _binary_file_error(path: Path, err: UnicodeDecodeError) -> InputError:
    """The refusal of a calibration file that is not text: a Sintel ``.cam`` (the tag 202021.25, a
    camera's intrinsic 3x3 and extrinsic 3x4 float64 matrices) named with the flags its intrinsics
    give, as it holds no baseline; another file with the formats that are read."""
    try:
        data = path.read_bytes()
    except OSError:
        data = b""
    if len(data) == _SINTEL_CAM_SIZE and data.startswith(_SINTEL_CAM_TAG):
        K = np.frombuffer(data, dtype="<f8", count=9, offset=4).reshape(3, 3)
        return InputError(
            f"{path}: a Sintel .cam file (binary: one camera's intrinsic 3x3 and extrinsic 3x4 matrices), which holds "
            f"no stereo baseline; give its intrinsics as --fx {K[0, 0]:.6g} --fy {K[1, 1]:.6g} --cx {K[0, 2]:.6g} "
            f"--cy {K[1, 2]:.6g} and the rig's --baseline in metres"
        )
    return InputError(f"{path}: calibration file is not text ({err.reason}); the formats read are {_FORMATS_READ}")


def _parse_number(token: str, path: Path, lineno: int | None, what: str) -> float:
    where = f"{path} line {lineno}" if lineno is not None else str(path)
    try:
        value = text_number(token)
    except ValueError:
        raise InputError(f"{where}: {what}: malformed number {token!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: {what}: number must be finite, got {token!r}")
    return value


def _parse_row(text: str, path: Path, lineno: int, what: str, count: int) -> np.ndarray:
    tokens = text.split()
    values = [_parse_number(tok, path, lineno, what) for tok in tokens]
    if len(values) != count:
        raise InputError(f"{path} line {lineno}: {what}: expected {count} numbers, got {len(values)}")
    return np.array(values, dtype=np.float64)


def _labelled_lines(text: str, path: Path | None = None) -> dict[str, tuple[int, str]]:
    """``label -> (line number, rest of the line)`` for lines ``label: ...`` / ``label=...``.

    With ``path`` (a file read for its calibration) a label on two lines is refused
    (:func:`_given_twice`); without it (telling the format of a text) the first is kept.
    """
    out: dict[str, tuple[int, str]] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        m = _LABEL.match(line)
        if not m:
            continue
        if m.group(1) in out and path is not None:
            raise _given_twice(path, m.group(1), (out[m.group(1)][0], lineno))
        out.setdefault(m.group(1), (lineno, m.group(2).strip()))
    return out


def _given_twice(path: Path, key: str, lines: tuple[int, int] | None) -> InputError:
    """The refusal of a calibration file that gives ``key`` twice (on ``lines``, where known): the
    formats disagree on which one counts (JSON and YAML readers keep the last, others the first)."""
    where = ("" if lines is None else f" (both on line {lines[0]})" if lines[0] == lines[1]
             else f" (lines {lines[0]} and {lines[1]})")
    return InputError(f"{path}: {key!r} given twice{where}; which one is meant is unclear, give it once")


#: How far apart the intrinsic entries of two rectified projection matrices may be, relative to fx (the
#: entries in pixels; the dimensionless bottom row absolutely): files print P with few decimals, and
#: hand-written ones round (114.3 for 114.25: 4e-4 of fx); an unrectified pair's fx, fy or cy differ by
#: far more. The principal points' cx, which differing puts disparity 0 off infinity, are held closer
#: (:func:`_principal_points_differ`).
_RECTIFIED_K_TOL = 1e-3
#: How far off the left camera's x axis the right rectified camera may lie, along y or z, as a share of
#: the baseline: KITTI's colour cameras (``P_rect_02`` / ``P_rect_03``, odometry ``P2`` / ``P3``), used
#: as a rectified pair everywhere, lie up to 0.65 % off it (rows 0.65 px apart at a disparity of 100 px);
#: a right camera's projection of an unrectified rig, or of another camera, lies far more.
_OFF_AXIS_TOL = 0.02
#: the entries of a rectified projection's ``K`` (its left 3x3), by name, in the order they are checked
_K_ENTRIES = (((0, 0), "fx"), ((1, 1), "fy"), ((1, 2), "cy"), ((0, 1), "skew"), ((1, 0), None), ((2, 0), None),
              ((2, 1), None), ((2, 2), None))
#: what the refusal of projections that are not a rectified pair's ends with
_NOT_RECTIFIED = ("the views are not rectified; rectify them first, or give the unrectified rig (an OpenCV file with the "
                  "K1 D1 K2 D2 R T of cv2.stereoCalibrate, or a Kalibr camchain) and tcstereo run rectifies them")


def _calib_from_projections(P_left: np.ndarray, P_right: np.ndarray, path: Path, names: tuple[str, str],
                            lines: tuple[int, int] | None = None) -> StereoCalibration:
    """Rectified calibration from two 3x4 projection matrices ``K [I | t]``, named ``names`` (on
    ``lines`` of the file, where known) in the refusals.

    A rectified horizontal pair shares ``K = [fx 0 cx; 0 fy cy; 0 0 1]`` (within
    :data:`_RECTIFIED_K_TOL`), and the right camera lies along the left one's x axis: the difference
    of their 4th columns is ``K (-baseline, 0, 0)`` (within :data:`_OFF_AXIS_TOL`).

    Raises:
        InputError: a focal length that is not positive; ``K`` entries that differ or are not a
            rectified camera's (naming the entry and both values); principal points that differ
            (:func:`_principal_points_differ`); a right camera mostly along y (a vertical rig); a
            negative baseline (the two swapped); a right camera off the x axis.
    """
    pair = f"{names[0]} and {names[1]}" + ("" if lines is None else f" (lines {lines[0]} and {lines[1]})")
    fx = float(P_left[0, 0])
    if fx <= 0:
        raise InputError(f"{path}: {names[0]} has non-positive focal length {fx:g}")
    K = np.array([[fx, 0.0, P_left[0, 2]], [0.0, P_left[1, 1], P_left[1, 2]], [0.0, 0.0, 1.0]])
    for (i, j), what in _K_ENTRIES:
        tol = _RECTIFIED_K_TOL * (fx if i < 2 else 1.0)
        left, right = float(P_left[i, j]), float(P_right[i, j])
        if abs(right - left) > tol:
            values = f"{what} (P[{i},{j}]: {left:g} and {right:g})" if what else f"P[{i},{j}] ({left:g} and {right:g})"
            raise InputError(f"{path}: {pair} differ in {values}, which a rectified pair's projections share: "
                             f"{_NOT_RECTIFIED}")
        if abs(left - K[i, j]) > tol:
            entry = f"{what} (P[{i},{j}])" if what else f"P[{i},{j}]"
            raise InputError(f"{path}: {pair} both have {entry} {left:g} where a rectified camera's is {K[i, j]:g}: "
                             f"{_NOT_RECTIFIED}")
    if abs(P_left[0, 2] - P_right[0, 2]) > 1e-3:
        raise _principal_points_differ(path, P_left[0, 2], P_right[0, 2])
    d = P_right[:, 3] - P_left[:, 3]
    baseline = -float(d[0]) / fx + 0.0  # + 0.0: no -0.0 in the refusal of a zero baseline
    # the right camera's offset along y and z as the baseline's along x: the 4th column's entry over the focal
    # length (P[1,3] = fy * t_y + cy * t_z, whose share of t_z is left out, as KITTI's baseline leaves out cx * t_z)
    off_axis = {"y": float(d[1]) / K[1, 1], "z": float(d[2])}
    if abs(off_axis["y"]) > abs(baseline):
        raise InputError(f"{path}: {pair} put the right camera {abs(off_axis['y']):.3g} m along y and "
                         f"{abs(baseline):.3g} m along x from the left one (P[1,3] {P_left[1, 3]:g} and {P_right[1, 3]:g}): the stereo rig is "
                         "vertical; tcstereo needs a left-right rig")
    _refuse_swapped(path, baseline, "the projection matrices give", "the right one's P[0,3] is -fx * baseline")
    for row, (axis, offset) in enumerate(off_axis.items(), start=1):
        if abs(offset) > _OFF_AXIS_TOL * baseline:
            share = f"{100 * abs(offset) / baseline:.3g} % of the baseline" if baseline > 0 else f"{abs(offset):.3g}"
            raise InputError(f"{path}: {pair} differ in P[{row},3] ({P_left[row, 3]:g} and {P_right[row, 3]:g}): the "
                             f"right camera lies {share} along {axis} off the left one's x axis (a rectified pair's lies "
                             f"on it, within {100 * _OFF_AXIS_TOL:g} %): {_NOT_RECTIFIED}")
    return _make(path, fx=fx, fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], baseline_m=baseline)


def _refuse_swapped(path: Path, baseline: float, source: str, relation: str) -> None:
    """Refuse a rectified calibration whose baseline, as ``source`` gives it (``the projection matrices
    give``, ``Q gives``) by ``relation``, is negative: the right camera lies to the left of the left one.

    Raises:
        InputError: naming the file and the baseline, and asking whether the two are swapped.
    """
    if baseline < 0:
        raise InputError(f"{path}: {source} a baseline of {baseline:.6g} m: the right camera lies to the left of "
                         f"the left one ({relation}); are the two swapped?")


def _make(path: Path, **values: float) -> StereoCalibration:
    try:
        return StereoCalibration(**{k: float(v) for k, v in values.items()})
    except InputError as err:
        raise InputError(f"{path}: {err}") from None


def _read_kitti_odometry(text: str, path: Path, left: int = 0) -> StereoCalibration:
    """``P{left}`` and ``P{left + 1}`` of a KITTI odometry / stereo 2012 file."""
    labels = _labelled_lines(text, path)
    names = (f"P{left}", f"P{left + 1}")
    rows: dict[str, np.ndarray] = {}
    where: dict[str, int] = {}
    if "P0" in labels or "P1" in labels:
        for name in names:
            if name not in labels:
                raise InputError(f"{path}: KITTI calibration has no row {name}")
            lineno, rest = labels[name]
            rows[name], where[name] = _parse_row(rest, path, lineno, name, 12).reshape(3, 4), lineno
    else:
        data = [
            (n, line)
            for n, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")
        ]
        _refuse_trajectory(data, path)
        if len(data) < left + 2:
            raise InputError(f"{path}: KITTI calibration needs rows {' and '.join(names)}, "
                             f"found {plural(len(data), 'row')}")
        for i, (lineno, line) in enumerate(data):
            row = _parse_row(line, path, lineno, f"P{i}", 12)
            if f"P{i}" in names:
                rows[f"P{i}"], where[f"P{i}"] = row.reshape(3, 4), lineno
    return _calib_from_projections(rows[names[0]], rows[names[1]], path, names, (where[names[0]], where[names[1]]))


#: how far from orthonormal (``max |R^T R - I|``) the left 3x3 of a row of 12 numbers may be to be taken
#: for a KITTI pose's rotation: loose, as pose files print few decimals; a projection's ``K`` is far off
#: (a rotation would be fx = fy = 1 px)
_POSE_ROTATION_TOL = 1e-2


def _row_numbers(line: str) -> list[float] | None:
    """The numbers of a line of unlabelled rows, or None where a token is no number."""
    try:
        return [text_number(token) for token in line.split()]
    except ValueError:
        return None


def _same_left_blocks(data: list[tuple[int, str]]) -> bool:
    """Whether every unlabelled row of 12 numbers of ``data`` has the same left 3x3 block, as the
    projections ``K [I | t]`` of a rectified rig's cameras do (a projection with ``K = I`` is a
    rotation too), where the poses of a turning camera differ."""
    rows = [_row_numbers(line) for _, line in data]
    if any(r is None or len(r) != 12 for r in rows):
        return False
    blocks = np.array(rows, dtype=np.float64).reshape(-1, 3, 4)[:, :, :3]
    return bool(np.allclose(blocks, blocks[0], rtol=0.0, atol=1e-9))


def _refuse_trajectory(data: list[tuple[int, str]], path: Path) -> None:
    """Refuse unlabelled rows (``data``: ``(line number, line)``) that are a camera trajectory, as
    :mod:`tcstereo_cli.io.poses` reads one, rather than a KITTI calibration's ``P0 .. P3``: lines of 8
    numbers each (TUM's ``timestamp tx ty tz qx qy qz qw``), or a first line of 12 whose left 3x3 is a
    rotation (KITTI poses' ``[R | t]``, where a projection's is its ``K``, a rotation only at fx = fy =
    1 px) in more than the 4 rows of a calibration, or in rows whose 3x3 blocks differ
    (:func:`_same_left_blocks`: a projection with ``K = I`` still reads). Told here, before the rows are read as projections, whose refusals (a row of 8 numbers, two
    cameras' ``cy`` that differ) would name a ``P0`` the file does not hold.

    Raises:
        InputError: naming the trajectory's format and ``--poses``, which reads it.
    """
    first = _row_numbers(data[0][1]) if data else None
    if first is None:
        return
    lines = plural(len(data), "line")
    if len(first) == 8 and all(len(line.split()) == 8 for _, line in data):
        layout = f"a TUM pose file: {lines} of 8 numbers, timestamp tx ty tz qx qy qz qw"
    elif len(first) == 12 and np.isfinite(first).all():
        R = np.array(first).reshape(3, 4)[:, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > _POSE_ROTATION_TOL or np.linalg.det(R) <= 0:
            return
        if len(data) <= 4 and _same_left_blocks(data):  # P0 .. P3 of one camera K: read as projections
            return
        layout = (f"a KITTI pose file: {lines} of 12 numbers, each a camera pose [R | t], where a KITTI calibration's "
                  "rows P0 .. P3 are projections K [I | t]")
    else:
        return
    raise InputError(f"{path}: a camera trajectory ({layout}), not a stereo calibration; pose files go to --poses")


def _read_kitti_raw(text: str, path: Path, left: int = 2) -> StereoCalibration:
    """``P_rect_0{left}`` and ``P_rect_0{left + 1}`` of a KITTI raw ``calib_cam_to_cam.txt``."""
    labels = _labelled_lines(text, path)
    names = (f"P_rect_0{left}", f"P_rect_0{left + 1}")
    mats = []
    for name in names:
        if name not in labels:
            raise InputError(f"{path}: KITTI raw calibration has no {name} line")
        lineno, rest = labels[name]
        mats.append(_parse_row(rest, path, lineno, name, 12).reshape(3, 4))
    return _calib_from_projections(mats[0], mats[1], path, names, (labels[names[0]][0], labels[names[1]][0]))


#: the matrices read from an OpenCV file, and their shapes
_OPENCV_SHAPES = {"P1": (3, 4), "P2": (3, 4), "Q": (4, 4)}
# The unrectified rig: each entry's accepted names, first found wins; shapes are checked by StereoRig.
_OPENCV_RIG = {"K1": ("K1", "M1", "cameraMatrix1"), "D1": ("D1", "distCoeffs1"), "K2": ("K2", "M2", "cameraMatrix2"),
               "D2": ("D2", "distCoeffs2"), "R": ("R",), "T": ("T",)}


def _number_list(values: Any, count: int) -> list[float] | None:
    """``values`` as ``count`` floats when it is a list of that many numbers (not bools), else None."""
    if not isinstance(values, list) or len(values) != count or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
    ):
        return None
    return [float(v) for v in values]


#: YAML 1.2 (core schema) integers: decimal, a leading zero no octal (``0150`` is 150), ``0o`` octal, ``0x``
#: hex, no underscores. PyYAML follows YAML 1.1, where ``0150`` is octal 104, ``1_000`` is 1000, ``1:30`` is 90.
_YAML12_INT = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
#: YAML 1.2 (core schema) floats, no underscores: PyYAML follows YAML 1.1, where ``1e-5`` and ``2e-1`` (no
#: dot) are strings and ``1_0.5`` is 10.5
_YAML12_FLOAT = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                           r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
_YAML_INT_TAG, _YAML_FLOAT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
#: OpenCV 3 / 4's FileStorage header, which no YAML parser takes (OpenCV 5 writes ``%YAML 1.2``)
_OPENCV_YAML_HEADER = re.compile(r"\A\s*%YAML:1\.\d+[^\n]*\n")


def _yaml12_int(loader: Any, node: Any) -> int:
    """The constructor of a YAML integer as YAML 1.2's core schema reads it (:data:`_YAML12_INT`):
    ``0150`` is 150, ``0o150`` 104, ``0x96`` 150. An explicitly tagged ``!!int`` of another spelling
    (``!!int 1_000``) is a YAML error, as the number's writer may have meant something else."""
    import yaml

    text = loader.construct_scalar(node)
    if not _YAML12_INT.match(text):
        raise yaml.constructor.ConstructorError(None, None, f"{text!r} is not a YAML 1.2 integer", node.start_mark)
    if text.startswith(("0o", "0x")):
        return int(text[2:], 8 if text[1] == "o" else 16)
    return int(text, 10)


def _read_numbers_as_yaml12(loader: type) -> None:
    """Make the PyYAML loader class ``loader`` tell and read numbers as YAML 1.2's core schema does
    (:data:`_YAML12_INT`, :data:`_YAML12_FLOAT`), in place of PyYAML's YAML 1.1 rules: a token that is
    neither (``1_000``, ``0b11``, ``1:30``) is a string, which the readers refuse as no number."""
    resolvers = {first: [(tag, rx) for tag, rx in found if tag not in (_YAML_INT_TAG, _YAML_FLOAT_TAG)]
                 for first, found in loader.yaml_implicit_resolvers.items()}  # type: ignore[attr-defined]
    loader.yaml_implicit_resolvers = resolvers  # type: ignore[attr-defined]
    loader.add_implicit_resolver(_YAML_INT_TAG, _YAML12_INT, list("-+0123456789"))  # type: ignore[attr-defined]
    loader.add_implicit_resolver(_YAML_FLOAT_TAG, _YAML12_FLOAT, list("-+0123456789."))  # type: ignore[attr-defined]
    loader.add_constructor(_YAML_INT_TAG, _yaml12_int)  # type: ignore[attr-defined]


def _load_yaml(text: str, path: Path) -> Any:
    """``yaml.safe_load`` of a calibration file, numbers read as YAML 1.2 reads them
    (:func:`_read_numbers_as_yaml12`: ``0150`` is 150, not YAML 1.1's octal 104), an OpenCV
    ``%YAML:1.0`` header skipped; a syntax error names the file and line, a key given twice in one
    mapping (which PyYAML takes, the last winning) both its lines (:func:`_given_twice`)."""
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<: *base" and the keys that override it are YAML's own way to repeat keys
                key, line = self.construct_object(key_node, deep=True), key_node.start_mark.line + 1
                try:
                    if key in seen:
                        raise _given_twice(path, str(key), (seen[key], line))
                    seen[key] = line
                except TypeError:
                    continue  # an unhashable key, which the constructor refuses below
            return super().construct_mapping(node, deep)

    _read_numbers_as_yaml12(Loader)
    try:
        return yaml.load(_OPENCV_YAML_HEADER.sub("", text, count=1), Loader=Loader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path} line {mark.line + 1}" if mark is not None else str(path)
        problem = getattr(err, "problem", None) or "syntax error"
        raise InputError(f"{where}: invalid YAML ({problem})") from None


def _principal_points_differ(path: Path, cx_left: float, cx_right: float) -> InputError:
    """The error for a rectification whose two principal points differ in x (disparity 0 not at infinity)."""
    return InputError(
        f"{path}: the rectified principal points differ (cx {cx_left:g} and {cx_right:g}), so disparity 0 "
        "is not at infinity; rectify with cv2.CALIB_ZERO_DISPARITY, or give --fx --fy --cx --cy --baseline"
    )


def _node_matrix(node: Any) -> np.ndarray | None:
    """The matrix of an OpenCV ``FileNode``, or None when it holds no well-formed one (a number,
    a list, an ``opencv-matrix`` with missing or miscounted data; cv2 asserts on those)."""
    import cv2

    try:
        return node.mat() if node.isMap() else None
    except cv2.error:
        return None


#: an integer written with a leading zero (``0300``, ``-08``): decimal to YAML 1.2 (:func:`_yaml12_int`) and to
#: the readers of the other formats, octal to OpenCV's FileStorage (``0300`` is 192; ``08`` does not parse)
_LEADING_ZERO_INT = re.compile(r"[-+]?0[0-9]+")
#: what holds no number in an OpenCV YAML file: quoted strings, comments
_YAML_NO_NUMBER = re.compile(r"\"(?:[^\"\\]|\\.)*\"?|'(?:[^']|'')*'?|(?<!\S)#[^\n]*")
#: what holds no number in an OpenCV XML file: comments, tags (their attributes), quoted strings
_XML_NO_NUMBER = re.compile(r"<!--.*?(?:-->|\Z)|<[^>]*>?|\"[^\"]*\"?", re.DOTALL)


def _yaml_plain_scalar(masked: str, start: int, end: int) -> bool:
    """Whether ``masked[start:end]`` is a whole plain scalar of an OpenCV YAML text (its strings and
    comments blanked): a mapping's value (after ``key:`` and a space), a flow sequence's or mapping's
    entry (after ``[``, ``{`` or ``,``) or a block sequence's (after ``- ``), ending the line or the
    entry; not part of a longer scalar (``1.0300``, ``Mon 05 09:03``), a key or a directive."""
    after = end
    while after < len(masked) and masked[after] in " \t":
        after += 1
    if after < len(masked) and masked[after] not in "\r\n,]}":
        return False
    before = start - 1
    while before >= 0 and masked[before] in " \t\r\n":
        before -= 1
    spaced = before < start - 1
    mark = masked[before] if before >= 0 else ""
    if mark in (",", "[", "{"):
        return True
    if mark == "-":  # a block sequence's "- ", not a sign
        return spaced and (before == 0 or masked[before - 1] in " \t\r\n")
    return mark == ":" and spaced


def _leading_zero_integers(text: str) -> list[tuple[int, int]]:
    """The spans of the integers an OpenCV file's ``text`` (YAML or XML) writes with a leading zero
    (:data:`_LEADING_ZERO_INT`), as OpenCV's parser takes them: whole scalars, outside quoted strings,
    comments and XML tags (``"0300"``, ``cam_0300`` and ``0300.5`` are none)."""
    xml = text.lstrip().startswith("<")
    masked = list(text)
    for found in (_XML_NO_NUMBER if xml else _YAML_NO_NUMBER).finditer(text):
        for k in range(*found.span()):
            if masked[k] != "\n":
                masked[k] = " "
    blanked = "".join(masked)
    spans = []
    for found in _LEADING_ZERO_INT.finditer(blanked):
        start, end = found.span()
        if xml:
            whole = (start == 0 or blanked[start - 1].isspace()) and (end == len(blanked) or blanked[end].isspace())
        else:
            whole = _yaml_plain_scalar(blanked, start, end)
        if whole:
            spans.append((start, end))
    return spans


def _decimal_integers(text: str) -> str:
    """An OpenCV file's ``text`` with its integers written with a leading zero (:func:`_leading_zero_integers`)
    written without it (``0300`` as ``300``, ``-08`` as ``-8``), for OpenCV's FileStorage to read them as
    decimal, as YAML 1.2 and the readers of the other formats do, not as octal (``0300`` is 192 to it,
    ``08`` a parse error). Lines are kept: OpenCV's errors name the file's own."""
    parts, last = [], 0
    for start, end in _leading_zero_integers(text):
        token = text[start:end]
        sign = token[0] if token[0] in "+-" else ""
        parts += [text[last:start], sign + str(int(token.lstrip("+-"), 10))]
        last = end
    return "".join(parts) + text[last:]


def _leading_zero_note(text: str) -> str | None:
    """A warning for an OpenCV file that writes integers with a leading zero that OpenCV's FileStorage
    reads otherwise than as decimal (``0300``: octal 192; ``08``: no number), naming the first one's
    line; None where it writes none (``07`` is 7 either way). Without the file's name
    (:func:`named_note`)."""
    differ = []
    for start, end in _leading_zero_integers(text):
        digits = text[start:end].lstrip("+-")
        octal = int(digits, 8) if set(digits) <= set("01234567") else None
        if octal != int(digits, 10):
            differ.append((text.count("\n", 0, start) + 1, text[start:end], int(digits, 10), octal))
    if not differ:
        return None
    line, token, decimal, octal = differ[0]
    sign = token[0] if token[0] in "+-" else ""
    opencv = f"reads octal {sign}{octal}" if octal is not None else "takes it for octal and cannot read it"
    more = f", and {plural(len(differ) - 1, 'other')} after it" if len(differ) > 1 else ""
    return (f"writes the integer {token} with a leading zero (line {line}{more}): it is read as decimal "
            f"{sign}{decimal}, where OpenCV's FileStorage {opencv}; write {sign}{decimal} for OpenCV to read the file "
            "as tcstereo does")


def _parse_opencv(text: str, path: Path) -> Any:
    """The ``cv2.FileStorage`` of an OpenCV file's ``text`` (parsed from memory: the file is not
    opened again); the caller releases it. Integers written with a leading zero are read as decimal
    (:func:`_decimal_integers`: ``image_width: 0300`` is 300, not OpenCV's octal 192), as our own YAML
    files' are (:func:`_read_numbers_as_yaml12`); :func:`_leading_zero_note` warns of them.

    Raises:
        InputError: the text does not parse, naming the line where OpenCV says one.
    """
    import cv2

    try:
        storage = cv2.FileStorage(_decimal_integers(text), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as err:  # the binding wraps the parser's cv2.error in a SystemError
        said = str(err.__cause__ or err.__context__ or err)
        found = re.search(r"\((\d+)\): ([^'\n]+)", said)
        where, reason = (f"{path} line {found[1]}", found[2]) if found else (str(path), said.strip().splitlines()[-1])
        raise InputError(f"{where}: cannot parse OpenCV calibration file ({reason})") from None
    names = list(storage.root().keys())
    twice = next((name for k, name in enumerate(names) if name in names[:k]), None)
    if twice is not None:  # OpenCV lists both; getNode gives the first
        storage.release()
        raise _given_twice(path, twice, _opencv_key_lines(text, twice))
    return storage


def _opencv_key_lines(text: str, key: str) -> tuple[int, int] | None:
    """The lines of the first two top-level entries ``key`` of an OpenCV file's ``text`` (YAML
    ``key:`` at the start of a line, XML ``<key>``), or None when they are not found so."""
    entry = re.compile(rf"^(?:{re.escape(key)}\s*:|\s*<{re.escape(key)}[\s>/])")
    lines = [n for n, line in enumerate(text.splitlines(), start=1) if entry.match(line)]
    return (lines[0], lines[1]) if len(lines) >= 2 else None


def _read_opencv(storage: Any, path: Path) -> StereoCalibration | StereoRig:
    """The calibration (``P1 P2`` or ``Q``) or the unrectified rig of an open OpenCV file."""
    names = list(storage.root().keys())
    mats: dict[str, np.ndarray] = {}
    for name, shape in _OPENCV_SHAPES.items():
        node = storage.getNode(name)
        if node.isNone():
            continue
        mat = _node_matrix(node)
        if mat is None or mat.shape != shape:
            got = "not a matrix" if mat is None else "x".join(map(str, mat.shape))
            raise InputError(f"{path}: {name} must be a {shape[0]}x{shape[1]} matrix, got {got}")
        mats[name] = mat.astype(np.float64)
    size = _opencv_image_size(storage, path)  # refused here when malformed, whichever is read
    rig = None if mats else _opencv_rig(storage, path, size)
    if not all(np.isfinite(m).all() for m in mats.values()):
        raise InputError(f"{path}: OpenCV calibration holds non-finite numbers")
    if "P1" in mats and "P2" in mats:
        return _calib_from_projections(mats["P1"], mats["P2"], path, ("P1", "P2"))
    if "Q" in mats:
        return _calib_from_q(mats["Q"], path)
    if rig is not None:
        return rig
    raise InputError(
        f"{path}: OpenCV calibration needs P1 and P2, or Q, from cv2.stereoRectify, or the unrectified "
        f"K1 D1 K2 D2 R T of cv2.stereoCalibrate; found {', '.join(names) or 'nothing'}{_rig_lacks(names)}"
    )


def _calib_from_q(Q: np.ndarray, path: Path) -> StereoCalibration:
    """The rectified calibration of a reprojection matrix ``Q`` (``[X Y Z W] = Q [u v d 1]``, up to
    scale): cv2.stereoRectify's or ROS image_geometry's.

    The left camera projects ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``; the right one, ``B`` to
    its right, ``u' = fx (X - B) / Z + cx'``, so ``d = u - u' = fx B / Z + (cx - cx')``, and with
    ``W = (d - (cx - cx')) / (fx B)``: ``Z W = 1``, ``X W = (u - cx) / fx``, ``Y W = (v - cy) / fy``.
    Times ``fx``, that is OpenCV's ``Q`` (which has fx = fy)::

        [1  0      0     -cx        ]
        [0  fx/fy  0     -cy fx/fy  ]
        [0  0      0      fx        ]
        [0  0      1/B   -(cx-cx')/B]

    ROS image_geometry (``StereoCameraModel::updateQ``) builds it times ``-fx fy B`` (its ``Tx`` is
    ``-B``): ``Q00 = fy Tx``, ``Q03 = -fy cx Tx``, ``Q11 = fx Tx``, ``Q13 = -fx cy Tx``,
    ``Q23 = fx fy Tx``, ``Q32 = -fy``, ``Q33 = fy (cx - cx')``. Divided by ``Q00``, either reads
    ``fx = Q23``, ``fy = fx / Q11``, ``cx = -Q03``, ``cy = -Q13 / Q11``, ``B = 1 / Q32``, and the
    right principal point ``cx' = cx + Q33 / Q32``.

    Raises:
        InputError: ``Q[0,0]`` zero, ``Q[1,1]`` of the other sign (no ``fx / fy``), ``Q[3,2]`` zero (no
            baseline), principal points that differ (:func:`_principal_points_differ`), a negative
            baseline (:func:`_refuse_swapped`), a camera beyond any (:func:`_make`).
    """
    if Q[0, 0] == 0:
        raise InputError(f"{path}: Q[0,0] is 0, where cv2.stereoRectify's Q has 1 and ROS image_geometry's fy * Tx")
    Q = Q / Q[0, 0]
    if Q[1, 1] <= 0:
        raise InputError(f"{path}: Q[1,1] / Q[0,0] is {Q[1, 1]:g}, where a Q's is fx / fy, positive (1 in "
                         "cv2.stereoRectify's Q)")
    if Q[3, 2] == 0:
        raise InputError(f"{path}: Q[3,2] is 0: no baseline")
    if abs(Q[3, 3]) > 1e-9:
        raise _principal_points_differ(path, -Q[0, 3], -Q[0, 3] + Q[3, 3] / Q[3, 2])
    baseline = 1.0 / Q[3, 2]
    _refuse_swapped(path, baseline, "Q gives", "Q[3,2] / Q[0,0] is 1 / baseline")
    fx = Q[2, 3]
    return _make(path, fx=fx, fy=fx / Q[1, 1], cx=-Q[0, 3], cy=-Q[1, 3] / Q[1, 1], baseline_m=baseline)


def _rig_missing(names: Collection[str]) -> list[str]:
    """The entries of the unrectified rig (:data:`_OPENCV_RIG`) that none of ``names`` (the keys of an
    OpenCV file) gives under any of their names."""
    return [key for key, aliases in _OPENCV_RIG.items() if not any(alias in names for alias in aliases)]


def _rig_lacks(names: Collection[str]) -> str:
    """What the refusal of an OpenCV file with part of the rig and no ``R T`` adds: the entries it
    lacks (and, for the intrinsics alone, where OpenCV's stereo sample writes ``R`` and ``T``); ""
    for a file with none of the rig."""
    missing = _rig_missing(names)
    if len(missing) == len(_OPENCV_RIG):
        return ""
    sample = (" (OpenCV's stereo sample writes R and T to extrinsics.yml: copy them into this file, without "
              "R1 R2 P1 P2 Q)" if missing == ["R", "T"] else "")
    return f"; the rig lacks {' '.join(missing)}{sample}"


def _rig_node(storage: Any, key: str) -> tuple[str, Any] | None:
    """``(name, node)`` of the rig's entry ``key`` (:data:`_OPENCV_RIG`) in an open OpenCV file, under
    the first of its names the file holds; None when it holds none."""
    for alias in _OPENCV_RIG[key]:
        node = storage.getNode(alias)
        if not node.isNone():
            return alias, node
    return None


def _opencv_rig(storage: Any, path: Path, size: tuple[int, int] | None) -> StereoRig | None:
    """The unrectified rig of an open OpenCV file (:data:`_OPENCV_RIG`), calibrated at ``size``
    ``(width, height)`` (:func:`_opencv_image_size`), or None when it holds none of it; a partial
    one is an error naming what is missing."""
    found: dict[str, np.ndarray] = {}
    named: dict[str, str] = {}
    for key in _OPENCV_RIG:
        entry = _rig_node(storage, key)
        if entry is not None:
            mat = _node_matrix(entry[1])
            if mat is None:
                raise InputError(f"{path}: {entry[0]} must be a matrix")
            found[key], named[key] = mat.astype(np.float64), entry[0]
    if not {"R", "T"} <= set(found):
        return None
    missing = _rig_missing(found)
    if missing:
        raise InputError(f"{path}: an unrectified calibration (R, T) needs {' '.join(_OPENCV_RIG)}; missing {' '.join(missing)}")
    node = storage.getNode("distortion_model")
    lens = "pinhole" if node.isNone() else _lens_model(node.string() if node.isString() else node.real(), str(path))
    return _rig(path, found["K1"], found["D1"], found["K2"], found["D2"], found["R"], found["T"], size, lens,
                (named["K1"], named["K2"]))


#: the two entries an OpenCV file states its frame size with (OpenCV's calibration sample), else one of the
#: pairs after them (``cv::FileStorage`` of a ``cv::Size``: a list, or a 1x2 / 2x1 matrix), width first
_OPENCV_SIZE_ENTRIES = ("image_width", "image_height")
_OPENCV_SIZE_PAIRS = ("image_size", "imageSize")


def _node_number(node: Any) -> float | None:
    """The number an OpenCV ``FileNode`` holds, or None when it is no number."""
    return node.real() if node.isInt() or node.isReal() else None


def _node_numbers(node: Any) -> list[float | None]:
    """The numbers an OpenCV ``FileNode`` holds: one of a number, each of a list (None for an entry
    that is no number), all of a matrix; ``[None]`` for anything else (a string, a mapping)."""
    if node.isSeq():
        return [_node_number(node.at(i)) for i in range(node.size())]
    mat = None if node.isInt() or node.isReal() else _node_matrix(node)
    return [_node_number(node)] if mat is None else [float(v) for v in mat.reshape(-1)]


def _as_number(value: Any) -> float:
    """``value`` as a float: an int or float (not a bool), or decimal ASCII text (:func:`text_number`);
    NaN for anything else."""
    if isinstance(value, str):
        try:
            return text_number(value)
        except ValueError:
            return math.nan
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def _size_from_numbers(path: Path, what: str, values: list[Any]) -> tuple[int, int]:
    """``(width, height)`` of the frame size ``what`` of a calibration file states as ``values``:
    two whole positive numbers (:func:`_as_number`).

    Raises:
        InputError: naming the file and ``what``: not two numbers, or not whole and positive.
    """
    numbers = [_as_number(value) for value in values]
    if len(numbers) != 2 or not all(math.isfinite(v) for v in numbers):
        shown = ", ".join(f"{v:g}" if isinstance(v, (int, float)) else "a non-number" if v is None else repr(v)
                          for v in values)
        raise InputError(f"{path}: {what} must hold 2 numbers (width, height), got {shown or 'none'}")
    w, h = numbers
    if not (w > 0 and h > 0 and w.is_integer() and h.is_integer()):
        raise InputError(f"{path}: {what} must be whole positive numbers of pixels (width, height), got {w:g} "
                         f"and {h:g}")
    return int(w), int(h)


def _opencv_image_size(storage: Any, path: Path) -> tuple[int, int] | None:
    """``(width, height)`` of the frames an open OpenCV file says it was made for, or None where it
    says nothing of it: ``image_width`` and ``image_height``, else ``image_size`` or ``imageSize``
    (:data:`_OPENCV_SIZE_ENTRIES`). The one rule for an unrectified rig's size (:func:`_opencv_rig`)
    and a rectification's (:func:`_stated_size`): the same keys, the same checks.

    Raises:
        InputError: one of ``image_width``, ``image_height`` without the other; a size that is not two
            whole positive numbers (:func:`_size_from_numbers`).
    """
    w, h = (storage.getNode(name) for name in _OPENCV_SIZE_ENTRIES)
    if w.isNone() != h.isNone():
        given, lacking = _OPENCV_SIZE_ENTRIES if h.isNone() else _OPENCV_SIZE_ENTRIES[::-1]
        raise InputError(f"{path}: {given} without {lacking}; give both, or neither")
    if not w.isNone():
        return _size_from_numbers(path, " and ".join(_OPENCV_SIZE_ENTRIES), [*_node_numbers(w), *_node_numbers(h)])
    for name in _OPENCV_SIZE_PAIRS:
        node = storage.getNode(name)
        if not node.isNone():
            return _size_from_numbers(path, name, _node_numbers(node))
    return None





def _block_numbers(data: dict, key: str) -> list[float] | None:
    """The numbers of a matrix block ``key: {rows, cols, data: [...]}`` of a YAML mapping (ROS
    camera_info, ASL sensor.yaml), or None when it holds no list of numbers there."""
    block = data.get(key)
    values = block.get("data") if isinstance(block, dict) else None
    return _number_list(values, len(values)) if isinstance(values, list) else None


def _is_camera_info(data: dict) -> bool:
    """Whether a YAML mapping is a ROS camera_info (its ``projection_matrix``, none of our own keys)."""
    return "projection_matrix" in data and "fx" not in data


def _read_ros_camera_info(data: dict, path: Path) -> StereoCalibration:
    """The rectified calibration of the right camera's camera_info: its ``projection_matrix``."""
    values = _block_numbers(data, "projection_matrix")
    if values is None or len(values) != 12:
        raise InputError(f"{path}: projection_matrix must hold data: [12 numbers]")
    P = np.asarray(values, dtype=np.float64).reshape(3, 4)
    if P[0, 3] == 0:
        raise InputError(
            f"{path}: projection_matrix has Tx = 0, as the left camera's camera_info does; "
            "pass the right camera's, whose Tx = -fx * baseline"
        )
    if P[0, 3] > 0:
        raise InputError(f"{path}: projection_matrix has Tx = {P[0, 3]:g} > 0: the camera lies to the left of the "
                         "other; pass the right camera's camera_info, whose Tx = -fx * baseline")
    return _make(path, fx=P[0, 0], fy=P[1, 1], cx=P[0, 2], cy=P[1, 2], baseline_m=-P[0, 3] / P[0, 0])


def _middlebury_matrix(labels: dict[str, tuple[int, str]], name: str, path: Path) -> np.ndarray:
    if name not in labels:
        raise InputError(f"{path}: Middlebury calibration has no {name}= line")
    lineno, rest = labels[name]
    body = rest.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise InputError(f"{path} line {lineno}: {name}: expected [fx 0 cx; 0 fy cy; 0 0 1], got {body!r}")
    rows = [r for r in body[1:-1].split(";")]
    if len(rows) != 3:
        raise InputError(f"{path} line {lineno}: {name}: expected 3 rows separated by ';', got {len(rows)}")
    return np.stack([_parse_row(r, path, lineno, name, 3) for r in rows])


def _middlebury_scalar(labels: dict[str, tuple[int, str]], name: str, path: Path) -> float:
    if name not in labels:
        raise InputError(f"{path}: Middlebury calibration has no {name}= line")
    lineno, rest = labels[name]
    return _parse_number(rest.strip(), path, lineno, name)


def _read_middlebury(text: str, path: Path) -> StereoCalibration:
    labels = _labelled_lines(text, path)
    K0 = _middlebury_matrix(labels, "cam0", path)
    baseline_mm = _middlebury_scalar(labels, "baseline", path)
    return _make(path, fx=K0[0, 0], fy=K0[1, 1], cx=K0[0, 2], cy=K0[1, 2], baseline_m=baseline_mm / 1000.0)


#: distortion model names (Kalibr, ASL, ROS, ours) -> the rig's lens model
_DISTORTION_MODELS = {
    "radtan": "pinhole", "radial-tangential": "pinhole", "plumb_bob": "pinhole", "rational_polynomial": "pinhole",
    "none": "pinhole", "equidistant": "fisheye", "fisheye": "fisheye",
}


def _lens_model(distortion: Any, where: str) -> str:
    """The :class:`StereoRig` lens model of a ``distortion_model`` name (see :data:`_DISTORTION_MODELS`)."""
    if not isinstance(distortion, str) or distortion not in _DISTORTION_MODELS:
        raise InputError(
            f"{where}: distortion_model {distortion!r} is not supported (radtan / radial-tangential / plumb_bob: "
            "OpenCV's k1 k2 p1 p2; equidistant / fisheye: OpenCV's fisheye k1 k2 k3 k4; none)"
        )
    return _DISTORTION_MODELS[distortion]


def _yaml_camera(block: Any, name: str, path: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None, str]:
    """``(K [3, 3], D, (width, height) or None, lens model)`` of one camera of a Kalibr camchain
    (``name`` = ``cam0``, ``cam1``) or an ASL ``sensor.yaml`` (``name`` = its path): ``intrinsics``
    ``[fu, fv, pu, pv]``, four coefficients in ``distortion_coeffs`` (Kalibr) or
    ``distortion_coefficients`` (ASL): ``radtan`` / ``radial-tangential`` ``k1 k2 p1 p2`` (OpenCV's
    order) or ``equidistant`` ``k1 k2 k3 k4`` (OpenCV's fisheye model); ``resolution``."""
    if not isinstance(block, dict):
        raise InputError(f"{path}: {name} must be a mapping")
    model = block.get("camera_model", "pinhole")
    if model != "pinhole":
        raise InputError(f"{path}: {name}: camera_model {model!r} is not supported (pinhole only)")
    distortion = block.get("distortion_model", "radtan")
    lens = _lens_model(distortion, f"{path}: {name}")
    coeffs_key = "distortion_coefficients" if "distortion_coefficients" in block else "distortion_coeffs"

    def numbers(key: str, count: int) -> list[float]:
        values = _number_list(block.get(key), count)
        if values is None:
            raise InputError(f"{path}: {name}.{key} must be a list of {count} numbers")
        return values

    fu, fv, pu, pv = numbers("intrinsics", 4)
    coeffs = [] if distortion == "none" else numbers(coeffs_key, 4)
    size = block.get("resolution")
    wh = tuple(int(v) for v in numbers("resolution", 2)) if size is not None else None
    K = np.array([[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]])
    return K, np.array(coeffs), wh, lens  # type: ignore[return-value]


def _read_kalibr(data: dict, path: Path) -> StereoRig:
    """A Kalibr camchain (``cam0``, ``cam1`` with ``T_cn_cnm1``): an unrectified rig."""
    K1, D1, size1, lens1 = _yaml_camera(data["cam0"], "cam0", path)
    K2, D2, size2, lens2 = _yaml_camera(data["cam1"], "cam1", path)
    _same_cameras(path, size1, size2, lens1, lens2)
    rows = data["cam1"].get("T_cn_cnm1")
    square = isinstance(rows, list) and len(rows) == 4 and all(isinstance(r, list) and len(r) == 4 for r in rows)
    values = _number_list([v for r in rows for v in r] if square else None, 16)
    if values is None:
        raise InputError(f"{path}: cam1.T_cn_cnm1 must be a 4x4 matrix of numbers (cam0 to cam1)")
    T = np.asarray(values).reshape(4, 4)
    return _rig(path, K1, D1, K2, D2, T[:3, :3], T[:3, 3], size1, lens1)


def _same_cameras(path: Path, size1: tuple[int, int] | None, size2: tuple[int, int] | None, lens1: str,
                  lens2: str) -> None:
    """Refuse a rig whose two cameras differ in resolution or lens model (one rectification maps both)."""
    if size1 != size2:
        raise InputError(f"{path}: cam0 and cam1 have different resolutions ({size1} and {size2})")
    if lens1 != lens2:
        raise InputError(f"{path}: cam0 is a {lens1} lens and cam1 a {lens2} one; both must have the same model")


def _rig(path: Path, K1: np.ndarray, D1: np.ndarray, K2: np.ndarray, D2: np.ndarray, R: np.ndarray,
         T: np.ndarray, size: tuple[int, int] | None, lens_model: str,
         names: tuple[str, str] = ("K1", "K2")) -> StereoRig:
    """:class:`StereoRig`, its complaints prefixed with the file they came from; a ``K`` with skew
    refused (:func:`_refuse_skew`), naming it by ``names`` (as the file does: ``M1``, ``K1``)."""
    try:
        rig = StereoRig(K1, D1, K2, D2, R, T, image_size=size, lens_model=lens_model)
    except InputError as err:
        raise InputError(f"{path}: {str(err).removeprefix('stereo rig: ')}") from None
    for K, name in zip((rig.K1, rig.K2), names):
        _refuse_skew(path, K, name)
    return rig


#: How large the skew ``K[0,1]`` of an unrectified rig's camera may be, relative to its fx, to be taken
#: for 0: rectification (cv2.initUndistortRectifyMap, cv2.stereoRectify) ignores it, which shifts each
#: pixel along x by skew * (y - cy) / fy; at 1e-6 * fx that is under 0.01 px (fx ~ fy) in frames of up to
#: 10^4 rows, where a zero's rounding (-1.2e-13) lies. OpenCV's calibration never estimates a skew, but other
#: tools (MATLAB with EstimateSkew, a hand-written K) may give one: a skew of 8 px, ignored, raised a
#: measured sequence's median depth error from 1.8 % to 5.4 %.
_RIG_SKEW_TOL = 1e-6


def _refuse_skew(path: Path, K: np.ndarray, name: str) -> None:
    """Refuse an unrectified camera's ``K`` (named ``name``) whose skew ``K[0,1]`` is not 0 (within
    :data:`_RIG_SKEW_TOL` of its fx), which the rectification would silently ignore.

    Raises:
        InputError: naming the file, the matrix and the skew, as a rectified ``P`` with skew is
            (:func:`_calib_from_projections`).
    """
    skew, fx = float(K[0, 1]), float(K[0, 0])
    if abs(skew) > _RIG_SKEW_TOL * fx:
        raise InputError(f"{path}: {name} has skew (K[0,1]) {skew:g} where OpenCV's camera model has 0 (within "
                         f"{_RIG_SKEW_TOL:g} * fx): its rectification ignores the skew and would misalign the views; "
                         "calibrate with the skew fixed at 0 (cv2.stereoCalibrate does), or rectify the frames "
                         "yourself and give the rectified calibration (P1 and P2)")


def _sensor_pose(data: Any, path: Path) -> np.ndarray:
    """``T_BS`` ``[4, 4]`` of an ASL ``sensor.yaml``'s mapping: the sensor's pose in the body frame."""
    values = _block_numbers(data, "T_BS") if isinstance(data, dict) else None
    if values is None or len(values) != 16:
        raise InputError(f"{path}: T_BS must hold data: [16 numbers] (the camera's pose in the body frame)")
    return np.asarray(values, dtype=np.float64).reshape(4, 4)


def asl_sensor_pose(path: str | Path) -> np.ndarray:
    """``T_BS`` ``[4, 4]`` of an ASL / EuRoC ``sensor.yaml``: ``X_body = T_BS X_sensor``."""
    p = Path(path)
    return _sensor_pose(_load_yaml(_read_text(p), p), p)


def _is_asl_sensor(data: dict) -> bool:
    """Whether a parsed mapping is one camera's ASL / EuRoC ``sensor.yaml`` (``T_BS`` beside
    ``intrinsics`` or ``sensor_type: camera``)."""
    return "T_BS" in data and ("intrinsics" in data or data.get("sensor_type") == "camera")


def _asl_folder_hint(sensor: Path) -> str:
    """The ``mav0`` folder to pass for a camera's ``sensor.yaml`` (``mav0/cam0/sensor.yaml``): the
    folder above the camera's when it holds both cameras' files, else a placeholder naming them."""
    folder = sensor.parent.parent
    if all((folder / cam / "sensor.yaml").is_file() for cam in ("cam0", "cam1")):
        return str(folder)
    return "MAV0 (the folder of cam0/sensor.yaml and cam1/sensor.yaml)"


def _read_asl(folder: Path) -> StereoRig:
    """An ASL / EuRoC ``mav0`` folder: ``cam0/sensor.yaml`` and ``cam1/sensor.yaml``, each camera's
    pose in the body frame ``T_BS`` (``X_body = T_BS X_cam``), so ``X_cam1 = inv(T_BS1) T_BS0 X_cam0``."""
    cams = []
    for name in ("cam0", "cam1"):
        f = folder / name / "sensor.yaml"
        data = _load_yaml(_read_text(f), f)
        cams.append((*_yaml_camera(data, name, f), _sensor_pose(data, f)))
    (K1, D1, size1, lens1, T_b0), (K2, D2, size2, lens2, T_b1) = cams
    _same_cameras(folder, size1, size2, lens1, lens2)
    T = np.linalg.inv(T_b1) @ T_b0
    return _rig(folder, K1, D1, K2, D2, T[:3, :3], T[:3, 3], size1, lens1)


class _DuplicateKey(Exception):
    """A key given twice in one JSON object (:func:`_unique_pairs`)."""

    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """The ``object_pairs_hook`` of a JSON calibration: the object as a dict, or :class:`_DuplicateKey`
    (``json`` itself keeps the last of a key given twice)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _json_key_lines(text: str, key: str) -> tuple[int, int] | None:
    """The lines of the first two times ``key`` is a key of one object of the JSON ``text`` (valid up
    to there), or None when it is not found so (a text that does not scan)."""
    keys: list[dict[str, int] | None] = []  # per open object its keys and their lines; None for an array
    expect_key, i = False, 0
    try:
        while i < len(text):
            c = text[i]
            if c == '"':
                name, end = json.decoder.scanstring(text, i + 1)
                if expect_key and keys and keys[-1] is not None:
                    line = text.count("\n", 0, i) + 1
                    if name == key and key in keys[-1]:
                        return keys[-1][key], line
                    keys[-1].setdefault(name, line)
                expect_key, i = False, end
                continue
            if c in "{[":
                keys.append({} if c == "{" else None)
            elif c in "]}":
                keys.pop()
            if c in "{,":
                expect_key = bool(keys) and keys[-1] is not None
            elif not c.isspace():
                expect_key = False
            i += 1
    except (ValueError, IndexError):
        return None
    return None


def _parse_mapping(text: str, path: Path, kind: str) -> Any:
    """The parsed ``text`` of a JSON (``kind`` ``json``) or YAML file; a syntax error names the line,
    a key given twice in one object both its lines (:func:`_given_twice`)."""
    if kind != "json":
        return _load_yaml(text, path)
    try:
        return json.loads(text, object_pairs_hook=_unique_pairs)
    except json.JSONDecodeError as err:
        raise InputError(f"{path} line {err.lineno}: invalid JSON ({err.msg})") from None
    except _DuplicateKey as dup:
        raise _given_twice(path, dup.key, _json_key_lines(text, dup.key)) from None


def _read_mapping(data: Any, path: Path) -> StereoCalibration | StereoRig:
    """The calibration of a JSON / YAML file's parsed mapping: ours, ROS camera_info or Kalibr."""
    if not isinstance(data, dict):
        raise InputError(f"{path}: calibration must be a mapping with keys fx, fy, cx, cy, baseline")
    if _is_camera_info(data):
        return _read_ros_camera_info(data, path)
    if "cam0" in data and "cam1" in data and "fx" not in data:
        return _read_kalibr(data, path)
    if "cam0" in data and "fx" not in data:
        raise InputError(f"{path}: a Kalibr camchain with cam0 only; a stereo calibration needs cam1 too")
    if _is_asl_sensor(data) and "fx" not in data:
        raise InputError(f"{path}: one camera's EuRoC / ASL sensor.yaml; the stereo rig is read from the mav0 folder "
                         f"that holds cam0/ and cam1/: pass --calib {_asl_folder_hint(path)}")
    if "camera_matrix" in data and "fx" not in data:
        raise InputError(f"{path}: a ROS camera_info without projection_matrix; give the right camera's, which holds "
                         "-fx * baseline")
    values: dict[str, float] = {}
    for key in ("fx", "fy", "cx", "cy", "baseline"):
        names = ("baseline", "baseline_m") if key == "baseline" else (key,)
        found = [n for n in names if n in data]
        if not found:
            raise InputError(f"{path}: calibration has no key {key!r}")
        value = data[found[0]]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{path}: key {found[0]!r} must be a number, got {value!r}")
        values["baseline_m" if key == "baseline" else key] = float(value)
    return _make(path, **values)


def _detect(text: str, path: Path) -> str:
    head = text.lstrip()[:200]
    if "opencv-matrix" in text or "<opencv_storage>" in head:
        return "opencv"  # OpenCV's matrix tag or its XML root
    if head.startswith("%YAML:"):
        return "yaml"  # OpenCV's YAML header without its matrices: plain keys (our own, Kalibr's)
    suffix = path.suffix.lower()
    if suffix == ".json":
        return "json"
    if suffix in (".yaml", ".yml"):
        return "yaml"
    labels = _labelled_lines(text)
    if "cam0" in labels and labels["cam0"][1].startswith("["):
        return "middlebury"  # cam0=[fx 0 cx; 0 fy cy; 0 0 1]
    if _KITTI_RAW_LEFT in labels or _KITTI_RAW_RIGHT in labels:
        return "kitti_raw"
    if "P0" in labels or "P1" in labels:
        return "kitti_odometry"
    stripped = text.lstrip()
    if stripped.startswith("{"):
        return "json"
    if "fx" in labels:
        return "yaml"
    return "kitti_odometry"  # unlabelled rows of numbers; errors name the offending line


def _camera_info(msg: Any, topic: str, path: Path) -> dict[str, Any]:
    """``K [3, 3], D, R [3, 3], P [3, 4]``, the lens model and the size of a ``sensor_msgs/CameraInfo``
    message (ROS 1 names its matrices in capitals, ROS 2 in lower case)."""
    where = f"{path} {topic}"
    kind = getattr(msg, "__msgtype__", type(msg).__name__)
    if kind != "sensor_msgs/msg/CameraInfo":
        raise InputError(f"{where}: holds {kind}, not sensor_msgs/CameraInfo")

    def matrix(name: str, shape: tuple[int, ...] | None) -> np.ndarray:
        value = getattr(msg, name, None)
        value = getattr(msg, name.lower()) if value is None else value
        a = np.asarray(value, dtype=np.float64).reshape(-1)
        if shape is not None and a.size != int(np.prod(shape)):
            raise InputError(f"{where}: {name} holds {plural(a.size, 'number')}, expected {int(np.prod(shape))}")
        if not np.isfinite(a).all():
            raise InputError(f"{where}: {name} holds non-finite numbers")
        return a if shape is None else a.reshape(shape)

    P = matrix("P", (3, 4))
    if P[0, 0] <= 0:
        raise InputError(f"{where}: P has no focal length: the camera is not calibrated")
    return {"K": matrix("K", (3, 3)), "D": matrix("D", None), "R": matrix("R", (3, 3)), "P": P,
            "lens": _lens_model(str(msg.distortion_model or "plumb_bob"), where),
            "size": (int(msg.width), int(msg.height))}


def _read_bag(path: Path, topics: tuple[str, ...] | None) -> tuple[StereoCalibration | StereoRig, CalibrationFacts]:
    """The calibration of a ROS bag's two views, from their ``camera_info`` topics (module
    docstring), and its :class:`CalibrationFacts`: of rectified views, the frame size their
    camera_info states (:func:`_rectified_info_size`), which a run scales the calibration from as
    it does a camera_info YAML's; a rig's size is the rig's own (:attr:`StereoRig.image_size`).

    The rig's pose between the cameras comes from the difference of the two ``P``'s 4th columns,
    ``K' t`` (ROS: ``Tx = -fx' * B`` of the right camera's, 0 for a left camera's, which may not be 0
    where both are given from a third camera), as :func:`_calib_from_projections` takes it.

    Raises:
        InputError: what :func:`~tcstereo_cli.io.rosbag.view_topics` raises; both views in one
            namespace, whose one camera_info cannot calibrate both; no camera_info beside a view;
            what :func:`_camera_info`, :func:`_check_views_in_order`, :func:`_calib_from_projections`,
            :func:`_rectified_info_size`, :func:`_same_cameras` and :class:`StereoRig` raise.
    """
    from tcstereo_cli.io import rosbag

    views = rosbag.view_topics(path, topics)
    parts = [rosbag.image_topic_parts(t) for t in views]
    info_topics = [f"{namespace}/camera_info" for namespace, _ in parts]
    if info_topics[0] == info_topics[1]:
        raise InputError(f"{path}: the views {views[0]} and {views[1]} both resolve to the same camera_info topic "
                         f"{info_topics[0]} (a camera's is the one in its image topic's namespace), which holds one "
                         "camera's calibration, not the pair's; give the calibration as a file (--calib FILE)")
    found = rosbag.first_messages(path, info_topics)
    missing = [t for t in info_topics if t not in found]
    if missing:
        raise InputError(f"{path}: no {', '.join(missing)} beside the image topics {', '.join(views)}; "
                         "give the calibration as a file (--calib FILE)")
    left, right = (_camera_info(found[t], t, path) for t in info_topics)
    _check_views_in_order(path, views, info_topics, left["P"], right["P"])
    if all(name.startswith("image_rect") for _, name in parts):
        calib = _calib_from_projections(left["P"], right["P"], path, (f"{info_topics[0]}'s P", f"{info_topics[1]}'s P"))
        return calib, CalibrationFacts(image_size=_rectified_info_size(path, info_topics, left["size"], right["size"]))
    _same_cameras(path, left["size"], right["size"], left["lens"], right["lens"])
    P_l, P_r = left["P"], right["P"]
    d = P_r[:, 3] - P_l[:, 3]  # K' t: the right rectified camera's offset from the left one
    t_rect = np.array([d[0] / P_r[0, 0], d[1] / P_r[1, 1], d[2]])
    R_rel = right["R"].T @ left["R"]
    rig = _rig(path, left["K"], left["D"], right["K"], right["D"], R_rel, right["R"].T @ t_rect, left["size"],
               left["lens"], (f"{info_topics[0]}'s K", f"{info_topics[1]}'s K"))
    return rig, CalibrationFacts()


def _rectified_info_size(path: Path, info_topics: list[str], left: tuple[int, int],
                         right: tuple[int, int]) -> tuple[int, int] | None:
    """``(H, W)`` of the frames the camera_info of a bag's rectified views states (``width``,
    ``height``, given ``(W, H)``: ``left``, ``right``), as :func:`_stated_size` reads a
    camera_info YAML's; None where neither states one (0, unset).

    Raises:
        InputError: the two state different sizes (a rectified pair's views have one).
    """
    stated = {(h, w) for w, h in (left, right) if w > 0 and h > 0}
    if len(stated) > 1:
        raise InputError(f"{path}: {info_topics[0]} is for {left[0]}x{left[1]} images and {info_topics[1]} for "
                         f"{right[0]}x{right[1]} ones; the two views of a rectified pair have one size")
    return next(iter(stated), None)


def _check_views_in_order(path: Path, views: tuple[str, str], info_topics: list[str], P_left: np.ndarray,
                          P_right: np.ndarray) -> None:
    """Refuse a bag's views taken in the wrong order: the right view's camera_info has ``Tx = 0``
    (``P[0, 3]``), as a left camera's has, and the left view's a non-zero one.

    Raises:
        InputError: naming the two topics, and the ``--topics`` that takes them the other way round.
    """
    if P_right[0, 3] == 0 and P_left[0, 3] != 0:
        raise InputError(f"{path}: the right view's {info_topics[1]} has Tx = 0 (P[0,3]), as a left camera's has, and "
                         f"the left view's {info_topics[0]} has Tx = {P_left[0, 3]:g}: the topics {views[0]} (left) and "
                         f"{views[1]} (right) look swapped; give --topics {views[1]},{views[0]}")


@dataclass(frozen=True)
class CalibrationFacts:
    """What a calibration file says beside the calibration, read with it (:func:`read_calibration_file`).

    Attributes:
        disparity_offset: the disparity offset it declares (a Middlebury ``doffs``), 0 for the others
            (:func:`_doffs`).
        image_size: ``(H, W)`` of the frames a rectified calibration says it was made for, or None
            (:func:`_stated_size`; a bag's, its camera_info's ``width`` and ``height``:
            :func:`_read_bag`).
        notes: what to warn about how it is read (:func:`_rig_notes`), each worded to
            follow the file's name, which it leaves out (``holds the unrectified rig ...``): whoever
            shows one names the file (:func:`named_note`).
    """

    disparity_offset: float = 0.0
    image_size: tuple[int, int] | None = None
    notes: tuple[str, ...] = ()


class _Contents:
    """A calibration file read once: its text, its format (:func:`_detect`), and what is parsed from
    the text when first asked for (the mapping of a JSON / YAML file, the ``cv2.FileStorage`` of an
    OpenCV one). A context manager: the FileStorage is released on exit.

    Raises:
        InputError: the file is missing or not text (:func:`_read_text`).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.text = _read_text(path)
        self.kind = _detect(self.text, path)
        self._mapping: tuple[Any] | None = None
        self._storage: Any = None

    def mapping(self) -> Any:
        """The parsed JSON / YAML (:func:`_parse_mapping`), parsed on the first call."""
        if self._mapping is None:
            self._mapping = (_parse_mapping(self.text, self.path, self.kind),)
        return self._mapping[0]

    def storage(self) -> Any:
        """The OpenCV FileStorage of the text (:func:`_parse_opencv`), parsed on the first call."""
        if self._storage is None:
            self._storage = _parse_opencv(self.text, self.path)
        return self._storage

    def __enter__(self) -> "_Contents":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._storage is not None:
            self._storage.release()
            self._storage = None


def _read_container(path: Path, topics: tuple[str, ...] | None
                    ) -> tuple[StereoCalibration | StereoRig, CalibrationFacts] | None:
    """The calibration of a ROS bag or an ASL ``mav0`` folder, and its :class:`CalibrationFacts` (a
    bag's: :func:`_read_bag`; none of a ``mav0`` folder); None for any other path (a file of text)."""
    if is_bag(path):
        return _read_bag(path, topics)
    if path.is_dir() and (path / "cam0" / "sensor.yaml").is_file():
        return _read_asl(path), CalibrationFacts()
    return None


def _calibration(contents: _Contents, frames: str | Path | None) -> StereoCalibration | StereoRig:
    """The calibration or rig a file of text holds, in the format :class:`_Contents` found."""
    kind, text, p = contents.kind, contents.text, contents.path
    if kind in ("json", "yaml"):
        return _read_mapping(contents.mapping(), p)
    if kind == "opencv":
        return _read_opencv(contents.storage(), p)
    if kind == "middlebury":
        return _read_middlebury(text, p)
    if kind == "kitti_raw":
        return _read_kitti_raw(text, p, _kitti_raw_left(frames))
    pair = kitti_pair(frames)
    return _read_kitti_odometry(text, p, 0 if pair is None else pair)


def named_note(path: str | Path, note: str) -> str:
    """One of a calibration file's notes (:attr:`CalibrationFacts.notes`) as users read it, naming
    the file by ``path``: ``rig.yml holds the unrectified rig ...`` of ``holds the unrectified rig
    ...``."""
    return f"{path} {note}"


def _rig_notes(contents: _Contents) -> list[str]:
    """Warnings on how a calibration file read is interpreted where that may not be what it was saved
    for, without the file's name (:func:`named_note`); empty for any other file:

    * an OpenCV file that holds its rectification (``P1 P2`` or ``Q``) beside the unrectified rig
      (``K1 D1 K2 D2 R T``), as people save everything ``cv2.stereoCalibrate`` and
      ``cv2.stereoRectify`` return, or beside part of it (``R T``, ``R1 R2``, as OpenCV's stereo
      sample writes ``extrinsics.yml``): it is read as a rectified calibration, right only for
      frames already rectified; an OpenCV rig whose ``D1`` and ``D2`` hold four coefficients and
      that names no ``distortion_model``: read as pinhole ``k1 k2 p1 p2``, not as a fisheye's
      ``k1 k2 k3 k4`` (:func:`_opencv_notes`);
    * an OpenCV file that writes an integer with a leading zero (``image_width: 0300``): read as
      decimal (300), where OpenCV's FileStorage reads octal (192) (:func:`_leading_zero_note`);
    * a ROS camera_info YAML with lens distortion or a rectification rotation: read through its
      ``projection_matrix``, right only for rectified (``image_rect``) frames
      (:func:`_camera_info_notes`).
    """
    try:
        if contents.kind == "opencv":
            zeros = _leading_zero_note(contents.text)
            return [*([zeros] if zeros is not None else []), *_opencv_notes(contents.storage())]
        if contents.kind in ("json", "yaml"):
            data = contents.mapping()
            return _camera_info_notes(data) if isinstance(data, dict) else []
    except InputError:
        return []  # the reader of the calibration says what is wrong with it
    return []


#: what an OpenCV file's rectified calibration is read from, in the order :func:`_read_opencv` tries them
_RECTIFIED_ENTRIES = (("P1", "P2"), ("Q",))
#: the entries cv2.stereoRectify's rectification is saved with (OpenCV's stereo sample: extrinsics.yml)
_RECTIFICATION_ENTRIES = ("R", "T", "R1", "R2")


def _opencv_notes(storage: Any) -> list[str]:
    """How an open OpenCV file is read, where that may not be what it was saved for: the rectification
    (``P1 P2`` or ``Q``) beside the rig (``K1 D1 K2 D2 R T``) or beside part of it (``R T``, ``R1 R2``);
    a rig whose lenses may be fisheyes (:func:`_four_coefficient_notes`). Notes without the file's
    name (:func:`named_note`)."""
    names = set(storage.root().keys())
    read_as = next((" ".join(entries) for entries in _RECTIFIED_ENTRIES if set(entries) <= names), None)
    missing = _rig_missing(names)
    if read_as is None:
        return [] if missing else _four_coefficient_notes(storage)
    if not missing:
        return [f"holds the unrectified rig (K1 D1 K2 D2 R T) and its rectification ({read_as}): it is "
                "read as the rectification, right for frames already rectified; for raw frames remove P1, P2 and Q, "
                "and tcstereo run rectifies them with the rig"]
    beside = [name for name in _RECTIFICATION_ENTRIES if name in names]
    if not beside:
        return []
    return [f"holds {' '.join(beside)} beside {read_as}, as cv2.stereoRectify's output is saved (OpenCV's "
            f"stereo sample's extrinsics.yml), without the rig's {' '.join(missing)}: it is read as the "
            f"rectification ({read_as}), right only for frames already rectified; for raw frames give one file with "
            "the rig K1 D1 K2 D2 R T (the stereo sample's M1 D1 M2 D2 of intrinsics.yml and R T of extrinsics.yml, "
            "without R1 R2 P1 P2 Q), and tcstereo run rectifies them with it"]


def _four_coefficient_notes(storage: Any) -> list[str]:
    """A warning for an OpenCV rig whose ``D1`` and ``D2`` hold four coefficients each and that states
    no ``distortion_model``: read as the standard model's ``k1 k2 p1 p2``, which a fisheye's
    ``k1 k2 k3 k4`` cannot be told apart from. Without the file's name (:func:`named_note`)."""
    if not storage.getNode("distortion_model").isNone():
        return []
    sizes = []
    for key in ("D1", "D2"):
        entry = _rig_node(storage, key)
        mat = None if entry is None else _node_matrix(entry[1])
        sizes.append(None if mat is None else mat.size)
    if sizes != [4, 4]:
        return []
    return ["holds D1 and D2 of 4 coefficients and states no distortion_model: they are read as "
            "the standard (pinhole) model's k1 k2 p1 p2; if the lenses are fisheyes (cv2.fisheye's k1 k2 k3 k4), "
            "add distortion_model: fisheye to the file"]


def _camera_info_notes(data: dict) -> list[str]:
    """A warning for a ROS camera_info YAML of a camera whose raw images are distorted or rotated by
    the rectification (non-zero ``distortion_coefficients``, a ``rectification_matrix`` other than
    the identity): it is read through ``projection_matrix`` as the rectified calibration. Without
    the file's name (:func:`named_note`)."""
    if not _is_camera_info(data):
        return []
    found = []
    distortion = _block_numbers(data, "distortion_coefficients")
    if distortion is not None and any(distortion):
        found.append("non-zero distortion_coefficients")
    rotation = _block_numbers(data, "rectification_matrix")
    if rotation is not None and len(rotation) == 9 and not np.allclose(rotation, np.eye(3).ravel(), rtol=0, atol=1e-9):
        found.append("a rectification_matrix other than the identity")
    if not found:
        return []
    return [f"is a camera_info with {' and '.join(found)}: it is read through its projection_matrix as the "
            "rectification, right only for frames already rectified (image_rect topics); for raw frames "
            "(image_raw) give --calib the bag, whose camera_info topics beside the image topics give the rig, or "
            "the rig as an OpenCV file (K1 D1 K2 D2 R T) or a Kalibr camchain, and tcstereo run rectifies them"]


def _kitti_raw_left(frames: str | Path | None) -> int:
    """The left camera of the pair a KITTI raw ``calib_cam_to_cam.txt`` is read for: the pair whose
    folder holds ``frames`` (:func:`kitti_pair`), else the colour one (2)."""
    pair = kitti_pair(frames)
    return 2 if pair is None else pair


def _stated_size(contents: _Contents, frames: str | Path | None = None) -> tuple[int, int] | None:
    """``(H, W)`` of the frames a rectified calibration file read says it was made for, or None when
    it says nothing of it: Middlebury ``width=`` / ``height=``; KITTI raw ``S_rect_0N`` of the pair
    read (``S_rect_00`` for the grey pair of frames under ``image_00``, else ``S_rect_02``:
    :func:`kitti_pair` of ``frames``); the ``image_width`` / ``image_height`` of ROS camera_info and
    our own JSON / YAML files; of OpenCV files ``image_width`` / ``image_height`` or ``image_size`` /
    ``imageSize``, read as a rig's own size is (:func:`_opencv_image_size`). Unreadable entries read
    as None: the reader of the calibration itself reports what is wrong with the file (of an OpenCV
    file, :func:`read_calibration` refuses a malformed size)."""
    kind = contents.kind
    if kind == "opencv":
        try:
            size = _opencv_image_size(contents.storage(), contents.path)
        except InputError:
            return None  # the reader refuses it (:func:`_read_opencv`)
        return None if size is None else (size[1], size[0])
    values: list[Any] = []
    if kind == "middlebury":
        labels = _labelled_lines(contents.text)
        values = [labels.get("width", (0, ""))[1], labels.get("height", (0, ""))[1]]
    elif kind == "kitti_raw":
        values = _labelled_lines(contents.text).get(f"S_rect_0{_kitti_raw_left(frames)}", (0, ""))[1].split()
    elif kind in ("json", "yaml"):
        try:
            data = contents.mapping()
        except InputError:
            return None
        values = [data.get("image_width"), data.get("image_height")] if isinstance(data, dict) else []
    try:
        w, h = _size_from_numbers(contents.path, "the frame size", values)
    except InputError:
        return None  # unstated, or unreadable: these formats' readers do not read it
    return h, w


def _doffs(contents: _Contents) -> float:
    """The disparity offset a file read declares: a Middlebury ``calib.txt``'s ``doffs`` (the
    x-difference of the principal points, pixels: depth is ``fx * baseline / (d + doffs)``, which
    the caller applies); 0 for every other file, whose rectified views share their principal point
    (readers refuse those that do not).

    Raises:
        InputError: a Middlebury file's ``doffs`` is missing or malformed, naming the file and line.
    """
    if contents.kind != "middlebury":
        return 0.0
    return _middlebury_scalar(_labelled_lines(contents.text, contents.path), "doffs", contents.path)


def _facts(contents: _Contents, frames: str | Path | None = None) -> CalibrationFacts:
    """The :class:`CalibrationFacts` of a file read, for the KITTI pair of ``frames``."""
    return CalibrationFacts(_doffs(contents), _stated_size(contents, frames), tuple(_rig_notes(contents)))


def read_calibration_or_rig(
    path: str | Path, topics: tuple[str, ...] | None = None, frames: str | Path | None = None
) -> StereoCalibration | StereoRig:
    """Read a calibration file of any supported format (see the module docstring): the rectified
    pair's :class:`StereoCalibration`, or the unrectified :class:`StereoRig` of an OpenCV file.

    Args:
        path: the file (or ASL ``mav0`` folder, or ROS bag).
        topics: of a ROS bag, the image topics of the two views (default: its two image topics).
        frames: the left view's frames, whose KITTI folder picks the pair of a KITTI file
            (:func:`kitti_pair`).
    Raises:
        InputError: as :func:`read_calibration`, without the refusal of an unrectified rig.
    """
    p = Path(path)
    found = _read_container(p, topics)
    if found is not None:
        return found[0]
    with _Contents(p) as contents:
        return _calibration(contents, frames)


def read_calibration_file(
    path: str | Path, topics: tuple[str, ...] | None = None, frames: str | Path | None = None
) -> tuple[StereoCalibration | StereoRig, CalibrationFacts]:
    """:func:`read_calibration_or_rig` and the :class:`CalibrationFacts` of the file, which is read
    (opened and parsed) once for both. Of a bag, the frame size its rectified views' camera_info
    states (:func:`_read_bag`); an ASL folder states no facts.

    Raises:
        InputError: as :func:`read_calibration_or_rig`, and a Middlebury file whose ``doffs`` is
            missing or malformed (:func:`_doffs`).
    """
    p = Path(path)
    found = _read_container(p, topics)
    if found is not None:
        return found
    with _Contents(p) as contents:
        return _calibration(contents, frames), _facts(contents, frames)


def calibration_facts(path: str | Path, frames: str | Path | None = None) -> CalibrationFacts:
    """The :class:`CalibrationFacts` of a calibration file whose calibration the caller holds already,
    the file read once; none for a path that is not a file of text (a bag, whose facts
    :func:`read_calibration_file` gives with its calibration; a ``mav0`` folder). ``frames``: the
    left view's frames, whose KITTI folder picks the pair of a KITTI file (:func:`_stated_size`).

    Raises:
        InputError: as :func:`read_calibration_file` for the facts.
    """
    p = Path(path)
    if not p.is_file() or is_bag(p):
        return CalibrationFacts()
    with _Contents(p) as contents:
        return _facts(contents, frames)


def read_calibration(path: str | Path, frames: str | Path | None = None) -> StereoCalibration:
    """Read a calibration file of any supported format (see the module docstring).

    Args:
        path: calibration file.
        frames: the left view's frames, whose KITTI folder picks the pair of a KITTI file.
    Returns:
        :class:`StereoCalibration` of the rectified left camera, baseline in metres.
    Raises:
        InputError: missing/unreadable file, unknown layout, missing key or row,
            malformed number (the message names the file and line); an OpenCV file
            with the unrectified rig only (``tcstereo run`` rectifies with it), or with
            offset principal points; a ROS file of the left camera.
    """
    calib = read_calibration_or_rig(path, frames=frames)
    if isinstance(calib, StereoRig):
        raise InputError(
            f"{path}: an unrectified calibration (K1 D1 K2 D2 R T); tcstereo run rectifies the frames "
            "with it; here give the rectified calibration (P1 and P2; a rectified run records it in run.json, "
            "settings.calibration)"
        )
    return calib


def write_calibration_json(path: str | Path, calib: StereoCalibration) -> None:
    """Write ``{"fx", "fy", "cx", "cy", "baseline"}`` (baseline in metres) atomically."""
    data = {"fx": calib.fx, "fy": calib.fy, "cx": calib.cx, "cy": calib.cy, "baseline": calib.baseline_m}
    with atomic_write(path, "w") as f:
        json.dump({k: float(v) for k, v in data.items()}, f, indent=2)
        f.write("\n")
