"""A batched :meth:`Predictor.step` falls back per item, and poses are checked to be rigid.

Two clips in one batch on a tiny network: on frame 1 clip 0 moves 1 cm forward (its warp covers
the whole frame) while clip 1's camera turns round (its warp covers nothing). Only clip 1 starts
again from the cost volume's (WTA) initialisation; clip 0 stays temporal, as it runs alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from test_train_state import _pose
from tcstereo_cli.errors import InputError
from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.predictor import Predictor

H, W = 32, 48
TINY = ModelConfig(hidden_dims=(16, 16, 16), encoder_dims=(16, 16, 16), feature_dim=32, motion_dim=16,
                   grad_context_dim=8, completion_dim=8)
K1 = [[40.0, 0.0, 23.5], [0.0, 40.0, 15.5], [0.0, 0.0, 1.0]]


def _model() -> torch.nn.Module:
    from tcstereo_cli.model.tcstereo import TCStereo

    torch.manual_seed(0)
    return TCStereo(TINY).eval()


class _Spy(torch.nn.Module):
    """Counts the network's calls: ``(batch size, temporal given, min_coverage)`` each."""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model
        self.calls: list[tuple[int, bool, float]] = []

    def forward(self, left, right, temporal=None, iters=5, min_coverage=0.0):
        self.calls.append((left.shape[0], temporal is not None, min_coverage))
        return self.model(left, right, temporal=temporal, iters=iters, min_coverage=min_coverage)


def _clips(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``left, right [2, 3, H, W]``: two clips' images (about 3 px disparity)."""
    gen = torch.Generator().manual_seed(seed)
    left = torch.rand(2, 3, H, W, generator=gen) * 255
    return left, torch.roll(left, shifts=-3, dims=-1)


@pytest.fixture(scope="module")
def predictor() -> Predictor:
    return Predictor(_Spy(_model()), iters=1, precision="fp32", device="cpu")


def _run(predictor: Predictor, items: list[int], frames: list[torch.Tensor]):
    """The clips ``items`` as one batch over the frames' poses ``[2, 4, 4]`` each: (prediction, state) per frame."""
    left, right = _clips()
    K, bl = torch.tensor(K1).expand(len(items), 3, 3).clone(), torch.full((len(items),), 0.2)
    state, out = predictor.init_state(), []
    for T in frames:
        pred, state = predictor.step(left[items], right[items], state, K, bl, T[items])
        out.append((pred, state))
    return out


FRAMES = [torch.stack([_pose(), _pose()]), torch.stack([_pose(tz=0.01), _pose(yaw=math.pi, tz=0.0)]),
          torch.stack([_pose(tz=0.02), _pose(yaw=math.pi, tz=0.01)])]


def test_only_the_item_whose_warp_covers_too_little_falls_back(predictor):
    predictor.model.calls.clear()
    batch = _run(predictor, [0, 1], FRAMES)
    (p1, s1), (p2, s2) = batch[1:]
    assert (p1.item_fell_back, p1.item_temporal, p1.item_coverage) == ((False, True), (True, False), (1.0, 0.0))
    assert (p1.fell_back, p1.temporal, p1.coverage, s1.fallbacks) == (True, False, 0.5, 1)
    # frame 1 ran the network on both clips (falling back), then on clip 0 alone, temporally
    assert predictor.model.calls[1:3] == [(2, True, 0.2), (1, True, 0.0)]
    # clip 0 used its warp (a full sparse mask); the warp's own entries are left out of the merge
    assert p1.aux["sparse_mask"][0].mean().item() == 1.0 and "warped_mask" not in p1.aux
    # the next frame: both temporal, each from its own state
    assert (p2.item_fell_back, p2.item_temporal, p2.item_coverage) == ((False, False), (True, True), (1.0, 1.0))
    assert (p2.fell_back, p2.temporal, s2.fallbacks) == (False, True, 1)

    # each clip as it runs alone: clip 0 temporal, clip 1 falling back (the whole batch fell back before:
    # clip 0 then ran from WTA, its disparity up to 2.3 px from its own on frame 1, 1.3 px on frame 2)
    alone = {item: _run(predictor, [item], FRAMES) for item in (0, 1)}
    assert (alone[0][1][0].temporal, alone[1][1][0].fell_back) == (True, True)
    for k in (1, 2):
        for item in (0, 1):
            torch.testing.assert_close(batch[k][0].disparity[item], alone[item][k][0].disparity[0], atol=1e-4, rtol=0)
            torch.testing.assert_close(batch[k][1].disp_q[item], alone[item][k][1].disp_q[0], atol=1e-4, rtol=0)
    assert torch.equal(p1.aux["sparse_mask"][1], alone[1][1][0].aux["sparse_mask"][0])  # clip 1: WTA's mask


def test_a_batch_without_fallback_and_a_batch_of_one_run_the_network_once(predictor):
    """One network call per frame with the arguments the predictor passed before fallback was decided
    per item, so these results are unchanged, bit for bit."""
    predictor.model.calls.clear()
    still = [torch.stack([_pose(tz=0.01 * k), _pose(yaw=0.02 * k, tz=0.01 * k)]) for k in range(3)]
    preds = _run(predictor, [0, 1], still)
    assert [p.item_fell_back for p, _ in preds] == [(False, False)] * 3
    assert predictor.model.calls == [(2, False, 0.0), (2, True, 0.2), (2, True, 0.2)]
    predictor.model.calls.clear()
    cut = _run(predictor, [1], FRAMES)
    assert (cut[1][0].item_fell_back, cut[1][0].item_coverage, cut[1][0].fell_back) == ((True,), (0.0,), True)
    assert predictor.model.calls == [(1, False, 0.0), (1, True, 0.2), (1, True, 0.2)]


def test_training_never_falls_back_and_runs_once():
    from tcstereo_cli.train.loop import training_predictor

    spy = _Spy(_model().train())
    trainer = training_predictor(spy, 1, "fp32", "cpu")
    left, right = _clips()
    K, bl = torch.tensor(K1).expand(2, 3, 3).clone(), torch.full((2,), 0.2)
    _, state = trainer.step(left, right, trainer.init_state(), K, bl, FRAMES[0], grad=True)
    pred, _ = trainer.step(left, right, state, K, bl, FRAMES[1], grad=True)
    assert (pred.item_fell_back, pred.item_temporal, pred.item_coverage) == ((False, False), (True, True), (1.0, 0.0))
    assert len(spy.calls) == 2 and pred.disparity.requires_grad


def test_step_refuses_a_pose_that_is_not_a_rigid_motion():
    """A NaN pose ran silently (NaN disparities on the next frame), a pose scaled by 3 too."""
    plain = Predictor(_model(), iters=1, precision="fp32", device="cpu")
    left, right = _clips()
    K, bl = torch.tensor(K1)[None], torch.tensor([0.2])
    _, state = plain.step(left[:1], right[:1], plain.init_state(), K, bl, _pose()[None])
    scaled = _pose(tz=0.01)
    scaled[:3, :3] *= 3
    for T, message in ((torch.full((1, 4, 4), float("nan"), dtype=torch.float64),
                        "step: T_world_cam: pose contains NaN or infinite values"),
                       (scaled[None], "step: T_world_cam: rotation is not orthonormal (max |R^T R - I| = 8 > 0.0001)"),
                       (_pose(tz=0.01)[None] * 3, "step: T_world_cam: last row of the pose must be [0, 0, 0, 1], got "
                                               "[0.0, 0.0, 0.0, 3.0]")):
        with pytest.raises(InputError) as err:
            plain.step(left[:1], right[:1], state, K, bl, T)
        assert str(err.value) == message and isinstance(err.value, ValueError)
    mirrored = torch.stack([_pose(), torch.diag(torch.tensor([1.0, 1.0, -1.0, 1.0], dtype=torch.float64))])
    with pytest.raises(InputError, match=r"^step: T_world_cam\[1\]: rotation has determinant -1 \(a reflection"):
        plain.step(left, right, plain.init_state(), K.expand(2, 3, 3), bl.expand(2), mirrored)
    # float32 poses of a rigid motion pass
    plain.step(left[:1], right[:1], state, K, bl, _pose(tz=0.01)[None].float())
    assert np.isfinite(plain.step(left[:1], right[:1], state, K, bl, _pose(tz=0.01)[None])[0].disparity.numpy()).all()
