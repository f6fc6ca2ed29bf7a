"""Temporal disparity completion against the compat vector, plus the blend rule."""

from pathlib import Path

import pytest
import torch

from tcstereo_cli.model.completion import TemporalDisparityCompletion, UpsampleBlock
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.model.weights import official_init_state_dict

COMPAT = Path(__file__).resolve().parents[2] / "shared" / "compat"


@pytest.fixture(scope="module")
def vector():
    path = COMPAT / "tcstereo_vector.pt"
    if not path.is_file():
        pytest.skip(f"compat vector not found at {path}")
    return torch.load(path, weights_only=True)


@pytest.fixture(scope="module")
def model():
    m = TCStereo()
    m.load_state_dict(official_init_state_dict(m))
    return m.eval()


@pytest.mark.parametrize("frame", [0, 1])
def test_completion_matches_vector(vector, model, frame):
    p = f"frame{frame}/"
    with torch.no_grad():
        out = model.completion(
            vector[p + "sparse_disp"], vector[p + "cost"], vector[p + "sparse_mask"],
            [vector[p + f"cnet_net/{l}"] for l in range(3)],
        )
    assert (out.disp_init - vector[p + "disp_init"]).abs().max() < 1e-4
    assert (out.disp_mono - vector[p + "disp_mono"]).abs().max() < 1e-4
    assert (out.w - vector[p + "w"]).abs().max() < 1e-5
    for l in range(3):
        assert (out.states[l] - vector[p + f"completor_net/{l}"]).abs().max() < 1e-4
    # the weight multiplies the semi-dense input (SPEC 3.6)
    blend = out.w * vector[p + "sparse_disp"] + (1 - out.w) * out.disp_mono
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
