"""Shared-backbone encoder against the compat vector, plus shapes and normalisation."""

import pytest
import torch

from tcstereo_cli.model.encoder import ContextEncoder, FeatureHead, ResidualBlock, normalize_images


def test_normalize_images_maps_0_255_to_minus1_1():
    x = torch.tensor([0.0, 127.5, 255.0]).view(1, 3, 1, 1)
    assert normalize_images(x).flatten().tolist() == [-1.0, 0.0, 1.0]


def test_encoder_matches_vector(compat_vector, official_model):
    images = normalize_images(torch.cat([compat_vector["input/left"][1], compat_vector["input/right"][1]]))
    with torch.no_grad():
        levels, trunk = official_model.context_encoder(images)
        fmap1, fmap2 = official_model.feature_head(trunk)
    assert fmap1.dtype == torch.float32 and fmap1.shape == (1, 256, 24, 40)
    assert (fmap1 - compat_vector["frame1/fmap1"]).abs().max() < 1e-4
    assert (fmap2 - compat_vector["frame1/fmap2"]).abs().max() < 1e-4
    for level, (net, inp) in enumerate(levels):
        assert (net - compat_vector[f"frame1/cnet_net/{level}"]).abs().max() < 1e-4
        assert (inp - compat_vector[f"frame1/cnet_inp/{level}"]).abs().max() < 1e-4


def test_shapes_at_one_eighth_and_bad_input():
    enc = ContextEncoder((16, 24, 32), (8, 12, 12), n_downsample=3)
    levels, trunk = enc(torch.zeros(4, 3, 64, 96))
    assert trunk.shape == (4, 32, 8, 12)
    assert [tuple(n.shape) for n, _ in levels] == [(2, 8, 8, 12), (2, 12, 4, 6), (2, 12, 2, 3)]
    f1, f2 = FeatureHead(32, 20)(trunk)
    assert f1.shape == f2.shape == (2, 20, 8, 12)
    with pytest.raises(ValueError, match=r"\(3, 3, 64, 96\)"):
        enc(torch.zeros(3, 3, 64, 96))


def test_residual_block_projection_only_when_needed():
    assert ResidualBlock(8, 8).downsample is None
    assert ResidualBlock(8, 16).downsample is not None
    block = ResidualBlock(4, 4, "instance", stride=2)
    assert block(torch.randn(1, 4, 6, 6)).shape == (1, 4, 3, 3)
    with pytest.raises(ValueError, match="batch"):
        ResidualBlock(4, 4, "batch")
