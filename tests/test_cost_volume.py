"""Cosine correlation, lookup pyramid, masked cost volume, WTA (unit vectors + hand cases)."""

from __future__ import annotations

import pytest
import torch

from tcstereo_cli.model.cost_volume import (
    CorrPyramid1D,
    cosine_correlation,
    masked_cost_volume,
    wta_disparity,
)


def test_wta_matches_reference_vector(compat_vector):
    corr = cosine_correlation(compat_vector["unit/wta/fmap1"], compat_vector["unit/wta/fmap2"])
    cv = masked_cost_volume(corr)
    assert (cv - compat_vector["unit/wta/cost_volume_masked"]).abs().max() <= 1e-5
    sparse, cost, mask = wta_disparity(cv, threshold=0.3)
    assert torch.equal(mask, compat_vector["unit/wta/mask"])
    assert (sparse - compat_vector["unit/wta/sparse_disp"]).abs().max() <= 1e-5
    assert (cost - compat_vector["unit/wta/main_cost"]).abs().max() <= 1e-5
    assert 0.4 < mask.mean().item() < 0.6  # the vector's 52 % pass rate


def test_lookup_matches_reference_vector(compat_vector):
    corr = cosine_correlation(compat_vector["unit/wta/fmap1"], compat_vector["unit/wta/fmap2"])
    pyramid = CorrPyramid1D(corr, num_levels=4, radius=4)
    out = pyramid(compat_vector["unit/corr/coords1"])
    assert out.shape == (1, 36, 8, 24) and pyramid.channels == 36
    assert (out - compat_vector["unit/corr/lookup"]).abs().max() <= 1e-5


def test_cosine_correlation_hand_case():
    # Row of 3 pixels, 2 channels: directions 0, 90 and 180 degrees (with different norms).
    f1 = torch.tensor([[1.0, 0.0, -3.0], [0.0, 2.0, 0.0]]).view(1, 2, 1, 3)
    f2 = torch.tensor([[2.0, 0.0, 0.0], [0.0, 0.0, 5.0]]).view(1, 2, 1, 3)
    corr = cosine_correlation(f1, f2)
    expected = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    assert corr.shape == (1, 1, 3, 3)
    assert torch.allclose(corr[0, 0], expected, atol=1e-7)


def test_masked_cost_volume_zeroes_negative_disparities():
    corr = torch.arange(1.0, 10.0).view(1, 1, 3, 3)  # corr[0, 0, x1, x2] = 3 x1 + x2 + 1
    cv = masked_cost_volume(corr)
    assert cv.shape == (1, 3, 1, 3)
    # cv[0, x2, 0, x1]: kept only where x2 <= x1.
    expected = torch.tensor([[1.0, 4.0, 7.0], [0.0, 5.0, 8.0], [0.0, 0.0, 9.0]])
    assert torch.equal(cv[0, :, 0, :], expected)


def test_wta_hand_made_volume():
    # Two left pixels (x1 = 3, 4 of a width-5 row), candidates x2 = 0..4.
    cv = torch.zeros(1, 5, 1, 5)
    # x1 = 3: best at x2 = 1 (d = 2) with 0.9, neighbour x2 = 2 (0.8, ignored), runner-up x2 = 3 at 0.5.
    cv[0, :, 0, 3] = torch.tensor([0.1, 0.9, 0.8, 0.5, 0.0])
    # x1 = 4: best at x2 = 4 (d = 0) 0.7 but x2 = 0 has 0.6 -> margin 0.1 fails.
    cv[0, :, 0, 4] = torch.tensor([0.6, 0.0, 0.0, 0.1, 0.7])
    sparse, cost, mask = wta_disparity(cv, threshold=0.3)
    assert mask[0, 0, 0].tolist() == [0.0, 0.0, 0.0, 1.0, 0.0]
    assert sparse[0, 0, 0, 3].item() == 2.0
    assert cost[0, 0, 0, 3].item() == pytest.approx(0.9)
    assert sparse[0, 0, 0, 4].item() == 0.0 and cost[0, 0, 0, 4].item() == 0.0
    # Lowering the threshold below the 0.1 margin admits pixel 4 with d = 0.
    _, _, mask_low = wta_disparity(cv, threshold=0.05)
    assert mask_low[0, 0, 0, 4].item() == 1.0


def test_pyramid_interpolation_and_pooling_by_hand():
    # One left pixel, W2 = 4: corr values 0, 10, 20, 30.
    corr = torch.tensor([0.0, 10.0, 20.0, 30.0]).view(1, 1, 1, 4)
    pyramid = CorrPyramid1D(corr, num_levels=2, radius=1)
    out = pyramid(torch.tensor([1.25]).view(1, 1, 1, 1))[0, :, 0, 0]
    # Level 0 at 0.25, 1.25, 2.25 -> 2.5, 12.5, 22.5.
    # Level 1 = [5, 25] sampled at -0.375, 0.625, 1.625 -> 5*0.625 = 3.125, 5*0.375 + 25*0.625 = 17.5,
    # 25*0.375 = 9.375 (zero outside).
    assert torch.allclose(out, torch.tensor([2.5, 12.5, 22.5, 3.125, 17.5, 9.375]))


def test_pyramid_drops_the_odd_tail_when_pooling():
    # W2 = 5: corr 0, 10, 20, 30, 40 -> level 1 = [5, 25] (40 dropped) -> level 2 = [15].
    corr = torch.tensor([0.0, 10.0, 20.0, 30.0, 40.0]).view(1, 1, 1, 5)
    pyramid = CorrPyramid1D(corr, num_levels=3, radius=0)
    # Samples at c / 2^i: level 0 at 4 -> 40; level 1 at 2 -> outside [0, 1] -> 0; level 2 at 1 -> 0.
    assert pyramid(torch.tensor([4.0]).view(1, 1, 1, 1))[0, :, 0, 0].tolist() == [40.0, 0.0, 0.0]
    # At 1: level 0 -> 10, level 1 at 0.5 -> (5 + 25) / 2 = 15, level 2 at 0.25 -> 15 * 0.75 = 11.25.
    assert pyramid(torch.tensor([1.0]).view(1, 1, 1, 1))[0, :, 0, 0].tolist() == [10.0, 15.0, 11.25]


def test_shape_errors_name_the_shape():
    with pytest.raises(ValueError, match=r"\(1, 2, 3\)"):
        cosine_correlation(torch.zeros(1, 2, 3), torch.zeros(1, 2, 3))
    with pytest.raises(ValueError, match="too narrow"):
        CorrPyramid1D(torch.zeros(1, 2, 3, 3), num_levels=4)
    pyramid = CorrPyramid1D(torch.zeros(1, 2, 3, 8))
    with pytest.raises(ValueError, match="coords_x"):
        pyramid(torch.zeros(1, 1, 2, 4))


def test_lookup_far_outside_and_at_the_borders_is_zero_padded():
    corr = torch.tensor([1.0, 2.0, 3.0, 4.0]).view(1, 1, 1, 4)
    pyramid = CorrPyramid1D(corr, num_levels=2, radius=1)
    far = pyramid(torch.tensor([[[[-500.0]]]]))
    assert torch.equal(far, torch.zeros(1, 6, 1, 1))
    # At x = 3.5 (between the last sample and the zero beyond it): level 0 samples
    # 2.5, 3.5, 4.5 -> 3.5, 2.0, 0.0; level 1 ([1.5, 3.5]) at 0.75, 1.75, 2.75 -> 3.0, 0.875, 0.
    edge = pyramid(torch.tensor([[[[3.5]]]]))[0, :, 0, 0]
    assert torch.allclose(edge, torch.tensor([3.5, 2.0, 0.0, 3.0, 0.875, 0.0]))
