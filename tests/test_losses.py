"""Training losses: each on a tiny case whose value was worked out by hand."""

from __future__ import annotations

import pytest
import torch

from tcstereo_cli.train.losses import (
    LossConfig,
    cost_volume_loss,
    disparity_loss,
    downsample_ground_truth,
    frame_loss,
    gradient_loss,
    gradient_span_valid,
    gradient_targets,
    iteration_weights,
    masked_l1,
    median_pool,
    upsample_disparity,
)


def _map(rows: list[list[float]]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float32)[None, None]


def test_iteration_weights_are_powers_of_gamma() -> None:
    assert iteration_weights(3, 0.9) == pytest.approx([0.81, 0.9, 1.0])


def test_masked_l1_mean_over_valid_only() -> None:
    pred = _map([[1.0, 5.0, 0.0]])
    gt = _map([[2.0, 2.0, 100.0]])
    valid = _map([[1, 1, 0]]).bool()
    assert float(masked_l1(pred, gt, valid)) == pytest.approx(2.0)  # (1 + 3) / 2
    none = torch.zeros_like(valid)
    assert float(masked_l1(pred.requires_grad_(), gt, none).detach()) == 0.0


def test_cost_volume_loss_hand_case_and_gradient() -> None:
    # One valid pixel: x1 = 6, d = 2.25 -> pos = 3.75; psi = 0.25*C[3] + 0.75*C[4] = 0.8.
    # Excluded window [2.25, 5.25): x2 = 3, 4, 5. Best three others: 0.6, 0.25, 0.2.
    # hinge = relu(0.6+0.5-0.8) + relu(0.25+0.5-0.8) + relu(0.2+0.5-0.8) = 0.3 -> mean 0.1.
    # L = (1 - 0.8) + 0.1 = 0.3.
    column = torch.tensor([0.1, 0.6, 0.2, 0.5, 0.9, 0.8, 0.25, 0.0])
    cv = torch.zeros(1, 8, 1, 8)
    cv[0, :, 0, 6] = column
    cv.requires_grad_()
    disp = torch.zeros(1, 1, 1, 8)
    disp[0, 0, 0, 6] = 2.25
    disp[0, 0, 0, 1] = 2.0  # pos = -1: out of range, must not count
    valid = torch.zeros(1, 1, 1, 8, dtype=torch.bool)
    valid[0, 0, 0, 6] = True
    valid[0, 0, 0, 1] = True
    loss = cost_volume_loss(cv, disp, valid, margin=0.5, top_k=3, window=1.5)
    assert float(loss.detach()) == pytest.approx(0.3, abs=1e-6)
    loss.backward()
    g = cv.grad[0, :, 0, 6]
    expected = torch.tensor([0.0, 1 / 3, 0.0, -0.25, -0.75, 0.0, 0.0, 0.0])
    assert torch.allclose(g, expected, atol=1e-6)
    assert float(cv.grad.abs().sum()) == pytest.approx(float(expected.abs().sum()), abs=1e-6)


def test_cost_volume_loss_perfect_match_is_zero_and_no_valid_pixel_is_zero() -> None:
    w = 8
    cv = torch.zeros(1, w, 2, w)
    disp = torch.full((1, 1, 2, w), 2.0)
    for x1 in range(2, w):
        cv[0, x1 - 2, :, x1] = 1.0
    valid = torch.ones(1, 1, 2, w, dtype=torch.bool)
    assert float(cost_volume_loss(cv, disp, valid)) == pytest.approx(0.0, abs=1e-7)
    assert float(cost_volume_loss(cv, disp, torch.zeros_like(valid))) == 0.0
    with pytest.raises(ValueError, match=r"\[1, 1, 2, 8\]"):
        cost_volume_loss(cv, disp[:, :, :1], valid)


def test_disparity_loss_hand_case() -> None:
    # L = 0.1*0.5 + 0.9*(0.5 + 1.2*0) + 1.0*(0 + 1.2*0.5) = 1.1
    gt = _map([[2.0, 4.0]])
    valid = torch.ones_like(gt, dtype=torch.bool)
    loss, parts = disparity_loss(
        gt,
        valid,
        disp_init=_map([[3.0, 4.0]]),
        dsr_iters=[_map([[2.0, 5.0]]), _map([[2.0, 4.0]])],
        gdp_iters=[_map([[2.0, 4.0]]), _map([[1.0, 4.0]])],
        gamma=0.9,
        lambda_dc=0.1,
        lambda_gdp=1.2,
    )
    assert float(loss) == pytest.approx(1.1)
    assert float(parts["dc"]) == pytest.approx(0.05)
    assert float(parts["dsr"]) == pytest.approx(0.45)
    assert float(parts["gdp"]) == pytest.approx(0.6)
    with_mono, _ = disparity_loss(
        gt, valid, _map([[3.0, 4.0]]), [_map([[2.0, 4.0]])], [_map([[2.0, 4.0]])], disp_mono=_map([[2.0, 2.0]])
    )
    assert float(with_mono) == pytest.approx(0.1 * (0.5 + 1.0))


def test_median_pool_takes_lower_median() -> None:
    x = torch.tensor([3.0, 1.0, 4.0, 2.0]).reshape(1, 1, 2, 2)
    assert float(median_pool(x, 2)) == 2.0
    x16 = torch.randperm(16, generator=torch.Generator().manual_seed(0)).float().reshape(1, 1, 4, 4)
    assert float(median_pool(x16, 4)) == 7.0


def test_downsample_and_upsample_ground_truth() -> None:
    disp = torch.arange(16.0).reshape(1, 1, 4, 4)
    valid = torch.ones(1, 1, 4, 4, dtype=torch.bool)
    valid[0, 0, 3, 3] = False
    d_q, v_q = downsample_ground_truth(disp, valid, 2)
    assert d_q.flatten().tolist() == [0.0, 1.0, 4.0, 5.0]  # pixels (0,0),(0,2),(2,0),(2,2) halved
    assert v_q.flatten().tolist() == [True, True, True, False]
    up = upsample_disparity(_map([[1.0, 2.0]]), 2)
    # align_corners=True: columns at 0, 1/3, 2/3, 1 of the way, values doubled.
    assert torch.allclose(up[0, 0, 0], torch.tensor([2.0, 2 + 2 / 3, 2 + 4 / 3, 4.0]))


def _ramp_gt() -> torch.Tensor:
    return _map([[1, 2, 4, 7], [1, 2, 4, 7], [2, 3, 5, 8], [2, 3, 5, 8]])


def test_gradient_targets_hand_case() -> None:
    # gx rows: [1,2,3,0]; gy rows: [0,0,0,0],[1,1,1,1],[0,0,0,0],[0,0,0,0].
    # Only block (0,0) has all gradients valid (last column / row have no forward neighbour).
    g_gt, ok = gradient_targets(_ramp_gt(), torch.ones(1, 1, 4, 4, dtype=torch.bool), 2, max_grad=5.0)
    assert g_gt[0, 0].tolist() == [[1.0, 0.0], [1.0, 0.0]]  # medians of [1,2,1,2] and [3,0,3,0]
    assert g_gt[0, 1].tolist() == [[0.0, 0.0], [0.0, 0.0]]  # medians of [0,0,1,1] and [0,0,0,0]
    assert ok[0, 0].tolist() == [[True, False], [False, False]]
    _, ok_strict = gradient_targets(_ramp_gt(), torch.ones(1, 1, 4, 4, dtype=torch.bool), 2, max_grad=1.0)
    assert not bool(ok_strict.any())  # |gx| = 1 is not < 1
    valid = torch.ones(1, 1, 4, 4, dtype=torch.bool)
    valid[0, 0, 0, 2] = False  # the forward neighbour of (0, 1) -> block (0, 0) loses its gx
    _, ok_hole = gradient_targets(_ramp_gt(), valid, 2)
    assert not bool(ok_hole.any())


def test_gradient_loss_hand_case() -> None:
    g_gt, ok = gradient_targets(_ramp_gt(), torch.ones(1, 1, 4, 4, dtype=torch.bool), 2)
    g1 = torch.zeros(1, 2, 2, 2)
    g1[0, :, 0, 0] = torch.tensor([2.0, 0.0])  # |2-1| + |0-0| -> 0.5
    g2 = torch.zeros(1, 2, 2, 2)
    g2[0, :, 0, 0] = torch.tensor([1.0, -1.0])  # 0.5
    d1 = _map([[0.0, 1.0], [0.0, 1.0]])  # forward gradient at (0,0) = (1, 0) -> 0
    d2 = _map([[0.0, 3.0], [2.0, 3.0]])  # (3, 2) -> (2 + 2) / 2 = 2
    loss, parts = gradient_loss([g1, g2], [d1, d2], g_gt, ok, gamma=0.9)
    assert float(loss) == pytest.approx(0.9 * 0.5 + 1.0 * (0.5 + 2.0))
    assert float(parts["gsr"]) == pytest.approx(0.95)
    assert float(parts["gdp_grad"]) == pytest.approx(2.0)


def test_exact_coarse_disparity_is_the_minimum_of_the_propagated_gradient_term_at_an_edge() -> None:
    """A step from 10 to 30 px between full-resolution columns 7 and 8 (factor 4). The exact coarse
    disparity (every 4th pixel, quartered: 2.5, 2.5, 7.5, 7.5) has the coarse difference 5 across
    block 1, where the block median of the full-resolution differences (the target) is 0: against
    ``valid_g`` alone the exact map scores 5 / 6 (3 valid coarse pixels, 2 components) and a map
    with the edge erased 0. With :func:`gradient_span_valid` the edge's blocks are left out, both
    score their true errors there (none), and a ramp keeps every interior pixel."""
    gt = torch.full((1, 1, 8, 16), 10.0)
    gt[..., 8:] = 30.0
    valid = torch.ones_like(gt, dtype=torch.bool)
    g_gt, ok_g = gradient_targets(gt, valid, 4)
    d_q, _ = downsample_ground_truth(gt, valid, 4)
    assert d_q[0, 0, 0].tolist() == [2.5, 2.5, 7.5, 7.5]
    span = ok_g & gradient_span_valid(gt, valid, 4)
    _, before = gradient_loss([g_gt], [d_q], g_gt, ok_g)
    assert float(before["gdp_grad"]) == pytest.approx(5 / 6)
    _, after = gradient_loss([g_gt], [d_q], g_gt, ok_g, valid_gdp=span)
    assert float(after["gdp_grad"]) == 0.0
    assert span[0, 0].tolist() == [[False, False, False, False], [False, False, False, False]]
    ramp = 0.5 * torch.arange(16.0).expand(1, 1, 12, 16).clone()
    ramp_valid = torch.ones_like(ramp, dtype=torch.bool)
    g_r, ok_r = gradient_targets(ramp, ramp_valid, 4)
    span_r = ok_r & gradient_span_valid(ramp, ramp_valid, 4)
    # blocks whose forward neighbour holds the last column / row (no forward difference) drop out
    assert span_r[0, 0].tolist() == [[True, True, False, False], [False, False, False, False], [False] * 4]
    r_q, _ = downsample_ground_truth(ramp, ramp_valid, 4)
    _, parts = gradient_loss([g_r], [r_q], g_r, ok_r, valid_gdp=span_r)
    assert float(parts["gdp_grad"]) == 0.0


def _perfect_aux(n_iters: int, h: int, w: int, d_q: float) -> dict:
    cv = torch.zeros(1, w, h, w)
    for x1 in range(w):
        if x1 - d_q >= 0:
            cv[0, int(x1 - d_q), :, x1] = 1.0
    const = torch.full((1, 1, h, w), d_q)
    return {
        "cost_volume": cv,
        "disp_init": const.clone(),
        "disp_q_iters": [const.clone() for _ in range(n_iters)],
        "refined_iters": [const.clone() for _ in range(n_iters)],
        "grad_iters": [torch.zeros(1, 2, h, w) for _ in range(n_iters)],
    }


def test_frame_loss_perfect_prediction_then_one_pixel_off() -> None:
    # Full-res 16x16 with GT 4 px; coarse 8x8 (factor 2) with 2 coarse px.
    gt = torch.full((1, 1, 16, 16), 4.0)
    valid = torch.ones_like(gt)
    aux = _perfect_aux(3, 8, 8, 2.0)
    loss, parts = frame_loss(aux, gt, valid)
    assert float(loss) == pytest.approx(0.0, abs=1e-6)
    assert parts["valid_frac"] == 1.0
    aux["refined_iters"][-1] = aux["refined_iters"][-1] + 1.0  # +1 coarse px = +2 full-res px
    loss, parts = frame_loss(aux, gt, valid, LossConfig())
    assert parts["gdp"] == pytest.approx(1.2 * 2.0)
    assert parts["epe"] == pytest.approx(2.0)
    assert parts["gdp_grad"] == pytest.approx(0.0)  # a constant offset has no gradient
    assert float(loss) == pytest.approx(2.4)
    del aux["cost_volume"]
    with pytest.raises(KeyError, match="cost_volume"):
        frame_loss(aux, gt, valid)


def test_frame_loss_without_dual_space_supervises_the_final_maps_only() -> None:
    gt = torch.full((1, 1, 16, 16), 4.0)
    aux = _perfect_aux(2, 8, 8, 2.0)
    aux["grad_iters"] = []
    aux["refined_iters"][-1] = aux["refined_iters"][-1] + 1.0
    aux["disp_mono"] = torch.full((1, 1, 8, 8), 1.0)  # with TDC: L_dc = L1(init) + L1(mono) = 0 + 2
    loss, parts = frame_loss(aux, gt, torch.ones_like(gt, dtype=torch.bool))
    assert parts["dsr"] == pytest.approx(2.0)  # the refined map, weight 1 at the last iteration
    assert parts["gdp"] == 0.0 and parts["gsr"] == 0.0 and parts["gdp_grad"] == 0.0
    assert parts["dc"] == pytest.approx(0.1 * 2.0)
    assert float(loss) == pytest.approx(2.2)
