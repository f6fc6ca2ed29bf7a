"""Training losses of TC-Stereo (paper Sec. 3.4, SPEC section 5).

The per-frame loss is

    L = λ_cv·L_cv + L_disp + λ_grad·L_grad

* ``L_cv`` -- contrastive loss on the masked cost volume (HITNet style), margin
  ``η = 0.5``, the ``top_k = 3`` best non-matches outside the window
  ``[pos - 1.5, pos + 1.5)`` around the ground-truth match (:func:`cost_volume_loss`);
* ``L_disp = λ_dc·L_dc + Σ_{i=1..N} γ^(N-i)·(L_dsr^i + λ_gdp·L_gdp^i)`` with
  ``γ = 0.9``, ``λ_dc = 0.1``, ``λ_gdp = 1.2``: L1 against the ground truth of the
  completion output, and of the disparity after the GRU update (``dsr``) and after the
  gradient-guided propagation (``gdp``) of every iteration, all upsampled to full
  resolution (:func:`disparity_loss`);
* ``L_grad = Σ_i γ^(N-i)·(‖g^gsr_i − g^gt‖₁ + ‖∇d^gdp_i − g^gt‖₁)``: the refined gradients
  and the gradients of the propagated disparity against the median-pooled forward
  differences of the ground truth (:func:`gradient_loss`); the second term leaves out
  coarse differences that span a depth edge (:func:`gradient_span_valid`), where the exact
  disparity would not be its minimum. The paper does not say at which resolution either
  gradient is taken; the reference has no second term (it compares surface normals).

Conventions (everywhere in this module): disparities are positive pixels of the map's
own resolution; ``valid`` maps are boolean; every L1 term is the mean over valid pixels
(0 when there is none, still connected to the graph); losses are computed in float32
whatever the dtype the network produced (bf16 / fp16 autocast outputs are cast).

The paper's final combination is unweighted (``λ_cv = λ_grad = 1``); the reference
code also supervises the completion's monocular head ``disp_mono`` (included in
``L_dc``) and adds a surface-normal term, which the paper does not list and we omit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from tcstereo_cli.model.disparity_gradients import forward_gradients

__all__ = [
    "LossConfig",
    "cost_volume_loss",
    "disparity_loss",
    "downsample_ground_truth",
    "frame_loss",
    "gradient_loss",
    "gradient_span_valid",
    "gradient_targets",
    "iteration_weights",
    "masked_l1",
    "median_pool",
    "upsample_disparity",
]


@dataclass(frozen=True)
class LossConfig:
    """Weights and thresholds of the training loss (defaults: the paper's).

    SPEC section 5 records two places where the reference code differs from the paper
    and from these defaults: its iteration weights are ``(0.9^(15/(N-1)))^(N-1-i)``
    (0.21 to 1.0 at ``N = 5``, against the paper's ``0.9^(N-i)``, 0.66 to 1.0), and its
    gradient targets count a 4x4 block when any of its pixels is valid and compare the
    signed gradient with 5; here (:func:`gradient_targets`) every forward difference in
    the block must be valid and ``|g| < max_grad``.

    Attributes:
        margin: ``η``, the required gap between the match and the best non-matches.
        top_k: number of non-matches penalised per pixel.
        window: half-width (pixels) of the window around the match excluded from the
            non-matches: candidates ``x2`` with ``pos - window <= x2 < pos + window``.
        gamma: iteration decay ``γ``; iteration ``i`` of ``N`` weighs ``γ^(N-i)``.
        lambda_dc: weight of the completion loss.
        lambda_gdp: weight of the propagated-disparity loss of each iteration.
        lambda_cv: weight of the cost-volume loss.
        lambda_grad: weight of the gradient loss.
        max_disp: ground truth at or above this (full-resolution pixels) is invalid.
        max_grad: ground-truth gradients with ``|g| >= max_grad`` (px/px) are ignored.
    """

    margin: float = 0.5
    top_k: int = 3
    window: float = 1.5
    gamma: float = 0.9
    lambda_dc: float = 0.1
    lambda_gdp: float = 1.2
    lambda_cv: float = 1.0
    lambda_grad: float = 1.0
    max_disp: float = 700.0
    max_grad: float = 5.0


def _check_map(name: str, x: Tensor, channels: int) -> None:
    if x.ndim != 4 or x.shape[1] != channels:
        raise ValueError(f"{name}: expected shape [B, {channels}, H, W], got {list(x.shape)}")


def _zero_like_graph(*tensors: Tensor) -> Tensor:
    """A float32 zero that keeps ``tensors`` in the graph (so backward still runs)."""
    return sum((t.float().sum() * 0.0 for t in tensors), torch.zeros((), device=tensors[0].device))


def masked_l1(pred: Tensor, target: Tensor, valid: Tensor) -> Tensor:
    """Mean of ``|pred - target|`` over the valid entries.

    Args:
        pred, target: tensors of one shape (any float dtype; computed in float32).
        valid: boolean tensor broadcastable to that shape.
    Returns:
        float32 scalar; 0 (connected to ``pred``) when nothing is valid.
    """
    err = (pred.float() - target.float()).abs()
    mask = valid.expand_as(err)
    count = mask.sum()
    if count == 0:
        return _zero_like_graph(pred)
    return err[mask].sum() / count


def iteration_weights(n: int, gamma: float) -> list[float]:
    """``[γ^(n-1), γ^(n-2), ..., γ, 1]``: the weights of iterations ``1..n``."""
    return [gamma ** (n - i) for i in range(1, n + 1)]


def upsample_disparity(disp: Tensor, factor: int) -> Tensor:
    """Bilinear upsampling of a coarse disparity map to full resolution.

    Args:
        disp: ``[B, 1, h, w]`` positive pixels of the coarse grid.
        factor: integer resolution ratio.
    Returns:
        ``[B, 1, factor*h, factor*w]``, values multiplied by ``factor`` (full-res pixels);
        ``align_corners=True`` as the reference's ``L_dc`` upsampling.
    """
    _check_map("upsample_disparity", disp, 1)
    if factor == 1:
        return disp
    h, w = disp.shape[-2:]
    up = F.interpolate(disp.float(), size=(h * factor, w * factor), mode="bilinear", align_corners=True)
    return up * factor


def downsample_ground_truth(disp: Tensor, valid: Tensor, factor: int) -> tuple[Tensor, Tensor]:
    """Ground truth on the coarse grid of the cost volume.

    Coarse pixel ``(y, x)`` covers full-resolution pixels ``factor*y .. factor*y+factor-1``
    (the convex-upsampling convention), and takes the disparity of its top-left pixel
    ``(factor*y, factor*x)`` (nearest), divided by ``factor``; it is valid when the whole
    ``factor x factor`` block is valid.

    Args:
        disp: ``[B, 1, H, W]`` full-resolution positive disparity; H, W multiples of ``factor``.
        valid: ``[B, 1, H, W]`` boolean.
        factor: integer ratio.
    Returns:
        ``(disp_q [B, 1, H/f, W/f] float32 coarse pixels, valid_q [B, 1, H/f, W/f] bool)``.
    """
    _check_map("downsample_ground_truth (disp)", disp, 1)
    _check_map("downsample_ground_truth (valid)", valid, 1)
    H, W = disp.shape[-2:]
    if H % factor or W % factor:
        raise ValueError(f"downsample_ground_truth: size {H}x{W} is not a multiple of {factor}")
    disp_q = disp[:, :, ::factor, ::factor].float() / factor
    valid_q = -F.max_pool2d(-(valid.float()), factor) > 0.5
    return disp_q, valid_q


def median_pool(x: Tensor, factor: int) -> Tensor:
    """Median over non-overlapping ``factor x factor`` blocks.

    For an even number of entries the *lower* median is taken (``torch.median``'s rule):
    the ``(n-1)//2``-th smallest of the ``n = factor²`` values.

    Args:
        x: ``[B, C, H, W]``, H and W multiples of ``factor``.
    Returns:
        ``[B, C, H/factor, W/factor]``.
    """
    if x.ndim != 4:
        raise ValueError(f"median_pool: expected shape [B, C, H, W], got {list(x.shape)}")
    B, C, H, W = x.shape
    if H % factor or W % factor:
        raise ValueError(f"median_pool: size {H}x{W} is not a multiple of {factor}")
    blocks = x.reshape(B, C, H // factor, factor, W // factor, factor).permute(0, 1, 2, 4, 3, 5)
    return blocks.reshape(B, C, H // factor, W // factor, factor * factor).median(dim=-1).values


def _fine_gradients(disp: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """``(forward_gradients(disp) [B, 2, H, W], valid [B, 1, H, W] bool)``: a forward difference is
    valid where the pixel and both forward neighbours are (so the last column / row never is)."""
    g = forward_gradients(disp.float())
    v = valid.clone()
    v[..., :, :-1] &= valid[..., :, 1:]
    v[..., :-1, :] &= valid[..., 1:, :]
    v[..., :, -1] = False
    v[..., -1, :] = False
    return g, v


def gradient_span_valid(disp: Tensor, valid: Tensor, factor: int, max_grad: float = 5.0) -> Tensor:
    """Where the forward differences of a *coarse* disparity may be compared with the targets of
    :func:`gradient_targets`: coarse pixels whose block and forward neighbour block (the one to
    the right for ``g_x``, below for ``g_y``) hold only valid full-resolution differences with
    ``|g| < max_grad``.

    The coarse difference ``d(x+1) - d(x)`` spans both blocks, so across a depth edge it holds the
    jump even where the block median (the target) ignores it: there the exact coarse disparity
    would be penalised and an edge smoothed away rewarded. Such pixels are left out.

    Args:
        disp: ``[B, 1, H, W]`` full-resolution positive disparity.
        valid: ``[B, 1, H, W]`` boolean.
        factor: integer ratio between full and coarse resolution.
        max_grad: gradient magnitude (px/px) from which a full-resolution difference is an edge.
    Returns:
        ``[B, 1, H/f, W/f]`` bool.

    Example:
        >>> d = torch.full((1, 1, 12, 20), 10.0); d[..., 8:] = 30.0  # an edge at the end of block 1
        >>> gradient_span_valid(d, torch.ones_like(d, dtype=torch.bool), 4)[0, 0, 0].tolist()
        [False, False, True, False, False]
    """
    _check_map("gradient_span_valid (disp)", disp, 1)
    _check_map("gradient_span_valid (valid)", valid, 1)
    return _span_valid(*_fine_gradients(disp, valid), factor, max_grad)


def _span_valid(g: Tensor, v: Tensor, factor: int, max_grad: float) -> Tensor:
    """:func:`gradient_span_valid` from the full-resolution differences (:func:`_fine_gradients`)."""
    smooth = v & (g.abs() < max_grad)  # [B, 2, H, W]
    block = -F.max_pool2d(-smooth.float(), factor) > 0.5  # every difference of the block smooth
    span_x = torch.zeros_like(block[:, :1])
    span_x[..., :, :-1] = block[:, :1, :, :-1] & block[:, :1, :, 1:]
    span_y = torch.zeros_like(block[:, 1:])
    span_y[..., :-1, :] = block[:, 1:, :-1, :] & block[:, 1:, 1:, :]
    return span_x & span_y


def gradient_targets(disp: Tensor, valid: Tensor, factor: int, max_grad: float = 5.0) -> tuple[Tensor, Tensor]:
    """Ground-truth disparity gradients on the coarse grid, and where they count.

    ``g = forward_gradients(disp)`` at full resolution (``d(x+1) - d(x)``,
    ``d(y+1) - d(y)``, px per px); a full-resolution gradient is valid where the pixel
    and both forward neighbours are valid (so the last column / row never is). The
    target is the block median (:func:`median_pool`) of each component; a coarse pixel
    counts when all its block's gradients are valid and ``|g_x|, |g_y| < max_grad``, so the
    last coarse column and row never count (their blocks hold the last full-resolution
    column / row, which has no forward neighbour): 1.8 % of the coarse pixels of a 320x720
    crop at 1/4. The reference counts a coarse pixel when any of its block is valid (SPEC
    section 5); here a block's median must come from valid differences only.
    Gradients are scale-free (px/px), so coarse predictions compare directly.

    Args:
        disp: ``[B, 1, H, W]`` full-resolution positive disparity.
        valid: ``[B, 1, H, W]`` boolean.
        factor: integer ratio between full and coarse resolution.
        max_grad: gradient magnitude (px/px) above which a target is ignored.
    Returns:
        ``(g_gt [B, 2, H/f, W/f] float32, valid_g [B, 1, H/f, W/f] bool)``.
    """
    _check_map("gradient_targets (disp)", disp, 1)
    _check_map("gradient_targets (valid)", valid, 1)
    return _targets(*_fine_gradients(disp, valid), factor, max_grad)


def _targets(g: Tensor, v: Tensor, factor: int, max_grad: float) -> tuple[Tensor, Tensor]:
    """:func:`gradient_targets` from the full-resolution differences (:func:`_fine_gradients`)."""
    g_gt = median_pool(g, factor)
    valid_g = -F.max_pool2d(-(v.float()), factor) > 0.5
    valid_g &= (g_gt.abs() < max_grad).all(dim=1, keepdim=True)
    return g_gt, valid_g


def cost_volume_loss(
    cost_volume: Tensor,
    disp_gt: Tensor,
    valid: Tensor,
    margin: float = 0.5,
    top_k: int = 3,
    window: float = 1.5,
) -> Tensor:
    """Contrastive loss on the cost volume (HITNet; paper Eq. for ``L_cv``).

    For a pixel at column ``x1`` with ground-truth disparity ``d``, the match lies at
    ``pos = x1 - d`` in the right image. With ``C`` the similarity along ``x2``:

        ψ(pos)  = (pos - ⌊pos⌋)·C(⌊pos⌋ + 1) + (⌊pos⌋ + 1 - pos)·C(⌊pos⌋)
        C_nm    = C with the candidates pos - window <= x2 < pos + window set to 0
        L_cv    = (1 - mean ψ) + mean_k relu(top_k(C_nm) + margin - sg(ψ))

    ``sg`` stops the gradient; means over valid pixels (and the ``k`` non-matches).
    A pixel counts when ``valid`` and ``0 <= pos <= W2 - 1``.

    The zeroed window and the masked negative disparities stay among the top-k candidates, as in
    the reference (SPEC section 5): where every real non-match is negative, a candidate is 0 and
    the hinge is ``relu(margin - sg(ψ))``. The paper's argmax over non-matches alone would skip them.

    Args:
        cost_volume: ``[B, W2, h, w]`` similarity for every right column ``x2`` and left
            pixel ``(y, x1)`` (the model's masked cost volume, 0 where ``x2 > x1``).
        disp_gt: ``[B, 1, h, w]`` ground truth in pixels of this grid.
        valid: ``[B, 1, h, w]`` boolean.
        margin: ``η``. top_k: ``k``. window: half-width of the excluded window.
    Returns:
        float32 scalar.
    """
    if cost_volume.ndim != 4:
        raise ValueError(f"cost_volume_loss: expected cost volume [B, W2, h, w], got {list(cost_volume.shape)}")
    B, W2, h, w = cost_volume.shape
    for name, t in (("disp_gt", disp_gt), ("valid", valid)):
        if tuple(t.shape) != (B, 1, h, w):
            raise ValueError(f"cost_volume_loss: {name} must be [{B}, 1, {h}, {w}], got {list(t.shape)}")
    if W2 < top_k:
        raise ValueError(f"cost_volume_loss: {W2} candidates are fewer than top_k={top_k}")
    cv = cost_volume.float()
    x1 = torch.arange(w, device=cv.device, dtype=torch.float32).view(1, 1, 1, w)
    pos = x1 - disp_gt.float()
    ok = valid & (pos >= 0) & (pos <= W2 - 1)
    if not bool(ok.any()):
        return _zero_like_graph(cost_volume)
    pos = torch.where(ok, pos, torch.zeros_like(pos))
    lo = pos.floor().long().clamp(0, W2 - 1)
    hi = (lo + 1).clamp(max=W2 - 1)
    frac = pos - lo.float()
    psi = (1.0 - frac) * cv.gather(1, lo) + frac * cv.gather(1, hi)  # [B,1,h,w]
    x2 = torch.arange(W2, device=cv.device, dtype=torch.float32).view(1, W2, 1, 1)
    excluded = (x2 >= pos - window) & (x2 < pos + window)
    top = cv.masked_fill(excluded, 0.0).topk(top_k, dim=1).values  # [B,k,h,w]
    hinge = F.relu(top + margin - psi.detach())
    n = ok.sum()
    return (1.0 - psi[ok].sum() / n) + hinge[ok.expand_as(hinge)].sum() / (n * top_k)


def disparity_loss(
    disp_gt: Tensor,
    valid: Tensor,
    disp_init: Tensor | None,
    dsr_iters: Sequence[Tensor],
    gdp_iters: Sequence[Tensor],
    disp_mono: Tensor | None = None,
    gamma: float = 0.9,
    lambda_dc: float = 0.1,
    lambda_gdp: float = 1.2,
) -> tuple[Tensor, dict[str, Tensor]]:
    """``L_disp = λ_dc·L_dc + Σ_{i=1..N} γ^(N-i)·(L_dsr^i + λ_gdp·L_gdp^i)``.

    ``L_dc = L1(disp_init) [+ L1(disp_mono)]``; ``L_dsr^i = L1(dsr_i)``;
    ``L_gdp^i = L1(gdp_i)``; ``L1`` = :func:`masked_l1` against ``disp_gt``.

    Args:
        disp_gt: ``[B, 1, H, W]`` full-resolution positive ground truth.
        valid: ``[B, 1, H, W]`` boolean.
        disp_init: ``[B, 1, H, W]`` completion output, already upsampled to full resolution,
            or None (no completion module: no ``L_dc``).
        dsr_iters: N maps ``[B, 1, H, W]``: the GRU-updated disparity of each iteration.
        gdp_iters: N maps ``[B, 1, H, W]``: the propagated (refined) disparity, or none
            (no dual-space refinement: no ``L_gdp``).
        disp_mono: optional ``[B, 1, H, W]`` monocular head of the completion.
        gamma, lambda_dc, lambda_gdp: see :class:`LossConfig`.
    Returns:
        ``(loss, parts)`` with parts ``dc``, ``dsr``, ``gdp`` (weighted sums, detached).
    """
    _check_map("disparity_loss (disp_gt)", disp_gt, 1)
    if not dsr_iters or (gdp_iters and len(gdp_iters) != len(dsr_iters)):
        raise ValueError(f"disparity_loss: need N >= 1 dsr maps and N or 0 gdp maps, got {len(dsr_iters)} and {len(gdp_iters)}")
    maps = [*(("dsr", t) for t in dsr_iters), *(("gdp", t) for t in gdp_iters)]
    if disp_init is not None:
        maps.append(("disp_init", disp_init))
    for name, t in maps:
        if t.shape != disp_gt.shape:
            raise ValueError(f"disparity_loss: {name} must match disp_gt {list(disp_gt.shape)}, got {list(t.shape)}")
    l_dc = torch.zeros((), device=disp_gt.device)
    if disp_init is not None:
        l_dc = masked_l1(disp_init, disp_gt, valid)
    if disp_mono is not None:
        l_dc = l_dc + masked_l1(disp_mono, disp_gt, valid)
    l_dsr = torch.zeros((), device=disp_gt.device)
    l_gdp = torch.zeros((), device=disp_gt.device)
    weights = iteration_weights(len(dsr_iters), gamma)
    for i, (wgt, dsr) in enumerate(zip(weights, dsr_iters)):
        l_dsr = l_dsr + wgt * masked_l1(dsr, disp_gt, valid)
        if gdp_iters:
            l_gdp = l_gdp + wgt * lambda_gdp * masked_l1(gdp_iters[i], disp_gt, valid)
    total = lambda_dc * l_dc + l_dsr + l_gdp
    return total, {"dc": (lambda_dc * l_dc).detach(), "dsr": l_dsr.detach(), "gdp": l_gdp.detach()}


def gradient_loss(
    grad_iters: Sequence[Tensor],
    gdp_iters: Sequence[Tensor],
    g_gt: Tensor,
    valid_g: Tensor,
    gamma: float = 0.9,
    valid_gdp: Tensor | None = None,
) -> tuple[Tensor, dict[str, Tensor]]:
    """``L_grad = Σ_{i=1..N} γ^(N-i)·(‖g^gsr_i − g^gt‖₁ + ‖∇d^gdp_i − g^gt‖₁)``.

    ``‖·‖₁`` is the mean absolute difference over valid coarse pixels and both
    components; ``∇`` is :func:`forward_gradients` on the coarse propagated disparity, whose
    term counts only where ``valid_gdp`` is True (``valid_g`` when not given; ``frame_loss``
    passes ``valid_g`` and :func:`gradient_span_valid`, which leaves depth edges out).

    Args:
        grad_iters: N refined gradients ``[B, 2, h, w]`` (px/px).
        gdp_iters: N propagated disparities ``[B, 1, h, w]`` at the same coarse resolution.
        g_gt, valid_g: targets from :func:`gradient_targets`, ``[B, 2, h, w]`` / ``[B, 1, h, w]``.
        gamma: iteration decay.
        valid_gdp: ``[B, 1, h, w]`` bool, where the propagated disparity's differences count.
    Returns:
        ``(loss, parts)`` with parts ``gsr`` and ``gdp_grad`` (weighted sums, detached).
    """
    _check_map("gradient_loss (g_gt)", g_gt, 2)
    if len(grad_iters) != len(gdp_iters) or not grad_iters:
        raise ValueError(f"gradient_loss: need N >= 1 maps of each kind, got {len(grad_iters)} and {len(gdp_iters)}")
    l_gsr = torch.zeros((), device=g_gt.device)
    l_gdp = torch.zeros((), device=g_gt.device)
    for wgt, g, d in zip(iteration_weights(len(grad_iters), gamma), grad_iters, gdp_iters):
        if g.shape != g_gt.shape or d.shape[-2:] != g_gt.shape[-2:]:
            raise ValueError(
                f"gradient_loss: predictions {list(g.shape)} / {list(d.shape)} do not match targets {list(g_gt.shape)}"
            )
        l_gsr = l_gsr + wgt * masked_l1(g, g_gt, valid_g)
        l_gdp = l_gdp + wgt * masked_l1(forward_gradients(d.float()), g_gt, valid_g if valid_gdp is None else valid_gdp)
    return l_gsr + l_gdp, {"gsr": l_gsr.detach(), "gdp_grad": l_gdp.detach()}


def _aux(aux: Mapping[str, Any], key: str) -> Any:
    if key not in aux or aux[key] is None:
        raise KeyError(f"frame_loss: the model output has no '{key}' (run the predictor with grad=True)")
    return aux[key]


def frame_loss(
    aux: Mapping[str, Any],
    disp_gt: Tensor,
    valid: Tensor,
    config: LossConfig = LossConfig(),
) -> tuple[Tensor, dict[str, float]]:
    """Total loss of one frame from the model's training intermediates.

    Reads from ``aux`` (``ModelOutput.aux``): ``cost_volume [B, W2, h, w]``,
    ``disp_init [B, 1, h, w]`` and ``disp_mono`` (with the completion module; ``L_dc``
    only then), ``disp_q_iters`` and ``refined_iters`` (N maps ``[B, 1, h, w]``), their
    full-resolution versions ``disp_up_iters`` / ``refined_up_iters`` (N maps
    ``[B, 1, H, W]``; upsampled here bilinearly when absent) and ``grad_iters`` (N maps
    ``[B, 2, h, w]``; empty without dual-space refinement, which drops ``L_gdp`` and
    ``L_grad`` and supervises ``refined_up_iters`` as ``L_dsr``). The coarse factor is
    ``H / h``. Ground truth is valid where ``valid`` and ``0 < d < max_disp``.

    Args:
        aux: the model intermediates (unpadded: images must be multiples of 32).
        disp_gt: ``[B, 1, H, W]`` full-resolution positive ground truth, pixels.
        valid: ``[B, 1, H, W]`` boolean or float (``>= 0.5`` = valid).
        config: weights and thresholds.
    Returns:
        ``(loss float32 scalar, parts)`` where parts holds floats ``total``, ``cv``,
        ``dc``, ``dsr``, ``gdp``, ``gsr``, ``gdp_grad``, ``epe`` (of the final refined
        disparity) and ``valid_frac``.
    """
    _check_map("frame_loss (disp_gt)", disp_gt, 1)
    if valid.shape != disp_gt.shape:
        raise ValueError(f"frame_loss: valid must match disp_gt {list(disp_gt.shape)}, got {list(valid.shape)}")
    gt = disp_gt.float()
    ok = (valid >= 0.5) if valid.dtype != torch.bool else valid.clone()
    ok &= (gt > 0) & (gt < config.max_disp) & torch.isfinite(gt)
    gt = torch.where(ok, gt, torch.zeros_like(gt))

    disp_q_iters = list(_aux(aux, "disp_q_iters"))
    refined_iters = list(_aux(aux, "refined_iters"))
    h, w = refined_iters[-1].shape[-2:]
    H, W = gt.shape[-2:]
    if H % h or W % w or H // h != W // w:
        raise ValueError(f"frame_loss: coarse maps {h}x{w} are not an integer fraction of the ground truth {H}x{W}")
    f = H // h

    def full(key: str, coarse: list[Tensor]) -> list[Tensor]:
        got = aux.get(key)
        return list(got) if got is not None else [upsample_disparity(d, f) for d in coarse]

    grad_iters = list(aux.get("grad_iters") or [])
    dual = bool(grad_iters)
    gdp_up = full("refined_up_iters", refined_iters)
    # Without dual-space refinement the GRU output is the final one (its upsampling carries the mask's gradient).
    dsr_up = full("disp_up_iters", disp_q_iters) if dual else gdp_up
    mono = aux.get("disp_mono")
    l_disp, p_disp = disparity_loss(
        gt,
        ok,
        upsample_disparity(_aux(aux, "disp_init"), f) if mono is not None else None,
        dsr_up,
        gdp_up if dual else [],
        disp_mono=None if mono is None else upsample_disparity(mono, f),
        gamma=config.gamma,
        lambda_dc=config.lambda_dc,
        lambda_gdp=config.lambda_gdp,
    )
    gt_q, ok_q = downsample_ground_truth(gt, ok, f)
    l_cv = cost_volume_loss(_aux(aux, "cost_volume"), gt_q, ok_q, config.margin, config.top_k, config.window)
    if dual:
        fine = _fine_gradients(gt, ok)  # the differences both the targets and their span mask are made of
        g_gt, ok_g = _targets(*fine, f, config.max_grad)
        ok_span = ok_g & _span_valid(*fine, f, config.max_grad)
        l_grad, p_grad = gradient_loss(grad_iters, refined_iters, g_gt, ok_g, config.gamma, valid_gdp=ok_span)
    else:
        l_grad = torch.zeros((), device=gt.device)
        p_grad = {"gsr": l_grad, "gdp_grad": l_grad}
    total = config.lambda_cv * l_cv + l_disp + config.lambda_grad * l_grad
    with torch.no_grad():
        epe = masked_l1(gdp_up[-1], gt, ok)
    parts = {
        "total": float(total.detach()),
        "cv": float(config.lambda_cv * l_cv.detach()),
        **{k: float(v) for k, v in p_disp.items()},
        **{k: float(config.lambda_grad * v) for k, v in p_grad.items()},
        "epe": float(epe),
        "valid_frac": float(ok.float().mean()),
    }
    return total, parts
