"""InputPadder: reference sizes, replicate values, round trip, principal-point shift."""

from __future__ import annotations

import pytest
import torch

from tcstereo_cli.model.padding import InputPadder


@pytest.mark.parametrize(
    "size, padded, shift, sides",
    [
        ((480, 640), (480, 640), (0, 0), (0, 0, 0, 0)),
        ((540, 960), (544, 960), (0, 2), (0, 0, 2, 2)),
        ((375, 1242), (384, 1248), (3, 4), (3, 3, 4, 5)),
    ],
)
def test_sizes_of_the_reference_datasets(size, padded, shift, sides):
    p = InputPadder((1, 3, *size), divis_by=32)
    assert p.padded_size == padded
    assert p.shift == shift
    assert (p.left, p.right, p.top, p.bottom) == sides


def test_replicate_values_and_round_trip():
    x = torch.arange(12.0).view(1, 1, 3, 4)
    p = InputPadder(x.shape, divis_by=4)  # -> 4 x 4: top 0, bottom 1
    (y,) = p.pad(x)
    assert y.shape == (1, 1, 4, 4)
    assert torch.equal(y[0, 0, 3], x[0, 0, 2])  # bottom row replicated
    assert torch.equal(p.unpad(y), x)


def test_pad_several_and_shift_is_left_top():
    a, b = torch.rand(2, 3, 5, 7), torch.rand(2, 3, 5, 7)
    p = InputPadder(a.shape, divis_by=8)  # ph = 3 (top 1, bottom 2), pw = 1 (left 0, right 1)
    pa, pb = p.pad(a, b)
    assert pa.shape == pb.shape == (2, 3, 8, 8)
    assert p.shift == (0, 1)
    # Pixel (x, y) of the input sits at (x + left, y + top) in the padded image.
    assert torch.equal(pa[:, :, 1 + 2, 0 + 4], a[:, :, 2, 4])


def test_wrong_shapes_raise():
    p = InputPadder((1, 3, 10, 10), divis_by=8)
    with pytest.raises(ValueError, match=r"got \(1, 3, 9, 10\)"):
        p.pad(torch.zeros(1, 3, 9, 10))
    with pytest.raises(ValueError, match="unpad"):
        p.unpad(torch.zeros(1, 1, 10, 10))


def test_nothing_to_pad_returns_the_tensors_themselves() -> None:
    t = torch.rand(1, 3, 64, 96)
    padder = InputPadder(t.shape, 32)
    (out,) = padder.pad(t)
    assert out is t and padder.shift == (0, 0)
    (wide,) = InputPadder((1, 3, 64, 90), 32).pad(t[..., :90])
    assert wide.shape == (1, 3, 64, 96) and torch.equal(wide[..., 3:93], t[..., :90])
