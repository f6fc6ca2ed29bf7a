"""Every preset and ablation setting: forward + backward on a tiny 2-frame clip, no NaNs.

The wide presets run with their channel widths narrowed (switches, levels, resolution,
correlation and iteration logic unchanged) to keep the suite fast on a shared CPU; the
official widths are exercised by ``test_tcstereo_vector.py``. ``fast`` runs as is.
"""

from dataclasses import replace

import pytest
import torch

from tcstereo_cli.model.registry import PRESETS, available_presets, get_config, get_preset
from tcstereo_cli.model.tcstereo import TCStereo, TemporalInput

H, W = 64, 96
NARROW = dict(encoder_dims=(16, 16, 16), feature_dim=32, motion_dim=16, grad_context_dim=8,
              completion_dim=8, refine_dim=8)


def _test_config(name):
    cfg = get_config(name)
    if name == "fast":
        return cfg
    return replace(cfg, hidden_dims=(16,) * cfg.n_gru_layers, **NARROW)


def _clip():
    g = torch.Generator().manual_seed(0)
    left = torch.rand(2, 1, 3, H, W, generator=g) * 255
    right = torch.roll(left, shifts=-3, dims=-1)
    K = torch.tensor([[[60.0, 0, 48], [0, 60, 32], [0, 0, 1]]])
    T = torch.eye(4)[None].clone()
    T[0, 2, 3] = -0.05  # camera moved 5 cm forward
    return left, right, K, T


def test_registry_contents():
    names = available_presets()
    assert names[:3] == ["official", "fast", "raft_baseline"]
    assert [n for n in names if n.startswith("ablation_")] == [f"ablation_{c}" for c in "ABCDEFGHI"]
    switches = {c: tuple(getattr(get_config(f"ablation_{c}"), s) for s in ("temporal", "state_fusion", "tdc", "dual_space"))
                for c in "ABCDEFGHI"}
    assert switches["A"] == switches["B"] == (False, False, False, False)
    assert switches["C"] == (True, False, False, False)
    assert switches["D"] == (True, True, False, False)
    assert switches["E"] == (True, True, True, False)
    assert switches["F"] == (True, True, False, True)
    assert switches["G"] == switches["H"] == (True, True, True, True)
    assert switches["I"] == (False, True, True, True)
    assert get_config("ablation_B").iters == 32 and get_config("ablation_A").iters == 5
    assert get_preset("ablation_H").train_clip_length == 4 and get_preset("ablation_G").train_clip_length == 2
    assert get_config("ablation_G") == get_config("official")
    fast = get_config("fast")
    assert (fast.n_downsample, fast.n_gru_layers, fast.factor) == (3, 2, 8)
    with pytest.raises(KeyError, match="official"):
        get_preset("nope")


def test_baseline_has_no_method_modules():
    names = {n for n, _ in TCStereo(get_config("raft_baseline")).named_children()}
    assert {"completion", "state_fusion", "gradient_refiner", "propagation", "state_updater"}.isdisjoint(names)
    assert "mask_head" in names


@pytest.mark.parametrize("name", list(PRESETS))
def test_forward_backward_two_frames(name):
    torch.manual_seed(0)
    cfg = _test_config(name)
    model = TCStereo(cfg).train()
    left, right, K, T = _clip()
    out0 = model(left[0], right[0], None, iters=2)
    temporal = TemporalInput(out0.disp_q, out0.net_list, out0.fmap1, T, K, torch.tensor([0.25]))
    out1 = model(left[1], right[1], temporal, iters=2)
    h, w = H // cfg.factor, W // cfg.factor
    assert out1.disp.shape == (1, 1, H, W) and out1.disp_q.shape == (1, 1, h, w)
    aux = out1.aux
    assert len(aux["disp_up_iters"]) == len(aux["refined_up_iters"]) == 2
    assert aux["refined_up_iters"][-1].shape == (1, 1, H, W)
    assert aux["cost_volume"].shape == (1, w, h, w)
    assert (out1.coverage is not None) == cfg.temporal
    if cfg.dual_space:
        assert aux["grad_iters"][0].shape == (1, 2, h, w)
    loss = sum(x.abs().mean() for x in aux["refined_up_iters"] + aux["disp_up_iters"])
    if cfg.tdc:
        loss = loss + aux["disp_init"].abs().mean() + aux["disp_mono"].abs().mean()
    loss.backward()
    for t in [out1.disp, out1.disp_q, *out1.net_list]:
        assert torch.isfinite(t).all()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert model.update_block.delta_head.conv2.weight.grad.abs().sum() > 0


def test_fallback_when_coverage_is_too_low():
    torch.manual_seed(0)
    model = TCStereo(get_config("fast")).eval()
    left, right, K, T = _clip()
    with torch.no_grad():
        out0 = model(left[0], right[0])
        far = T.clone()
        far[0, 0, 3] = -1e4  # a jump that moves every point out of view
        temporal = TemporalInput(out0.disp_q, out0.net_list, out0.fmap1, far, K, torch.tensor([0.25]))
        out1 = model(left[1], right[1], temporal, min_coverage=0.2)
        plain = model(left[1], right[1])
    assert out1.fell_back and out1.coverage.item() < 0.2
    assert torch.equal(out1.disp, plain.disp)


def test_bf16_autocast_and_channels_last():
    torch.manual_seed(0)
    model = TCStereo(get_config("fast")).eval()
    left, right, _, _ = _clip()
    with torch.no_grad():
        ref = model(left[0], right[0])
        with torch.autocast("cpu", dtype=torch.bfloat16):
            half = model(left[0], right[0])
        model = model.to(memory_format=torch.channels_last)
        cl = model(left[0], right[0])
    assert half.disp.dtype == torch.float32 and torch.isfinite(half.disp).all()
    assert half.aux["cost_volume"].dtype == torch.float32
    assert (half.disp - ref.disp).abs().mean() < 0.1 * (ref.disp.abs().mean() + 1)
    assert torch.allclose(cl.disp, ref.disp, atol=1e-3)
