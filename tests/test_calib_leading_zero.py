"""io/calib.py: integers written with a leading zero in an OpenCV file (``image_width: 0300``), which
OpenCV's FileStorage reads as octal (192) and our own YAML reader, as YAML 1.2 does, as decimal (300).
They are read as decimal in OpenCV files too, with a warning naming the line."""

from __future__ import annotations

import pytest

from tcstereo_cli.calibration_fit import calibration_for_size
from tcstereo_cli.io.calib import (
    calibration_facts, named_note, read_calibration, read_calibration_file, read_calibration_or_rig,
)
from test_calib import _write

# a rectification for 300x200 frames, hand-written: fx 250, cx 149.5, cy 99.5, baseline 30 / 250 = 0.12 m;
# to OpenCV's parser 0300 is 192, 0200 128, 0250 168 and -030 -24
_YAML = """%YAML:1.0
---
calibration_time: "Mon Jan 05 09:03:00 2024"
image_width: 0300
image_height: 0200  # 0300 x 0200, as measured
camera: cam_0300
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 0250, 0., 0149.5, 0., 0., 0250, 099.5, 0.,
       0., 0., 1., 0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 0250, 0., 0149.5, -030, 0., 0250, 099.5, 0., 0., 0., 1., 0. ]
"""
_XML = """<?xml version="1.0"?>
<opencv_storage>
<!-- image_width 0300 -->
<image_width>0300</image_width>
<image_height>0200</image_height>
<camera>"cam 0300"</camera>
<P1 type_id="opencv-matrix"><rows>3</rows><cols>4</cols><dt>d</dt>
<data>0250 0. 0149.5 0. 0. 0250 099.5 0. 0. 0. 1. 0.</data></P1>
<P2 type_id="opencv-matrix"><rows>3</rows><cols>4</cols><dt>d</dt>
<data>0250 0. 0149.5 -030 0. 0250 099.5 0. 0. 0. 1. 0.</data></P2>
</opencv_storage>
"""
_NOTE = ("writes the integer 0300 with a leading zero (line {line}, and 6 others after it): it is read as decimal "
         "300, where OpenCV's FileStorage reads octal 192; write 300 for OpenCV to read the file as tcstereo does")


@pytest.mark.parametrize(("name", "text", "line"), [("rect.yml", _YAML, 4), ("rect.xml", _XML, 4)], ids=["yaml", "xml"])
def test_an_opencv_file_s_leading_zero_integers_are_read_as_decimal(tmp_path, name, text, line):
    """Before, ``image_width: 0300`` / ``image_height: 0200`` were read as OpenCV reads them, octal
    192x128, and the calibration, for 300x200 frames, was scaled by 300 / 192 to them (as were the
    matrices' integers: fx 0250 read as 168). Strings (quoted, ``cam_0300``) and comments are left
    alone: the note counts the 7 integers that are numbers (0300 0200 and 0250 0250 0250 0250 -030)."""
    path = _write(tmp_path, name, text)
    assert calibration_facts(path).image_size == (200, 300)
    calib, facts = read_calibration_file(path)
    assert facts.image_size == (200, 300)
    assert (calib.fx, calib.fy, calib.cx, calib.cy) == (250.0, 250.0, 149.5, 99.5)
    assert calib.baseline_m == pytest.approx(0.12, rel=1e-12)
    assert read_calibration(path) == calib
    note = f"{path} {_NOTE.format(line=line)}"
    assert [named_note(path, n) for n in calibration_facts(path).notes] == [note]
    assert calibration_for_size(calib, str(path), (200, 300), facts) == (calib, [note])  # not scaled


def test_a_leading_zero_integer_opencv_cannot_read_is_read_as_decimal(tmp_path):
    """``08`` is no octal number: OpenCV's parser refused the whole file ("Incorrect indentation");
    ``07`` is 7 either way, and not warned about."""
    path = _write(tmp_path, "rect.yml", _YAML.replace("0300", "0308").replace("0200", "07"))
    assert calibration_facts(path).image_size == (7, 308)
    assert read_calibration_or_rig(path).fx == 250.0
    notes = [named_note(path, n) for n in calibration_facts(path).notes]
    assert notes[0] == (f"{path} writes the integer 0308 with a leading zero (line 4, and 5 others after it): it is "
                        "read as decimal 308, where OpenCV's FileStorage takes it for octal and cannot read it; write "
                        "308 for OpenCV to read the file as tcstereo does")
    # a file without such integers has no note
    plain = _write(tmp_path, "plain.yml", _YAML.replace("0300", "300").replace("0200", "200").replace("0250", "250")
                   .replace("-030", "-30"))
    assert calibration_facts(plain).notes == ()
    assert read_calibration(plain) == read_calibration(path)
