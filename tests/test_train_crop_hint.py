"""The hint of a source of stored frames too small for ``--crop`` names a crop that ``--crop`` takes.

It named the multiples of 32 within the frames, whatever the network: frames of 40x60 (HxW)
were told "the largest --crop that fits is 32x32", which ``--crop 32x32`` of ``fast`` then
refused (1x1 at its coarsest instance-normalised level). It looked at one sequence only: a
folder of 40x100 and 100x40 sequences was told 32x96, which the other refused. Sizes are
height x width there, as ``--crop`` takes them (``tcstereo synth --size`` is width x height),
so every crop a message prints says so.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.model.registry import PRESETS
from tcstereo_cli.train.data import build_sources, check_crop_fits, parse_data_spec
from tcstereo_cli.train.loop import TrainConfig, _check_resume, coarsest_norm_factor

FAST = coarsest_norm_factor(PRESETS["fast"].config)  # 32
FAST_TOO_SMALL = ("leaves 1x1 at the coarsest level of the fast network (1/32 of it), too small for its instance "
                  "norm; the smallest that work are 32x64 and 64x32")


def _sequence(d: Path, h: int, w: int, n: int = 2) -> Path:
    """A sequence in our layout of ``n`` frames of ``h`` x ``w`` (height x width)."""
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.io.calib import write_calibration_json
    from tcstereo_cli.io.poses import Trajectory, write_tum

    for view in ("left", "right", "disp"):
        (d / view).mkdir(parents=True)
    img = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    for i in range(n):
        for view in ("left", "right"):
            cv2.imwrite(str(d / view / f"{i:06d}.png"), img)
        np.save(d / "disp" / f"{i:06d}.npy", np.full((h, w), 3.0, dtype=np.float32))
    write_calibration_json(d / "calib.json", StereoCalibration(40.0, 40.0, w / 2, h / 2, 0.1))
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, 2, 3] = np.arange(n) * 0.1
    write_tum(d / "poses_tum.txt", Trajectory(T))
    return d


def _message(size: tuple[int, int], preset: str) -> str:
    factor = coarsest_norm_factor(PRESETS[preset].config)
    with pytest.raises(InputError) as caught:
        check_crop_fits("x", size, (256, 320), norm_factor=factor, network=preset)
    return str(caught.value)


@functools.cache
def _accepted(preset: str, crop: tuple[int, int]) -> bool:
    try:
        TrainConfig(preset=preset, crop=crop)
    except ValueError:
        return False
    return True


def test_frames_that_hold_only_a_crop_the_network_refuses_are_told_no_crop_fits() -> None:
    assert _message((40, 60), "fast") == (
        f"x: frames of 40x60 (HxW) are smaller than --crop 256x320 (HxW); no --crop fits them: the largest within "
        f"them, 32x32 (HxW), {FAST_TOO_SMALL}")
    assert not _accepted("fast", (32, 32))
    # official's coarsest level is 1/16: 32x32 leaves 2x2, so it is the hint, and --crop takes it
    assert _message((40, 60), "official").endswith("; the largest --crop that fits them is 32x32 (HxW)")
    assert _accepted("official", (32, 32))
    # one axis under 32: no multiple of 32 fits, whatever the network
    assert _message((20, 40), "official") == ("x: frames of 20x40 (HxW) are smaller than --crop 256x320 (HxW); "
                                              "no --crop fits them: --crop takes multiples of 32")


def test_every_crop_the_hint_names_is_taken_by_every_preset_and_is_the_largest() -> None:
    sides = [20, 31, 32, 40, 63, 64, 65, 96, 100, 127]
    for preset in PRESETS:
        for h in sides:
            for w in sides:
                msg = _message((h, w), preset)
                fits = [(a, b) for a in range(32, h + 1, 32) for b in range(32, w + 1, 32) if _accepted(preset, (a, b))]
                named = re.search(r"the largest --crop that fits them is (\d+)x(\d+) \(HxW\)$", msg)
                if not fits:
                    assert named is None and "no --crop fits them: " in msg, (preset, h, w, msg)
                    continue
                assert named is not None, (preset, h, w, msg)
                hint = (int(named[1]), int(named[2]))
                assert hint in fits and all(a <= hint[0] and b <= hint[1] for a, b in fits), (preset, h, w, hint)


def test_the_hint_fits_every_sequence_and_every_source(tmp_path: Path) -> None:
    """A folder of a 40x100 and a 100x40 sequence was told 32x96 (fits the first only)."""
    _sequence(tmp_path / "seqs" / "a", 40, 100)
    _sequence(tmp_path / "seqs" / "b", 100, 40)
    a = tmp_path / "seqs" / "a"
    with pytest.raises(InputError) as caught:
        build_sources(parse_data_spec(str(tmp_path / "seqs")), 2, (128, 128), norm_factor=16, network="official")
    assert str(caught.value) == (
        f"{a}: frames of 40x100 (HxW) are smaller than --crop 128x128 (HxW); the largest --crop that fits all the "
        "stored frames (the lowest are 40 high, the narrowest 40 wide) is 32x32 (HxW)")
    with pytest.raises(InputError) as caught:
        build_sources(parse_data_spec(str(tmp_path / "seqs")), 2, (128, 128), norm_factor=FAST, network="fast")
    assert str(caught.value) == (
        f"{a}: frames of 40x100 (HxW) are smaller than --crop 128x128 (HxW); no --crop fits all the stored frames "
        f"(the lowest are 40 high, the narrowest 40 wide): the largest within them, 32x32 (HxW), {FAST_TOO_SMALL}")
    # a source whose frames fit the crop bounds the hint too: 96x64 frames after 40x100 ones
    _sequence(tmp_path / "c", 96, 64)
    with pytest.raises(InputError) as caught:
        build_sources(parse_data_spec(f"{a},synth,{tmp_path / 'c'}"), 2, (64, 64), norm_factor=FAST, network="fast")
    assert str(caught.value) == (
        f"{a}: frames of 40x100 (HxW) are smaller than --crop 64x64 (HxW); the largest --crop that fits all the "
        "stored frames (the lowest are 40 high, the narrowest 64 wide) is 32x64 (HxW)")
    assert build_sources(parse_data_spec(f"{a},synth,{tmp_path / 'c'}"), 2, (32, 64), norm_factor=FAST)[0].sample(
        1, np.random.default_rng(0))["left"].shape[-2:] == (32, 64)


def test_tcstereo_train_names_no_crop_the_preset_refuses(tmp_path: Path) -> None:
    seq = _sequence(tmp_path / "seq", 40, 60)
    runner = CliRunner()
    args = ["train", "--data", str(seq), "--steps", "1", "--batch", "1", "--frames", "1", "--val-presets", "none",
            "--iters", "1", "-q", "--crop", "64x64"]
    res = runner.invoke(cli, [*args, "--out", str(tmp_path / "fast")])
    assert res.exit_code == 1, res.output
    assert res.output == (f"Error: {seq}: frames of 40x60 (HxW) are smaller than --crop 64x64 (HxW); no --crop fits "
                          f"them: the largest within them, 32x32 (HxW), {FAST_TOO_SMALL}\n")
    res = runner.invoke(cli, [*args, "--preset", "official", "--out", str(tmp_path / "official")])
    assert res.exit_code == 1, res.output
    assert res.output == (f"Error: {seq}: frames of 40x60 (HxW) are smaller than --crop 64x64 (HxW); the largest "
                          "--crop that fits them is 32x32 (HxW)\n")
    # two sources, and a folder of two sequences: the hint fits them all (it said 32x96, for the first alone)
    _sequence(tmp_path / "seqs" / "a", 40, 100)
    _sequence(tmp_path / "seqs" / "b", 100, 40)
    args[2] = f"{tmp_path / 'seqs'},synth"
    res = runner.invoke(cli, [*args, "--preset", "official", "--out", str(tmp_path / "two")])
    assert res.exit_code == 1, res.output
    assert res.output == (f"Error: {tmp_path / 'seqs' / 'a'}: frames of 40x100 (HxW) are smaller than --crop 64x64 "
                          "(HxW); the largest --crop that fits all the stored frames (the lowest are 40 high, the "
                          "narrowest 40 wide) is 32x32 (HxW)\n")
    args[2] = f"{tmp_path / 'seqs' / 'a'},{seq}"
    res = runner.invoke(cli, [*args, "--out", str(tmp_path / "fast-two")])
    assert res.exit_code == 1, res.output
    assert res.output == (f"Error: {tmp_path / 'seqs' / 'a'}: frames of 40x100 (HxW) are smaller than --crop 64x64 "
                          "(HxW); no --crop fits all the stored frames (the lowest are 40 high, the narrowest 60 "
                          f"wide): the largest within them, 32x32 (HxW), {FAST_TOO_SMALL}\n")


def test_every_message_that_prints_a_crop_says_which_side_is_which(tmp_path: Path) -> None:
    runner = CliRunner()
    for option in ("--crop", "--val-size"):
        res = runner.invoke(cli, ["train", "--steps", "1", "--out", str(tmp_path / "x"), option, "30x64"])
        assert res.exit_code == 2
        assert (f"Invalid value for '{option}': height and width must be positive multiples of 32, got 30x64 (HxW)"
                in res.output)
        res = runner.invoke(cli, ["train", "--steps", "1", "--out", str(tmp_path / "x"), option, "64"])
        assert f"Invalid value for '{option}': expected HxW (height x width), e.g. 256x320, got '64'" in res.output
    with pytest.raises(ValueError, match=r"^TrainConfig: crop height and width must be positive multiples of 32, "
                                         r"got 48x64 \(HxW\)$"):
        TrainConfig(crop=(48, 64))
    help_text = " ".join(runner.invoke(cli, ["train", "--help"]).output.split())
    assert "--crop TEXT Training size HxW, height x width (256x320: 256 high, 320 wide;" in help_text
    assert "--val-size TEXT Validation size HxW, height x width, as --crop." in help_text
    saved = TrainConfig(crop=(32, 64))
    with pytest.raises(InputError, match=r"^--resume: --crop 64x32 \(HxW\), but the run was trained with 32x64 "
                                         r"\(HxW\); only "):
        _check_resume(saved, TrainConfig(crop=(64, 32)))
