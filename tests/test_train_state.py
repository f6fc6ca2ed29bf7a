"""What a training step hands from frame to frame, and what the loss consumes.

* the training predictor never falls back to frame-0 (WTA) mode, whose test is decided
  over the whole batch (:func:`training_predictor`, used by :func:`train`);
* :func:`train_step`: frame 0 without temporal input, later frames with the previous
  frame's detached state, the loss averaged over the frames, one optimiser step;
* at inference the frame after a low-coverage fallback runs temporally from the
  fallback frame's state;
* ``L_dsr`` is upsampled with the detached mask, ``L_gdp`` with the mask's gradient;
* ``iters = N`` gives N entries per iteration list and the weights ``γ^(N-i)``.

Everything runs a tiny network on 32x32 images, single-threaded (much faster than two
threads on two busy cores). No torch optimiser is built: constructing one imports
``torch._dynamo``, seconds on this machine; :class:`_CountingOptimizer` stands in.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
import torch

from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.predictor import Predictor
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.model.upsample import convex_upsample
from tcstereo_cli.train.loop import TrainConfig, train, train_step, training_predictor
from tcstereo_cli.train.losses import LossConfig, frame_loss, iteration_weights, masked_l1

TINY_FIELDS = {"hidden_dims": (8, 8, 8), "encoder_dims": (8, 8, 8), "feature_dim": 16, "motion_dim": 8,
               "grad_context_dim": 8, "completion_dim": 8, "refine_dim": 8, "corr_levels": 2}
TINY = ModelConfig(**TINY_FIELDS)
K1 = [[40.0, 0.0, 15.5], [0.0, 40.0, 15.5], [0.0, 0.0, 1.0]]


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _model(seed: int = 0, train_mode: bool = True) -> TCStereo:
    torch.manual_seed(seed)
    return TCStereo(TINY).train(train_mode)


def _images(b: int, seed: int, t: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Random RGB left images (``[b, 3, 32, 32]``, or ``[b, t, 3, 32, 32]``) and their 2-px-shifted right views."""
    g = torch.Generator().manual_seed(seed)
    shape = (b, 3, 32, 32) if t is None else (b, t, 3, 32, 32)
    left = torch.rand(*shape, generator=g) * 255
    return left, torch.roll(left, -2, dims=-1)


def _pose(yaw: float = 0.0, tz: float = 0.0) -> torch.Tensor:
    """``[4, 4]`` float64 camera-to-world pose: a turn about y by ``yaw``, then ``tz`` along z."""
    T = torch.eye(4, dtype=torch.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=torch.float64)
    T[2, 3] = tz
    return T


class _Spy(torch.nn.Module):
    """Wraps a TCStereo and records each call's temporal input and output (and the order in ``events``)."""

    def __init__(self, model: TCStereo, events: list[str] | None = None) -> None:
        super().__init__()
        self.m = model
        self.calls: list[tuple[object, object]] = []
        self.events = events if events is not None else []

    def forward(self, left, right, temporal=None, iters=5, min_coverage=0.0):
        out = self.m(left, right, temporal=temporal, iters=iters, min_coverage=min_coverage)
        self.calls.append((temporal, out))
        self.events.append("forward")
        return out


class _CountingOptimizer:
    """Stands in for a torch optimiser: ``zero_grad`` clears the gradients, ``step`` only counts."""

    def __init__(self, params, events: list[str] | None = None, **_: object) -> None:
        self.param_groups = [{"params": list(params), "lr": 0.0}]
        self.events = events if events is not None else []

    def zero_grad(self, set_to_none: bool = True) -> None:
        self.events.append("zero_grad")
        for p in self.param_groups[0]["params"]:
            p.grad = None

    def step(self) -> None:
        self.events.append("step")


# ----------------------------------------------------------------------------- item 1: no fallback in training


def test_training_predictor_keeps_every_clip_temporal_when_one_clip_has_no_coverage() -> None:
    """Batch of 2 clips; on frame 1 clip 1's camera turns round (warp coverage 0), clip 0
    stays put (coverage 1). The training predictor does not fall back and clip 0 uses its
    own warp (sparse mask all ones; same disparity as clip 0 run alone); the
    inference-default predictor (min_coverage 0.2) sends clip 1 alone to WTA (per batch item:
    it sent the whole batch, moving clip 0 by ~2 px)."""
    model = _model()
    left, right = _images(2, seed=0)
    K = torch.tensor(K1).expand(2, 3, 3).clone()
    bl = torch.tensor([0.2, 0.2])
    T0 = torch.stack([_pose(), _pose()])
    T1 = torch.stack([_pose(), _pose(math.pi)])
    trainer = training_predictor(model, 1, "fp32", "cpu")
    default = Predictor(model, iters=1, precision="fp32", device="cpu")
    assert trainer.min_coverage == 0.0 and default.min_coverage == 0.2

    p0, state = trainer.step(left, right, trainer.init_state(), K, bl, T0, grad=True)
    p1, _ = trainer.step(left, right, state, K, bl, T1, grad=True)
    assert (p1.fell_back, p1.temporal, p1.coverage) == (False, True, 0.5)
    assert p1.aux["warped_mask"].mean(dim=(1, 2, 3)).tolist() == [1.0, 0.0]
    assert p1.aux["sparse_mask"].mean(dim=(1, 2, 3)).tolist() == [1.0, 0.0]

    q1, _ = default.step(left, right, state, K, bl, T1, grad=True)
    assert (q1.fell_back, q1.temporal, q1.item_fell_back) == (True, False, (False, True))
    assert torch.equal(q1.aux["sparse_mask"][1], p0.aux["sparse_mask"][1])  # clip 1: WTA, as on frame 0
    assert q1.aux["sparse_mask"][0].mean().item() == 1.0  # clip 0: its own warp

    # clip 0 in the batch behaves as clip 0 alone, with either predictor
    s0 = trainer.init_state()
    _, s0 = trainer.step(left[:1], right[:1], s0, K[:1], bl[:1], T0[:1], grad=True)
    alone, _ = trainer.step(left[:1], right[:1], s0, K[:1], bl[:1], T1[:1], grad=True)
    assert torch.allclose(alone.disparity, p1.disparity[:1], atol=1e-3)
    assert torch.allclose(alone.disparity, q1.disparity[:1], atol=1e-3)


class _Stop(Exception):
    pass


def test_train_builds_its_predictor_with_min_coverage_zero(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """``train()`` builds the predictor it trains through with ``min_coverage = 0`` (and the
    configured iterations). Stopped right there: the predictor's constructor raises once it
    has run; the optimiser and scheduler are stubbed (see the module docstring)."""
    built: list[Predictor] = []
    init = Predictor.__init__

    def spy_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        built.append(self)
        raise _Stop

    monkeypatch.setattr(Predictor, "__init__", spy_init)
    monkeypatch.setattr(torch.optim, "AdamW", _CountingOptimizer)
    monkeypatch.setattr(torch.optim.lr_scheduler, "LambdaLR", lambda optimizer, fn: None)
    config = TrainConfig(preset="official", data="synth", steps=1, batch=1, frames=2, crop=(32, 32), iters=2,
                         precision="fp32", val_every=0, ckpt_every=0, val_presets=(),
                         model_config=dict(TINY_FIELDS))
    with pytest.raises(_Stop):
        train(config, tmp_path / "run", device="cpu", quiet=True)
    assert len(built) == 1
    assert built[0].min_coverage == 0.0 and built[0].iters == 2 and not built[0].single_frame


# ----------------------------------------------------------------------------- item 2a: train_step


def test_train_step_chains_detached_states_averages_frames_and_steps_once() -> None:
    """A clip of T = 3 frames: frame 0 gets no temporal input; frames 1 and 2 get the
    state of the frame just before (its disp_q, fmap1 and hidden states, none requiring
    grad) and the relative pose to it. Gradients are cleared once before frame 0, then
    each frame's loss / T is back-propagated (gradients equal the sum of the per-frame
    gradients of loss_t / 3 recomputed here, stale gradients dropped), and the optimiser
    steps once. The reported parts are the means of the per-frame parts."""
    model = _model()
    events: list[str] = []
    spy = _Spy(model, events)
    predictor = training_predictor(spy, 1, "fp32", "cpu")
    B, T = 1, 3
    left, right = _images(B, seed=0, t=T)
    poses = torch.stack([_pose(tz=0.01 * t) for t in range(T)])[None]
    batch = {"left": left, "right": right, "disp": torch.full((B, T, 1, 32, 32), 2.0),
             "valid": torch.ones(B, T, 1, 32, 32, dtype=torch.bool), "T_world_cam": poses,
             "K": torch.tensor([K1], dtype=torch.float64), "baseline": torch.tensor([0.2], dtype=torch.float64)}
    params = list(model.parameters())
    for p in params:  # stale gradients that zero_grad must drop
        p.grad = torch.full_like(p, 1e3)
    optimizer = _CountingOptimizer(params, events)
    scaler = torch.amp.GradScaler("cpu", enabled=False)
    parts = train_step(spy, predictor, batch, optimizer, scaler, LossConfig(), grad_clip=1e9)

    assert events == ["zero_grad", "forward", "forward", "forward", "step"]
    assert spy.calls[0][0] is None  # frame 0: no temporal input (WTA)
    for t, temporal in ((1, spy.calls[1][0]), (2, spy.calls[2][0])):
        prev = spy.calls[t - 1][1]
        assert temporal is not None, f"frame {t} got no temporal input"
        assert not temporal.disp_q.requires_grad and not temporal.fmap1.requires_grad
        assert not any(n.requires_grad for n in temporal.net_list) and len(temporal.net_list) == 3
        assert torch.equal(temporal.disp_q, prev.disp_q) and torch.equal(temporal.fmap1, prev.fmap1)
        assert all(torch.equal(a, b) for a, b in zip(temporal.net_list, prev.net_list))
        # relative pose to the previous frame: 1 cm along -z (the camera moved 1 cm along +z)
        want = torch.eye(4)
        want[2, 3] = -0.01
        assert torch.allclose(temporal.T_cur_prev[0], want, atol=1e-6)
    assert not torch.equal(spy.calls[2][0].disp_q, spy.calls[0][1].disp_q)  # frame 2 uses frame 1, not frame 0
    assert spy.calls[1][1].fell_back is False and spy.calls[2][1].fell_back is False

    # the same frames again, by hand: state chained, loss / T per frame
    ref_grads = [torch.zeros_like(p) for p in params]
    per_frame = []
    state = predictor.init_state()
    for t in range(T):
        pred, state = predictor.step(left[:, t], right[:, t], state, batch["K"], batch["baseline"], poses[:, t],
                                     grad=True)
        loss, p_t = frame_loss(pred.aux, batch["disp"][:, t], batch["valid"][:, t], LossConfig())
        per_frame.append(p_t)
        for acc, g in zip(ref_grads, torch.autograd.grad(loss / T, params, allow_unused=True)):
            if g is not None:
                acc += g
    for key in ("total", "cv", "dc", "dsr", "gdp", "gsr", "gdp_grad", "epe"):
        assert parts[key] == pytest.approx(sum(p[key] for p in per_frame) / T, rel=1e-5, abs=1e-7), key
    assert len({round(p["total"], 6) for p in per_frame}) == T  # three different frame losses
    for p, g in zip(params, ref_grads):
        got = torch.zeros_like(p) if p.grad is None else p.grad
        assert torch.allclose(got, g, rtol=1e-4, atol=1e-6)
    assert parts["grad_norm"] == pytest.approx(float(torch.linalg.vector_norm(torch.stack(
        [torch.linalg.vector_norm(g) for g in ref_grads]))), rel=1e-4)
    assert parts["skipped"] == 0.0


# ----------------------------------------------------------------------------- item 2b: after a fallback


def test_frame_after_an_inference_fallback_runs_temporally_from_the_fallback_state() -> None:
    """Inference (min_coverage 0.2): frame 1 is a scene cut (new images, camera turned
    round): coverage 0, it falls back. Frame 2 moves 1 cm forward from frame 1's pose: it
    runs temporally (coverage 1.0) from frame 1's state -- disp_q, fmap1, hidden states
    and pose -- not frame 0's."""
    spy = _Spy(_model(train_mode=False))
    predictor = Predictor(spy, iters=1, precision="fp32", device="cpu")
    assert predictor.min_coverage == 0.2
    (l0, r0), (l1, r1) = _images(1, seed=1), _images(1, seed=2)
    K, bl = torch.tensor([K1]), torch.tensor([0.2])
    p0, s0 = predictor.step(l0, r0, predictor.init_state(), K, bl, _pose()[None])
    p1, s1 = predictor.step(l1, r1, s0, K, bl, _pose(math.pi)[None])
    p2, s2 = predictor.step(l1, r1, s1, K, bl, _pose(math.pi, 0.01)[None])
    assert (p0.temporal, p0.fell_back, p0.coverage) == (False, False, None)
    assert (p1.temporal, p1.fell_back, p1.coverage, s1.fallbacks) == (False, True, 0.0, 1)
    assert (p2.temporal, p2.fell_back, p2.coverage, s2.fallbacks) == (True, False, 1.0, 1)
    assert p2.aux["sparse_mask"].mean().item() == 1.0

    t2, out1, out0 = spy.calls[2][0], spy.calls[1][1], spy.calls[0][1]
    assert torch.equal(t2.disp_q, out1.disp_q) and torch.equal(t2.fmap1, out1.fmap1)
    assert all(torch.equal(a, b) for a, b in zip(t2.net_list, out1.net_list))
    assert not torch.equal(out1.disp_q, out0.disp_q)  # frame 0's state would be told apart
    want = torch.eye(4)
    want[2, 3] = 0.01  # relative to frame 1's pose: no turn (frame 0's would be a half turn)
    assert torch.allclose(t2.T_cur_prev[0], want, atol=1e-6)


# ----------------------------------------------------------------------------- item 2c: detached mask


def test_dsr_upsampling_uses_the_detached_mask_and_gdp_the_live_one() -> None:
    """With dual-space refinement both full-resolution lists are upsampled with the same
    mask values, but the L_dsr list (``disp_up_iters``) through a detached copy: the mask
    head gets no gradient from L_dsr alone (the rest of the network does), a nonzero one
    from L_gdp alone; through ``frame_loss`` too (every weight but L_dsr's set to 0)."""
    model = _model()
    left, right = _images(1, seed=0)
    out = model(left, right, iters=2)
    aux = out.aux
    for i in range(2):
        assert torch.allclose(aux["disp_up_iters"][i], convex_upsample(aux["disp_q_iters"][i], aux["up_masks"][i], 4))
        assert torch.allclose(aux["refined_up_iters"][i],
                              convex_upsample(aux["refined_iters"][i], aux["up_masks"][i], 4))
    gt = torch.full((1, 1, 32, 32), 2.0)
    valid = torch.ones_like(gt, dtype=torch.bool)
    w = iteration_weights(2, 0.9)
    l_dsr = sum(wi * masked_l1(d, gt, valid) for wi, d in zip(w, aux["disp_up_iters"]))
    l_gdp = sum(wi * 1.2 * masked_l1(d, gt, valid) for wi, d in zip(w, aux["refined_up_iters"]))
    mask_head = list(model.propagation.mask.parameters())
    others = list(model.update_block.parameters())

    def norm(loss: torch.Tensor, ps: list[torch.nn.Parameter]) -> float:
        grads = torch.autograd.grad(loss, ps, retain_graph=True, allow_unused=True)
        return sum(0.0 if g is None else float(g.abs().sum()) for g in grads)

    assert norm(l_dsr, mask_head) == 0.0
    assert norm(l_dsr, others) > 1e-6
    assert norm(l_gdp, mask_head) > 1e-3
    only_dsr = LossConfig(lambda_dc=0.0, lambda_gdp=0.0, lambda_cv=0.0, lambda_grad=0.0)
    loss, parts = frame_loss(aux, gt, valid, only_dsr)
    assert parts["dsr"] == pytest.approx(float(l_dsr.detach()), rel=1e-6)
    assert norm(loss, mask_head) == 0.0
    loss, _ = frame_loss(aux, gt, valid, LossConfig(lambda_dc=0.0, lambda_cv=0.0, lambda_grad=0.0))
    assert norm(loss, mask_head) == pytest.approx(norm(l_gdp, mask_head), rel=1e-4)


# ----------------------------------------------------------------------------- item 2d: N iterations


def test_n_iterations_give_n_entries_and_weights_gamma_to_the_n_minus_i() -> None:
    """``iters = 3`` through the training predictor: 3 entries in every per-iteration list
    the loss reads; the loss weighs iteration i (1-based) by γ^(3-i) -- with γ = 0.5:
    0.25, 0.5, 1 for L_dsr and L_gdp (times 1.2) -- recomputed here from the lists."""
    predictor = training_predictor(_model(), 3, "fp32", "cpu")
    left, right = _images(1, seed=0)
    pred, _ = predictor.step(left, right, predictor.init_state(), grad=True)
    aux = pred.aux
    for key in ("disp_q_iters", "refined_iters", "delta_flow_iters", "grad_iters", "disp_up_iters",
                "refined_up_iters", "up_masks"):
        assert len(aux[key]) == 3, key
    assert iteration_weights(3, 0.5) == [0.25, 0.5, 1.0]
    assert iteration_weights(3, 0.9) == pytest.approx([0.81, 0.9, 1.0])
    assert iteration_weights(5, 0.9) == pytest.approx([0.6561, 0.729, 0.81, 0.9, 1.0])

    gt = torch.full((1, 1, 32, 32), 2.0)
    valid = torch.ones_like(gt, dtype=torch.bool)
    _, parts = frame_loss(aux, gt, valid, LossConfig(gamma=0.5))
    dsr = [float(masked_l1(d.detach(), gt, valid)) for d in aux["disp_up_iters"]]
    gdp = [float(masked_l1(d.detach(), gt, valid)) for d in aux["refined_up_iters"]]
    assert parts["dsr"] == pytest.approx(0.25 * dsr[0] + 0.5 * dsr[1] + 1.0 * dsr[2], rel=1e-6)
    assert parts["gdp"] == pytest.approx(1.2 * (0.25 * gdp[0] + 0.5 * gdp[1] + 1.0 * gdp[2]), rel=1e-6)
    # the per-iteration errors differ enough that another weighting would be seen
    assert parts["dsr"] != pytest.approx(1.0 * dsr[0] + 0.5 * dsr[1] + 0.25 * dsr[2], rel=1e-3)
    assert parts["dsr"] != pytest.approx(sum(dsr), rel=1e-3)
