"""Iterative refinement: disparity-space GRU update and gradient-space refinement.

Parts (reference names in brackets):

* :class:`MotionEncoder` [``update_block.encoder``] -- correlation + current flow ->
  motion features (``motion_dim`` channels, the last one the flow itself).
* :class:`ConvGRU` [``gru08/16/32``] -- ``z, r = sigmoid(convzr[h ‖ x] + (cz, cr))``,
  ``q = tanh(convq[r h ‖ x] + cq)``, ``h' = (1 - z) h + z q``.
* :class:`UpdateBlock` [``update_block``] -- multi-level GRUs (coarsest first) and the
  delta head; ``delta`` is a *flow* increment (``flow = -disparity``).
* :class:`GradientRefiner` [``disp_grad_refine``] -- encoder-decoder in the gradient
  space: refines the forward-difference gradients of the current disparity from 16
  plane-fit candidates and the gradient context; returns refined gradients and a context.
* :class:`Propagation` [``disp_refine``] -- gradient-guided propagation: softmax weights
  over the 9 planar candidates from the 3x3 neighbourhood; also the convex-upsampling
  mask head.
* :class:`HiddenStateUpdater` [``hiddenstate_update``] -- 1x1 GRU that writes the
  propagation's correction ``refined - disp_q`` back into the finest hidden state.
* :class:`MaskHead` -- convex-upsampling mask from the finest hidden state, used only
  when dual-space refinement is switched off (RAFT-Stereo baseline).

All tensors here are at feature resolution ``[B, C, h, w]``; disparities in positive
feature-resolution pixels unless named ``flow``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from tcstereo_cli.model.completion import UpsampleBlock
from tcstereo_cli.model.disparity_gradients import (
    forward_gradients,
    plane_gradient_candidates,
    propagation_candidates,
)

__all__ = [
    "MotionEncoder",
    "ConvGRU",
    "UpdateBlock",
    "GradientRefiner",
    "Propagation",
    "HiddenStateUpdater",
    "MaskHead",
    "pool2x",
    "resize_to",
]

#: Scale of the gradients fed to / returned by the gradient predictor.
GRAD_SCALE = 5.0


def pool2x(x: Tensor) -> Tensor:
    """3x3 average pooling with stride 2 and padding 1 (``[B,C,H,W] -> [B,C,ceil(H/2),ceil(W/2)]``)."""
    return F.avg_pool2d(x, 3, stride=2, padding=1)


def resize_to(x: Tensor, ref: Tensor) -> Tensor:
    """Bilinear resize of ``x`` to ``ref``'s spatial size (align_corners=True)."""
    return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=True)


class MotionEncoder(nn.Module):
    """Flow ``[B, 1, h, w]`` and correlation ``[B, corr_ch, h, w]`` -> ``[B, motion_dim, h, w]``
    (the last channel is the flow itself)."""

    def __init__(self, corr_channels: int, motion_dim: int = 128) -> None:
        super().__init__()
        self.convc1 = nn.Conv2d(corr_channels, 64, 1)
        self.convc2 = nn.Conv2d(64, 64, 3, padding=1)
        self.convf1 = nn.Conv2d(1, 64, 7, padding=3)
        self.convf2 = nn.Conv2d(64, 64, 3, padding=1)
        self.conv = nn.Conv2d(128, motion_dim - 1, 3, padding=1)

    def forward(self, flow: Tensor, corr: Tensor) -> Tensor:
        c = F.relu(self.convc2(F.relu(self.convc1(corr))))
        f = F.relu(self.convf2(F.relu(self.convf1(flow))))
        out = F.relu(self.conv(torch.cat([c, f], dim=1)))
        return torch.cat([out, flow.to(out.dtype)], dim=1)


class ConvGRU(nn.Module):
    """Convolutional GRU with additive context terms (see module docstring).

    Args:
        hidden_dim: channels of ``h``.
        input_dim: channels of the concatenated inputs ``x``.
        kernel_size: 3 (refinement GRUs) or 1.
    """

    def __init__(self, hidden_dim: int, input_dim: int, kernel_size: int = 3) -> None:
        super().__init__()
        self.hidden_dim = hidden_dim
        self.convzr = nn.Conv2d(hidden_dim + input_dim, 2 * hidden_dim, kernel_size, padding=kernel_size // 2)
        self.convq = nn.Conv2d(hidden_dim + input_dim, hidden_dim, kernel_size, padding=kernel_size // 2)

    def forward(self, h: Tensor, cz: Tensor, cr: Tensor, cq: Tensor, *inputs: Tensor) -> Tensor:
        """``h [B, C, H, W]``, context terms ``[B, C, H, W]``, inputs concatenated -> new ``h``."""
        x = torch.cat(inputs, dim=1)
        z, r = self.convzr(torch.cat([h, x], dim=1)).split(self.hidden_dim, dim=1)
        z = torch.sigmoid(z + cz)
        r = torch.sigmoid(r + cr)
        q = torch.tanh(self.convq(torch.cat([r * h, x], dim=1)) + cq)
        return (1.0 - z) * h + z * q


class DeltaHead(nn.Module):
    """conv3x3 -> ReLU -> conv3x3 to one channel (reference ``FlowHead`` with 1 output)."""

    def __init__(self, in_dim: int, mid: int = 256) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_dim, mid, 3, padding=1)
        self.conv2 = nn.Conv2d(mid, 1, 3, padding=1)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv2(F.relu(self.conv1(x)))


class UpdateBlock(nn.Module):
    """Multi-level GRU update in disparity space.

    Args:
        hidden_dims: per level, finest first (1-3 levels).
        corr_channels: channels of one correlation lookup.
        motion_dim: channels of the motion features.
    """

    def __init__(self, hidden_dims: tuple[int, ...], corr_channels: int, motion_dim: int = 128) -> None:
        super().__init__()
        n = len(hidden_dims)
        self.n_levels = n
        self.motion_encoder = MotionEncoder(corr_channels, motion_dim)
        self.gru0 = ConvGRU(hidden_dims[0], motion_dim + (hidden_dims[1] if n > 1 else 0))
        if n > 1:
            self.gru1 = ConvGRU(hidden_dims[1], hidden_dims[0] + (hidden_dims[2] if n > 2 else 0))
        if n > 2:
            self.gru2 = ConvGRU(hidden_dims[2], hidden_dims[1])
        self.delta_head = DeltaHead(hidden_dims[0])

    def forward(
        self, net: list[Tensor], inp: list[list[Tensor]], corr: Tensor, flow: Tensor
    ) -> tuple[list[Tensor], Tensor]:
        """One update.

        Args:
            net: hidden states per level (finest first), ``[B, C_l, h_l, w_l]``.
            inp: per level the context terms ``[cz, cr, cq]``.
            corr: ``[B, corr_channels, h, w]`` correlation lookup at the current estimate.
            flow: ``[B, 1, h, w]`` current flow (``-disparity``).
        Returns:
            ``(new net list, delta [B, 1, h, w])`` -- ``delta`` is added to the flow.
        """
        net = list(net)
        n = self.n_levels
        if n > 2:
            net[2] = self.gru2(net[2], *inp[2], pool2x(net[1]))
        if n > 1:
            extra = [pool2x(net[0])] + ([resize_to(net[2], net[1])] if n > 2 else [])
            net[1] = self.gru1(net[1], *inp[1], *extra)
        motion = self.motion_encoder(flow, corr)
        extra0 = [resize_to(net[1], net[0])] if n > 1 else []
        net[0] = self.gru0(net[0], *inp[0], motion, *extra0)
        return net, self.delta_head(net[0])


def _conv_relu(in_dim: int, out_dim: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_dim, out_dim, 3, stride=stride, padding=1), nn.ReLU(inplace=True))


def _two_convs(in_dim: int, mid: int, out_dim: int, kernel: int, last_kernel: int | None = None, tail: bool = False) -> nn.Sequential:
    lk = kernel if last_kernel is None else last_kernel
    layers: list[nn.Module] = [
        nn.Conv2d(in_dim, mid, kernel, padding=kernel // 2),
        nn.ReLU(inplace=True),
        nn.Conv2d(mid, out_dim, lk, padding=lk // 2),
    ]
    if tail:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class GradientRefiner(nn.Module):
    """Gradient-space encoder-decoder (reference ``DispGradPredictor``).

    Widths are multiples of ``dim`` = c (64 in the reference). Inputs: ``5 g``
    (forward-difference gradients of ``disp_q``) through a stem (2 -> c/2), the 16
    plane-fit candidates (channels ``component * 16 + k``, unscaled) through a stem
    (32 -> c), and the three levels of gradient context. Encoder (conv3x3 + ReLU):
    ``x4 = [grad ‖ cand ‖ gctx0] -> c``; ``x8 = [s2(x4) ‖ gctx1] -> 1.5c``;
    ``x16 = [s2(x8) ‖ gctx2] -> 2c``; decoder :class:`UpsampleBlock` (no second norm)
    back to the feature grid; heads: ``residual`` (2 ch) and a context (conv3x3 + ReLU,
    c ch).

    Returns ``(g + residual / 5, context)``.
    """

    def __init__(self, grad_context_dim: int = 64, dim: int = 64) -> None:
        super().__init__()
        gc, c = grad_context_dim, dim
        c2, c3, c4 = c // 2, 3 * c // 2, 2 * c
        self.conv_grad_stem = _two_convs(2, c2, c2, 3)
        self.conv_grad_candidate_stem = _two_convs(32, c, c, 3)
        self.conv_4_4 = _conv_relu(c2 + c + gc, c)
        self.conv_4_8 = _conv_relu(c, c3, stride=2)
        self.conv_8_8 = _conv_relu(c3 + gc, c3)
        self.conv_8_16 = _conv_relu(c3, c4, stride=2)
        self.conv_16_16 = _conv_relu(c4 + gc, c4)
        self.conv_16_8 = UpsampleBlock(c4, c3, second_norm=False)
        self.conv_8_4 = UpsampleBlock(c3, c, second_norm=False)
        self.residual_head = _two_convs(c, c4, 2, 3)
        self.conv_out = _conv_relu(c, c)

    def forward(self, disp: Tensor, grad_context: list[Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        """``disp [B, 1, h, w]`` positive px, ``grad_context`` 3 levels ``[B, gc, h/2**l, w/2**l]``.

        Returns:
            ``(refined_grad [B, 2, h, w], context [B, c, h, w], grad [B, 2, h, w])`` where
            ``grad`` is the unrefined forward difference (d/dx, d/dy) in px per px.
        """
        grad = forward_gradients(disp)
        cands = plane_gradient_candidates(disp).flatten(1, 2)
        x = torch.cat(
            [self.conv_grad_stem(GRAD_SCALE * grad), self.conv_grad_candidate_stem(cands), grad_context[0]], dim=1
        )
        x4 = self.conv_4_4(x)
        x8 = self.conv_8_8(torch.cat([self.conv_4_8(x4), grad_context[1]], dim=1))
        x16 = self.conv_16_16(torch.cat([self.conv_8_16(x8), grad_context[2]], dim=1))
        d4 = self.conv_8_4(self.conv_16_8(x16, x8), x4)
        refined = grad + self.residual_head(d4) / GRAD_SCALE
        return refined, self.conv_out(d4), grad


class Propagation(nn.Module):
    """Gradient-guided propagation (reference ``DispRefine``) and the convex-upsampling mask.

    With c = ``dim`` (64 in the reference): ``ctx = compress([net0 ‖ grad_context])``
    (3x3, 1.5c ch), ``feat = stem([cands ‖ |dg|])`` (1x1, 1.5c ch),
    ``fused = fuse([feat ‖ ctx])`` (3x3 + ReLU, 2c ch), weights
    ``softmax(w_head(fused))`` over the 9 candidates, ``refined = sum(w * cands)``;
    mask ``0.25 * mask_head(fused)`` with ``9 * factor**2`` channels.
    """

    def __init__(self, hidden_dim: int, dim: int = 64, factor: int = 4) -> None:
        super().__init__()
        c3, c4 = 3 * dim // 2, 2 * dim
        self.context_compress = _two_convs(hidden_dim + dim, c3, c3, 3)
        self.disp_f_stem = _two_convs(27, c3, c3, 1)
        self.conv_fuse = _two_convs(2 * c3, c4, c4, 3, tail=True)
        self.w_head = _two_convs(c4, c4, 9, 3, last_kernel=1)
        self.mask = _two_convs(c4, 2 * c4, 9 * factor * factor, 3, last_kernel=1)

    def forward(
        self, disp: Tensor, grad: Tensor, net0: Tensor, context: Tensor, with_mask: bool
    ) -> tuple[Tensor, Tensor | None, Tensor]:
        """Propagate.

        Args:
            disp: ``[B, 1, h, w]`` current disparity ``disp_q`` (positive px).
            grad: ``[B, 2, h, w]`` refined gradients.
            net0: ``[B, C, h, w]`` finest hidden state after the GRU.
            context: ``[B, c, h, w]`` gradient-predictor context.
            with_mask: also compute the up-sampling mask.
        Returns:
            ``(refined [B, 1, h, w], mask [B, 9 f^2, h, w] | None, weights [B, 9, h, w])``.
        """
        cands, diffs = propagation_candidates(disp, grad)
        ctx = self.context_compress(torch.cat([net0, context], dim=1))
        feat = self.disp_f_stem(torch.cat([cands.to(ctx.dtype), diffs.to(ctx.dtype)], dim=1))
        fused = self.conv_fuse(torch.cat([feat, ctx], dim=1))
        weights = torch.softmax(self.w_head(fused).float(), dim=1)
        refined = (weights * cands.float()).sum(dim=1, keepdim=True)
        mask = 0.25 * self.mask(fused) if with_mask else None
        return refined, mask, weights


class HiddenStateUpdater(nn.Module):
    """1x1 GRU writing the propagation correction back into the finest hidden state.

    ``x = convs(refined - disp_q)`` (1x1: 1 -> 64, LeakyReLU 0.01, -> 64); ``z, r = sigmoid(convzr[h ‖ x])``;
    ``q = tanh(convq[r h ‖ x])``; ``h' = z h + (1 - z) q`` (note: the opposite gate
    convention to :class:`ConvGRU`, as in the reference).
    """

    def __init__(self, hidden_dim: int, dim: int = 64) -> None:
        super().__init__()
        self.hidden_dim = hidden_dim
        self.convs = nn.Sequential(nn.Conv2d(1, dim, 1), nn.LeakyReLU(0.01, inplace=True), nn.Conv2d(dim, dim, 1))
        self.convzr = nn.Conv2d(hidden_dim + dim, 2 * hidden_dim, 1)
        self.convq = nn.Conv2d(hidden_dim + dim, hidden_dim, 1)

    def forward(self, h: Tensor, correction: Tensor) -> Tensor:
        """``h [B, C, h, w]``, ``correction [B, 1, h, w]`` (px) -> new ``h``."""
        x = self.convs(correction.to(h.dtype))
        z, r = torch.sigmoid(self.convzr(torch.cat([h, x], dim=1))).split(self.hidden_dim, dim=1)
        q = torch.tanh(self.convq(torch.cat([r * h, x], dim=1)))
        return z * h + (1.0 - z) * q


class MaskHead(nn.Module):
    """Convex-upsampling mask from the finest hidden state (used without dual-space refinement)."""

    def __init__(self, hidden_dim: int, factor: int) -> None:
        super().__init__()
        self.net = _two_convs(hidden_dim, 256, 9 * factor * factor, 3, last_kernel=1)

    def forward(self, net0: Tensor) -> Tensor:
        """``[B, C, h, w]`` -> ``0.25 * logits [B, 9 f^2, h, w]``."""
        return 0.25 * self.net(net0)
