"""Warps between consecutive frames at feature resolution (pure PyTorch, no custom kernels).

* :func:`softsplat` -- forward (push) softmax splatting, 'soft-clipeps' semantics.
* :func:`forward_warp` -- push the previous disparity and features into the current view.
* :func:`backward_grids` / :func:`warp_hidden_states` -- pull the previous hidden states
  into the current view.
* :func:`scale_intrinsics`, :func:`invert_rigid` -- small helpers (the one torch
  pose inverse of the project; numpy code uses ``geometry/pose.py``).

Conventions (see ``geometry/camera.py``): pixel centres at integer coordinates, ``x``
right, ``y`` down; camera ``x`` right, ``y`` down, ``z`` forward; disparity positive
pixels; ``T_b_a`` maps points in camera ``a`` to camera ``b``. All ops run in float32
(or float64) regardless of any surrounding autocast.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "invert_rigid",
    "scale_intrinsics",
    "softsplat",
    "forward_warp",
    "backward_grids",
    "warp_hidden_states",
]


def invert_rigid(T: Tensor) -> Tensor:
    """Inverse of rigid transforms ``[..., 4, 4]`` (``[R | t] -> [R^T | -R^T t]``), same dtype."""
    raise NotImplementedError


def scale_intrinsics(K: Tensor, factor: float) -> Tensor:
    """``diag(factor, factor, 1) @ K`` for ``K [B, 3, 3]``: fx, fy, cx, cy times ``factor``.

    No half-pixel correction (matches the reference, which uses ``factor = 1/4``).
    """
    raise NotImplementedError


def softsplat(features: Tensor, flow: Tensor, metric: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Softmax splatting ('soft-clipeps') of ``features`` along ``flow``.

    Args:
        features: ``[B, C, H, W]`` float, the values pushed (multiplied by ``valid`` here).
        flow: ``[B, 2, H, W]`` displacement ``(dx, dy)`` in pixels; source pixel ``p``
            lands at ``p + flow[p]``; non-finite targets contribute nothing.
        metric: ``[B, 1, H, W]`` importance; weight ``a_p = valid_p * exp(metric_p)``.
        valid: ``[B, 1, H, W]`` 0/1 source validity.

    Returns:
        ``(out [B, C, H, W], mask [B, 1, H, W])`` with, over the four bilinear corners
        ``c`` of every target (corners outside the image dropped),
        ``S(c) = sum_p b_p(c) a_p``, ``out(c) = sum_p b_p(c) a_p F_p / max(S(c), 1e-7)``,
        ``mask(c) = 1[S(c) != 0]`` (float). Differentiable w.r.t. features, flow, metric.
    """
    raise NotImplementedError


def forward_warp(
    disp: Tensor, feats: Tensor, T_cur_prev: Tensor, K_s: Tensor, baseline: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Forward-warp the previous disparity and features into the current camera.

    Args:
        disp: ``[B, 1, h, w]`` previous disparity, positive pixels at this resolution.
        feats: ``[B, C, h, w]`` previous features (e.g. ``fmap1``).
        T_cur_prev: ``[B, 4, 4]`` maps previous-camera points to the current camera.
        K_s: ``[B, 3, 3]`` intrinsics at this resolution.
        baseline: ``[B]`` metres.

    Returns:
        ``(warped_disp [B, 1, h, w], warped_feats [B, C, h, w], mask [B, 1, h, w])``;
        the warped disparity is the *re-projected* disparity in the current view.
    """
    raise NotImplementedError


def backward_grids(
    disp_cur: Tensor, T_prev_cur: Tensor, K_s: Tensor, baseline: Tensor, levels: int
) -> list[Tensor]:
    """Pixel-coordinate grids into the previous frame for ``levels`` resolutions.

    Args:
        disp_cur: ``[B, 1, h, w]`` current disparity, positive pixels (clamped at 0.01).
        T_prev_cur: ``[B, 4, 4]`` maps current-camera points to the previous camera.
        K_s: ``[B, 3, 3]`` intrinsics at resolution ``h, w``.
        baseline: ``[B]`` metres.
        levels: number of grids; level ``l+1`` is ``0.5 * interpolate(grid_l, 0.5,
            bilinear, align_corners=True)``.

    Returns:
        list of ``[B, 2, h_l, w_l]`` pixel coordinates ``(x, y)`` in the previous view;
        ``-1`` where not finite or where the previous depth is ``<= 0``.
    """
    raise NotImplementedError


def warp_hidden_states(states: list[Tensor], grids: list[Tensor]) -> list[Tensor]:
    """Sample each ``states[l] [B, C, h_l, w_l]`` at ``grids[l] [B, 2, h_l, w_l]`` (pixels).

    Bilinear ``grid_sample``, ``align_corners=True``, zero padding; returns float32 tensors.
    """
    raise NotImplementedError
