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
            level = _full_precision(corr).reshape(b * h * w1, w2)
            lengths = [w2 // 2**i for i in range(num_levels)]
            starts = [sum(n + 2 for n in lengths[:i]) for i in range(num_levels)]
            # All levels side by side, each with one zero on both sides, so that a lookup is
            # a single gather: an index outside a level is clamped onto one of its zeros.
            self._table = level.new_zeros(b * h * w1, starts[-1] + lengths[-1] + 2)  # [B*H*W1, sum(L_i + 2)]
            for i, (start, n) in enumerate(zip(starts, lengths)):
                if i:  # the mean of pairs, as avg_pool1d(kernel 2, stride 2) computes it, odd tail dropped
                    level = (level[:, 0 : 2 * n : 2] + level[:, 1 : 2 * n : 2]) / 2
                self._table[:, start + 1 : start + 1 + n] = level
            self._lengths = torch.tensor(lengths, device=corr.device).view(1, -1, 1)
            self._starts = torch.tensor(starts, device=corr.device).view(1, -1, 1)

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
            table = self._table
            c = coords_x.to(table.dtype).permute(0, 2, 3, 1).reshape(b * h * w1, 1)
            r = self.radius
            # Samples c/2^i + k (k = -r..r) share the fraction of c/2^i: gather the 2r+2
            # integer neighbours v[x0-r .. x0+r+1] once and blend consecutive pairs.
            scale = torch.tensor([2.0**-i for i in range(self.num_levels)], dtype=c.dtype, device=c.device)
            pos = c * scale  # [N, levels], exact (powers of two)
            x0 = torch.floor(pos)
            frac = (pos - x0).unsqueeze(-1)  # [N, levels, 1]
            steps = torch.arange(-r, r + 2, device=c.device)
            idx = x0.long().unsqueeze(-1) + steps  # [N, levels, 2r+2], level-local in [-1, L] after clamping
            idx = torch.minimum(idx.clamp(min=-1), self._lengths) + 1 + self._starts
            values = torch.gather(table, 1, idx.reshape(idx.shape[0], -1)).view(idx.shape)
            out = (1 - frac) * values[..., :-1] + frac * values[..., 1:]  # [N, levels, 2r+1]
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
