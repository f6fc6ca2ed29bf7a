"""The moving average of the weights (train/ema.py), by hand on a two-tensor network."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from tcstereo_cli.train.ema import WeightEMA


class _Net(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.zeros(2))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))


def test_average_follows_the_formula_by_hand() -> None:
    net = _Net()
    with torch.no_grad():
        net.w.copy_(torch.tensor([4.0, -8.0]))
    ema = WeightEMA(net, decay=0.75)
    for value, count in ((8.0, 1), (0.0, 2)):
        with torch.no_grad():
            net.w.fill_(value)
            net.count.fill_(count)
        ema.update(net)
    # 0.75 * (0.75 * [4, -8] + 0.25 * 8) + 0.25 * 0 = [3.75, -3.0]
    torch.testing.assert_close(ema.state_dict()["w"], torch.tensor([3.75, -3.0]), rtol=0, atol=1e-7)
    assert ema.state_dict()["count"].item() == 2  # counters are copied, not averaged
    averaged = ema.averaged_model(net)
    torch.testing.assert_close(averaged.w.detach(), torch.tensor([3.75, -3.0]), rtol=0, atol=1e-7)
    assert torch.equal(net.w.detach(), torch.zeros(2))  # the trained network keeps its own weights


def test_decay_zero_is_the_latest_weights_and_the_average_is_float32() -> None:
    net = _Net().to(torch.bfloat16)
    ema = WeightEMA(net, decay=0.0)
    assert ema.state_dict()["w"].dtype == torch.float32
    with torch.no_grad():
        net.w.fill_(1.5)
    ema.update(net)
    assert torch.equal(ema.state_dict()["w"], torch.full((2,), 1.5))


def test_state_round_trip_and_bad_inputs() -> None:
    net = _Net()
    a = WeightEMA(net, decay=0.5)
    with torch.no_grad():
        net.w.fill_(2.0)
    a.update(net)
    b = WeightEMA(_Net(), decay=0.5)
    b.load_state_dict({k: v.clone() for k, v in a.state_dict().items()})
    assert torch.equal(b.state_dict()["w"], torch.ones(2))
    with pytest.raises(ValueError, match="decay must be in"):
        WeightEMA(net, decay=1.0)
    with pytest.raises(ValueError, match="saved tensors differ"):
        b.load_state_dict({"w": torch.zeros(2)})
    with pytest.raises(ValueError, match="tensors differ"):
        a.update(nn.Linear(2, 2))
