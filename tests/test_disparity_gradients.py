"""Disparity-gradient space: reference vectors, planes worked out by hand."""

from __future__ import annotations

import pytest
import torch

from tcstereo_cli.model.disparity_gradients import (
    NEIGHBOURS_3X3,
    forward_gradients,
    gradient_edge_mask,
    plane_gradient_candidates,
    propagation_candidates,
)


def _plane(h: int, w: int, a: float, b: float, c: float) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    return (a + b * xs + c * ys).view(1, 1, h, w)


def test_reference_vectors(compat_vector):
    p = "unit/grad/"
    grad = forward_gradients(compat_vector[p + "disp"])
    assert (grad - compat_vector[p + "grad_xy"]).abs().max() <= 1e-5
    assert torch.equal(gradient_edge_mask(grad).float(), compat_vector[p + "edge_mask"])
    cands = plane_gradient_candidates(compat_vector[p + "disp"], levels=2)
    assert cands.shape == (1, 2, 16, 6, 10)
    assert (cands - compat_vector[p + "grad_candidates_level2"]).abs().max() <= 1e-5
    prop, diff = propagation_candidates(compat_vector[p + "disp"], compat_vector[p + "prop_grad_in"])
    assert (prop - compat_vector[p + "propagated"]).abs().max() <= 1e-5
    assert (diff - compat_vector[p + "grad_diff_abs"]).abs().max() <= 1e-5


def test_forward_gradients_of_a_plane():
    grad = forward_gradients(_plane(4, 5, 2.0, 0.5, -0.25))
    assert torch.allclose(grad[0, 0, :, :-1], torch.full((4, 4), 0.5, dtype=torch.float64))
    assert torch.allclose(grad[0, 1, :-1, :], torch.full((3, 5), -0.25, dtype=torch.float64))
    assert grad[0, 0, :, -1].abs().max() == 0 and grad[0, 1, -1, :].abs().max() == 0


def test_edge_mask_flags_big_gradients():
    disp = torch.tensor([[[[0.0, 1.0, 7.0], [0.0, 1.0, 2.0]]]])
    mask = gradient_edge_mask(forward_gradients(disp))
    # gx = [[1, 6, 0], [1, 1, 0]]; gy = [[0, 0, -5], [0, 0, 0]] -> |.| < 5 fails at (0, 1) and (0, 2).
    assert mask[0, 0].tolist() == [[True, False, False], [True, True, True]]


@pytest.mark.parametrize("levels", [1, 2])
def test_every_plane_candidate_recovers_a_plane_gradient(levels):
    cands = plane_gradient_candidates(_plane(9, 10, 3.0, 0.7, -1.3), levels=levels)
    assert cands.shape == (1, 2, 8 * levels, 9, 10)
    inner = cands[..., levels:-levels, levels:-levels]  # away from the zero padding
    assert torch.allclose(inner[0, 0], torch.full_like(inner[0, 0], 0.7))
    assert torch.allclose(inner[0, 1], torch.full_like(inner[0, 1], -1.3))


def test_candidate_pairs_follow_the_ring_with_wrap_around():
    # A single bump at the pixel above (x=3, y=2) of the centre (3, 3): only planes using
    # neighbour U (dilation 1) see it. Candidates are (N[k], N[k+2]) with
    # N = [UL, U, UR, R, DR, D, DL, L] (dilation 1) + the same at dilation 2.
    disp = torch.zeros(1, 1, 7, 7)
    disp[0, 0, 2, 3] = 1.0
    cands = plane_gradient_candidates(disp, levels=2)[0, :, :, 3, 3]  # [2, 16]
    touched = (cands.abs() > 0).any(dim=0).nonzero().flatten().tolist()
    # U is N[1]: pairs (1, 3) and (15, 1) -- the latter is the wrap-around pair (L2, U).
    assert touched == [1, 15]
    # Pair (U, R): plane through (0,0,0), (0,-1,1), (1,0,0) -> gradient (0, -1).
    assert cands[:, 1].tolist() == [0.0, -1.0]
    # Pair (L2, U): through (-2,0,0) and (0,-1,1) -> gx = 0, gy = -1.
    assert cands[:, 15].tolist() == [0.0, -1.0]


def test_propagation_of_a_plane_reproduces_it():
    disp = _plane(5, 6, 4.0, 0.3, 0.2)
    grad = torch.zeros(1, 2, 5, 6, dtype=torch.float64)
    grad[:, 0], grad[:, 1] = 0.3, 0.2
    cands, diff = propagation_candidates(disp, grad)
    assert torch.allclose(cands[..., 1:-1, 1:-1], disp[..., 1:-1, 1:-1].expand(1, 9, 3, 4))
    assert diff[..., 1:-1, 1:-1].abs().max().item() == 0.0
    # At the border the zero-padded gradient makes |g - g_n| = |g|.
    assert diff[0, 0, 0, 0].item() == pytest.approx(0.3) and diff[0, 9, 0, 0].item() == pytest.approx(0.2)


def test_propagation_candidate_by_hand():
    disp = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]]])
    grad = torch.tensor([[[[0.5, 0.0], [0.0, 0.0]], [[0.25, 0.0], [0.0, 0.0]]]])
    cands, _ = propagation_candidates(disp, grad)
    # Pixel (1, 1) from its up-left neighbour (0, 0): 1 + 0.5 * 1 + 0.25 * 1.
    k = NEIGHBOURS_3X3.index((-1, -1))
    assert cands[0, k, 1, 1].item() == pytest.approx(1.75)
    # Pixel (0, 0) from "up-left" = replicate pad of itself, gradient padded with 0: 1.
    assert cands[0, k, 0, 0].item() == pytest.approx(1.0)
    assert NEIGHBOURS_3X3[4] == (0, 0)


def test_shape_checks():
    with pytest.raises(ValueError, match=r"\[B, 1, h, w\], got \(1, 2, 3, 3\)"):
        forward_gradients(torch.zeros(1, 2, 3, 3))
    with pytest.raises(ValueError, match="do not match"):
        propagation_candidates(torch.zeros(1, 1, 3, 3), torch.zeros(1, 2, 3, 4))
