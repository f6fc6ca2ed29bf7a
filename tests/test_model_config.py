"""ModelConfig validation, derived quantities and dict round trip."""

from dataclasses import fields

import pytest

from tcstereo_cli.model.config import SWITCHES, ModelConfig
from tcstereo_cli.model.registry import PRESETS


def test_official_defaults_and_derived_values():
    cfg = ModelConfig()
    assert cfg.hidden_dims == (128, 128, 128)
    assert cfg.context_dims == (128, 128, 128)
    assert cfg.factor == 4
    assert cfg.corr_channels == 4 * 9
    assert cfg.wta_threshold == 0.3
    assert (cfg.temporal, cfg.state_fusion, cfg.tdc, cfg.dual_space) == (True, True, True, True)


def test_the_switches_are_the_configs_flags_in_its_order_and_the_baseline_has_them_off():
    """``SWITCHES`` names what the registry turns off for the baseline and what bench checks."""
    assert SWITCHES == tuple(f.name for f in fields(ModelConfig) if f.type in ("bool", bool))
    assert not any(getattr(PRESETS["raft_baseline"].config, s) for s in SWITCHES)
    assert all(getattr(PRESETS["official"].config, s) for s in SWITCHES)


def test_two_levels_repeat_the_coarsest_context_dim():
    cfg = ModelConfig(hidden_dims=(64, 48), n_gru_layers=2, n_downsample=3, corr_levels=2, corr_radius=3)
    assert cfg.context_dims == (64, 48, 48)
    assert cfg.factor == 8
    assert cfg.corr_channels == 2 * 7


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(n_gru_layers=4, hidden_dims=(1, 1, 1, 1)), "n_gru_layers"),
        (dict(hidden_dims=(128, 128)), "hidden_dims"),
        (dict(n_downsample=1), "n_downsample"),
        (dict(iters=0), "iters"),
        (dict(encoder_dims=(64, 96)), "encoder_dims"),
        (dict(corr_radius=0), "corr_radius"),
    ],
)
def test_invalid_values_raise_with_the_field_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ModelConfig(**kwargs)


def test_dict_round_trip_and_unknown_fields():
    cfg = ModelConfig(hidden_dims=(64, 64), n_gru_layers=2, dual_space=False, iters=7)
    data = cfg.to_dict()
    assert data["hidden_dims"] == [64, 64] and data["dual_space"] is False
    assert ModelConfig.from_dict(data) == cfg
    with pytest.raises(ValueError, match="bogus"):
        ModelConfig.from_dict({**data, "bogus": 1})
