"""Pose and calibration files: numbers are decimal ASCII. Python's float() read ``1_0`` as 10 and
the Arabic-Indic digit ``١`` as 1, so such a pose file ran with those values, exit 0."""

from __future__ import annotations

import re

import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.io.text_number import text_number


@pytest.mark.parametrize("token, value", [("1", 1.0), ("-2.5", -2.5), ("+.5", 0.5), ("3.", 3.0), ("7.215377e+02", 721.5377),
                                          ("1E-3", 1e-3), ("-0", -0.0)])
def test_decimal_numbers_are_read(token, value):
    assert text_number(token) == value


@pytest.mark.parametrize("token", ["1_0", "\u0661", "0x10", " 1", "1 ", "1e", "e3", "--1", "1,5", "\uff11", ""])
def test_other_spellings_are_refused(token):
    with pytest.raises(ValueError, match="not a decimal number"):
        text_number(token)


def test_nan_and_inf_reach_the_callers_own_message(tmp_path):
    assert text_number("nan") != text_number("nan") and text_number("-Inf") == float("-inf")
    poses = tmp_path / "p.txt"
    poses.write_text("0 0 0 0 0 0 0 1\n0.1 nan 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=re.escape(f"{poses} line 2: pose contains NaN or infinite values")):
        read_poses(poses)


@pytest.mark.parametrize("token", ["1_0", "\u0661"])
def test_a_pose_file_with_a_number_only_python_reads_is_refused(tmp_path, token):
    poses = tmp_path / "p.txt"
    poses.write_text(f"0 0 0 0 0 0 0 1\n0.1 {token} 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=f"^{re.escape(f'{poses} line 2: malformed number {token!r}')}$"):
        read_poses(poses)


def test_a_kitti_calibration_with_a_number_only_python_reads_is_refused(tmp_path):
    calib = tmp_path / "calib.txt"
    calib.write_text("P0: 7.2e+02 0 6.0e+02 0 0 7.2e+02 1.7e+02 0 0 0 1 0\n"
                     "P1: 7.2e+02 0 6.0e+02 -3.8e+02 0 7.2e+02 1.7e+02 0 0 0 1_0 0\n")
    with pytest.raises(InputError, match=re.escape("malformed number '1_0'")):
        read_calibration(calib)
