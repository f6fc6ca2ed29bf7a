"""Convex upsampling: unit vector, constant fields, hand-worked neighbour averages."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tcstereo_cli.model.upsample import convex_upsample

VECTOR = Path(__file__).resolve().parents[2] / "shared" / "compat" / "tcstereo_vector.pt"


def test_matches_reference_vector():
    if not VECTOR.exists():
        pytest.skip(f"compat test vector not found at {VECTOR}")
    v = torch.load(VECTOR, weights_only=True)
    out = convex_upsample(v["unit/upsample/flow"], v["unit/upsample/mask"], factor=4)
    assert out.shape == (1, 1, 24, 40)
    assert (out - v["unit/upsample/out"]).abs().max() <= 1e-5


def test_one_hot_mask_picks_a_neighbour_times_factor():
    x = torch.arange(6.0).view(1, 1, 2, 3)  # [[0, 1, 2], [3, 4, 5]]
    mask = torch.full((1, 9 * 4, 2, 3), -1e4)
    # Every sub-pixel picks the right neighbour (k = 5, offset dx = +1, dy = 0).
    mask[:, 5 * 4 : 6 * 4] = 0.0
    out = convex_upsample(x, mask, factor=2)
    # Right neighbour of column 2 is the zero padding.
    expected_coarse = torch.tensor([[1.0, 2.0, 0.0], [4.0, 5.0, 0.0]]) * 2
    assert torch.allclose(out[0, 0], expected_coarse.repeat_interleave(2, 0).repeat_interleave(2, 1))


def test_uniform_mask_averages_the_3x3_neighbourhood():
    x = torch.ones(1, 1, 3, 3)
    out = convex_upsample(x, torch.zeros(1, 9 * 16, 3, 3), factor=4)
    # Centre pixel: all 9 neighbours inside -> 4; corner pixel: 4 of 9 inside -> 4 * 4 / 9.
    assert torch.allclose(out[0, 0, 4:8, 4:8], torch.full((4, 4), 4.0))
    assert torch.allclose(out[0, 0, 0:4, 0:4], torch.full((4, 4), 16.0 / 9.0))


def test_sub_pixel_channel_layout():
    # Channel k * f^2 + f * sy + sx: make only sub-pixel (sx=1, sy=0) take the left neighbour.
    x = torch.tensor([[[[10.0, 20.0]]]])
    mask = torch.full((1, 9 * 4, 1, 2), -1e4)
    mask[:, 4 * 4 : 5 * 4] = 0.0  # every sub-pixel: centre
    mask[:, 4 * 4 + 1] = -1e4  # (sx=1, sy=0) not the centre ...
    mask[:, 3 * 4 + 1] = 0.0  # ... but the left neighbour (k = 3)
    out = convex_upsample(x, mask, factor=2)[0, 0]
    assert out.tolist() == [[20.0, 0.0, 40.0, 20.0], [20.0, 20.0, 40.0, 40.0]]


def test_bad_mask_shape_raises():
    with pytest.raises(ValueError, match=r"\(1, 9, 2, 2\)"):
        convex_upsample(torch.zeros(1, 1, 2, 2), torch.zeros(1, 9, 2, 2))


def _loop_upsample(x: torch.Tensor, mask: torch.Tensor, f: int) -> torch.Tensor:
    """Independent re-derivation, one fine pixel at a time, straight from the docstring."""
    b, d, h, w = x.shape
    out = torch.zeros(b, d, f * h, f * w, dtype=torch.float64)
    xp = torch.nn.functional.pad(x.double() * f, (1, 1, 1, 1))
    m = mask.double()
    for yy in range(h):
        for xx in range(w):
            for sy in range(f):
                for sx in range(f):
                    logits = torch.stack([m[:, k * f * f + f * sy + sx, yy, xx] for k in range(9)], dim=1)  # [B, 9]
                    wts = torch.softmax(logits, dim=1)
                    nb = torch.stack([xp[:, :, yy + k // 3, xx + k % 3] for k in range(9)], dim=2)  # [B, D, 9]
                    out[:, :, f * yy + sy, f * xx + sx] = (wts[:, None] * nb).sum(dim=2)
    return out


@pytest.mark.parametrize("channels_last", [False, True])
def test_matches_a_per_pixel_loop_in_either_memory_layout(channels_last: bool) -> None:
    """The autocast path hands in channels_last masks; the layout must not change the result."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 2, 3, 4, generator=g) * 5
    mask = torch.randn(2, 9 * 9, 3, 4, generator=g) * 3
    if channels_last:
        mask = mask.contiguous(memory_format=torch.channels_last)
    out = convex_upsample(x, mask, factor=3)
    assert out.shape == (2, 2, 9, 12) and out.dtype == torch.float32
    assert torch.allclose(out.double(), _loop_upsample(x, mask, 3), atol=1e-5)
