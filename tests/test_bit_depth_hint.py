"""``--bit-depth auto`` does not pick 14 bits (a dim 16-bit frame would pass for 14-bit data): when it
picks 16 for a frame whose samples all fit in 14, the run says so before it starts, naming the frame and
its largest sample, and suggests ``--bit-depth 14``; the depth auto picks stays 16."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.frames import SampleRange
from tcstereo_cli.pipeline import RunConfig, run_sequence, sample_warnings


def _sixteen_bit_views(seq, root: Path, factor: int) -> dict[str, Path]:
    """``{"left": root/left16, "right": root/right16}``: the sequence's frames x ``factor`` as 16-bit PNGs."""
    views = {}
    for view in ("left", "right"):
        views[view] = root / f"{view}16"
        views[view].mkdir()
        for f in sorted(getattr(seq, view).glob("*.png")):
            assert cv2.imwrite(str(views[view] / f.name), cv2.imread(str(f)).astype(np.uint16) * factor)
    return views


def _run(seq, views: dict[str, Path], out: Path, bit_depth: int | None = None) -> tuple[dict, list[str]]:
    heard: list[str] = []
    run_sequence(RunConfig(left=views["left"], right=views["right"], out_dir=out, calib=read_calibration(seq.calib),
                           method="sgbm", max_disp=16, video=False, formats=("npy",), bit_depth=bit_depth),
                 warn=heard.append)
    return json.loads((out / "run.json").read_text()), heard


def test_sixteen_bits_picked_for_a_frame_within_14_bits_suggest_bit_depth_14(stereo_sequence, tmp_path):
    """A 14-bit camera's frames (the 8-bit ones x 64, peak 16320): read as 16-bit, 4 times dark, and
    nothing said; now a warning before the first frame names the frame and its peak."""
    views = _sixteen_bit_views(stereo_sequence, tmp_path, 64)
    peak = max(int(cv2.imread(str(views[view] / "000000.png"), cv2.IMREAD_UNCHANGED).max()) for view in views)
    assert 4096 <= peak < 16384
    doc, heard = _run(stereo_sequence, views, tmp_path / "auto")
    assert doc["settings"]["inputs"]["bit_depth"] == 16  # auto's choice is unchanged
    hint = [w for w in heard if "--bit-depth 14" in w]
    assert hint == [w for w in doc["warnings"] if "--bit-depth 14" in w] and len(hint) == 1
    assert hint[0].startswith("the 16-bit frames' largest sample in ")
    assert "/000000.png, the frame that set their range, is " f"{peak}, which fits in 14 bits" in hint[0]
    assert "rerun with --bit-depth 14" in hint[0]
    assert heard[0] == doc["warnings"][0] == hint[0]  # said before the frames, with how they are read
    # asked for 16 bits: nothing to suggest; 14 bits read them as their camera stored them
    doc, heard = _run(stereo_sequence, views, tmp_path / "sixteen", bit_depth=16)
    assert not any("--bit-depth 14" in w for w in heard)
    doc, heard = _run(stereo_sequence, views, tmp_path / "fourteen", bit_depth=14)
    assert doc["settings"]["inputs"]["bit_depth"] == 14 and not any("--bit-depth 14" in w for w in heard)


def test_sixteen_bit_data_above_14_bits_or_a_smaller_depth_get_no_hint():
    """Samples beyond 14 bits are 16-bit data; a depth under 16 keeps its own warning."""
    assert sample_warnings(SampleRange(16, True, 16384, reference="l/000000.png")) == []
    assert sample_warnings(SampleRange(16, False, 9000, reference="l/000000.png")) == []
    (said,) = sample_warnings(SampleRange(16, True, 9000, reference="l/000000.png (frame 0)"))
    assert said == ("the 16-bit frames' largest sample in l/000000.png (frame 0), the frame that set their range, is "
                    "9000, which fits in 14 bits: taken as 16-bit data (65535 is white), they come out 4 times darker "
                    "than as 14-bit data; if the camera stores 14-bit samples, rerun with --bit-depth 14 "
                    "(--bit-depth auto picks 8, 10, 12 or 16 bits)")
    (twelve,) = sample_warnings(SampleRange(12, True, 4000, reference="l/000000.png"))
    assert "taken as 12-bit data" in twelve and "--bit-depth 14" not in twelve
