"""Audit 97: what ``method.step`` and ``Predictor.step`` take.

``sgbm`` took a calibration given as a dict, poses of shape ``[3, 4]`` or ``[6, 4, 4]``, all NaN or
scaled 2x, and ``state="hello"``, all of which ``tcstereo`` refuses; both now refuse them through one
check, in the same words. ``Predictor.step`` checked ``K`` and ``baseline`` only once a warp was made
(a numpy ``K`` passed frame 0 and failed frame 1) and took bool images. ``save_state(None)`` raised an
AttributeError, the network-size refusal named only the CLI flag, read-only frames leaked torch's
"not writable" warning, and ``SGBMMethod(block_size=5.5)`` became block 5.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from test_predictor import TINY

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.methods.sgbm import SGBMMethod
from tcstereo_cli.methods.tcstereo import TCStereoMethod
from tcstereo_cli.model.predictor import Predictor

CALIB = StereoCalibration(40.0, 40.0, 23.5, 15.5, 0.2)


@pytest.fixture(scope="module")
def predictor() -> Predictor:
    from tcstereo_cli.model.tcstereo import TCStereo

    torch.manual_seed(0)
    return Predictor(TCStereo(TINY).eval(), iters=1, precision="fp32", device="cpu")


def _method(predictor: Predictor, net_scale: float | str = 1, preset: str = "tiny-test") -> TCStereoMethod:
    return TCStereoMethod(predictor, {"preset": preset}, net_scale)


def _pair(h: int = 32, w: int = 48) -> tuple[np.ndarray, np.ndarray]:
    left = np.random.default_rng(0).integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    return left, np.roll(left, -3, axis=1)


def _message(call) -> str:
    with pytest.raises(InputError) as err:
        call()
    return str(err.value)


_BAD_STEP_INPUTS = {
    "calib as a dict": ({"fx": 40.0, "fy": 40.0, "cx": 23.5, "cy": 15.5, "baseline": 0.2}, None, None,
                        "calib must be a StereoCalibration (as read_calibration returns) or None, got dict"),
    "pose [3, 4]": (CALIB, np.eye(4)[:3], None, "T_world_cam must be [4, 4], got [3, 4]"),
    "pose all NaN": (CALIB, np.full((4, 4), np.nan), None, "T_world_cam: pose contains NaN or infinite values"),
    "pose scaled 2x": (CALIB, np.diag([2.0, 2.0, 2.0, 1.0]), None,
                       "T_world_cam: rotation is not orthonormal (max |R^T R - I| = 3 > 0.0001)"),
    "a trajectory [6, 4, 4]": (CALIB, np.stack([np.eye(4)] * 6), None, "T_world_cam must be [4, 4], got [6, 4, 4]"),
    "pose as text": (CALIB, "abc", None, "T_world_cam must be a [4, 4] array of numbers, got str"),
    "state 'hello'": (CALIB, None, "hello", "state must be what init_state() or step() returned, or None; got str"),
}


@pytest.mark.parametrize("case", list(_BAD_STEP_INPUTS))
def test_sgbm_refuses_the_step_inputs_tcstereo_refuses_in_the_same_words(case, predictor):
    """Finding 1: sgbm accepted all of these (it uses neither calib nor pose) and tcstereo refused them."""
    calib, pose, state, words = _BAD_STEP_INPUTS[case]
    left, right = _pair()
    sgbm = SGBMMethod(max_disp=16)
    assert _message(lambda: sgbm.step(left, right, state, calib, pose)) == f"SGBMMethod.step: {words}"
    assert _message(lambda: _method(predictor).step(left, right, state, calib, pose)) == f"tcstereo: {words}"
    out, new_state = sgbm.step(left, right, None, CALIB, np.eye(4).tolist())  # a good pose passes
    assert out.disparity.shape == (32, 48) and new_state is None


def test_predictor_checks_k_and_baseline_on_every_frame_and_refuses_bool_images(predictor):
    """Finding 2: a numpy K and a float baseline passed frame 0 (and failed frame 1), a batch-1 K passed a
    batch-2 frame 0, and bool images ran (a median disparity of 3.35 px for 15.72)."""
    gen = torch.Generator().manual_seed(3)
    left = torch.rand(1, 3, 32, 48, generator=gen) * 255
    right = torch.roll(left, shifts=-3, dims=-1)
    K = torch.tensor([[[40.0, 0.0, 23.5], [0.0, 40.0, 15.5], [0.0, 0.0, 1.0]]])
    baseline, pose = torch.tensor([0.2]), torch.eye(4, dtype=torch.float64)[None]
    fresh = predictor.init_state()
    assert _message(lambda: predictor.step(left, right, fresh, K[0].numpy(), baseline, pose)) == \
        "K: expected a tensor of shape [1, 3, 3], got ndarray"
    assert _message(lambda: predictor.step(left, right, None, K, 0.2, pose)) == \
        "baseline: expected a tensor of shape [1], got float"
    assert _message(lambda: predictor.step(left, right, None, K[0], baseline)) == \
        "K: expected a tensor of shape [1, 3, 3], got (3, 3)"  # without a pose too
    both = torch.cat([left, left])
    assert _message(lambda: predictor.step(both, torch.cat([right, right]), None, K, baseline.expand(2),
                                           pose.expand(2, 4, 4))) == \
        "K: expected a tensor of shape [2, 3, 3], got (1, 3, 3)"
    assert _message(lambda: predictor.step(left > 100, right > 100, None)) == \
        "left: the image is a bool tensor (a mask?); step takes RGB in [0, 255]"
    with pytest.warns(UserWarning, match=r"left: the image's values are at most 1; step takes RGB in \[0, 255\]"):
        predictor.step((left > 100).to(torch.uint8), right, None)  # an integer image of 0/1 is warned of as [0, 1]


def test_save_state_of_none_is_a_new_stream(predictor):
    """Finding 3: ``save_state(None)`` raised AttributeError; None is a state, a new stream."""
    method = _method(predictor)
    left, right = _pair()
    restored = method.load_state(method.save_state(None))
    got, _ = method.step(left, right, restored, CALIB, np.eye(4))
    want, _ = method.step(left, right, None, CALIB, np.eye(4))
    assert np.array_equal(got.disparity, want.disparity) and got.info == want.info
    assert _message(lambda: method.save_state("hello")) == \
        "tcstereo: state must be what init_state() or step() returned, or None; got str"


def test_read_only_frames_give_no_torch_warning(predictor):
    """Finding 3: at ``net_scale=1`` a read-only frame leaked "The given NumPy array is not writable"."""
    method = _method(predictor)
    left, right = _pair()
    want, _ = method.step(left, right, None, None, None)
    left.setflags(write=False)
    right.setflags(write=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got, _ = method.step(left, right, None, None, None)
    assert np.array_equal(got.disparity, want.disparity)


@pytest.mark.parametrize(("options", "message"), [
    ({"block_size": 5.5}, "SGBMMethod: block_size must be a whole number >= 1, got 5.5"),
    ({"block_size": True}, "SGBMMethod: block_size must be a whole number >= 1, got True"),
    ({"max_disp": float("inf")}, "SGBMMethod: max_disp must be a number > 0, got inf"),
    ({"max_disp": "64"}, "SGBMMethod: max_disp must be a number > 0, got '64'"),
    ({"fill": "false"}, "SGBMMethod: fill must be True or False, got 'false'"),
])
def test_sgbm_refuses_options_of_the_wrong_kind(options, message):
    """Finding 3: ``SGBMMethod(block_size=5.5)`` became block 5, ``fill="false"`` a fill, ``max_disp=inf`` an
    OverflowError at the first frame and ``"64"`` a TypeError."""
    assert _message(lambda: SGBMMethod(**options)) == message
    assert SGBMMethod(block_size=5.0).block_size == 5 and SGBMMethod(max_disp=np.float32(64)).max_disp == 64.0
