"""The look-ahead for the samples' depth stays within the run's frames: a 16-bit stream whose first
frame fits in 8 bits read up to 60 more frames per view at every open, past ``--end`` too (80 frames
of 1280x960: 0.4 s to open before the look-ahead, 12-15 s after, also for a run of 3 frames)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tcstereo_cli.io import frames
from tcstereo_cli.io.frames import open_stereo


def _views(tmp_path: Path, peaks: list[int]) -> tuple[Path, Path]:
    """Two folders of 16-bit 16x32 grey PNGs, frame ``k`` a ramp up to ``peaks[k]``."""
    folders = tmp_path / "left", tmp_path / "right"
    for folder in folders:
        folder.mkdir()
        for k, peak in enumerate(peaks):
            img = np.broadcast_to(np.linspace(0, peak, 32).round().astype(np.uint16), (16, 32))
            assert cv2.imwrite(str(folder / f"{k:06d}.png"), img)
    return folders


def test_the_depth_look_ahead_reads_no_frame_at_or_after_end(tmp_path, monkeypatch):
    left, right = _views(tmp_path, [70, 80, 90, 4000, 4000, 4000])
    assert open_stereo(left, right)[0].samples.bits == 12  # the scene shows at frame 3
    read: list[Path] = []
    decode = frames._decode_image
    monkeypatch.setattr(frames, "_decode_image", lambda path, *a, **k: read.append(Path(path)) or decode(path, *a, **k))
    views = open_stereo(left, right, end=3)
    assert views[0].samples.bits == 8  # frames 0-2, all the run processes, fit in 8 bits
    assert sorted({p.name for p in read}) == ["000000.png", "000001.png", "000002.png"]
