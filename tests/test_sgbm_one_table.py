"""SGBM's OpenCV parameters are written once (:func:`matcher_parameters`): the matcher is made from that
table and the description that run.json records (and ``--resume`` compares) reports it, so that neither can
change without the other. The ``block_size`` rule is one public check (:func:`check_block_size`), which the
``--block-size`` option can call, and the options' type checks one loop for the class and the factory."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.methods import sgbm
from tcstereo_cli.methods.registry import create_method
from tcstereo_cli.methods.sgbm import MAX_BLOCK_SIZE, SGBMMethod, check_block_size, matcher_parameters


def _pair(h: int = 24, w: int = 64) -> tuple[np.ndarray, np.ndarray]:
    left = np.random.default_rng(0).integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    return left, np.roll(left, -3, axis=1)


def _made_with(monkeypatch: pytest.MonkeyPatch, method: SGBMMethod) -> dict[str, Any]:
    """The keyword arguments ``method`` makes its OpenCV matcher with (one step of a small pair)."""
    import cv2

    made: list[dict[str, Any]] = []
    real = cv2.StereoSGBM_create

    def spy(**kwargs: Any) -> Any:
        made.append(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(cv2, "StereoSGBM_create", spy)
    method.step(*_pair(), None)
    (kwargs,) = made
    return kwargs


@pytest.mark.parametrize("block", [1, 5, 7, MAX_BLOCK_SIZE])
def test_the_matcher_is_made_with_the_table_and_the_description_reports_it(monkeypatch, block):
    import cv2

    method = SGBMMethod(max_disp=32, block_size=block)
    kwargs = _made_with(monkeypatch, method)
    table = matcher_parameters(block)
    mode = cv2.STEREO_SGBM_MODE_SGBM_3WAY
    assert kwargs == {"numDisparities": 32, **{k: (mode if k == "mode" else v) for k, _, v in table}}
    described = method.describe()
    assert {name: described[name] for _, name, _ in table if name is not None} == \
        {name: value for _, name, value in table if name is not None}
    matcher = method._matcher(32)  # what OpenCV holds is what the table says
    for keyword, _, value in table:
        got = getattr(matcher, "get" + keyword[0].upper() + keyword[1:])()
        assert got == (mode if keyword == "mode" else value), keyword


def test_a_changed_table_changes_the_matcher_and_the_record_alike(monkeypatch):
    """Before, P1 was written in ``_matcher`` and again in ``describe``: changing one let the outputs
    change while run.json (and so ``--resume``) said the same."""
    changed = tuple((k, n, 7 * v if k == "P1" else v) for k, n, v in matcher_parameters(5))
    monkeypatch.setattr(sgbm, "matcher_parameters", lambda block_size: changed)
    method = SGBMMethod(max_disp=16)
    assert _made_with(monkeypatch, method)["P1"] == method.describe()["P1"] == 7 * 600


def test_the_description_is_what_runs_recorded():
    """run.json's ``settings.method.description`` of an sgbm run, key for key and in order, as runs
    recorded it before the table: a difference would refuse every earlier run's ``--resume``."""
    import cv2

    for block in (5, 9):
        described = SGBMMethod(max_disp=64, block_size=block, fill=True).describe()
        assert list(described.items()) == [
            ("name", "sgbm"), ("opencv", cv2.__version__), ("max_disp", 64.0), ("block_size", block),
            ("P1", 8 * 3 * block * block), ("P2", 32 * 3 * block * block), ("mode", "SGBM_3WAY"),
            ("uniqueness_ratio", 10), ("speckle_window", 100), ("speckle_range", 2), ("disp12_max_diff", 1),
            ("fill", True)]
        assert all(type(v) is int for k, v in described.items() if k in ("block_size", "P1", "P2"))


def test_check_block_size_is_the_one_rule():
    overflow = "OpenCV's 16-bit costs overflow above"
    for good in (1, 3, 5, MAX_BLOCK_SIZE):
        check_block_size(good, "--block-size")
    for bad in (0, 2, 4, MAX_BLOCK_SIZE + 1, MAX_BLOCK_SIZE + 2, 9461):
        with pytest.raises(InputError) as err:
            check_block_size(bad, "--block-size")
        assert str(err.value) == f"--block-size must be odd, 1 to 17 ({overflow}), got {bad}"
    for make, bad in ((lambda: SGBMMethod(block_size=4), 4), (lambda: create_method("sgbm", block_size=19), 19)):
        with pytest.raises(InputError) as err:
            make()
        assert str(err.value) == f"SGBMMethod: block_size must be odd, 1 to 17 ({overflow}), got {bad}"


@pytest.mark.parametrize("options", [{"max_disp": "64"}, {"max_disp": float("inf")}, {"block_size": 5.5},
                                     {"block_size": True}, {"fill": "false"}, {"fill": 1}])
def test_the_class_and_the_factory_refuse_an_option_alike(options):
    """One loop checks the options' types for both, each naming itself."""
    said = []
    for who, make in (("SGBMMethod", SGBMMethod), ("sgbm", sgbm.create)):
        with pytest.raises(InputError) as err:
            make(**options)
        assert str(err.value).startswith(f"{who}: ")
        said.append(str(err.value).removeprefix(f"{who}: "))
    assert said[0] == said[1]
