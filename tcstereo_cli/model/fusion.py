"""Temporal state fusion (the reference's ``Lightfuse``, one per GRU level).

With ``h = tanh(current state)`` (TDC state or context "net" head) and ``x`` the previous
frame's hidden state backward-warped into the current view (zeros at frame 0)::

    z, r = sigmoid(conv_zr([h ‖ x])).split(C)        # 1x1 conv, 2C channels
    q    = tanh(conv_q([r * h ‖ x]))                 # 1x1 conv
    h0   = z * h + (1 - z) * q

``h0`` is the initial hidden state of the refinement at that level.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["StateFusion"]


class StateFusion(nn.Module):
    """GRU-like 1x1 fusion of the current state with the warped previous one.

    Args:
        dim: hidden channels ``C`` of this level.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim
        self.convzr = nn.Conv2d(2 * dim, 2 * dim, 1)
        self.convq = nn.Conv2d(2 * dim, dim, 1)

    def forward(self, h: Tensor, previous: Tensor) -> Tensor:
        """``h``, ``previous``: ``[B, C, H, W]`` (``h`` already ``tanh``-ed) -> ``[B, C, H, W]``."""
        if h.shape != previous.shape or h.dim() != 4 or h.shape[1] != self.dim:
            raise ValueError(
                f"h {tuple(h.shape)} and previous {tuple(previous.shape)} must both be [B, {self.dim}, H, W]"
            )
        z, r = torch.sigmoid(self.convzr(torch.cat([h, previous], dim=1))).split(self.dim, dim=1)
        q = torch.tanh(self.convq(torch.cat([r * h, previous], dim=1)))
        return z * h + (1.0 - z) * q
