"""Refinement parts against the compat vector (first iterations of frame 1) and by hand."""

import pytest
import torch

from tcstereo_cli.model.cost_volume import CorrPyramid1D, cosine_correlation
from tcstereo_cli.model.refinement import ConvGRU, HiddenStateUpdater, Propagation, pool2x, resize_to


def test_two_iterations_match_vector(compat_vector, official_model):
    """From the vector's fused states and disp_init: GRU update, gradient refinement,
    propagation and hidden-state update reproduce disp_q / refined / delta of iterations 0-1."""
    p = "frame1/"
    pyramid = CorrPyramid1D(cosine_correlation(compat_vector[p + "fmap1"], compat_vector[p + "fmap2"]), 4, 4)
    inp = [torch.relu(compat_vector[p + f"cnet_inp/{l}"]) for l in range(3)]
    net = [compat_vector[p + f"fused_net/{l}"] for l in range(3)]
    coords0 = torch.arange(40.0).view(1, 1, 1, 40).expand(1, 1, 24, 40)
    flow = -compat_vector[p + "disp_init"]
    with torch.no_grad():
        gru_ctx = [list(official_model.context_gru_convs[l](inp[l]).split(128, dim=1)) for l in range(3)]
        grad_ctx = [official_model.context_grad_convs[l](inp[l]) for l in range(3)]
        for i in range(2):
            net, delta = official_model.update_block(net, gru_ctx, pyramid(coords0 + flow), flow)
            assert (delta - compat_vector[p + "delta_flow_iters"][i]).abs().max() < 1e-4
            disp_q = -(flow + delta)
            assert (disp_q - compat_vector[p + "disp_q_iters"][i]).abs().max() < 1e-4
            g_ref, g_ctx, _ = official_model.gradient_refiner(disp_q, grad_ctx)
            refined, mask, weights = official_model.propagation(disp_q, g_ref, net[0], g_ctx, with_mask=True)
            assert (refined - compat_vector[p + "refined_iters"][i]).abs().max() < 2e-4
            assert mask.shape == (1, 144, 24, 40)
            assert torch.allclose(weights.sum(dim=1), torch.ones(1, 24, 40), atol=1e-5)
            net[0] = official_model.state_updater(net[0], refined - disp_q)
            flow = -refined


def test_conv_gru_with_zero_weights_is_a_half_step_to_tanh_cq():
    gru = ConvGRU(2, 3)
    for prm in gru.parameters():
        torch.nn.init.zeros_(prm)
    h = torch.full((1, 2, 2, 2), 0.4)
    zero = torch.zeros(1, 2, 2, 2)
    cq = torch.full((1, 2, 2, 2), 0.5)
    out = gru(h, zero, zero, cq, torch.ones(1, 3, 2, 2))
    # z = sigmoid(0) = 0.5, q = tanh(0.5): h' = 0.5 * 0.4 + 0.5 * tanh(0.5)
    assert torch.allclose(out, torch.full_like(h, 0.2 + 0.5 * float(torch.tanh(torch.tensor(0.5)))))


def test_state_updater_gate_convention():
    upd = HiddenStateUpdater(2, dim=4)
    for prm in upd.parameters():
        torch.nn.init.zeros_(prm)
    h = torch.full((1, 2, 1, 1), 0.6)
    # z = 0.5, q = tanh(0) = 0 -> h' = z h = 0.3
    assert torch.allclose(upd(h, torch.ones(1, 1, 1, 1)), torch.full_like(h, 0.3))


def test_propagation_is_a_convex_combination_of_the_candidates():
    prop = Propagation(hidden_dim=8, dim=16, factor=4)
    disp = torch.rand(1, 1, 5, 7) * 10
    grad = torch.zeros(1, 2, 5, 7)
    refined, mask, weights = prop(disp, grad, torch.randn(1, 8, 5, 7), torch.randn(1, 16, 5, 7), with_mask=False)
    assert mask is None
    # zero gradients: the candidates are the replicate-padded 3x3 neighbours
    padded = torch.nn.functional.pad(disp, (1, 1, 1, 1), mode="replicate")
    neigh = torch.nn.functional.unfold(padded, 3).view(1, 9, 5, 7)
    assert torch.allclose(refined, (weights * neigh).sum(1, keepdim=True), atol=1e-5)
    assert (refined >= neigh.min(1, keepdim=True).values - 1e-5).all()
    assert (refined <= neigh.max(1, keepdim=True).values + 1e-5).all()


def test_pool_and_resize_shapes():
    x = torch.arange(25.0).view(1, 1, 5, 5)
    assert pool2x(x).shape == (1, 1, 3, 3)
    # 3x3 window at (0, 0) with zero padding counted: (0 + 1 + 5 + 6) / 9
    assert pool2x(x)[0, 0, 0, 0].item() == pytest.approx(12 / 9)
    assert resize_to(torch.ones(1, 2, 3, 3), torch.zeros(1, 1, 6, 5)).shape == (1, 2, 6, 5)
