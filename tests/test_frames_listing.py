"""Listing a frame folder: one ``os.scandir`` and numbered names put in order without natsort
(``frames._folder_files``, ``frames._numbered_order``), against the per-file listing and natsort's
order they replace, which took about 20 s for two folders of 100,000 frames."""

from __future__ import annotations

import os
import random
from pathlib import Path

import cv2
import natsort
import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io import frames
from tcstereo_cli.io.frames import open_frames


def _natsorted(paths: list[Path]) -> list[Path]:
    return natsort.natsorted(paths, key=str, alg=natsort.ns.PATH)


@pytest.mark.parametrize("pattern", ["{:06d}.png", "{}.png", "frame_{}.jpg", "left{:04d}.png", "img-{}.tif"])
def test_numbered_names_are_put_in_natsorts_order(pattern):
    rng = random.Random(3)
    numbers = rng.sample(range(100_000), 500) + [0, 9, 10, 99, 100]
    paths = [Path("seq/left") / pattern.format(n) for n in numbers]
    rng.shuffle(paths)
    assert frames._numbered_order([p.name for p in paths]) is not None  # the fast path is the one tested
    assert frames._natural(paths) == _natsorted(paths)


@pytest.mark.parametrize("names", [
    ["a2.png", "b1.png"],  # two prefixes
    ["1.png", "2.jpg"],  # two suffixes
    ["1.5.png", "1.25.png"],  # times, not numbers
    ["cam1_2.png", "cam1_10.png", "cam2_1.png"],  # two numbers
    ["x.png", "10.png", "9.png"],  # one without a number
])
def test_other_names_keep_natsorts_order(names):
    paths = [Path("f") / n for n in names]
    assert frames._numbered_order(names) is None
    assert frames._natural(paths) == _natsorted(paths)


def test_files_of_two_folders_keep_natsorts_order():
    paths = [Path("b/2.png"), Path("a/10.png"), Path("a/9.png")]
    assert frames._natural(paths) == _natsorted(paths) == [Path("a/9.png"), Path("a/10.png"), Path("b/2.png")]


def test_a_folders_listing_equals_the_per_file_one(tmp_path):
    ok, png = cv2.imencode(".png", np.zeros((4, 6, 3), np.uint8))
    for n in (0, 1, 2, 10, 11):
        (tmp_path / f"{n:03d}.png").write_bytes(png.tobytes())
    (tmp_path / "real.png").write_bytes(png.tobytes())
    (tmp_path / "012.png").symlink_to(tmp_path / "real.png")  # a link to a file is a frame
    (tmp_path / ".hidden.png").write_bytes(png.tobytes())  # hidden: neither
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / ".DS_Store").write_text("x")
    (tmp_path / "folder.png").mkdir()  # a folder named like an image: neither
    (tmp_path / "README").write_text("x")
    children = list(tmp_path.iterdir())
    images, others = frames._folder_files(tmp_path)
    assert images == frames._image_files(children)
    assert others == frames._not_images(children) == [tmp_path / "README", tmp_path / "notes.txt"]
    assert [p.name for p in images] == ["000.png", "001.png", "002.png", "010.png", "011.png", "012.png",
                                        "real.png"]
    assert [open_frames(tmp_path).name(i) for i in range(7)] == [p.name for p in images]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_among_the_frames_is_refused_by_name(tmp_path):
    ok, png = cv2.imencode(".png", np.zeros((4, 6, 3), np.uint8))
    (tmp_path / "000000.png").write_bytes(png.tobytes())
    os.mkfifo(tmp_path / "000001.png")
    with pytest.raises(InputError) as err:
        open_frames(tmp_path)
    assert str(err.value) == f"{tmp_path / '000001.png'}: is a FIFO, not an image file"


def test_a_looping_link_among_the_frames_is_refused_by_name(tmp_path):
    """``os.scandir``'s entry raises for a looping link where a look-up by name says what it is."""
    ok, png = cv2.imencode(".png", np.zeros((4, 6, 3), np.uint8))
    (tmp_path / "000000.png").write_bytes(png.tobytes())
    (tmp_path / "000001.png").symlink_to("000001.png")
    with pytest.raises(InputError) as err:
        open_frames(tmp_path)
    assert str(err.value) == f"{tmp_path / '000001.png'}: is a looping symbolic link (to 000001.png), not an image file"


def test_one_frame_twice_reads_times_one_name_at_a_time():
    """``_is_time`` is what ``timestamps_from_names`` says of one name."""
    for stem in ("1305031102.175304", "1403636579763555584", "000012", "12", "99999999", "100000000", "1.5",
                 "nan", "inf.", "1e9", "a.b", "²", "1.5e400", "frame_3"):
        assert frames._is_time(stem) == (frames.timestamps_from_names([Path(stem + ".png")]) is not None), stem
