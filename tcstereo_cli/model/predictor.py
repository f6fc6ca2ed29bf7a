"""Online TC-Stereo predictor: one frame in, one disparity out, state as an explicit value.

Stub (signatures first); see the implementation commit for details.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from torch import Tensor, nn

__all__ = ["StreamState", "Prediction", "Predictor"]


@dataclass(frozen=True)
class StreamState:
    """What one stream carries from frame to frame (immutable; tensors are detached).

    Attributes:
        frame_index: number of frames this stream has seen.
        disp_q: ``[B, 1, h, w]`` previous refined disparity, positive feature-res pixels
            (padded image coordinates) or ``None`` before the first frame.
        net_list: previous hidden states, one ``[B, C_l, h_l, w_l]`` per GRU level.
        fmap1: ``[B, C, h, w]`` previous left matching features (float32).
        T_world_cam: ``[B, 4, 4]`` float64 camera-to-world pose of the previous frame, or
            ``None`` when that frame had no pose.
        fallbacks: how many frames of this stream fell back to frame-0 initialisation.
        image_size: ``(H, W)`` of the unpadded images of this stream.
    """

    frame_index: int = 0
    disp_q: Tensor | None = None
    net_list: tuple[Tensor, ...] | None = None
    fmap1: Tensor | None = None
    T_world_cam: Tensor | None = None
    fallbacks: int = 0
    image_size: tuple[int, int] | None = None


@dataclass
class Prediction:
    """Output of one :meth:`Predictor.step`.

    Attributes:
        disparity: ``[B, 1, H, W]`` float32 positive full-resolution pixels (unpadded).
        disp_q: ``[B, 1, h, w]`` refined feature-resolution disparity (padded coordinates).
        fell_back: True if a pose was given but the warp covered too little of the frame,
            so the frame was initialised from scratch (WTA).
        coverage: fraction of the feature-res frame covered by the forward warp, or None
            when no warp was made.
        aux: the model's intermediates (``ModelOutput.aux``).
    """

    disparity: Tensor
    disp_q: Tensor
    fell_back: bool
    coverage: float | None
    aux: dict[str, Any] = field(default_factory=dict)


class Predictor:
    """Runs a :class:`~tcstereo_cli.model.tcstereo.TCStereo` frame by frame."""

    def __init__(
        self,
        model: nn.Module,
        iters: int = 5,
        precision: str = "auto",
        device: str = "auto",
        min_coverage: float = 0.2,
    ) -> None:
        raise NotImplementedError

    def init_state(self) -> StreamState:
        """State of a stream that has seen no frame."""
        return StreamState()

    def step(
        self,
        left: Tensor,
        right: Tensor,
        state: StreamState,
        K: Tensor,
        baseline: Tensor,
        T_world_cam: Tensor | None = None,
        grad: bool = False,
    ) -> tuple[Prediction, StreamState]:
        """Predict one frame; see the module docstring."""
        raise NotImplementedError
