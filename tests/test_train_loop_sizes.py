"""Training sizes the network can take: ``--crop 32x32`` passed the "multiples of 32" check, then
torch raised "Expected more than 1 spatial element when training, got input size [1, 32, 1, 1]"
(an instance norm of ``fast`` at 1/32 of the crop), leaving a run folder without a checkpoint."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from test_train_loop import TINY_MODEL
from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.registry import PRESETS
from tcstereo_cli.train.loop import TrainConfig, coarsest_norm_factor, training_predictor

TOO_SMALL = (r"^TrainConfig: {name} 32x32 leaves 1x1 at the coarsest level of the fast network \(1/32 of it\), "
             r"too small for its instance norm; the smallest that work are 32x64 and 64x32$")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _smallest_normalised_map(config: ModelConfig, h: int, w: int) -> tuple[int, int]:
    """The smallest ``(h, w)`` an instance norm of the network sees over two training frames."""
    from tcstereo_cli.model.tcstereo import TCStereo

    torch.manual_seed(0)
    net = TCStereo(config).train()
    seen: list[tuple[int, int]] = []
    for module in net.modules():
        if isinstance(module, torch.nn.InstanceNorm2d):
            module.register_forward_hook(lambda m, inputs, out: seen.append(tuple(inputs[0].shape[-2:])))
    predictor = training_predictor(net, 1, "fp32", "cpu")
    left, right = torch.rand(1, 3, h, w) * 255, torch.rand(1, 3, h, w) * 255
    K = torch.tensor([[[40.0, 0.0, w / 2], [0.0, 40.0, h / 2], [0.0, 0.0, 1.0]]])
    state = predictor.init_state()
    for _ in range(2):  # frame 0 (WTA initialisation), then a temporal frame
        _, state = predictor.step(left, right, state, K=K, baseline=torch.tensor([0.1]),
                                  T_world_cam=torch.eye(4, dtype=torch.float64)[None], grad=True)
    return min(seen)


@pytest.mark.parametrize("n_downsample", [2, 3])
@pytest.mark.parametrize("tdc, dual_space", [(True, True), (True, False), (False, True), (False, False)])
def test_the_coarsest_norm_factor_is_the_networks_own(n_downsample: int, tdc: bool, dual_space: bool) -> None:
    config = replace(ModelConfig.from_dict({**PRESETS["fast"].config.to_dict(), **TINY_MODEL}),
                     n_downsample=n_downsample, tdc=tdc, dual_space=dual_space)
    factor = coarsest_norm_factor(config)
    assert _smallest_normalised_map(config, 64, 128) == (64 // factor, 128 // factor)


def test_every_preset_has_the_factor_of_its_levels() -> None:
    factors = {name: coarsest_norm_factor(p.config) for name, p in PRESETS.items()}
    assert factors["fast"] == 32 and factors["official"] == 16 and factors["raft_baseline"] == 4
    assert factors["ablation_F"] == 8  # dual-space refinement without TDC


def test_a_crop_with_one_element_at_the_coarsest_level_is_refused_with_the_smallest_that_work() -> None:
    with pytest.raises(ValueError, match=TOO_SMALL.format(name="crop")):
        TrainConfig(crop=(32, 32))
    with pytest.raises(ValueError, match=TOO_SMALL.format(name="val_size")):
        TrainConfig(val_size=(32, 32))
    assert TrainConfig(crop=(32, 64)).crop == (32, 64) and TrainConfig(crop=(64, 32)).crop == (64, 32)
    # 1/16 at the coarsest: 32x32 leaves 2x2
    assert TrainConfig(preset="official", crop=(32, 32), val_size=(32, 32)).crop == (32, 32)
    assert TrainConfig(crop=(32, 32), model_config={"tdc": False}).crop == (32, 32)


def test_the_smallest_crops_train(tmp_path: Path) -> None:
    from tcstereo_cli.train.loop import train

    for crop in ((32, 64), (64, 32)):
        config = TrainConfig(data="synth", steps=1, batch=1, frames=1, crop=crop, iters=1, precision="fp32",
                             val_presets=(), model_config=TINY_MODEL)
        result = train(config, tmp_path / f"{crop[0]}x{crop[1]}", device="cpu", quiet=True)
        assert result.step == 1 and not result.interrupted
