"""io/frames.py: a dataset's folder given as LEFT alone says which two of its folders (or files)
are the views; a KITTI raw camera folder says its images are in data/."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import IMAGE_SUFFIXES, open_frames, open_stereo


def _images(folder: Path, names: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        assert cv2.imwrite(str(folder / name), np.zeros((8, 12, 3), dtype=np.uint8))


def _refused(left: Path, hint: str) -> None:
    message = f"{left}: no RIGHT view given; the folder holds the two views: pass {hint}"
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        open_stereo(left)


def test_kitti_folders_given_as_left_name_the_pairs_to_pass(tmp_path: Path) -> None:
    seq = tmp_path / "sequences" / "00"
    for cam in ("image_0", "image_1", "image_2", "image_3"):
        _images(seq / cam, ["000000.png", "000001.png"])
    _refused(seq, f"{seq}/image_2 {seq}/image_3 as LEFT RIGHT (colour), or {seq}/image_0 {seq}/image_1 (grey)")
    training = tmp_path / "kitti15" / "training"
    for cam in ("image_2", "image_3"):
        _images(training / cam, ["000000_10.png", "000000_11.png"])
    (training / "disp_occ_0").mkdir()
    _refused(training, f"{training}/image_2 {training}/image_3 as LEFT RIGHT (colour)")
    sync = tmp_path / "2011_09_26_drive_0001_sync"
    for cam in ("image_00", "image_01", "image_02", "image_03"):
        _images(sync / cam / "data", ["0000000000.png"])
        (sync / cam / "timestamps.txt").write_text("2011-09-26 13:02:25.000000000\n")
    _refused(sync, f"{sync}/image_02/data {sync}/image_03/data as LEFT RIGHT (colour), "
                   f"or {sync}/image_00/data {sync}/image_01/data (grey)")


def test_tartanair_middlebury_and_our_folders_given_as_left_name_the_views(tmp_path: Path) -> None:
    traj = tmp_path / "P000"
    _images(traj / "image_left", ["000000_left.png"])
    _images(traj / "image_right", ["000000_right.png"])
    (traj / "pose_left.txt").write_text("0 0 0 0 0 0 1\n")
    _refused(traj, f"{traj}/image_left {traj}/image_right as LEFT RIGHT")
    scene = tmp_path / "Adirondack-perfect"
    _images(scene, ["im0.png", "im1.png", "im1E.png"])
    _refused(scene, f"{scene}/im0.png {scene}/im1.png as LEFT RIGHT")
    ours = tmp_path / "synth"
    for view in ("left", "right"):
        _images(ours / view, ["000000.png"])
    _refused(ours, f"{ours}/left {ours}/right as LEFT RIGHT")
    # a folder of frames holding both views: the layout option, as before
    plain = tmp_path / "plain"
    _images(plain, ["0.png"])
    with pytest.raises(InputError, match=r"plain: no RIGHT view given \(or pass --stereo-layout sbs / tb for frames "
                                         r"holding both views\)$"):
        open_stereo(plain)


def test_a_camera_folder_with_its_images_in_data_says_so(tmp_path: Path) -> None:
    cam = tmp_path / "image_02"
    _images(cam / "data", ["0000000000.png", "0000000001.png"])
    (cam / "timestamps.txt").write_text("t\n")
    message = (f"{cam}: folder contains no images ({' '.join(IMAGE_SUFFIXES)}); its data/ subfolder holds 2 images: "
               f"pass {cam}/data")
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        open_frames(cam)
    assert len(open_frames(cam / "data")) == 2
