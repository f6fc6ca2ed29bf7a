"""All-pairs 1-D cosine correlation, its lookup pyramid, the masked cost volume and WTA.

Indexing convention (used by every function here): ``corr[b, y, x1, x2]`` correlates
left pixel ``(x1, y)`` with right pixel ``(x2, y)`` of the same row; the disparity of
that pair is ``d = x1 - x2`` (positive pixels). Everything runs in float32 (float64
inputs stay float64), with autocast switched off locally, as in the reference.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["cosine_correlation", "CorrPyramid1D", "masked_cost_volume", "wta_disparity"]


def _full_precision(x: Tensor) -> Tensor:
    return x if x.dtype == torch.float64 else x.float()


def _check_4d(name: str, x: Tensor) -> None:
    if x.dim() != 4:
        raise ValueError(f"{name}: expected a 4-D tensor, got shape {tuple(x.shape)}")


def cosine_correlation(fmap1: Tensor, fmap2: Tensor) -> Tensor:
    """Cosine similarity of all pixel pairs on the same row.

    Args:
        fmap1, fmap2: ``[B, C, H, W]`` left / right features (any float dtype).

    Returns:
        ``corr [B, H, W1, W2]`` float32 (float64 for float64 input), each feature vector
        L2-normalised over channels with ``eps = 1e-12``; values in ``[-1, 1]``.

    Example:
        >>> f = torch.randn(1, 8, 2, 5)
        >>> cosine_correlation(f, f).diagonal(dim1=2, dim2=3).allclose(torch.ones(1, 2, 5))
        True
    """
    _check_4d("fmap1", fmap1)
    if fmap1.shape[:3] != fmap2.shape[:3]:
        raise ValueError(
            f"fmap1 and fmap2 must share [B, C, H], got {tuple(fmap1.shape)} and {tuple(fmap2.shape)}"
        )
    with torch.autocast(device_type=fmap1.device.type, enabled=False):
        n1 = F.normalize(_full_precision(fmap1), dim=1, eps=1e-12)
        n2 = F.normalize(_full_precision(fmap2), dim=1, eps=1e-12)
        return torch.einsum("bchi,bchj->bhij", n1, n2)


def _linear_sample_1d(values: Tensor, x: Tensor) -> Tensor:
    """Linear interpolation of ``values [N, L]`` at positions ``x [N, S]`` (0 outside [0, L-1])."""
    length = values.shape[-1]
    x0 = torch.floor(x)
    frac = x - x0
    x0 = x0.long()
    out = torch.zeros_like(x)
    for idx, weight in ((x0, 1.0 - frac), (x0 + 1, frac)):
        inside = (idx >= 0) & (idx < length)
        picked = torch.gather(values, 1, idx.clamp(0, length - 1))
        out = out + torch.where(inside, picked * weight, torch.zeros_like(picked))
    return out


class CorrPyramid1D:
    """Correlation pyramid along ``x2`` with a radius lookup (RAFT-Stereo style).

    Level 0 is ``corr``; level ``i`` averages pairs of ``x2`` entries of level ``i-1``
    (floor of odd widths). A lookup at right-image position ``c`` samples level ``i`` at
    ``c / 2**i + k`` for ``k = -radius..radius`` by linear interpolation, zero outside
    the level (``grid_sample`` with ``align_corners=True`` semantics: sample ``j`` sits at
    position ``j``).

    Args:
        corr: ``[B, H, W1, W2]`` from :func:`cosine_correlation` (not masked).
        num_levels: pyramid levels.
        radius: lookup radius ``r`` (``2r + 1`` samples per level).
    """

    def __init__(self, corr: Tensor, num_levels: int = 4, radius: int = 4) -> None:
        _check_4d("corr", corr)
        if num_levels < 1 or radius < 0:
            raise ValueError(f"need num_levels >= 1 and radius >= 0, got {num_levels}, {radius}")
        if corr.shape[3] < 2 ** (num_levels - 1):
            raise ValueError(
                f"corr: width W2={corr.shape[3]} is too narrow for {num_levels} pyramid levels (shape {tuple(corr.shape)})"
            )
        self.num_levels = num_levels
        self.radius = radius
        self.shape = tuple(corr.shape)
        b, h, w1, w2 = corr.shape
        with torch.autocast(device_type=corr.device.type, enabled=False):
            level = _full_precision(corr).reshape(b * h * w1, 1, w2)
            self.levels: list[Tensor] = [level.reshape(b * h * w1, w2)]
            for _ in range(1, num_levels):
                level = F.avg_pool1d(level, kernel_size=2, stride=2)
                self.levels.append(level.reshape(b * h * w1, -1))

    @property
    def channels(self) -> int:
        """Number of output channels, ``num_levels * (2 radius + 1)``."""
        return self.num_levels * (2 * self.radius + 1)

    def __call__(self, coords_x: Tensor) -> Tensor:
        """Look up the pyramid.

        Args:
            coords_x: ``[B, 1, H, W1]`` right-image x position per left pixel, pixels
                (``x1 - disparity``).

        Returns:
            ``[B, num_levels * (2 radius + 1), H, W1]`` float32, channels level-major, then
            ``k`` ascending.
        """
        b, h, w1, _ = self.shape
        if coords_x.shape != (b, 1, h, w1):
            raise ValueError(f"coords_x: expected shape {(b, 1, h, w1)}, got {tuple(coords_x.shape)}")
        with torch.autocast(device_type=coords_x.device.type, enabled=False):
            levels = self.levels
            c = coords_x.to(levels[0].dtype).permute(0, 2, 3, 1).reshape(b * h * w1, 1)
            offsets = torch.arange(-self.radius, self.radius + 1, device=c.device, dtype=c.dtype)
            samples = [
                _linear_sample_1d(level, c / 2**i + offsets[None, :]) for i, level in enumerate(levels)
            ]
            out = torch.cat(samples, dim=1)  # [B*H*W1, channels]
            return out.reshape(b, h, w1, -1).permute(0, 3, 1, 2).contiguous()


def masked_cost_volume(corr: Tensor) -> Tensor:
    """Cost volume over disparity candidates, negative disparities masked.

    Args:
        corr: ``[B, H, W1, W2]``.
    Returns:
        ``[B, W2, H, W1]``: ``corr`` permuted, with entries where ``x2 > x1`` set to 0.
    """
    _check_4d("corr", corr)
    w1, w2 = corr.shape[2], corr.shape[3]
    cv = corr.permute(0, 3, 1, 2)
    x1 = torch.arange(w1, device=corr.device)
    x2 = torch.arange(w2, device=corr.device)
    negative = (x2[:, None] > x1[None, :])[None, :, None, :]  # [1, W2, 1, W1]
    return cv.masked_fill(negative, 0.0)


def wta_disparity(cost_volume: Tensor, threshold: float = 0.3) -> tuple[Tensor, Tensor, Tensor]:
    """Winner-take-all semi-dense disparity with a distinctiveness test.

    For every left pixel: ``main = max_x2 CV``, ``idx = argmax`` (torch's tie rule);
    ``sub`` = the maximum after zeroing the candidates ``x2`` in ``{idx-1, idx, idx+1}``;
    the pixel is kept when ``main - sub > threshold``.

    Args:
        cost_volume: ``[B, W2, H, W1]`` from :func:`masked_cost_volume`.
        threshold: the margin (0.3 in the reference, at training and test time).

    Returns:
        ``(sparse_disp, cost, mask)``, each ``[B, 1, H, W1]`` float: ``sparse_disp =
        (x1 - idx) * mask`` (pixels), ``cost = main * mask``, ``mask`` in {0, 1}.
    """
    _check_4d("cost_volume", cost_volume)
    with torch.autocast(device_type=cost_volume.device.type, enabled=False):
        cv = _full_precision(cost_volume)
        main, idx = torch.max(cv, dim=1, keepdim=True)  # [B, 1, H, W1]
        x2 = torch.arange(cv.shape[1], device=cv.device).view(1, -1, 1, 1)
        near = (x2 >= idx - 1) & (x2 <= idx + 1)
        sub = cv.masked_fill(near, 0.0).max(dim=1, keepdim=True).values
        mask = (main - sub > threshold).to(cv.dtype)
        x1 = torch.arange(cv.shape[3], device=cv.device, dtype=cv.dtype).view(1, 1, 1, -1)
        sparse_disp = (x1 - idx.to(cv.dtype)) * mask
        return sparse_disp, main * mask, mask
