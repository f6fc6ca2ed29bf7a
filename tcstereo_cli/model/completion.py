"""Temporal disparity completion (TDC): semi-dense disparity -> dense initial disparity.

Inputs at feature resolution: a semi-dense disparity (WTA at frame 0, forward-warped
previous disparity later; positive pixels, 0 in holes), its cost (cosine similarity,
detached), its binary mask and the three levels of context (the context encoder's "net"
heads).

Architecture (c = ``dim``, 64 in the reference; "block" = conv3x3 -> InstanceNorm ->
ReLU -> conv3x3; ``‖`` = channel concatenation, in this order):

1. stems (1x1 conv -> ReLU -> 1x1 conv): ``disp / beta`` (beta = 10) -> c,
   ``cost`` -> c/2, ``mask - 0.5`` -> c/2; fused by a 1x1 MLP ``[disp ‖ cost ‖ mask]``
   (2c -> 2c -> c).
2. encoder: ``x4 = block[x ‖ ctx0]``; ``x8 = block[block_s2(x4) ‖ ctx1]``;
   ``x16 = block[block_s2(x8) ‖ ctx2]``.
3. decoder (:class:`UpsampleBlock`, LeakyReLU 0.01): ``d8 = up(x16, skip x8)``,
   ``d4 = up(d8, skip x4)``.
4. heads on ``d4`` (conv3x3 -> ReLU -> conv3x3): ``mono`` and ``w = sigmoid(.)``;
   ``disp_init = w * sparse_disp + (1 - w) * beta * mono`` (the weight multiplies the
   semi-dense input, as the reference code does).
5. state features per GRU level (block on ``[decoder feature ‖ ctx_l]``, with
   ``x16``, ``d8``, ``d4`` for levels 2, 1, 0) -> ``hidden_dims[l]`` channels, returned
   before ``tanh``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["UpsampleBlock", "CompletionOutput", "TemporalDisparityCompletion"]

BETA = 10.0


class _ConvUnit(nn.Module):
    """One (transposed) convolution, optional InstanceNorm, LeakyReLU(0.01)."""

    def __init__(self, in_dim: int, out_dim: int, transposed: bool, norm: bool) -> None:
        super().__init__()
        if transposed:
            self.conv: nn.Module = nn.ConvTranspose2d(in_dim, out_dim, 4, stride=2, padding=1, bias=False)
        else:
            self.conv = nn.Conv2d(in_dim, out_dim, 3, padding=1, bias=False)
        self.norm: nn.Module = nn.InstanceNorm2d(out_dim) if norm else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return F.leaky_relu(self.norm(self.conv(x)), 0.01)


class UpsampleBlock(nn.Module):
    """Decoder step shared by the completion and gradient encoder-decoders.

    ``y = lrelu(IN(convT4x4_s2(x)))``; nearest-resized to ``skip`` if sizes differ;
    ``out = lrelu(norm(conv3x3(y + skip)))`` where ``norm`` is InstanceNorm when
    ``second_norm`` (completion) and identity otherwise (gradient predictor).
    """

    def __init__(self, in_dim: int, out_dim: int, second_norm: bool) -> None:
        super().__init__()
        self.conv1 = _ConvUnit(in_dim, out_dim, transposed=True, norm=True)
        self.conv2 = _ConvUnit(out_dim, out_dim, transposed=False, norm=second_norm)

    def forward(self, x: Tensor, skip: Tensor) -> Tensor:
        """``x [B, in, h, w]``, ``skip [B, out, H, W]`` (H ~ 2h) -> ``[B, out, H, W]``."""
        y = self.conv1(x)
        if y.shape[-2:] != skip.shape[-2:]:
            y = F.interpolate(y, size=skip.shape[-2:], mode="nearest")
        return self.conv2(y + skip)


def _mlp1x1(in_dim: int, mid: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_dim, mid, 1), nn.ReLU(inplace=True), nn.Conv2d(mid, out_dim, 1))


def _block(in_dim: int, mid: int, out_dim: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_dim, mid, 3, stride=stride, padding=1),
        nn.InstanceNorm2d(mid),
        nn.ReLU(inplace=True),
        nn.Conv2d(mid, out_dim, 3, padding=1),
    )


def _head(in_dim: int, mid: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_dim, mid, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(mid, 1, 3, padding=1))


@dataclass
class CompletionOutput:
    """Outputs of :class:`TemporalDisparityCompletion` (feature resolution, positive px).

    Attributes:
        disp_init: ``[B, 1, h, w]`` fused initial disparity.
        disp_mono: ``[B, 1, h, w]`` the network's own ("monocular") disparity, ``beta * mono``.
        w: ``[B, 1, h, w]`` in (0, 1), weight of the semi-dense input.
        states: per GRU level ``[B, hidden_dims[l], h/2**l, w/2**l]``, before ``tanh``.
    """

    disp_init: Tensor
    disp_mono: Tensor
    w: Tensor
    states: list[Tensor]


class TemporalDisparityCompletion(nn.Module):
    """TDC module (reference ``disp_completor``); see the module docstring.

    Args:
        context_dims: channels of the three context levels (finest first).
        hidden_dims: channels of the state outputs, one per GRU level (1 to 3 levels).
        dim: width ``c`` of the encoder-decoder (64 in the reference).
    """

    def __init__(self, context_dims: tuple[int, int, int], hidden_dims: tuple[int, ...], dim: int = 64) -> None:
        super().__init__()
        c, half = dim, dim // 2
        self.conv_disp_stem = _mlp1x1(1, c, c)
        self.conv_cost_stem = _mlp1x1(1, half, half)
        self.conv_mask_stem = _mlp1x1(1, half, half)
        self.conv_disp_fuse = _mlp1x1(c + 2 * half, 2 * c, c)
        self.conv_4_4 = _block(c + context_dims[0], c + context_dims[0], c)
        self.conv_4_8 = _block(c, c, c, stride=2)
        self.conv_8_8 = _block(c + context_dims[1], c + context_dims[1], c)
        self.conv_8_16 = _block(c, c, c, stride=2)
        self.conv_16_16 = _block(c + context_dims[2], c + context_dims[2], c)
        self.conv_16_8 = UpsampleBlock(c, c, second_norm=True)
        self.conv_8_4 = UpsampleBlock(c, c, second_norm=True)
        self.disp_head = _head(c, 2 * c)
        self.w_head = _head(c, 2 * c)
        n = len(hidden_dims)
        names = ("conv_out4_disp", "conv_out8_disp", "conv_out16_disp")
        for level in range(n):
            ch = c + context_dims[level]
            setattr(self, names[level], _block(ch, ch, hidden_dims[level]))
        self.n_levels = n

    def forward(self, sparse_disp: Tensor, cost: Tensor, sparse_mask: Tensor, context: list[Tensor]) -> CompletionOutput:
        """Complete the semi-dense disparity.

        Args:
            sparse_disp: ``[B, 1, h, w]`` positive px at feature resolution, 0 in holes.
            cost: ``[B, 1, h, w]`` cosine cost of the semi-dense samples (detached by the caller).
            sparse_mask: ``[B, 1, h, w]`` 1 where ``sparse_disp`` is valid.
            context: three tensors ``[B, context_dims[l], h/2**l, w/2**l]``.
        """
        if sparse_disp.dim() != 4 or sparse_disp.shape[1] != 1:
            raise ValueError(f"sparse_disp must be [B, 1, h, w], got {tuple(sparse_disp.shape)}")
        if cost.shape != sparse_disp.shape or sparse_mask.shape != sparse_disp.shape:
            raise ValueError(
                f"cost {tuple(cost.shape)} and sparse_mask {tuple(sparse_mask.shape)} must match "
                f"sparse_disp {tuple(sparse_disp.shape)}"
            )
        if len(context) != 3:
            raise ValueError(f"context needs 3 levels, got {len(context)}")
        x = torch.cat(
            [
                self.conv_disp_stem(sparse_disp / BETA),
                self.conv_cost_stem(cost),
                self.conv_mask_stem(sparse_mask - 0.5),
            ],
            dim=1,
        )
        x = self.conv_disp_fuse(x)
        x4 = self.conv_4_4(torch.cat([x, context[0]], dim=1))
        x8 = self.conv_8_8(torch.cat([self.conv_4_8(x4), context[1]], dim=1))
        x16 = self.conv_16_16(torch.cat([self.conv_8_16(x8), context[2]], dim=1))
        d8 = self.conv_16_8(x16, x8)
        d4 = self.conv_8_4(d8, x4)
        mono = BETA * self.disp_head(d4)
        w = torch.sigmoid(self.w_head(d4))
        disp_init = w * sparse_disp + (1.0 - w) * mono
        feats = (d4, d8, x16)
        heads = (self.conv_out4_disp, getattr(self, "conv_out8_disp", None), getattr(self, "conv_out16_disp", None))
        states = [heads[l](torch.cat([feats[l], context[l]], dim=1)) for l in range(self.n_levels)]
        return CompletionOutput(disp_init=disp_init, disp_mono=mono, w=w, states=states)
