"""io/calib.py: files of public datasets that are not a stereo calibration (EuRoC's per-camera
sensor.yaml, Sintel's binary .cam) and other binary files are refused saying what they are."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.calib import read_calibration, read_calibration_or_rig

SENSOR_YAML = """%YAML:1.0
---
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)
T_BS:
  cols: 4
  rows: 4
  data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375]
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def test_one_camera_s_euroc_sensor_yaml_names_the_mav0_folder(tmp_path: Path) -> None:
    mav0 = tmp_path / "MH_01_easy" / "mav0"
    for cam, x in (("cam0", "0"), ("cam1", "0.11")):  # cam1 11 cm to the right of cam0
        (mav0 / cam).mkdir(parents=True)
        (mav0 / cam / "sensor.yaml").write_text(SENSOR_YAML.replace("1, 0, 0, 0, 0, 1", f"1, 0, 0, {x}, 0, 1", 1))
    sensor = mav0 / "cam0" / "sensor.yaml"
    message = (f"{sensor}: one camera's EuRoC / ASL sensor.yaml; the stereo rig is read from the mav0 folder that "
               f"holds cam0/ and cam1/: pass --calib {mav0}")
    for read in (read_calibration_or_rig, read_calibration):
        with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
            read(sensor)
    read_calibration_or_rig(mav0)  # the folder it names is read
    lone = tmp_path / "sensor.yaml"
    lone.write_text(SENSOR_YAML)
    with pytest.raises(InputError, match=r"pass --calib MAV0 \(the folder of cam0/sensor\.yaml and cam1/sensor\.yaml\)$"):
        read_calibration_or_rig(lone)


def test_a_sintel_cam_file_is_named_with_the_flags_its_intrinsics_give(tmp_path: Path) -> None:
    K = np.array([[1120.0, 0, 511.5], [0, 1120.0, 217.5], [0, 0, 1]])
    E = np.hstack([np.eye(3), [[0.5], [0.0], [-1.25]]])
    cam = tmp_path / "frame_0001.cam"
    cam.write_bytes(np.float32(202021.25).tobytes() + K.astype("<f8").tobytes() + E.astype("<f8").tobytes())
    message = (f"{cam}: a Sintel .cam file (binary: one camera's intrinsic 3x3 and extrinsic 3x4 matrices), which holds "
               "no stereo baseline; give its intrinsics as --fx 1120 --fy 1120 --cx 511.5 --cy 217.5 and the rig's "
               "--baseline in metres")
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        read_calibration_or_rig(cam)


def test_another_binary_file_lists_the_formats_read(tmp_path: Path) -> None:
    blob = tmp_path / "calib.bin"
    blob.write_bytes(b"\x00\xff\xfe binary")
    with pytest.raises(InputError, match=r"calib\.bin: calibration file is not text \(invalid start byte\); the "
                                         r"formats read are JSON/YAML \{fx, fy, cx, cy, baseline\}, KITTI calib\.txt "
                                         r"or calib_cam_to_cam\.txt, Middlebury calib\.txt, OpenCV YAML/XML, a ROS "
                                         r"camera_info YAML, a Kalibr camchain, an ASL / EuRoC mav0 folder or a ROS "
                                         r"bag$"):
        read_calibration(blob)
