"""Softmax splatting, forward warp and hidden-state backward warp.

Reference unit vectors, float64 gradchecks, identity / pure-translation poses and
hand-worked splatting cases.
"""

from __future__ import annotations

import math

import pytest
import torch

from tcstereo_cli.geometry.warp import (
    backward_grids,
    forward_warp,
    invert_rigid,
    scale_intrinsics,
    softsplat,
    warp_hidden_states,
)


def _K(fx: float, cx: float, cy: float, dtype=torch.float32) -> torch.Tensor:
    return torch.tensor([[[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]]], dtype=dtype)


def _rot_y(a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# ---------------------------------------------------------------- reference vectors


def test_softsplat_matches_reference(compat_vector):
    out, mask = softsplat(
        compat_vector["unit/softsplat/in"],
        compat_vector["unit/softsplat/flow"],
        compat_vector["unit/softsplat/metric"],
        compat_vector["unit/softsplat/valid"],
    )
    assert torch.equal(mask, compat_vector["unit/softsplat/mask"])
    assert (out - compat_vector["unit/softsplat/out"]).abs().max() <= 1e-5


# The warp vectors are fp32 results, and where the splatting's normaliser is small the
# rounding shows: the reference's warped features are up to 3.5e-5 and its warped disparity
# up to 6.9e-5 from the fp64 result of the same inputs (our warp run in float64). Agreement
# closer than that is agreement in rounding: on an AVX-512 CPU our fp32 warp came within
# 1e-5, on an AVX2-only one 3.1e-5 (features) and 1.8e-5 (hidden states). So these vectors
# are held to 1e-4, in fp32 and in fp64; the masks stay exact.
WARP_TOL = 1e-4


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_forward_warp_matches_reference(compat_vector, dtype):
    p = "unit/warp/"
    assert torch.allclose(compat_vector[p + "T_cur"] @ invert_rigid(compat_vector[p + "T_prev"]), compat_vector[p + "relative_T"])
    disp, feats, mask = forward_warp(
        *(compat_vector[p + k].to(dtype) for k in ("disp_prev", "fmap_prev", "relative_T", "K_scaled", "baseline"))
    )
    assert torch.equal(mask.float(), compat_vector[p + "warped_mask"])
    assert mask.float().mean().item() == pytest.approx(0.875)
    assert (disp - compat_vector[p + "warped_disp"]).abs().max() <= WARP_TOL
    assert (feats - compat_vector[p + "warped_fmap"]).abs().max() <= WARP_TOL


def test_backward_grid_and_hidden_warp_match_reference(compat_vector):
    grids = backward_grids(
        compat_vector["unit/bgrid/disp_cur"],
        compat_vector["unit/bgrid/relative_T_cur_to_prev"],
        compat_vector["unit/warp/K_scaled"],
        compat_vector["unit/warp/baseline"],
        levels=3,
    )
    assert [tuple(g.shape) for g in grids] == [(1, 2, 24, 40), (1, 2, 12, 20), (1, 2, 6, 10)]
    assert (grids[0] - compat_vector["unit/bgrid/grid"]).abs().max() <= 1e-5
    warped = warp_hidden_states([compat_vector[f"unit/bgrid/net_prev/{l}"] for l in range(3)], grids)
    for level in range(3):
        assert (warped[level] - compat_vector[f"unit/bgrid/net_warped/{level}"]).abs().max() <= WARP_TOL


# ---------------------------------------------------------------- hand-worked splatting


def _one_pixel_case(h=4, w=4):
    feats = torch.zeros(1, 1, h, w)
    flow = torch.zeros(1, 2, h, w)
    metric = torch.zeros(1, 1, h, w)
    valid = torch.zeros(1, 1, h, w)
    return feats, flow, metric, valid


def test_fractional_landing_splits_by_bilinear_weights():
    feats, flow, metric, valid = _one_pixel_case()
    # Source A (value 0) at (1, 1) stays; source B (value 1) at (0, 0) lands at (1.25, 1.5).
    valid[0, 0, 1, 1] = 1.0
    feats[0, 0, 0, 0], valid[0, 0, 0, 0] = 1.0, 1.0
    flow[0, 0, 0, 0], flow[0, 1, 0, 0] = 1.25, 1.5
    out, mask = softsplat(feats, flow, metric, valid)
    # B's bilinear weights: (1,1) 0.375, (2,1) 0.125, (1,2) 0.375, (2,2) 0.125.
    assert out[0, 0, 1, 1].item() == pytest.approx(0.375 / 1.375)
    assert out[0, 0, 1, 2].item() == pytest.approx(1.0)  # (x=2, y=1): only B
    assert out[0, 0, 2, 1].item() == pytest.approx(1.0)
    expected_mask = torch.zeros(4, 4)
    expected_mask[1:3, 1:3] = 1.0
    assert torch.equal(mask[0, 0], expected_mask)


def test_low_weight_is_attenuated_not_renormalised():
    feats, flow, metric, valid = _one_pixel_case()
    feats[0, 0, 0, 0], valid[0, 0, 0, 0] = 1.0, 1.0
    flow[0, 0, 0, 0], flow[0, 1, 0, 0] = 1.25, 1.5
    metric[0, 0, 0, 0] = math.log(1e-8)  # a = 1e-8, so S = b * 1e-8 < 1e-7 everywhere
    out, mask = softsplat(feats, flow, metric, valid)
    # out = b * 1e-8 / 1e-7 = 0.1 b, but the mask is still 1.
    assert out[0, 0, 1, 1].item() == pytest.approx(0.0375, rel=1e-5)
    assert out[0, 0, 1, 2].item() == pytest.approx(0.0125, rel=1e-5)
    assert out[0, 0, 2, 2].item() == pytest.approx(0.0125, rel=1e-5)
    assert mask[0, 0, 1:3, 1:3].eq(1).all()


def test_two_sources_on_one_target_softmax_by_metric():
    feats, flow, metric, valid = _one_pixel_case()
    # A at (0, 2), value 1, metric 2; B at (3, 2), value 5, metric 0; both land exactly on (2, 2).
    feats[0, 0, 2, 0], metric[0, 0, 2, 0], valid[0, 0, 2, 0], flow[0, 0, 2, 0] = 1.0, 2.0, 1.0, 2.0
    feats[0, 0, 2, 3], metric[0, 0, 2, 3], valid[0, 0, 2, 3], flow[0, 0, 2, 3] = 5.0, 0.0, 1.0, -1.0
    out, mask = softsplat(feats, flow, metric, valid)
    e2 = math.exp(2.0)
    assert out[0, 0, 2, 2].item() == pytest.approx((e2 * 1.0 + 5.0) / (e2 + 1.0))
    # Integer landings give zero weight to the other corners: only the target is covered.
    assert mask.sum().item() == 1.0 and mask[0, 0, 2, 2].item() == 1.0


def test_invalid_out_of_image_and_non_finite_sources_contribute_nothing():
    feats, flow, metric, valid = _one_pixel_case()
    feats.fill_(7.0)
    valid[0, 0, 0, 0] = 1.0
    flow[0, 0, 0, 0] = float("nan")  # non-finite target
    valid[0, 0, 3, 3] = 1.0
    flow[0, 0, 3, 3] = 5.0  # lands outside the image
    out, mask = softsplat(feats, flow, metric, valid)  # every other source has valid = 0
    assert mask.sum().item() == 0.0
    assert out.abs().sum().item() == 0.0


def test_softsplat_gradcheck_float64():
    gen = torch.Generator().manual_seed(3)
    b, c, h, w = 1, 2, 4, 5
    feats = torch.randn(b, c, h, w, generator=gen, dtype=torch.float64, requires_grad=True)
    # Keep targets away from integer coordinates (where the corner choice jumps).
    frac = 0.2 + 0.6 * torch.rand(b, 2, h, w, generator=gen, dtype=torch.float64)
    whole = torch.randint(-1, 2, (b, 2, h, w), generator=gen).to(torch.float64)
    flow = (whole + frac).requires_grad_(True)
    metric = torch.randn(b, 1, h, w, generator=gen, dtype=torch.float64, requires_grad=True)
    valid = (torch.rand(b, 1, h, w, generator=gen) > 0.2).to(torch.float64)
    assert torch.autograd.gradcheck(lambda f, fl, m: softsplat(f, fl, m, valid)[0], (feats, flow, metric))


def test_memory_layout_does_not_change_the_splat():
    """Autocast runs hand in channels_last features; the result must equal the contiguous one."""
    gen = torch.Generator().manual_seed(5)
    b, c, h, w = 2, 5, 6, 7
    feats = torch.randn(b, c, h, w, generator=gen)
    flow = 2.0 * torch.randn(b, 2, h, w, generator=gen)
    metric = torch.randn(b, 1, h, w, generator=gen)
    valid = (torch.rand(b, 1, h, w, generator=gen) > 0.2).float()
    out, mask = softsplat(feats, flow, metric, valid)
    out_cl, mask_cl = softsplat(feats.contiguous(memory_format=torch.channels_last), flow, metric, valid)
    assert torch.equal(out, out_cl) and torch.equal(mask, mask_cl)
    disp = 1.0 + 3.0 * torch.rand(b, 1, h, w, generator=gen)
    T = torch.eye(4).repeat(b, 1, 1)
    T[:, 0, 3] = 0.05
    K = _K(6.0, 3.0, 2.5).repeat(b, 1, 1)
    base = torch.full((b,), 0.2)
    ref = forward_warp(disp, feats, T, K, base)
    got = forward_warp(disp, feats.contiguous(memory_format=torch.channels_last), T, K, base)
    for r, g in zip(ref, got):
        assert torch.equal(r, g)


# ---------------------------------------------------------------- forward warp


@pytest.mark.parametrize("dtype, atol", [(torch.float64, 1e-9), (torch.float32, 1e-4)])
def test_identity_pose_forward_warp_returns_input(dtype, atol):
    # In float32 the round trip K^-1 then K lands a hair off the integer grid, so a
    # neighbour gets a ~1e-7 bilinear weight (times the softmax factor): hence 1e-4.
    gen = torch.Generator().manual_seed(0)
    disp = (1.0 + 4.0 * torch.rand(1, 1, 6, 8, generator=gen)).to(dtype)
    feats = torch.randn(1, 3, 6, 8, generator=gen).to(dtype)
    K = _K(5.0, 3.5, 2.5, dtype)
    wd, wf, mask = forward_warp(disp, feats, torch.eye(4, dtype=dtype)[None], K, torch.tensor([0.2], dtype=dtype))
    assert wd.dtype == dtype
    assert torch.equal(mask, torch.ones_like(mask))
    assert torch.allclose(wd, disp, atol=atol)
    assert torch.allclose(wf, feats, atol=atol)


def test_baseline_translation_shifts_by_disparity():
    # Constant disparity 2 px; the camera moves one baseline to the left (points move
    # +baseline along x), so the image moves 2 px to the right and depth is unchanged.
    disp = torch.full((1, 1, 3, 6), 2.0)
    feats = torch.arange(18.0).view(1, 1, 3, 6)
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = 0.5
    wd, wf, mask = forward_warp(disp, feats, T, _K(4.0, 2.5, 1.0), torch.tensor([0.5]))
    assert mask[0, 0].tolist() == [[0, 0, 1, 1, 1, 1]] * 3
    assert torch.allclose(wf[0, 0, :, 2:], feats[0, 0, :, :4], atol=1e-5)
    assert torch.allclose(wd[0, 0, :, 2:], torch.full((3, 4), 2.0), atol=1e-5)
    assert wf[0, 0, :, :2].abs().max().item() == 0.0


@pytest.mark.parametrize("metric_scale", [1.0, 0.5, 0.0])
def test_metric_scale_sets_how_much_the_nearer_source_wins(metric_scale):
    # Pure x translation keeps depth, and moves each pixel by its disparity times
    # t_x / baseline = 1: the d = 2 pixel at x = 0 and the d = 1 pixel at x = 1 both land
    # exactly on x = 2, weighted exp(scale * d) (the mean of d' cancels in the ratio).
    disp = torch.tensor([[[[2.0, 1.0, 1.0, 1.0]]]], dtype=torch.float64)  # the others land on x = 3, 4
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 0, 3] = 0.5
    wd, _, mask = forward_warp(
        disp, torch.zeros(1, 1, 1, 4, dtype=torch.float64), T, _K(4.0, 1.5, 0.0, torch.float64),
        torch.tensor([0.5], dtype=torch.float64), metric_scale=metric_scale,
    )
    w2, w1 = math.exp(2.0 * metric_scale), math.exp(1.0 * metric_scale)
    assert mask[0, 0, 0, 2].item() == 1.0
    assert wd[0, 0, 0, 2].item() == pytest.approx((2.0 * w2 + 1.0 * w1) / (w2 + w1), rel=1e-9)


def test_forward_warp_disparity_is_reprojected():
    # Moving forward by half the depth doubles the disparity; the centre pixel stays.
    disp = torch.full((1, 1, 5, 5), 1.0)  # depth = 0.5 * 2 / 1 = 1 m
    T = torch.eye(4)[None].clone()
    T[0, 2, 3] = -0.5
    wd, _, mask = forward_warp(disp, torch.zeros(1, 1, 5, 5), T, _K(2.0, 2.0, 2.0), torch.tensor([0.5]))
    assert mask[0, 0, 2, 2].item() == 1.0
    assert wd[0, 0, 2, 2].item() == pytest.approx(2.0, rel=1e-5)


def test_forward_warp_gradcheck_float64():
    gen = torch.Generator().manual_seed(1)
    disp = (2.0 + torch.rand(1, 1, 4, 5, generator=gen, dtype=torch.float64)).requires_grad_(True)
    feats = torch.randn(1, 2, 4, 5, generator=gen, dtype=torch.float64, requires_grad=True)
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, :3, :3] = _rot_y(0.03).to(torch.float64)
    T[0, :3, 3] = torch.tensor([0.013, -0.007, 0.021], dtype=torch.float64)
    K = _K(3.0, 2.1, 1.4, torch.float64)
    base = torch.tensor([0.3], dtype=torch.float64)
    fn = lambda d, f: torch.cat(forward_warp(d, f, T, K, base)[:2], dim=1)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (disp, feats))


# ---------------------------------------------------------------- backward warp


def test_identity_backward_grid_is_the_pixel_grid_and_warp_returns_input():
    h, w = 8, 10
    grids = backward_grids(torch.full((1, 1, h, w), 3.0), torch.eye(4)[None], _K(5.0, 4.5, 3.5), torch.tensor([0.1]), 2)
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    assert torch.allclose(grids[0][0], torch.stack([xs, ys]), atol=1e-4)
    # Level 1 is 0.5 * an align_corners resize of level 0: x = 0.5 * linspace(0, w-1, w/2).
    assert torch.allclose(grids[1][0, 0, 0], 0.5 * torch.linspace(0, w - 1, w // 2), atol=1e-4)
    state = torch.randn(1, 4, h, w)
    assert torch.allclose(warp_hidden_states([state], grids[:1])[0], state, atol=1e-4)


def test_points_behind_the_previous_camera_get_minus_one():
    T = torch.eye(4)[None].clone()
    T[0, :3, :3] = _rot_y(math.pi)  # previous camera looks the other way: depth < 0
    grids = backward_grids(torch.full((1, 1, 4, 4), 2.0), T, _K(3.0, 1.5, 1.5), torch.tensor([0.2]), 1)
    assert torch.equal(grids[0], torch.full((1, 2, 4, 4), -1.0))
    # Sampling at (-1, -1) is fully outside: zeros.
    out = warp_hidden_states([torch.ones(1, 2, 4, 4)], grids)[0]
    assert out.abs().max().item() == 0.0


def test_backward_warp_gradcheck_float64():
    gen = torch.Generator().manual_seed(2)
    state = torch.randn(1, 2, 5, 6, generator=gen, dtype=torch.float64, requires_grad=True)
    grid = torch.stack(
        [0.3 + 4.4 * torch.rand(1, 5, 6, generator=gen, dtype=torch.float64), 0.3 + 3.4 * torch.rand(1, 5, 6, generator=gen, dtype=torch.float64)],
        dim=1,
    ).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda s, g: warp_hidden_states([s], [g])[0], (state, grid))


# ---------------------------------------------------------------- helpers and checks


def test_invert_rigid_and_scale_intrinsics():
    T = torch.eye(4)[None].repeat(2, 1, 1)
    T[:, :3, :3] = _rot_y(0.4)
    T[:, :3, 3] = torch.tensor([1.0, -2.0, 0.5])
    assert torch.allclose(T @ invert_rigid(T), torch.eye(4).expand(2, 4, 4), atol=1e-6)
    K_s = scale_intrinsics(_K(100.0, 80.0, 48.0), 0.25)
    assert torch.equal(K_s, _K(25.0, 20.0, 12.0))


def test_shape_errors_name_the_received_shape():
    with pytest.raises(ValueError, match=r"flow: expected shape \[1, 2, 4, 4\], got \(1, 1, 4, 4\)"):
        softsplat(torch.zeros(1, 1, 4, 4), torch.zeros(1, 1, 4, 4), torch.zeros(1, 1, 4, 4), torch.zeros(1, 1, 4, 4))
    with pytest.raises(ValueError, match="T_cur_prev"):
        forward_warp(torch.ones(1, 1, 4, 4), torch.zeros(1, 2, 4, 4), torch.eye(3)[None], _K(1, 1, 1), torch.ones(1))
