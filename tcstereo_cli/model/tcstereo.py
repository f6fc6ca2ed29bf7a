"""TC-Stereo: the network for one stereo frame, with optional state from the previous frame.

``forward`` reads like the method (SPEC section 3):

1. encode both images (shared backbone) -> context levels, ``fmap1``, ``fmap2``;
2. all-pairs cosine correlation -> lookup pyramid and masked cost volume (fp32);
3. semi-dense disparity: WTA on the cost volume (frame 0 / no temporal input / fallback)
   or the forward-warped previous disparity with the cosine cost against the warped
   previous features;
4. temporal disparity completion -> ``disp_init`` and state features;
5. hidden-state init: fusion of ``tanh(state)`` with the backward-warped previous states;
6. ``iters`` dual-space iterations: GRU update -> gradient refinement -> propagation ->
   hidden-state update;
7. convex upsampling of the last refined disparity.

Precision: the network parts follow the caller's ``torch.autocast``; the correlation,
lookup, WTA, the warps, the coordinate updates, the propagation's weighted sum and the
convex upsampling run in float32 (autocast disabled locally in those ops). Outputs are
float32. ``model.to(memory_format=torch.channels_last)`` is supported (inputs are
converted to match).

Signs: everything here is positive disparity in pixels of the resolution it lives at
(feature resolution ``h = H / f``, ``f = 2**n_downsample``, or full resolution); the
reference's ``flow = -disparity`` appears only inside the update loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from tcstereo_cli.geometry.warp import (
    backward_grids,
    forward_warp,
    invert_rigid,
    scale_intrinsics,
    warp_hidden_states,
)
from tcstereo_cli.model.completion import TemporalDisparityCompletion
from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.cost_volume import CorrPyramid1D, cosine_correlation, masked_cost_volume, wta_disparity
from tcstereo_cli.model.encoder import ContextEncoder, FeatureHead, normalize_images
from tcstereo_cli.model.fusion import StateFusion
from tcstereo_cli.model.refinement import (
    GradientRefiner,
    HiddenStateUpdater,
    MaskHead,
    Propagation,
    UpdateBlock,
)
from tcstereo_cli.model.upsample import convex_upsample

__all__ = ["TemporalInput", "ModelOutput", "TCStereo"]


@dataclass
class TemporalInput:
    """What the previous frame hands to the current one.

    Attributes:
        disp_q: ``[B, 1, h, w]`` previous refined disparity (``ModelOutput.disp_q``),
            positive px at feature resolution.
        net_list: previous hidden states per GRU level (``ModelOutput.net_list``).
        fmap1: ``[B, C, h, w]`` previous left matching features, float32.
        T_cur_prev: ``[B, 4, 4]`` maps previous-camera points to the current camera
            (``inv(T_world_cur) @ T_world_prev`` with camera-to-world poses).
        K: ``[B, 3, 3]`` intrinsics of the **padded full-resolution** image.
        baseline: ``[B]`` metres.
    """

    disp_q: Tensor
    net_list: list[Tensor]
    fmap1: Tensor
    T_cur_prev: Tensor
    K: Tensor
    baseline: Tensor


@dataclass
class ModelOutput:
    """Result of one frame.

    Attributes:
        disp: ``[B, 1, H, W]`` full-resolution disparity, positive px, ``>= 0``.
        disp_q: ``[B, 1, h, w]`` feature-resolution refined disparity, ``>= 0`` (the
            reference's ``-flow_q``), detached; feed it back as ``TemporalInput.disp_q``.
        net_list: hidden states after the last iteration, detached, float32.
        fmap1: ``[B, C, h, w]`` left matching features, detached, float32.
        coverage: ``[B]`` fraction of the feature grid the forward warp reached, or None
            when no temporal input was used.
        fell_back: True when temporal input was given but coverage < ``min_coverage`` and
            the frame ran in frame-0 (WTA) mode.
        aux: intermediates (feature resolution ``[B, 1, h, w]`` unless stated):

            * ``sparse_disp``, ``sparse_mask``, ``cost`` -- completion inputs;
            * ``disp_init``, ``disp_mono``, ``w`` -- completion outputs (``disp_mono`` and
              ``w`` only with TDC);
            * ``disp_q_iters`` / ``refined_iters`` -- lists (one per iteration) of the
              disparity after the GRU update and after propagation (identical tensors
              without dual-space refinement); ``delta_flow_iters`` -- GRU flow increments;
            * ``grad_iters`` -- refined gradients ``[B, 2, h, w]`` per iteration (dual-space);
            * ``disp_up_iters`` / ``refined_up_iters`` -- (grad enabled only) full-resolution
              ``[B, 1, H, W]`` convex upsampling of each ``disp_q`` with the **detached**
              mask and of each ``refined`` with the mask;
            * ``up_masks`` -- the masks used (last one only at inference);
            * ``cost_volume`` -- masked cost volume ``[B, W2, h, w]`` (fp32) for the
              contrastive loss;
            * ``fmap2``, ``cnet_net``, ``cnet_inp`` (raw context heads, 3 levels),
              ``completor_net`` (TDC states before tanh), ``fused_net`` (initial hidden
              states), ``warped_net`` (warped previous states, zeros without), and with
              temporal input ``warped_disp``, ``warped_mask``, ``warped_fmap1``,
              ``backward_grid`` ``[B, 2, h, w]``.
    """

    disp: Tensor
    disp_q: Tensor
    net_list: list[Tensor]
    fmap1: Tensor
    coverage: Tensor | None = None
    fell_back: bool = False
    aux: dict = field(default_factory=dict)


class TCStereo(nn.Module):
    """The TC-Stereo network built from a :class:`ModelConfig`.

    Top-level modules (reference names in brackets; the key map is in ``weights.py``):
    ``context_encoder`` [cnet], ``feature_head`` [conv2], ``context_gru_convs``
    [context_zqr_convs], ``context_grad_convs`` [context_zqr_convs_grad], ``completion``
    [disp_completor], ``state_fusion`` [previous_current_hideen_fuse], ``update_block``,
    ``gradient_refiner`` [disp_grad_refine], ``propagation`` [disp_refine],
    ``state_updater`` [hiddenstate_update]; ``mask_head`` only without dual-space.
    """

    def __init__(self, config: ModelConfig | None = None) -> None:
        super().__init__()
        cfg = config or ModelConfig()
        self.config = cfg
        hd, cd, n = cfg.hidden_dims, cfg.context_dims, cfg.n_gru_layers
        self.context_encoder = ContextEncoder(cfg.encoder_dims, cd, cfg.n_downsample)
        self.feature_head = FeatureHead(cfg.encoder_dims[2], cfg.feature_dim)
        self.update_block = UpdateBlock(hd, cfg.corr_channels, cfg.motion_dim)
        self.context_gru_convs = nn.ModuleList(nn.Conv2d(cd[l], 3 * hd[l], 3, padding=1) for l in range(n))
        if cfg.tdc:
            self.completion = TemporalDisparityCompletion(cd, hd, cfg.completion_dim)
        if cfg.state_fusion:
            self.state_fusion = nn.ModuleList(StateFusion(hd[l]) for l in range(n))
        if cfg.dual_space:
            self.context_grad_convs = nn.ModuleList(nn.Conv2d(cd[l], cfg.grad_context_dim, 3, padding=1) for l in range(3))
            self.gradient_refiner = GradientRefiner(cfg.grad_context_dim, cfg.refine_dim)
            self.propagation = Propagation(hd[0], cfg.refine_dim, cfg.factor)
            self.state_updater = HiddenStateUpdater(hd[0])
        else:
            self.mask_head = MaskHead(hd[0], cfg.factor)

    # ------------------------------------------------------------------ helpers
    def _semi_dense_from_previous(
        self, fmap1: Tensor, temporal: TemporalInput
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Forward warp -> ``(sparse_disp, cost, mask, warped_fmap1, K_s)`` (fp32, detached)."""
        K_s = scale_intrinsics(temporal.K.float(), 1.0 / self.config.factor)
        with torch.no_grad():
            warped_disp, warped_fmap, mask = forward_warp(
                temporal.disp_q.float(), temporal.fmap1.float(), temporal.T_cur_prev.float(), K_s,
                temporal.baseline.float(),
            )
        with torch.autocast(device_type=fmap1.device.type, enabled=False):
            n1 = F.normalize(fmap1.float(), dim=1, eps=1e-12)
            n2 = F.normalize(warped_fmap, dim=1, eps=1e-12)
            cost = (n1 * n2).sum(dim=1, keepdim=True) * mask
        return warped_disp.detach(), cost.detach(), mask.detach(), warped_fmap.detach(), K_s

    def _check_temporal(self, temporal: TemporalInput, b: int, h: int, w: int) -> None:
        if tuple(temporal.disp_q.shape) != (b, 1, h, w):
            raise ValueError(f"temporal.disp_q must be {(b, 1, h, w)}, got {tuple(temporal.disp_q.shape)}")
        if temporal.fmap1.shape[0] != b or temporal.fmap1.shape[-2:] != (h, w):
            raise ValueError(f"temporal.fmap1 must be [{b}, C, {h}, {w}], got {tuple(temporal.fmap1.shape)}")
        if len(temporal.net_list) != self.config.n_gru_layers:
            raise ValueError(f"temporal.net_list needs {self.config.n_gru_layers} levels, got {len(temporal.net_list)}")
        for name, t, shape in (("T_cur_prev", temporal.T_cur_prev, (b, 4, 4)), ("K", temporal.K, (b, 3, 3))):
            if tuple(t.shape) != shape:
                raise ValueError(f"temporal.{name} must be {shape}, got {tuple(t.shape)}")
        if tuple(temporal.baseline.shape) != (b,):
            raise ValueError(f"temporal.baseline must be [{b}], got {tuple(temporal.baseline.shape)}")

    # ------------------------------------------------------------------ forward
    def forward(
        self,
        left: Tensor,
        right: Tensor,
        temporal: TemporalInput | None = None,
        iters: int | None = None,
        min_coverage: float = 0.0,
    ) -> ModelOutput:
        """Run one frame.

        Args:
            left, right: ``[B, 3, H, W]`` RGB in ``[0, 255]``, ``H`` and ``W`` divisible by
                32 (pad with :class:`tcstereo_cli.model.padding.InputPadder`).
            temporal: previous-frame state, or None (frame 0 / single-frame mode). Ignored
                when ``config.temporal`` is False.
            iters: refinement iterations (default ``config.iters``).
            min_coverage: fall back to frame-0 mode when the forward-warped mask covers less
                than this fraction of the feature grid (any batch item).
        Returns:
            :class:`ModelOutput`.
        """
        cfg = self.config
        iters = cfg.iters if iters is None else int(iters)
        if iters < 1:
            raise ValueError(f"iters must be >= 1, got {iters}")
        if left.dim() != 4 or left.shape[1] != 3 or left.shape != right.shape:
            raise ValueError(f"left/right must both be [B, 3, H, W], got {tuple(left.shape)}, {tuple(right.shape)}")
        if left.shape[-2] % 32 or left.shape[-1] % 32:
            raise ValueError(f"H and W must be divisible by 32 (pad first), got {tuple(left.shape[-2:])}")
        n, f = cfg.n_gru_layers, cfg.factor
        grad_enabled = torch.is_grad_enabled()
        aux: dict = {}

        images = torch.cat([left, right], dim=0).float()
        if self.context_encoder.stem.weight.is_contiguous(memory_format=torch.channels_last):
            images = images.contiguous(memory_format=torch.channels_last)
        images = normalize_images(images)
        levels, trunk = self.context_encoder(images)
        fmap1, fmap2 = self.feature_head(trunk)
        net_heads = [lv[0] for lv in levels]
        inp = [torch.relu(lv[1]) for lv in levels]
        gru_ctx = [list(self.context_gru_convs[l](inp[l]).split(cfg.hidden_dims[l], dim=1)) for l in range(n)]
        b, _, h, w = fmap1.shape
        aux.update(fmap2=fmap2, cnet_net=net_heads, cnet_inp=[lv[1] for lv in levels])

        corr = cosine_correlation(fmap1, fmap2)
        pyramid = CorrPyramid1D(corr, cfg.corr_levels, cfg.corr_radius)
        cost_volume = masked_cost_volume(corr)
        aux["cost_volume"] = cost_volume

        # -- semi-dense disparity ------------------------------------------------
        use_temporal = temporal is not None and cfg.temporal
        coverage: Tensor | None = None
        fell_back = False
        if use_temporal:
            assert temporal is not None
            self._check_temporal(temporal, b, h, w)
            sparse_disp, cost, sparse_mask, warped_fmap, K_s = self._semi_dense_from_previous(fmap1, temporal)
            coverage = sparse_mask.mean(dim=(1, 2, 3))
            if float(coverage.min()) < min_coverage:
                use_temporal, fell_back = False, True
            else:
                aux.update(warped_disp=sparse_disp, warped_mask=sparse_mask, warped_fmap1=warped_fmap)
        if not use_temporal:
            if cfg.tdc:
                sparse_disp, cost, sparse_mask = wta_disparity(cost_volume, cfg.wta_threshold)
            else:
                sparse_disp = torch.zeros(b, 1, h, w, device=fmap1.device)
                cost, sparse_mask = torch.zeros_like(sparse_disp), torch.zeros_like(sparse_disp)
        aux.update(sparse_disp=sparse_disp, sparse_mask=sparse_mask, cost=cost)

        # -- completion ------------------------------------------------------------
        if cfg.tdc:
            comp = self.completion(sparse_disp, cost.detach(), sparse_mask, net_heads)
            disp_init = comp.disp_init.float()
            current = [torch.tanh(s) for s in comp.states]
            aux.update(disp_mono=comp.disp_mono.float(), w=comp.w.float(), completor_net=comp.states)
        else:
            disp_init = sparse_disp
            current = [torch.tanh(net_heads[l]) for l in range(n)]
        aux["disp_init"] = disp_init

        # -- hidden-state initialisation --------------------------------------------
        if use_temporal:
            assert temporal is not None
            T_prev_cur = invert_rigid(temporal.T_cur_prev.float())
            grids = backward_grids(disp_init.detach(), T_prev_cur, K_s, temporal.baseline.float(), n)
            warped_net = warp_hidden_states([s.float() for s in temporal.net_list], grids)
            aux["backward_grid"] = grids[0]
        else:
            warped_net = [torch.zeros_like(c, dtype=torch.float32) for c in current]
        aux["warped_net"] = warped_net
        if cfg.state_fusion:
            net = [self.state_fusion[l](current[l], warped_net[l].to(current[l].dtype)) for l in range(n)]
        elif use_temporal:
            # Setting C: the warped previous state replaces the current one where it exists.
            inside = warp_hidden_states([torch.ones_like(g[:, :1]) for g in grids], grids)
            net = [warped_net[l] + (1.0 - inside[l]) * current[l] for l in range(n)]
        else:
            net = current
        aux["fused_net"] = list(net)

        # -- iterative refinement ------------------------------------------------------
        grad_ctx = [self.context_grad_convs[l](inp[l]) for l in range(3)] if cfg.dual_space else []
        x = torch.arange(w, device=fmap1.device, dtype=torch.float32)
        coords0 = x.view(1, 1, 1, w).expand(b, 1, h, w)
        flow = -disp_init.detach()
        disp_q_iters, refined_iters, delta_iters, grad_iters, masks = [], [], [], [], []
        disp_up_iters, refined_up_iters = [], []
        refined = disp_init
        mask = None
        for i in range(iters):
            last = i == iters - 1
            flow = flow.detach()
            corr_feat = pyramid(coords0 + flow)
            net, delta = self.update_block(net, gru_ctx, corr_feat, flow)
            delta = delta.float()
            flow = flow + delta
            disp_q = -flow
            need_mask = last or grad_enabled
            if cfg.dual_space:
                g_ref, g_ctx, _ = self.gradient_refiner(disp_q, grad_ctx)
                refined, mask, _ = self.propagation(disp_q, g_ref.float(), net[0], g_ctx, need_mask)
                net[0] = self.state_updater(net[0], refined - disp_q)
                flow = -refined
                grad_iters.append(g_ref.float())
            else:
                refined = disp_q
                mask = self.mask_head(net[0]) if need_mask else None
            disp_q_iters.append(disp_q)
            refined_iters.append(refined)
            delta_iters.append(delta)
            if grad_enabled and mask is not None:
                disp_up_iters.append(convex_upsample(disp_q, mask.detach().float(), f))
                refined_up_iters.append(convex_upsample(refined, mask.float(), f))
                masks.append(mask)
        assert mask is not None
        if not masks:
            masks.append(mask)
        disp_full = refined_up_iters[-1] if refined_up_iters else convex_upsample(refined, mask.float(), f)
        aux.update(
            disp_q_iters=disp_q_iters,
            refined_iters=refined_iters,
            delta_flow_iters=delta_iters,
            grad_iters=grad_iters,
            up_masks=masks,
            disp_up_iters=disp_up_iters,
            refined_up_iters=refined_up_iters,
        )
        return ModelOutput(
            disp=disp_full.clamp(min=0.0),
            disp_q=refined.detach().float().clamp(min=0.0),
            net_list=[s.detach().float() for s in net],
            fmap1=fmap1.detach(),
            coverage=coverage,
            fell_back=fell_back,
            aux=aux,
        )
