"""The method API refuses what it cannot take with :class:`InputError` (a ``ValueError`` too), in
one line, instead of a raw ZeroDivisionError, cv2.error, AttributeError or numpy's conversion
error; ``state=None`` starts a stream for both methods."""

from __future__ import annotations

import re

import numpy as np
import pytest

from tcstereo_cli.errors import InputError, TcstereoError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.methods.sgbm import SGBMMethod

CALIB = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)


@pytest.fixture(scope="module")
def tcstereo():
    """The tcstereo method over a tiny network, at the frames' size."""
    import torch

    from tcstereo_cli.methods.tcstereo import TCStereoMethod
    from tcstereo_cli.model.config import ModelConfig
    from tcstereo_cli.model.predictor import Predictor
    from tcstereo_cli.model.tcstereo import TCStereo

    torch.manual_seed(0)
    model = TCStereo(ModelConfig(hidden_dims=(16, 16, 16), encoder_dims=(16, 16, 16), feature_dim=32, motion_dim=16,
                                 grad_context_dim=8, completion_dim=8)).eval()
    return TCStereoMethod(Predictor(model, iters=1, precision="fp32", device="cpu"), {"preset": "tiny-test"}, 1)


def _pair(h: int = 32, w: int = 48) -> tuple[np.ndarray, np.ndarray]:
    left = np.random.default_rng(0).integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    return left, np.roll(left, -3, axis=1)


def _refused(call, message: str) -> None:
    with pytest.raises(InputError) as err:
        call()
    assert str(err.value) == message and isinstance(err.value, ValueError)


def test_input_error_is_a_value_error_and_a_tcstereo_error():
    assert issubclass(InputError, ValueError) and issubclass(InputError, TcstereoError)


@pytest.mark.parametrize("who", ["tcstereo", "SGBMMethod.step"])
def test_empty_frames_and_bad_images_are_input_errors(who, tcstereo):
    method = tcstereo if who == "tcstereo" else SGBMMethod()
    left, right = _pair()
    for h, w in ((0, 0), (0, 40), (32, 0)):  # 0x0: ZeroDivisionError in network_scale; 0xN: cv2.error
        empty = np.zeros((h, w, 3), np.uint8)
        _refused(lambda: method.step(empty, empty, method.init_state(), None, None),
                 f"{who}: left is empty ({w}x{h} px)")
    _refused(lambda: method.step(left[..., 0], right, method.init_state(), None, None),
             f"{who}: left must be [H, W, 3] uint8 RGB (0..255), got [32, 48] uint8")
    _refused(lambda: method.step(left, right[:, :40], method.init_state(), None, None),
             f"{who}: left [32, 48, 3] and right [32, 40, 3] differ in size")


def test_sgbm_refuses_narrow_frames_and_takes_no_state():
    left, right = _pair(32, 16)
    _refused(lambda: SGBMMethod().step(left, right, None), "SGBMMethod.step: images must be wider than 16 px, got 16")
    _refused(lambda: SGBMMethod(block_size=4),
             "SGBMMethod: block_size must be odd, 1 to 17 (OpenCV's 16-bit costs overflow above), got 4")


def test_tcstereo_network_size_of_empty_frames(tcstereo):
    _refused(lambda: tcstereo.network_size((0, 0)), "tcstereo: the frames are empty (0x0 px)")


def test_tcstereo_takes_state_none_as_a_new_stream(tcstereo):
    left, right = _pair()
    fresh, s_fresh = tcstereo.step(left, right, tcstereo.init_state(), CALIB, np.eye(4))
    none, s_none = tcstereo.step(left, right, None, CALIB, np.eye(4))  # AttributeError before
    assert np.array_equal(none.disparity, fresh.disparity) and none.info == fresh.info
    assert s_none.frame_index == s_fresh.frame_index == 1
    _refused(lambda: tcstereo.step(left, right, {"a": 1}, CALIB, np.eye(4)),
             "tcstereo: state must be what init_state() or step() returned, or None; got dict")


def test_tcstereo_refuses_a_calibration_or_pose_of_the_wrong_kind(tcstereo):
    left, right = _pair()
    state = tcstereo.init_state()
    calib = {"fx": 40.0, "fy": 40.0, "cx": 23.5, "cy": 15.5, "baseline": 0.2}  # AttributeError 'scaled' before
    _refused(lambda: tcstereo.step(left, right, state, calib, np.eye(4)),
             "tcstereo: calib must be a StereoCalibration (as read_calibration returns) or None, got dict")
    _refused(lambda: tcstereo.step(left, right, state, CALIB, "abc"),  # numpy's "could not convert" before
             "tcstereo: T_world_cam must be a [4, 4] array of numbers, got str")
    _refused(lambda: tcstereo.step(left, right, state, CALIB, np.eye(4)[:3]),
             "tcstereo: T_world_cam must be [4, 4], got [3, 4]")
    _refused(lambda: tcstereo.step(left, right, state, None, np.full((4, 4), np.nan)),  # checked without calib too
             "tcstereo: T_world_cam: pose contains NaN or infinite values")
    out, _ = tcstereo.step(left, right, state, CALIB, np.eye(4).tolist())  # a nested list of numbers is a pose
    assert out.disparity.shape == (32, 48)


def test_tcstereo_frame_size_change_mid_stream_is_an_input_error(tcstereo):
    left, right = _pair()
    _, state = tcstereo.step(left, right, None, None, None)
    with pytest.raises(InputError, match=re.escape("tcstereo: frames of 40x32 (the network sees 40x32) after frames "
                                                   "the network saw at 48x32; start a new stream with init_state()")):
        tcstereo.step(left[:, :40].copy(), right[:, :40].copy(), state, None, None)


def test_predictor_input_faults_are_input_errors(tcstereo):
    import torch

    predictor = tcstereo.predictor
    left = torch.rand(1, 3, 32, 48) * 255
    _, state = predictor.step(left, left, predictor.init_state())
    _refused(lambda: predictor.step(left[0], left, predictor.init_state()),
             "left: expected a tensor of shape [*, 3, *, *], got (3, 32, 48)")
    _refused(lambda: predictor.step(left[..., :40], left[..., :40], state),
             "step: image size (32, 40) differs from this stream's (32, 48); start a new stream")
    _refused(lambda: predictor.step(left * 2, left, predictor.init_state()),
             f"left: RGB values must be in [0, 255], got {float(left.min()) * 2:g}..{float(left.max()) * 2:g}")
