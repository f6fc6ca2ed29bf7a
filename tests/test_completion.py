"""Temporal disparity completion against the compat vector, plus the blend rule."""

import pytest
import torch

from tcstereo_cli.model.completion import TemporalDisparityCompletion, UpsampleBlock


@pytest.mark.parametrize("frame", [0, 1])
def test_completion_matches_vector(compat_vector, official_model, frame):
    p = f"frame{frame}/"
    with torch.no_grad():
        out = official_model.completion(
            compat_vector[p + "sparse_disp"], compat_vector[p + "cost"], compat_vector[p + "sparse_mask"],
            [compat_vector[p + f"cnet_net/{l}"] for l in range(3)],
        )
    assert (out.disp_init - compat_vector[p + "disp_init"]).abs().max() < 1e-4
    assert (out.disp_mono - compat_vector[p + "disp_mono"]).abs().max() < 1e-4
    assert (out.w - compat_vector[p + "w"]).abs().max() < 1e-5
    for l in range(3):
        assert (out.states[l] - compat_vector[p + f"completor_net/{l}"]).abs().max() < 1e-4
    # the weight multiplies the semi-dense input (SPEC 3.6)
    blend = out.w * compat_vector[p + "sparse_disp"] + (1 - out.w) * out.disp_mono
    assert torch.allclose(out.disp_init, blend, atol=1e-5)


def test_two_level_module_and_shape_checks():
    tdc = TemporalDisparityCompletion((8, 8, 8), (8, 8), dim=16)
    assert not hasattr(tdc, "conv_out16_disp")
    ctx = [torch.randn(1, 8, 8, 12), torch.randn(1, 8, 4, 6), torch.randn(1, 8, 2, 3)]
    z = torch.zeros(1, 1, 8, 12)
    out = tdc(z, z, z, ctx)
    assert [tuple(s.shape) for s in out.states] == [(1, 8, 8, 12), (1, 8, 4, 6)]
    assert ((out.w > 0) & (out.w < 1)).all()
    # no semi-dense input: the initial disparity is (1 - w) * mono
    assert torch.allclose(out.disp_init, (1 - out.w) * out.disp_mono)
    with pytest.raises(ValueError, match="cost"):
        tdc(z, torch.zeros(1, 1, 4, 6), z, ctx)


def test_upsample_block_resizes_to_odd_skip():
    block = UpsampleBlock(4, 3, second_norm=True)
    assert block(torch.randn(1, 4, 3, 5), torch.randn(1, 3, 5, 9)).shape == (1, 3, 5, 9)
