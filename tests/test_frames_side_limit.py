"""The side limit of the image files read, and ``--scale``.

Images were read up to ``IMAGE_SIDE_PX`` (8192) px a side whatever the run did with them, so a
10000 px wide frame was refused though ``--scale 0.8`` brings it to the 8000 px the methods take.
The limit is now on what is processed: a reader told the scale (``open_stereo(..., scale=)``,
``open_frames(..., scale=)``) reads up to the side that scale brings within 8192 px, and never
decodes more than ``DECODE_SIDE_PX`` a side (a small file can hold a huge image), each refused from
the file's header before anything is decoded.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import DECODE_SIDE_PX, IMAGE_SIDE_PX, open_frames, open_stereo, read_side_px
from tcstereo_cli.resize import FRAME_SIDE_PX, scaled_size


def _views(tmp_path: Path, width: int, height: int = 16, n: int = 2) -> tuple[Path, Path]:
    """Two folders of ``n`` grey ``width`` x ``height`` PNGs (a ramp, so that a frame is not blank)."""
    img = np.broadcast_to((np.arange(width) % 256).astype(np.uint8), (height, width))
    folders = tmp_path / "left", tmp_path / "right"
    for folder in folders:
        folder.mkdir()
        for k in range(n):
            assert cv2.imwrite(str(folder / f"{k:06d}.png"), img)
    return folders


def test_the_side_read_is_the_one_the_scale_brings_within_the_frames_limit():
    assert IMAGE_SIDE_PX == FRAME_SIDE_PX[1] and DECODE_SIDE_PX == 2 * IMAGE_SIDE_PX
    assert [read_side_px(s) for s in (4.0, 1.0, 0.8, 0.75, 0.5, 0.1)] == [8192, 8192, 10240, 10923, 16384, 16384]
    for scale in (0.99, 0.8, 0.75, 2 / 3, 0.6, 0.51):
        side = read_side_px(scale)  # the largest side that, as the run rounds it, fits
        assert max(scaled_size((side, side), scale)) <= IMAGE_SIDE_PX < max(scaled_size((side + 1, side + 1), scale))
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="read_side_px: scale must be a positive number"):
            read_side_px(bad)


def test_a_frame_over_8192_px_is_read_at_a_scale_that_brings_it_within(tmp_path):
    """10000 x 16 frames: refused as before without a scale (the message is unchanged), read at
    --scale 0.8 (8000 px processed), refused at 0.9 (9000 px) naming the side read at it."""
    left, right = _views(tmp_path, 10000)
    frame0 = left / "000000.png"
    unchanged = f"{frame0}: image is 10000x16 (frame 0); images are read up to 8192 px a side"
    with pytest.raises(InputError, match=f"^{re.escape(unchanged)}$"):
        open_stereo(left, right)
    views = open_stereo(left, right, scale=0.8)
    assert [v.size for v in views] == [(16, 10000), (16, 10000)]
    frames = [frame for _, frame in views[0].iter_frames()]
    assert len(frames) == 2 and frames[1].shape == (16, 10000, 3) and int(frames[1][0, 300, 0]) == 300 % 256
    assert open_frames(left, scale=0.8).size == (16, 10000)
    with pytest.raises(InputError, match=f"^{re.escape(str(frame0))}: image is 10000x16 \\(frame 0\\); images are read "
                                         r"up to 9102 px a side at this --scale, which brings them to 8192$"):
        open_stereo(left, right, scale=0.9)


def test_no_scale_decodes_an_image_over_the_decode_limit(tmp_path, monkeypatch):
    """16385 px: refused at any scale, from its header (nothing is decoded), naming the decode limit."""
    left, right = _views(tmp_path, DECODE_SIDE_PX + 1, height=2, n=1)
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("cv2.imdecode was reached"))
    for scale in (0.5, 0.1):
        with pytest.raises(InputError, match=f"^{re.escape(str(left / '000000.png'))}: image is 16385x2 \\(frame 0\\); "
                                             r"images are decoded up to 16384 px a side, whatever --scale$"):
            open_stereo(left, right, scale=scale)


def test_run_and_export_video_read_frames_over_8192_px_that_scale_brings_within(tmp_path):
    """``tcstereo run --scale 0.5`` of 10000 x 64 frames ran into the reader's 8192 px limit
    before the scale was applied; so did ``export-video`` of that run, which re-reads its left view."""
    rng = np.random.default_rng(0)
    img = (rng.random((64, 10000)) * 255).astype(np.uint8)
    for folder, view in (("left", img), ("right", np.roll(img, -4, axis=1))):
        (tmp_path / folder).mkdir()
        for k in range(2):
            assert cv2.imwrite(str(tmp_path / folder / f"{k:06d}.png"), view)
    out = tmp_path / "out"
    run = CliRunner().invoke(cli, ["run", str(tmp_path / "left"), str(tmp_path / "right"), "--method", "sgbm",
                                   "--scale", "0.5", "--no-video", "--format", "npy", "-o", str(out)])
    assert run.exit_code == 0, run.output
    assert np.load(out / "disp" / "000001.npy").shape == (32, 5000)
    video = tmp_path / "v.mp4"
    export = CliRunner().invoke(cli, ["export-video", str(out), "--layout", "side", "-o", str(video)])
    assert export.exit_code == 0, export.output
    assert video.stat().st_size > 0
