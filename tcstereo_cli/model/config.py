"""Typed configuration of the TC-Stereo network.

One frozen dataclass, :class:`ModelConfig`, holds every architectural choice and the
four method switches used by the paper's ablation (Table 2 of the supplement):

* ``temporal`` -- use the previous frame (forward-warped disparity as the semi-dense
  input, backward-warped hidden states) when the caller provides it;
* ``state_fusion`` -- fuse the current state with the warped previous state (Lightfuse);
  off: the warped previous state replaces the current one where it exists;
* ``tdc`` -- temporal disparity completion; off: the initial disparity is the
  semi-dense map itself (0 in holes and at frame 0) and the initial hidden state is
  ``tanh`` of the context encoder's "net" head (RAFT-Stereo);
* ``dual_space`` -- gradient-space refinement and gradient-guided propagation after each
  GRU update; off: plain RAFT-Stereo updates with a convex-upsampling mask head on the
  finest hidden state.

All switches off gives the RAFT-Stereo-style baseline (settings A/B of the paper).

Level convention: lists indexed by GRU level are **finest first** (level 0 at
``1 / 2**n_downsample`` of the input, level 1 at half that, ...). The context encoder
always produces three levels (the completion module and the gradient encoder-decoder use
all three); the GRUs use the first ``n_gru_layers``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

__all__ = ["ModelConfig"]


#: the method switches of :class:`ModelConfig`, in its order (see the module docstring): all on
#: is TC-Stereo, all off the RAFT-Stereo-style baseline
SWITCHES: tuple[str, ...] = ("temporal", "state_fusion", "tdc", "dual_space")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and method switches.

    Attributes:
        hidden_dims: GRU hidden channels per level, finest first; length ``n_gru_layers``.
        n_gru_layers: 1, 2 or 3 GRU levels.
        corr_levels: levels of the 1-D correlation pyramid used by the lookup.
        corr_radius: lookup radius ``r`` (``2r+1`` samples per level).
        n_downsample: feature resolution ``1 / 2**n_downsample`` (2 -> 1/4, 3 -> 1/8).
        encoder_dims: channels of the encoder stem/stage 1, stage 2 and stages 3-5.
        feature_dim: channels of the matching features ``fmap1``/``fmap2``.
        motion_dim: channels of the motion features fed to the finest GRU (incl. the
            disparity channel).
        grad_context_dim: channels of the per-level context of the gradient predictor.
        completion_dim: channels of the completion encoder-decoder.
        refine_dim: base width of the gradient encoder-decoder and the propagation net.
        iters: default number of refinement iterations.
        temporal, state_fusion, tdc, dual_space: method switches (see module docstring).
        wta_threshold: top-1 minus top-2 cosine margin of the frame-0 WTA (0.3).
    """

    hidden_dims: tuple[int, ...] = (128, 128, 128)
    n_gru_layers: int = 3
    corr_levels: int = 4
    corr_radius: int = 4
    n_downsample: int = 2
    encoder_dims: tuple[int, int, int] = (64, 96, 128)
    feature_dim: int = 256
    motion_dim: int = 128
    grad_context_dim: int = 64
    completion_dim: int = 64
    refine_dim: int = 64
    iters: int = 5
    temporal: bool = True
    state_fusion: bool = True
    tdc: bool = True
    dual_space: bool = True
    wta_threshold: float = 0.3

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_dims", tuple(int(d) for d in self.hidden_dims))
        object.__setattr__(self, "encoder_dims", tuple(int(d) for d in self.encoder_dims))
        if self.n_gru_layers not in (1, 2, 3):
            raise ValueError(f"n_gru_layers must be 1, 2 or 3, got {self.n_gru_layers}")
        if len(self.hidden_dims) != self.n_gru_layers:
            raise ValueError(
                f"hidden_dims needs one entry per GRU level ({self.n_gru_layers}), got {self.hidden_dims}"
            )
        if len(self.encoder_dims) != 3:
            raise ValueError(f"encoder_dims needs 3 entries, got {self.encoder_dims}")
        if self.n_downsample not in (2, 3):
            raise ValueError(f"n_downsample must be 2 or 3, got {self.n_downsample}")
        if self.corr_levels < 1 or self.corr_radius < 1:
            raise ValueError(f"corr_levels and corr_radius must be >= 1, got {self.corr_levels}, {self.corr_radius}")
        if self.iters < 1:
            raise ValueError(f"iters must be >= 1, got {self.iters}")
        if min(self.hidden_dims + self.encoder_dims) < 1 or self.motion_dim < 2:
            raise ValueError("channel counts must be positive (motion_dim >= 2)")

    @property
    def context_dims(self) -> tuple[int, int, int]:
        """Channels of the three context levels (the GRU dims, the coarsest repeated)."""
        dims = self.hidden_dims + (self.hidden_dims[-1],) * (3 - self.n_gru_layers)
        return (dims[0], dims[1], dims[2])

    @property
    def factor(self) -> int:
        """Up-sampling factor from feature resolution to the input (4 or 8)."""
        return 2**self.n_downsample

    @property
    def corr_channels(self) -> int:
        """Channels of one correlation lookup, ``corr_levels * (2 corr_radius + 1)``."""
        return self.corr_levels * (2 * self.corr_radius + 1)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ModelConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown ModelConfig fields: {unknown}")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**kwargs)
