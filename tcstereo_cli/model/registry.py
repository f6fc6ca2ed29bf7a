"""Named model presets (typed, immutable).

* ``official`` -- the reference evaluation configuration (SPEC section 1); loads the
  authors' checkpoints.
* ``fast`` -- a CPU-friendly variant of the same method (every component kept): features
  at 1/8 (``n_downsample=3``), narrower encoder (32/48/64) and 128-ch matching features,
  two GRU levels of 64 channels, a 2-level correlation pyramid, 32-ch completion,
  gradient context and dual-space nets.
* ``raft_baseline`` -- all switches off: RAFT-Stereo-style (initial disparity 0, hidden
  state from the context encoder, plain GRU updates, convex upsampling).
* ``ablation_A`` ... ``ablation_I`` -- the settings of the paper's ablation (supplement
  Table 2) as switches on the official architecture; the training clip length the paper
  used for each setting is recorded in :attr:`Preset.train_clip_length` (``tcstereo train``
  takes the clip length from ``--frames``, 2 unless given).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from tcstereo_cli.model.config import SWITCHES, ModelConfig

__all__ = ["Preset", "PRESETS", "get_preset", "get_config", "available_presets"]


@dataclass(frozen=True)
class Preset:
    """A named configuration.

    Attributes:
        name: registry key.
        config: the model configuration (``config.iters`` is the default iteration count).
        train_clip_length: frames per training clip the paper used for this setting (a record;
            training takes ``--frames``).
        description: one line for ``--help`` / ``describe()``.
        net_width: the frame width, pixels, that weights of this preset were measured to
            work best at; ``--net-scale auto`` resizes frames towards it (see
            ``methods/tcstereo.py``). ``None``: frames run at their own size.
    """

    name: str
    config: ModelConfig
    train_clip_length: int
    description: str
    net_width: int | None = None


_OFFICIAL = ModelConfig()
_FAST = ModelConfig(
    hidden_dims=(64, 64),
    n_gru_layers=2,
    corr_levels=2,
    corr_radius=4,
    n_downsample=3,
    encoder_dims=(32, 48, 64),
    feature_dim=128,
    motion_dim=64,
    grad_context_dim=32,
    completion_dim=32,
    refine_dim=32,
    iters=5,
)
_OFF = dict.fromkeys(SWITCHES, False)


def _ablation(letter: str, iters: int, clip: int, what: str, **switches: bool) -> Preset:
    cfg = replace(_OFFICIAL, iters=iters, **{**_OFF, **switches})
    return Preset(f"ablation_{letter}", cfg, clip, f"ablation ({letter}): {what}, N={iters}, clips of {clip}")


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("official", _OFFICIAL, 4, "reference configuration (1/4 features, 3 GRU levels, 5 iterations)"),
        Preset("fast", _FAST, 4, "CPU-friendly: 1/8 features, narrow channels, 2 GRU levels, all components",
               net_width=640),
        Preset("raft_baseline", replace(_OFFICIAL, **_OFF), 2, "all switches off (RAFT-Stereo-style baseline)"),
        _ablation("A", 5, 2, "no components"),
        _ablation("B", 32, 2, "no components"),
        _ablation("C", 5, 2, "past disparity and state", temporal=True),
        _ablation("D", 5, 2, "past disparity and state + state fusion", temporal=True, state_fusion=True),
        _ablation("E", 5, 2, "+ state fusion + TDC", temporal=True, state_fusion=True, tdc=True),
        _ablation("F", 5, 2, "past + state fusion + dual-space", temporal=True, state_fusion=True, dual_space=True),
        _ablation("G", 5, 2, "all components", temporal=True, state_fusion=True, tdc=True, dual_space=True),
        _ablation("H", 5, 4, "all components", temporal=True, state_fusion=True, tdc=True, dual_space=True),
        _ablation("I", 5, 4, "all but past disparity and state", state_fusion=True, tdc=True, dual_space=True),
    )
}


def available_presets() -> list[str]:
    """Names of all presets, in registry order."""
    return list(PRESETS)


def get_preset(name: str) -> Preset:
    """The preset called ``name``; unknown names raise ``KeyError`` listing the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None


def get_config(name: str) -> ModelConfig:
    """``get_preset(name).config``."""
    return get_preset(name).config
