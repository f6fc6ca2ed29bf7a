"""Shared-backbone encoder: multi-level context heads and the matching-feature head.

:class:`ContextEncoder` (the reference's ``cnet``, norm ``'none'``) runs on the left and
right images stacked on the batch axis:

* stem: 7x7 conv (stride 1 at 1/4 features, 2 at 1/8) + ReLU;
* ``layer1`` (stride 1), ``layer2`` (stride 2), ``layer3`` (stride 2):
  two residual blocks each; the result ``v`` (both images, feature resolution) feeds the
  matching-feature head;
* the **left half** continues into the context heads: level 0 at feature resolution,
  ``layer4`` (stride 2) -> level 1, ``layer5`` (stride 2) -> level 2. Each level has a
  "net" head (index 0; the completion module's context and, without TDC, the initial
  hidden state) and an "inp" head (index 1; the GRU / gradient context).

:class:`FeatureHead` (the reference's ``conv2``): a residual block with instance norm and
a 3x3 conv to ``feature_dim`` channels, applied to ``v``; split on the batch axis it gives
``fmap1`` (left) and ``fmap2`` (right), returned as float32.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["ResidualBlock", "ContextEncoder", "FeatureHead", "normalize_images"]


def normalize_images(images: Tensor) -> Tensor:
    """``[B, 3, H, W]`` RGB in ``[0, 255]`` -> ``[-1, 1]`` (``2 x / 255 - 1``, in that order of
    operations), a new tensor in the memory format of ``images``."""
    return torch.div(images, 255.0).mul_(2.0).sub_(1.0)


class ResidualBlock(nn.Module):
    """Two 3x3 convs with a residual connection (RAFT ``ResidualBlock``).

    ``norm`` is ``'none'`` or ``'instance'`` (non-affine, no running stats). A 1x1
    projection (``downsample.0``) is added when the stride or the channel count changes.
    """

    def __init__(self, in_dim: int, out_dim: int, norm: str = "none", stride: int = 1) -> None:
        super().__init__()
        if norm not in ("none", "instance"):
            raise ValueError(f"norm must be 'none' or 'instance', got {norm!r}")
        self.conv1 = nn.Conv2d(in_dim, out_dim, 3, stride=stride, padding=1)
        self.conv2 = nn.Conv2d(out_dim, out_dim, 3, padding=1)
        self.relu = nn.ReLU(inplace=True)

        def make_norm() -> nn.Module:
            return nn.InstanceNorm2d(out_dim) if norm == "instance" else nn.Identity()

        self.norm1, self.norm2 = make_norm(), make_norm()
        self.downsample: nn.Module | None = None
        if stride != 1 or in_dim != out_dim:
            self.downsample = nn.Sequential(nn.Conv2d(in_dim, out_dim, 1, stride=stride), make_norm())

    def forward(self, x: Tensor) -> Tensor:
        """``[B, in_dim, H, W]`` -> ``[B, out_dim, H/stride, W/stride]``."""
        y = self.relu(self.norm1(self.conv1(x)))
        y = self.relu(self.norm2(self.conv2(y)))
        if self.downsample is not None:
            x = self.downsample(x)
        return self.relu(x + y)


def _stage(in_dim: int, out_dim: int, stride: int) -> nn.Sequential:
    return nn.Sequential(ResidualBlock(in_dim, out_dim, "none", stride), ResidualBlock(out_dim, out_dim, "none", 1))


class ContextEncoder(nn.Module):
    """Multi-level context encoder (norm ``'none'``) that also returns the shared trunk.

    Args:
        dims: ``(d1, d2, d3)`` channels of the stem/``layer1``, ``layer2`` and
            ``layer3..5``.
        context_dims: output channels of the three context levels (finest first).
        n_downsample: 2 (features at 1/4) or 3 (1/8).
    """

    def __init__(self, dims: tuple[int, int, int], context_dims: tuple[int, int, int], n_downsample: int) -> None:
        super().__init__()
        d1, d2, d3 = dims
        self.stem = nn.Conv2d(3, d1, 7, stride=1 + (n_downsample > 2), padding=3)
        self.layer1 = _stage(d1, d1, 1)
        self.layer2 = _stage(d1, d2, 2)
        self.layer3 = _stage(d2, d3, 2)
        self.layer4 = _stage(d3, d3, 2)
        self.layer5 = _stage(d3, d3, 2)
        # Levels 0 and 1: residual block + 3x3 conv; level 2: a single 3x3 conv (per head).
        self.heads0 = nn.ModuleList(
            nn.Sequential(ResidualBlock(d3, d3, "none", 1), nn.Conv2d(d3, context_dims[0], 3, padding=1))
            for _ in range(2)
        )
        self.heads1 = nn.ModuleList(
            nn.Sequential(ResidualBlock(d3, d3, "none", 1), nn.Conv2d(d3, context_dims[1], 3, padding=1))
            for _ in range(2)
        )
        self.heads2 = nn.ModuleList(nn.Conv2d(d3, context_dims[2], 3, padding=1) for _ in range(2))

    def forward(self, images: Tensor) -> tuple[list[tuple[Tensor, Tensor]], Tensor]:
        """Encode left and right images stacked on the batch axis.

        Args:
            images: ``[2B, 3, H, W]`` normalised to ``[-1, 1]``; the first ``B`` are the
                left images.
        Returns:
            ``(levels, trunk)``: ``levels[l] = (net_l, inp_l)`` raw head outputs of the
            left images, ``[B, context_dims[l], H/f/2**l, W/f/2**l]`` with ``f`` the
            feature factor; ``trunk`` ``[2B, d3, H/f, W/f]`` for the feature head.
        """
        if images.dim() != 4 or images.shape[1] != 3 or images.shape[0] % 2:
            raise ValueError(f"images must be [2B, 3, H, W], got {tuple(images.shape)}")
        x = torch.relu(self.stem(images))
        trunk = self.layer3(self.layer2(self.layer1(x)))
        x = trunk[: trunk.shape[0] // 2]
        levels = [(self.heads0[0](x), self.heads0[1](x))]
        y = self.layer4(x)
        levels.append((self.heads1[0](y), self.heads1[1](y)))
        z = self.layer5(y)
        levels.append((self.heads2[0](z), self.heads2[1](z)))
        return levels, trunk


class FeatureHead(nn.Module):
    """Matching-feature head on the shared trunk (reference ``conv2``)."""

    def __init__(self, in_dim: int, feature_dim: int) -> None:
        super().__init__()
        self.block = ResidualBlock(in_dim, in_dim, "instance", 1)
        self.proj = nn.Conv2d(in_dim, feature_dim, 3, padding=1)

    def forward(self, trunk: Tensor) -> tuple[Tensor, Tensor]:
        """``trunk [2B, C, h, w]`` -> ``(fmap1, fmap2)``, each ``[B, feature_dim, h, w]`` float32."""
        f = self.proj(self.block(trunk)).float()
        return f[: f.shape[0] // 2], f[f.shape[0] // 2 :]
