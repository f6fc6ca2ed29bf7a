"""A grey frame beside a colour one is decided per pair, not from the first frame alone: every pair
of frames is matched alike (two colour or two grey frames), however the frames of each view are stored,
through :func:`~tcstereo_cli.io.frames.iter_pairs` (the Python API) as through ``tcstereo run``, with
one warning on the pairs the first frame used did not show."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from tcstereo_cli.io import frames as frames_module
from tcstereo_cli.io.frames import open_stereo
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.pipeline import RunConfig, run_sequence


def _luma(rgb: np.ndarray) -> np.ndarray:
    return np.repeat(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)[:, :, None], 3, axis=2)


def _grey(rgb: np.ndarray) -> bool:
    return bool((rgb[..., 0] == rgb[..., 1]).all() and (rgb[..., 1] == rgb[..., 2]).all())


def _store_grey(path: Path) -> None:
    """Rewrite the colour image ``path`` as a one-channel grey one."""
    assert cv2.imwrite(str(path), cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY))


def _copy(seq, root: Path, suffix: str = ".png") -> dict[str, Path]:
    """The sequence's two views copied to ``root/left`` and ``root/right`` (as ``suffix`` files)."""
    views = {}
    for view in ("left", "right"):
        views[view] = root / view
        views[view].mkdir(parents=True)
        for f in sorted(getattr(seq, view).glob("*.png")):
            assert cv2.imwrite(str(views[view] / (f.stem + suffix)), cv2.imread(str(f)))
    return views


def _pairs(left, right, mixed=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """The frames of both views as the README's Python API reads them (:func:`iter_pairs`)."""
    return [(a, b) for _, a, b in frames_module.iter_pairs(left, right, mixed=mixed)]


def _mixed_warnings(left, right) -> list[str]:
    """The warning on the mixed pairs, once every pair was read."""
    mixed = frames_module.MixedPairs(left, right)
    _pairs(left, right, mixed)
    return mixed.warnings()


def test_a_first_frame_stored_grey_does_not_leave_the_later_colour_pairs_mixed(stereo_sequence, tmp_path):
    """Left frame 0 grey, frames 1-3 colour, right colour: the right view was read as grey from frame 0,
    so frames 1-3 were colour-left against luma-right. Now both are read as grey, as the warning says."""
    views = _copy(stereo_sequence, tmp_path)
    _store_grey(views["left"] / "000000.png")
    left, right = open_stereo(views["left"], views["right"])
    assert any("both views are read as grey, the right one's luma" in w for w in right.warnings)
    mixed = frames_module.MixedPairs(left, right)
    pairs = _pairs(left, right, mixed)
    assert len(pairs) == 4 and all(_grey(a) and _grey(b) for a, b in pairs)
    colour = cv2.cvtColor(cv2.imread(str(views["left"] / "000002.png")), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(pairs[2][0], _luma(colour))  # the colour frame's own luma
    (said,) = mixed.warnings()
    assert said.startswith(f"3 pairs of frames of left {views['left']} and right {views['right']} mix a colour "
                           "frame with a grey one, which the first frame used does not show: the first is frame 1, "
                           f"{views['left'] / '000001.png'} (colour) beside {views['right'] / '000001.png'} "
                           "(read as grey); the left frame of each is read as its luma")
    _pairs(left, right, mixed)  # read again (a replay): each pair counted once
    assert mixed.warnings() == [said]


def test_one_frame_stored_grey_inside_a_colour_view_has_its_partner_read_as_luma(stereo_sequence, tmp_path):
    """Left frame 2 alone grey: no warning, and that pair was matched grey against colour. Now its right
    frame is read as its luma, the other pairs stay colour, and one warning names the frame."""
    views = _copy(stereo_sequence, tmp_path)
    _store_grey(views["left"] / "000002.png")
    left, right = open_stereo(views["left"], views["right"])
    assert left.warnings == right.warnings == []  # the first frame used is a colour pair
    pairs = _pairs(left, right)
    for k, (a, b) in enumerate(pairs):
        assert _grey(a) == _grey(b) == (k == 2), k
    stored = cv2.cvtColor(cv2.imread(str(views["right"] / "000002.png")), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(pairs[2][1], _luma(stored))
    assert _mixed_warnings(left, right) == [
        f"1 pair of frames of left {views['left']} and right {views['right']} mixes a colour frame with a grey one, "
        f"which the first frame used does not show: the first is frame 2, {views['right'] / '000002.png'} (colour) "
        f"beside {views['left'] / '000002.png'} (grey); the right frame of it is read as its luma in all three "
        "channels, as a grey frame matched against a colour one gives worse disparity"]


def test_a_run_matches_a_grey_frame_s_pair_as_two_grey_frames_and_says_so_once(stereo_sequence, tmp_path):
    """The run gives the mixed pair the disparity of the pair stored grey in both views, the others
    that of the colour pairs, and records the warning once in run.json."""
    seq = stereo_sequence
    mixed = _copy(seq, tmp_path / "mixed")
    both = _copy(seq, tmp_path / "both")
    _store_grey(mixed["left"] / "000001.png")
    _store_grey(mixed["right"] / "000003.png")
    for view in ("left", "right"):
        for name in ("000001.png", "000003.png"):
            _store_grey(both[view] / name)
    heard: list[str] = []
    runs = {}
    for name, views in (("mixed", mixed), ("both", both), ("colour", {"left": seq.left, "right": seq.right})):
        runs[name] = tmp_path / f"out_{name}"
        run_sequence(RunConfig(left=views["left"], right=views["right"], out_dir=runs[name], method="sgbm",
                               max_disp=16, video=True, formats=("npy",), calib=read_calibration(seq.calib)),
                     warn=heard.append if name == "mixed" else None)
    for i in range(seq.n_frames):
        like = runs["both"] if i in (1, 3) else runs["colour"]
        np.testing.assert_array_equal(np.load(runs["mixed"] / "disp" / f"{i:06d}.npy"),
                                      np.load(like / "disp" / f"{i:06d}.npy"))
    doc = json.loads((runs["mixed"] / "run.json").read_text())
    said = [w for w in doc["warnings"] if "grey" in w]
    assert said == [w for w in heard if "grey" in w] and len(said) == 1
    assert said[0].startswith(f"2 pairs of frames of left {mixed['left']} and right {mixed['right']} mix a colour "
                              "frame with a grey one, which the first frame used does not show: the first is frame 1, "
                              f"{mixed['right'] / '000001.png'} (colour) beside {mixed['left'] / '000001.png'} (grey); "
                              "the colour frame of each is read (the left one in 1, the right one in 1) as its luma")
    assert doc["per_frame"][1]["input"] == ["000001.png", "000001.png"]  # the files' own names


def test_a_colour_file_of_a_grey_scene_is_a_colour_frame(stereo_sequence, tmp_path):
    """A colour camera filming a grey scene stores three equal channels: it is a colour frame (what the
    file stores decides, as for the first frame used), and its partner is read as stored."""
    views = _copy(stereo_sequence, tmp_path)
    grey = cv2.imread(str(views["left"] / "000001.png"), cv2.IMREAD_GRAYSCALE)
    assert cv2.imwrite(str(views["left"] / "000001.png"), cv2.merge([grey, grey, grey]))
    left, right = open_stereo(views["left"], views["right"])
    pairs = _pairs(left, right)
    assert _grey(pairs[1][0]) and not _grey(pairs[1][1])
    assert _mixed_warnings(left, right) == []


@pytest.mark.parametrize("kind", ["tif", "jpg", "palette"])
def test_each_frame_of_a_pair_is_decoded_once(stereo_sequence, tmp_path, monkeypatch, kind):
    """Which frame of a pair is grey is read off the two frames as they are decoded, nothing more:
    in step, each file is decoded once, whatever its format (a palette PNG's header does not say how
    OpenCV decodes it)."""
    suffix = ".png" if kind == "palette" else f".{kind}"
    views = _copy(stereo_sequence, tmp_path, suffix)
    if kind == "palette":
        for f in [*views["left"].iterdir(), *views["right"].iterdir()]:
            Image.open(f).convert("P").save(f)
    _store_grey(views["left"] / f"000002{suffix}")
    decoded: list[str] = []
    real = frames_module._decode_image

    def counted(path, *args, **kwargs):
        decoded.append(f"{Path(path).parent.name}/{Path(path).name}")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(frames_module, "_decode_image", counted)
    left, right = open_stereo(views["left"], views["right"])
    decoded.clear()
    pairs = _pairs(left, right)
    assert _grey(pairs[2][0]) and _grey(pairs[2][1]) and not _grey(pairs[1][1])
    assert sorted(decoded) == sorted(f"{view}/{k:06d}{suffix}" for k in range(4) for view in ("left", "right"))


def test_a_grey_camera_throughout_keeps_its_one_warning(stereo_sequence, tmp_path):
    """One camera grey throughout: the warning on the first frame used alone, as before."""
    views = _copy(stereo_sequence, tmp_path)
    for f in views["left"].glob("*.png"):
        _store_grey(f)
    shutil.rmtree(views["right"])
    left, right = open_stereo(views["left"], stereo_sequence.right)
    assert all(_grey(a) and _grey(b) for a, b in _pairs(left, right))
    assert len(right.warnings) == 1 and _mixed_warnings(left, right) == []
