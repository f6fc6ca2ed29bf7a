"""All-pairs 1-D cosine correlation, its lookup pyramid, the masked cost volume and WTA.

Indexing: ``corr[b, y, x1, x2]`` correlates left pixel ``(x1, y)`` with right pixel
``(x2, y)``; disparity ``d = x1 - x2``. Everything here runs in float32 (the callers
disable autocast around it).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["cosine_correlation", "CorrPyramid1D", "masked_cost_volume", "wta_disparity"]


def cosine_correlation(fmap1: Tensor, fmap2: Tensor) -> Tensor:
    """Cosine similarity of all pixel pairs on the same row.

    Args:
        fmap1, fmap2: ``[B, C, H, W]`` left / right features (cast to float32).
    Returns:
        ``[B, H, W1, W2]`` float32, features L2-normalised over channels (eps 1e-12).
    """
    raise NotImplementedError


class CorrPyramid1D:
    """Correlation pyramid (average pooling by 2 along ``x2``) with a radius lookup.

    Args:
        corr: ``[B, H, W1, W2]`` from :func:`cosine_correlation`.
        num_levels: pyramid levels (level 0 is ``corr`` itself).
        radius: samples ``k = -radius..radius`` per level.
    """

    def __init__(self, corr: Tensor, num_levels: int = 4, radius: int = 4) -> None:
        raise NotImplementedError

    def __call__(self, coords_x: Tensor) -> Tensor:
        """Look up at ``coords_x [B, 1, H, W]`` (right-image x, pixels) ->
        ``[B, num_levels * (2 radius + 1), H, W]`` float32, level-major then ``k`` ascending;
        level ``i`` is sampled at ``coords_x / 2**i + k`` with linear interpolation, 0 outside."""
        raise NotImplementedError


def masked_cost_volume(corr: Tensor) -> Tensor:
    """``corr [B, H, W1, W2]`` -> ``[B, W2, H, W1]`` with entries ``x2 > x1`` set to 0."""
    raise NotImplementedError


def wta_disparity(cost_volume: Tensor, threshold: float = 0.3) -> tuple[Tensor, Tensor, Tensor]:
    """Winner-take-all semi-dense disparity from the masked cost volume ``[B, W2, H, W1]``.

    ``main = max_x2``, ``idx = argmax``; ``sub`` = max after zeroing ``x2`` in
    ``{idx-1, idx, idx+1}``; ``mask = 1[main - sub > threshold]``.

    Returns:
        ``(sparse_disp [B, 1, H, W1] = (x1 - idx) * mask, cost [B, 1, H, W1] = main * mask,
        mask [B, 1, H, W1])``, float32.
    """
    raise NotImplementedError
