"""``tcstereo export-video`` of a folder whose frames are not all there: numbers skipped (0, 1, 3),
and entries named as a frame's file that are no files (a broken link, a FIFO, a folder), which
were passed over without a word."""

from __future__ import annotations

import os

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.io.disparity import write_disparity
from tcstereo_cli.io.video import probe_video


def _export(*args):
    return CliRunner().invoke(cli, ["export-video", *map(str, args)])


def _maps(folder, frames):
    """32x48 disparity maps of ``frames`` (frame k holds k + 10 px) in ``folder``."""
    for k in frames:
        write_disparity(folder / f"{k:06d}", np.full((32, 48), k + 10.0, np.float32), ["npy"])
    return folder


def test_a_gap_in_the_frame_numbers_is_named(tmp_path):
    """Frames 0, 1, 3: the video jumped from frame 1 to frame 3 without a word."""
    disp = _maps(tmp_path / "disp", (0, 1, 3))
    out = tmp_path / "v.mp4"
    result = _export(disp, "-o", out, "-q")
    assert result.exit_code == 0, result.output
    assert (f"warning: {disp}: no disparity file numbered 2 between frames 0 and 3: the video jumps over that frame"
            in result.output)
    assert "3 frames, range" in result.output and probe_video(out).n_frames == 3
    wide = _maps(tmp_path / "wide", (0, 1, 4, 6))
    result = _export(wide, "-o", tmp_path / "w.mp4", "-q")
    assert (f"warning: {wide}: no disparity file numbered 2, 3, 5 between frames 0 and 6: the video jumps over those "
            "frames") in result.output
    # every second frame (a --stride 2 run's maps, copied out) is no gap
    strided = _maps(tmp_path / "strided", (0, 2, 4))
    result = _export(strided, "-o", tmp_path / "s.mp4", "-q")
    assert result.exit_code == 0 and "warning" not in result.output, result.output


@pytest.mark.parametrize("kind", ["link", "fifo", "folder"])
def test_a_frame_entry_that_is_no_file_is_refused_naming_it(tmp_path, kind):
    if kind == "fifo" and not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    disp = _maps(tmp_path / "disp", (0, 1, 3))
    entry = disp / "000002.npy"
    what = {"link": f"a broken symbolic link (to {tmp_path / 'gone.npy'})", "fifo": "a FIFO", "folder": "a folder"}[kind]
    if kind == "link":
        entry.symlink_to(tmp_path / "gone.npy")
    elif kind == "fifo":
        os.mkfifo(entry)
    else:
        entry.mkdir()
    out = tmp_path / "v.mp4"
    result = _export(disp, "-o", out, "-q")
    assert result.exit_code == 1 and not out.exists()
    assert result.output == (f"Error: {disp}: 1 entry named as a frame's file is not a file: 000002.npy ({what}); put "
                             "the frame's file in its place, or remove it\n")
    # in the ground truth alike: its error panel would have been left blank
    gt = _maps(tmp_path / "gt", (0, 1))
    (gt / "000002.npy").symlink_to(tmp_path / "gone.npy")
    result = _export(_maps(tmp_path / "full", (0, 1, 2)), "--gt", gt, "-o", out, "-q")
    assert result.exit_code == 1 and not out.exists()
    assert result.output.startswith(f"Error: {gt}: 1 entry named as a frame's file is not a file: 000002.npy (a broken "
                                    "symbolic link (to ")
