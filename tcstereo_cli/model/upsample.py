"""Convex upsampling (RAFT): every fine pixel is a softmax-weighted mix of the 3x3 coarse
neighbours of its parent pixel. Runs in float32 with autocast off."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["convex_upsample"]


def convex_upsample(x: Tensor, mask: Tensor, factor: int = 4) -> Tensor:
    """Upsample ``x`` by ``factor`` with a learned convex combination.

    Args:
        x: ``[B, D, h, w]`` coarse field (``D = 1`` for flow / disparity) in coarse pixels;
            it is multiplied by ``factor`` here (coarse -> fine pixel units).
        mask: ``[B, 9 * factor**2, h, w]`` logits; channel ``k * factor**2 + factor * sy + sx``
            weighs neighbour ``k`` (3x3 row-major, ``k = 4`` is the centre; zero padding
            outside the image) for the fine pixel ``(factor * x + sx, factor * y + sy)``.

    Returns:
        ``[B, D, factor * h, factor * w]`` float32.
    """
    if x.dim() != 4 or mask.dim() != 4:
        raise ValueError(f"x and mask must be 4-D, got {tuple(x.shape)} and {tuple(mask.shape)}")
    b, d, h, w = x.shape
    if mask.shape != (b, 9 * factor * factor, h, w):
        raise ValueError(
            f"mask: expected shape {(b, 9 * factor * factor, h, w)} for x {tuple(x.shape)}, got {tuple(mask.shape)}"
        )
    with torch.autocast(device_type=x.device.type, enabled=False):
        dtype = torch.float64 if x.dtype == torch.float64 else torch.float32
        # Pixel-major [B, h, w, 1, 9, f*f]: free for the channels_last masks of autocast runs, where
        # the channel-major view made the softmax and the sum stride across the whole map
        # (3x slower per frame on a CPU); a contiguous mask pays one transposing copy.
        logits = mask.permute(0, 2, 3, 1).to(dtype).reshape(b, h, w, 1, 9, factor * factor)
        weights = torch.softmax(logits, dim=4)
        neighbours = F.unfold(factor * x.to(dtype), kernel_size=3, padding=1).view(b, d, 9, h, w)
        up = (weights * neighbours.permute(0, 3, 4, 1, 2)[..., None]).sum(dim=4)  # [B, h, w, D, f*f]
        up = up.view(b, h, w, d, factor, factor)  # [B, h, w, D, f(sy), f(sx)]
        return up.permute(0, 3, 1, 4, 2, 5).reshape(b, d, factor * h, factor * w)
