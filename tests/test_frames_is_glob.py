"""io/frames.py: :func:`is_glob`, the one test of whether an input is written as a glob pattern, as
open_frames and open_stereo read one."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import is_glob, open_frames, open_stereo


@pytest.mark.parametrize(("text", "glob"), [
    ("left/*.png", True), ("frame_??.png", True), ("img[0-9].png", True), (Path("left") / "*.jpg", True),
    ("left/000001.png", False), (Path("left"), False), ("", False),
])
def test_is_glob_tells_a_pattern_by_its_wildcards(text: str | Path, glob: bool) -> None:
    assert is_glob(text) is glob


def test_a_glob_is_expanded_and_a_missing_plain_path_is_named(tmp_path: Path) -> None:
    import cv2

    folder = tmp_path / "left"
    folder.mkdir()
    for i in range(2):
        cv2.imwrite(str(folder / f"{i:06d}.png"), np.full((4, 6, 3), 10 * i, np.uint8))
    assert len(open_frames(str(folder / "*.png"))) == 2
    with pytest.raises(InputError, match=r"the pattern matches no image files"):
        open_frames(str(folder / "*.jpg"))
    missing = tmp_path / "nothing"
    with pytest.raises(InputError, match=rf"^{re.escape(str(missing))}: no such file or folder$"):
        open_stereo(missing, None)
    with pytest.raises(InputError, match=r"no RIGHT view given"):  # a pattern, not a missing path
        open_stereo(str(tmp_path / "none" / "*.png"), None)
