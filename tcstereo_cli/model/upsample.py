"""Convex upsampling (RAFT): each fine pixel is a softmax-weighted mix of the 3x3 coarse
neighbours of its parent pixel."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["convex_upsample"]


def convex_upsample(x: Tensor, mask: Tensor, factor: int = 4) -> Tensor:
    """Upsample ``x [B, 1, h, w]`` by ``factor`` with the learned convex ``mask``.

    Args:
        x: ``[B, 1, h, w]`` coarse field (flow or disparity in coarse pixels); it is
            multiplied by ``factor`` here (coarse -> fine pixel units).
        mask: ``[B, 9 * factor**2, h, w]`` logits; channel ``k * factor**2 + factor * sy + sx``
            weighs neighbour ``k`` (3x3, row-major, zero padding) for sub-pixel ``(sx, sy)``.
    Returns:
        ``[B, 1, factor * h, factor * w]``.
    """
    raise NotImplementedError
