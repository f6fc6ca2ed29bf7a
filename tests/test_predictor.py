"""Online predictor on a tiny real TC-Stereo network: state as a value, modes, fallback,
padding and pose plumbing, precision and grad modes."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.predictor import (
    FrameInput,
    Predictor,
    StreamState,
    cpu_has_fast_bf16,
    resolve_precision,
)

H, W = 32, 48
TINY = ModelConfig(
    hidden_dims=(16, 16, 16),
    encoder_dims=(16, 16, 16),
    feature_dim=32,
    motion_dim=16,
    grad_context_dim=8,
    completion_dim=8,
)
K = torch.tensor([[[40.0, 0.0, 23.5], [0.0, 40.0, 15.5], [0.0, 0.0, 1.0]]])
BASELINE = torch.tensor([0.2])


def _model():
    from tcstereo_cli.model.tcstereo import TCStereo

    torch.manual_seed(0)
    return TCStereo(TINY).eval()


@pytest.fixture(scope="module")
def predictor() -> Predictor:
    return Predictor(_model(), iters=1, precision="fp32", device="cpu")


def _pose(tx: float = 0.0, yaw: float = 0.0) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
    T[0, 3] = tx
    return T[None]


def _stream(seed: int, n: int = 3) -> list[FrameInput]:
    gen = torch.Generator().manual_seed(seed)
    base = torch.rand(1, 3, H, W + 8 * n, generator=gen) * 255
    frames = []
    for k in range(n):
        left = base[..., 2 * k : 2 * k + W]
        right = torch.roll(left, shifts=-3, dims=-1)  # about 3 px disparity
        frames.append(FrameInput(left.clone(), right.clone(), K, BASELINE, _pose(tx=0.01 * k)))
    return frames


def _run(predictor: Predictor, frames: list[FrameInput]) -> list[torch.Tensor]:
    return [pred.disparity for pred, _ in predictor.run(frames)]


def test_run_equals_manual_steps(predictor):
    frames = _stream(1)
    state = predictor.init_state()
    manual = []
    for f in frames:
        pred, state = predictor.step(f.left, f.right, state, f.K, f.baseline, f.T_world_cam)
        manual.append(pred.disparity)
    for a, b in zip(_run(predictor, frames), manual):
        assert torch.equal(a, b)
    assert state.frame_index == 3 and state.image_size == (H, W)


def test_interleaved_streams_equal_separate_runs(predictor):
    a, b = _stream(2), _stream(3)
    sep_a, sep_b = _run(predictor, a), _run(predictor, b)
    sa, sb = predictor.init_state(), predictor.init_state()
    for k in range(3):
        pa, sa = predictor.step(a[k].left, a[k].right, sa, K, BASELINE, a[k].T_world_cam)
        pb, sb = predictor.step(b[k].left, b[k].right, sb, K, BASELINE, b[k].T_world_cam)
        assert torch.equal(pa.disparity, sep_a[k])
        assert torch.equal(pb.disparity, sep_b[k])
    assert not torch.equal(sep_a[1], sep_b[1])


def test_state_is_an_immutable_value(predictor):
    f0, f1 = _stream(4, 2)
    _, s1 = predictor.step(f0.left, f0.right, predictor.init_state(), K, BASELINE, f0.T_world_cam)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s1.frame_index = 7  # type: ignore[misc]
    p1, s2 = predictor.step(f1.left, f1.right, s1, K, BASELINE, f1.T_world_cam)
    p1_again, _ = predictor.step(f1.left, f1.right, s1, K, BASELINE, f1.T_world_cam)
    assert s1.frame_index == 1 and s2.frame_index == 2
    assert torch.equal(p1.disparity, p1_again.disparity)
    assert p1.temporal and not p1.fell_back
    assert s2.T_world_cam.dtype == torch.float64 and not s2.disp_q.requires_grad
    # the prediction has storage of its own: changing it in place left the next frame 0.674 px off
    p2, s3 = predictor.step(f1.left, f1.right, s1, K, BASELINE, f1.T_world_cam)
    p2.disp_q.clamp_(max=0.0)
    p3, _ = predictor.step(f0.left, f0.right, s3, K, BASELINE, f0.T_world_cam)
    p3_ref, _ = predictor.step(f0.left, f0.right, s2, K, BASELINE, f0.T_world_cam)
    assert torch.equal(p3.disparity, p3_ref.disparity)


def test_temporal_frame_uses_the_previous_state(predictor):
    f0, f1 = _stream(5, 2)
    _, s1 = predictor.step(f0.left, f0.right, predictor.init_state(), K, BASELINE, f0.T_world_cam)
    temporal, _ = predictor.step(f1.left, f1.right, s1, K, BASELINE, f1.T_world_cam)
    fresh, _ = predictor.step(f1.left, f1.right, predictor.init_state(), K, BASELINE, f1.T_world_cam)
    assert temporal.temporal and temporal.coverage is not None and temporal.coverage > 0.5
    assert not torch.allclose(temporal.disparity, fresh.disparity)


def test_no_pose_runs_single_frame(predictor):
    f0, f1 = _stream(6, 2)
    _, s1 = predictor.step(f0.left, f0.right, predictor.init_state(), K, BASELINE, f0.T_world_cam)
    no_pose, s2 = predictor.step(f1.left, f1.right, s1, K, BASELINE, None)
    fresh, _ = predictor.step(f1.left, f1.right, predictor.init_state(), None, None, None)
    assert not no_pose.temporal and no_pose.coverage is None and not no_pose.fell_back
    assert torch.equal(no_pose.disparity, fresh.disparity)
    # The next frame has a pose but this one had none: still single-frame.
    nxt, _ = predictor.step(f1.left, f1.right, s2, K, BASELINE, f1.T_world_cam)
    assert not nxt.temporal and s2.T_world_cam is None


def test_single_frame_option_ignores_poses():
    single = Predictor(_model(), iters=1, precision="fp32", device="cpu", single_frame=True)
    preds = [p for p, _ in single.run(_stream(7))]
    assert not any(p.temporal for p in preds)


def test_a_network_without_the_temporal_path_is_not_reported_temporal():
    """A config with ``temporal=False`` (the RAFT-Stereo baseline, ablations) ignores the previous
    frame, yet its frames with poses were reported temporal (run.json said so, and ``--resume``
    replayed every frame for it)."""
    from tcstereo_cli.methods.tcstereo import TCStereoMethod
    from tcstereo_cli.model.tcstereo import TCStereo

    torch.manual_seed(0)
    plain = Predictor(TCStereo(dataclasses.replace(TINY, temporal=False)).eval(), iters=1, precision="fp32",
                      device="cpu")
    preds = [p for p, _ in plain.run(_stream(7))]
    assert [p.temporal for p in preds] == [False] * 3 and [p.item_temporal for p in preds] == [(False,)] * 3
    assert not plain.uses_past and not TCStereoMethod(plain, {"preset": None}).temporal
    assert Predictor(_model(), iters=1, precision="fp32", device="cpu").uses_past


def test_fallback_on_a_scene_cut(predictor):
    f0, f1 = _stream(8, 2)
    _, s1 = predictor.step(f0.left, f0.right, predictor.init_state(), K, BASELINE, _pose())
    # The camera turns round: every previous point is behind it, nothing lands in view.
    cut, s2 = predictor.step(f1.left, f1.right, s1, K, BASELINE, _pose(yaw=math.pi))
    fresh, _ = predictor.step(f1.left, f1.right, predictor.init_state(), K, BASELINE, None)
    assert cut.fell_back and not cut.temporal
    assert cut.coverage is not None and cut.coverage < 0.2
    assert s2.fallbacks == 1 and s2.T_world_cam is not None
    assert torch.allclose(cut.disparity, fresh.disparity, atol=1e-5)


class _Spy(torch.nn.Module):
    """Wraps a model and records the arguments of each forward call."""

    def __init__(self, model):
        super().__init__()
        self.model = model
        self.calls: list[dict] = []

    def forward(self, left, right, temporal=None, iters=5, min_coverage=0.0):
        self.calls.append({"shape": tuple(left.shape), "temporal": temporal, "iters": iters, "min_coverage": min_coverage})
        return self.model(left, right, temporal=temporal, iters=iters, min_coverage=min_coverage)


def test_padding_shifts_the_principal_point_and_pose_is_relative():
    spy = _Spy(_model())
    pred_ = Predictor(spy, iters=1, precision="fp32", device="cpu", min_coverage=0.3)
    gen = torch.Generator().manual_seed(9)
    left = torch.rand(1, 3, 30, 50, generator=gen) * 255  # pads to 32 x 64: left 7, top 1
    T0, T1 = _pose(tx=0.1), _pose(tx=0.12, yaw=0.02)
    p0, s1 = pred_.step(left, left, pred_.init_state(), K, BASELINE, T0)
    p1, _ = pred_.step(left, left, s1, K, BASELINE, T1)
    assert p0.disparity.shape == p1.disparity.shape == (1, 1, 30, 50)
    assert spy.calls[0]["shape"] == (1, 3, 32, 64) and spy.calls[0]["temporal"] is None
    assert spy.calls[0]["min_coverage"] == 0.0 and spy.calls[1]["min_coverage"] == 0.3
    t = spy.calls[1]["temporal"]
    assert torch.allclose(t.K, torch.tensor([[[40.0, 0.0, 30.5], [0.0, 40.0, 16.5], [0.0, 0.0, 1.0]]]))
    expected = torch.linalg.inv(T1) @ T0  # previous camera -> current camera
    assert torch.allclose(t.T_cur_prev.double(), expected, atol=1e-6)
    assert t.T_cur_prev.dtype == torch.float32 and t.disp_q.shape == (1, 1, 8, 16)


def test_precision_choice_and_bf16_autocast():
    assert resolve_precision("auto", torch.device("cpu")) == ("bf16" if cpu_has_fast_bf16() else "fp32")
    assert resolve_precision("fp16", torch.device("cpu")) == "fp16"
    with pytest.raises(ValueError, match="precision"):
        resolve_precision("int8", torch.device("cpu"))
    model = _model()
    f = _stream(10, 1)[0]
    fp32, _ = Predictor(model, iters=2, precision="fp32", device="cpu").step(f.left, f.right, StreamState())
    bf16, _ = Predictor(model, iters=2, precision="bf16", device="cpu").step(f.left, f.right, StreamState())
    assert bf16.disparity.dtype == torch.float32 and torch.isfinite(bf16.disparity).all()
    assert not torch.equal(bf16.disparity, fp32.disparity)  # autocast really ran
    assert (bf16.disparity - fp32.disparity).abs().median().item() < 0.5


def test_grad_mode_for_training():
    model = _model().train()
    pred_ = Predictor(model, iters=1, precision="fp32", device="cpu", channels_last=False)
    frames = _stream(11, 2)
    state = pred_.init_state()
    for f in frames:
        pred, state = pred_.step(f.left, f.right, state, K, BASELINE, f.T_world_cam, grad=True)
        assert pred.disparity.requires_grad
        pred.disparity.mean().backward()
        assert all(t is not None for t in (state.disp_q, state.fmap1))
        assert not state.disp_q.requires_grad and not any(n.requires_grad for n in state.net_list)
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_bad_inputs_raise(predictor):
    f = _stream(12, 1)[0]
    with pytest.raises(ValueError, match=r"left: expected a tensor of shape \[\*, 3, \*, \*\], got \(3, 32, 48\)"):
        predictor.step(f.left[0], f.right, predictor.init_state())
    _, s1 = predictor.step(f.left, f.right, predictor.init_state(), K, BASELINE, f.T_world_cam)
    with pytest.raises(ValueError, match="differs from this stream"):
        predictor.step(f.left[..., :32], f.right[..., :32], s1)
    with pytest.raises(ValueError, match="needs K and baseline"):
        predictor.step(f.left, f.right, s1, None, None, f.T_world_cam)
    # pixel values: RGB in [0, 255]
    nan = f.right.clone()
    nan[0, 1, 2, 3] = float("nan")
    with pytest.raises(ValueError, match="right: the image holds NaN or infinite values"):
        predictor.step(f.left, nan, predictor.init_state())
    with pytest.raises(ValueError, match=r"left: RGB values must be in \[0, 255\], got 0\.\.4095"):
        predictor.step(torch.full_like(f.left, 4095.0).index_fill_(3, torch.tensor([0]), 0.0), f.right,
                       predictor.init_state())
    with pytest.warns(UserWarning, match=r"left: the image's values are at most 0\.5; step takes RGB in \[0, 255\]"):
        predictor.step(torch.full_like(f.left, 0.5), f.right, predictor.init_state())


def _has_cxx() -> bool:
    import shutil

    return any(shutil.which(c) for c in ("c++", "g++", "clang++"))


@pytest.mark.skipif(not _has_cxx(), reason="torch.compile (inductor) needs a C++ compiler")
def test_compiled_predictor_matches_eager():
    """Both paths (frame 0 WTA, then temporal) through the compiled parts agree with eager in fp32."""
    frames = _stream(5, n=2)
    eager = Predictor(_model(), iters=2, precision="fp32", device="cpu")
    compiled = Predictor(_model(), iters=2, precision="fp32", device="cpu", compile=True)
    assert compiled.describe()["compile"] is True and eager.describe()["compile"] is False
    for (a, _), (b, _) in zip(eager.run(frames), compiled.run(frames)):
        assert a.temporal == b.temporal
        torch.testing.assert_close(b.disparity, a.disparity, atol=1e-3, rtol=1e-4)
    with pytest.raises(ValueError, match="inference"):
        compiled.step(frames[0].left, frames[0].right, compiled.init_state(), grad=True)


def test_compile_failure_is_one_line():
    import torch._dynamo.exc as dynamo_exc

    from tcstereo_cli.errors import TcstereoError
    from tcstereo_cli.model.predictor import _compiled_calls

    with pytest.raises(TcstereoError) as info:
        with _compiled_calls(True):
            raise dynamo_exc.TorchDynamoException("InvalidCxxCompiler: No working C++ compiler found\nlong trace")
    assert str(info.value) == (
        "tcstereo: --compile failed (InvalidCxxCompiler: No working C++ compiler found); run without --compile"
    )
    with pytest.raises(KeyError):  # other errors pass through untouched
        with _compiled_calls(True):
            raise KeyError("x")
