"""Lightfuse state fusion: compat vector and a hand-worked case."""

import pytest
import torch

from tcstereo_cli.model.fusion import StateFusion


def test_fusion_matches_vector(compat_vector, official_model):
    for frame in (0, 1):
        for l in range(3):
            h = torch.tanh(compat_vector[f"frame{frame}/completor_net/{l}"])
            prev = compat_vector["frame1/warped_net/" + str(l)] if frame == 1 else torch.zeros_like(h)
            with torch.no_grad():
                out = official_model.state_fusion[l](h, prev)
            assert (out - compat_vector[f"frame{frame}/fused_net/{l}"]).abs().max() < 1e-5


def test_zero_weights_give_half_the_current_state():
    fuse = StateFusion(2)
    for p in fuse.parameters():
        torch.nn.init.zeros_(p)
    h = torch.tensor([0.5, -0.25]).view(1, 2, 1, 1)
    out = fuse(h, torch.ones_like(h))
    # z = r = sigmoid(0) = 0.5, q = tanh(0) = 0 -> h0 = 0.5 h
    assert torch.allclose(out, 0.5 * h)
    with pytest.raises(ValueError, match=r"\[B, 2, H, W\]"):
        fuse(h, torch.ones(1, 2, 2, 1))
