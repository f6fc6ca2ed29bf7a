"""Warps between consecutive frames at feature resolution (pure PyTorch, no custom kernels).

* :func:`softsplat` -- forward (push) softmax splatting, 'soft-clipeps' semantics.
* :func:`forward_warp` -- push the previous disparity and features into the current view.
* :func:`backward_grids` / :func:`warp_hidden_states` -- pull the previous hidden states
  into the current view.
* :func:`scale_intrinsics`, :func:`invert_rigid` -- helpers. :func:`invert_rigid` is the
  project's one torch pose inverse (numpy code uses ``geometry/pose.py``).

Conventions (``geometry/camera.py``): pixel centres at integer coordinates, ``x`` right,
``y`` down; camera ``x`` right, ``y`` down, ``z`` forward, metres; disparity positive
pixels, ``depth = baseline * fx / d``; ``T_b_a`` maps points in camera ``a`` to camera
``b``. Every op here runs in float32 (float64 inputs stay float64) with autocast
switched off locally, as the reference does.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "invert_rigid",
    "scale_intrinsics",
    "softsplat",
    "forward_warp",
    "backward_grids",
    "warp_hidden_states",
]

_SOFTSPLAT_EPS = 1e-7
_MIN_FORWARD_DISP = 1e-3
_MIN_BACKWARD_DISP = 1e-2
_METRIC_CLAMP = 50.0


def _dtype_of(x: Tensor) -> torch.dtype:
    return torch.float64 if x.dtype == torch.float64 else torch.float32


def _check(name: str, x: Tensor, shape: tuple[int | None, ...]) -> None:
    ok = x.dim() == len(shape) and all(s is None or s == d for s, d in zip(shape, x.shape))
    if not ok:
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")


def invert_rigid(T: Tensor) -> Tensor:
    """Inverse of rigid transforms.

    Args:
        T: ``[..., 4, 4]`` ``[[R, t], [0, 1]]`` with ``R`` a rotation.
    Returns:
        ``[..., 4, 4]`` ``[[R^T, -R^T t], [0, 1]]``, same dtype.
    """
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"invert_rigid: expected [..., 4, 4], got {tuple(T.shape)}")
    R_t = T[..., :3, :3].transpose(-1, -2)
    t = T[..., :3, 3:]
    out = torch.zeros_like(T)
    out[..., :3, :3] = R_t
    out[..., :3, 3:] = -R_t @ t
    out[..., 3, 3] = 1.0
    return out


def scale_intrinsics(K: Tensor, factor: float) -> Tensor:
    """Intrinsics of an image resized by ``factor``, as the reference does it.

    Args:
        K: ``[B, 3, 3]``.
        factor: e.g. ``1/4`` for the feature resolution.
    Returns:
        ``diag(factor, factor, 1) @ K`` (fx, fy, cx, cy scaled; no half-pixel correction).
    """
    _check("K", K, (None, 3, 3))
    scale = torch.tensor([factor, factor, 1.0], dtype=K.dtype, device=K.device)
    return scale.view(1, 3, 1) * K


def _pixel_grid(b: int, h: int, w: int, like: Tensor) -> tuple[Tensor, Tensor]:
    """``x, y`` pixel coordinates ``[B, 1, h, w]`` in the dtype / device of ``like``."""
    ys, xs = torch.meshgrid(
        torch.arange(h, dtype=like.dtype, device=like.device),
        torch.arange(w, dtype=like.dtype, device=like.device),
        indexing="ij",
    )
    return xs.expand(b, 1, h, w), ys.expand(b, 1, h, w)


def softsplat(features: Tensor, flow: Tensor, metric: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Softmax splatting, 'soft-clipeps' mode of the reference (pure torch scatter-add).

    Source pixel ``p`` lands at ``q_p = p + flow[p]`` and is shared among the four
    integer corners ``c`` around ``q_p`` with bilinear weights
    ``b_p(c) = (1 - |q_x - c_x|) (1 - |q_y - c_y|)``; corners outside the image are
    dropped, non-finite targets contribute nothing. With ``a_p = valid_p exp(metric_p)``::

        S(c)    = sum_p b_p(c) a_p
        out(c)  = sum_p b_p(c) a_p F_p / max(S(c), 1e-7)
        mask(c) = 1 if S(c) != 0 else 0

    i.e. a softmax-weighted average (larger metric wins) that is attenuated, not
    renormalised, where ``S < 1e-7``. Differentiable w.r.t. ``features``, ``flow`` and
    ``metric`` (not through the integer corner choice).

    Args:
        features: ``[B, C, H, W]`` values to push (``F_p``; pass them already times ``valid``).
        flow: ``[B, 2, H, W]`` displacement ``(dx, dy)``, pixels.
        metric: ``[B, 1, H, W]`` importance (the caller clamps it so ``exp`` stays finite).
        valid: ``[B, 1, H, W]`` source validity in {0, 1}.

    Returns:
        ``(out [B, C, H, W], mask [B, 1, H, W])``, float32 (float64 for float64 features);
        ``out`` is a view with channels_last strides (pixel-major memory).

    Example:
        >>> f = torch.ones(1, 1, 1, 3); fl = torch.zeros(1, 2, 1, 3); fl[0, 0, 0, 0] = 0.25
        >>> out, mask = softsplat(f, fl, torch.zeros(1, 1, 1, 3), torch.ones(1, 1, 1, 3))
        >>> out.flatten().tolist(), mask.flatten().tolist()
        ([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    """
    _check("features", features, (None, None, None, None))
    b, c, h, w = features.shape
    _check("flow", flow, (b, 2, h, w))
    _check("metric", metric, (b, 1, h, w))
    _check("valid", valid, (b, 1, h, w))
    with torch.autocast(device_type=features.device.type, enabled=False):
        dtype = _dtype_of(features)
        features, flow = features.to(dtype), flow.to(dtype)
        metric, valid = metric.to(dtype), valid.to(dtype)
        gx, gy = _pixel_grid(b, h, w, flow)
        qx = gx + flow[:, 0:1]
        qy = gy + flow[:, 1:2]
        weight = valid * torch.exp(metric)  # a_p

        finite = torch.isfinite(qx) & torch.isfinite(qy)
        qx = torch.where(finite, qx, torch.zeros_like(qx))
        qy = torch.where(finite, qy, torch.zeros_like(qy))
        x0 = torch.floor(qx)
        y0 = torch.floor(qy)
        batch = torch.arange(b, device=flow.device).view(b, 1, 1, 1)
        # Pixel-major rows [B*H*W, C+1] of (a_p F_p, a_p), so every corner adds whole contiguous rows (index_add
        # along dim 0); the channels_last features of autocast runs are pixel-major already.
        # Dropped corners get weight 0 at a clamped (in-image) index.
        weight_pm = weight.permute(0, 2, 3, 1)
        rows = torch.cat([features.permute(0, 2, 3, 1) * weight_pm, weight_pm], dim=3).reshape(b * h * w, c + 1)
        acc = torch.zeros(b * h * w, c + 1, dtype=dtype, device=flow.device)
        for cx, cy in ((x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)):
            bilinear = (1 - (qx - cx).abs()) * (1 - (qy - cy).abs())
            keep = finite & (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
            corner_weight = torch.where(keep, bilinear, torch.zeros_like(bilinear)).reshape(-1, 1)
            target = (batch * h + cy.long().clamp(0, h - 1)) * w + cx.long().clamp(0, w - 1)
            acc.index_add_(0, target.reshape(-1), rows * corner_weight)
        acc = acc.view(b, h, w, c + 1).permute(0, 3, 1, 2)
        total = acc[:, c:]
        mask = (total != 0).to(dtype)
        out = acc[:, :c] / total.clamp(min=_SOFTSPLAT_EPS)
        return out, mask


def _backproject(disp: Tensor, K_s: Tensor, baseline: Tensor, min_disp: float) -> Tensor:
    """Camera points ``[B, 3, h*w]`` of every pixel, depth ``baseline fx / max(d, min_disp)``."""
    b, _, h, w = disp.shape
    fx = K_s[:, 0, 0].view(b, 1, 1, 1)
    depth = baseline.view(b, 1, 1, 1) * fx / disp.clamp(min=min_disp)
    gx, gy = _pixel_grid(b, h, w, disp)
    pix = torch.cat([gx, gy, torch.ones_like(gx)], dim=1).reshape(b, 3, h * w)
    return (torch.linalg.inv(K_s) @ pix) * depth.reshape(b, 1, h * w)


def _transform(T: Tensor, points: Tensor) -> Tensor:
    """``R @ P + t`` for ``T [B, 4, 4]``, ``points [B, 3, N]``."""
    return T[:, :3, :3] @ points + T[:, :3, 3:]


def _project(K_s: Tensor, points: Tensor) -> Tensor:
    """Pixel coordinates ``[B, 2, N]`` of ``points [B, 3, N]``; non-finite entries -> -1."""
    uvw = K_s @ points
    xy = uvw[:, :2] / uvw[:, 2:3]
    return torch.where(torch.isfinite(xy), xy, torch.full_like(xy, -1.0))


def forward_warp(
    disp: Tensor, feats: Tensor, T_cur_prev: Tensor, K_s: Tensor, baseline: Tensor, metric_scale: float = 1.0
) -> tuple[Tensor, Tensor, Tensor]:
    """Forward-warp the previous disparity and features into the current camera.

    Steps (SPEC 3.5): depth ``z = baseline fx / max(d, 1e-3)``; back-project on the
    pixel grid; move with ``T_cur_prev``; new disparity ``d' = baseline fx / z'``
    (non-finite -> -1); source validity ``0 < d' < w``; target pixel ``K_s P' / z'``
    (non-finite coordinates -> -1); metric ``clamp(d' - mean(d'), -50, 50)`` with the mean
    over the whole tensor (all batch items and pixels); :func:`softsplat` of
    ``[d', feats] * valid``.

    ``metric_scale`` multiplies the metric before the clamp. The reference (and the
    network) use 1; smaller values soften the "nearer wins" rule, 0 gives a plain bilinear
    average. Only ``scripts/warp_bias.py`` passes another value: with 1, at a depth edge
    the foreground's splats outweigh the background's own by ``exp(disparity step)``, so
    the warp widens near objects (measured in docs/training.md, "Error growth over long
    streams").

    Args:
        disp: ``[B, 1, h, w]`` previous disparity, positive pixels at this resolution.
        feats: ``[B, C, h, w]`` previous features (e.g. ``fmap1``).
        T_cur_prev: ``[B, 4, 4]`` maps previous-camera points to the current camera.
        K_s: ``[B, 3, 3]`` intrinsics at this resolution (:func:`scale_intrinsics`).
        baseline: ``[B]`` metres.
        metric_scale: factor of the splatting metric (1 = the reference).

    Returns:
        ``(warped_disp [B, 1, h, w], warped_feats [B, C, h, w], mask [B, 1, h, w])``,
        float32; the warped disparity is the re-projected ``d'`` seen from the current
        camera; ``mask`` is 1 where anything landed. Not detached (callers detach).
    """
    _check("disp", disp, (None, 1, None, None))
    b, _, h, w = disp.shape
    _check("feats", feats, (b, None, h, w))
    _check("T_cur_prev", T_cur_prev, (b, 4, 4))
    _check("K_s", K_s, (b, 3, 3))
    _check("baseline", baseline, (b,))
    with torch.autocast(device_type=disp.device.type, enabled=False):
        dtype = _dtype_of(disp)
        disp, feats = disp.to(dtype), feats.to(dtype)
        T_cur_prev, K_s, baseline = T_cur_prev.to(dtype), K_s.to(dtype), baseline.to(dtype)
        moved = _transform(T_cur_prev, _backproject(disp, K_s, baseline, _MIN_FORWARD_DISP))
        fx = K_s[:, 0, 0].view(b, 1, 1)
        new_disp = baseline.view(b, 1, 1) * fx / moved[:, 2:3]
        new_disp = torch.where(torch.isfinite(new_disp), new_disp, torch.full_like(new_disp, -1.0))
        new_disp = new_disp.reshape(b, 1, h, w)
        valid = ((new_disp > 0) & (new_disp < w)).to(dtype)
        target = _project(K_s, moved).reshape(b, 2, h, w)
        gx, gy = _pixel_grid(b, h, w, disp)
        flow = target - torch.cat([gx, gy], dim=1)
        metric = (metric_scale * (new_disp - new_disp.mean())).clamp(-_METRIC_CLAMP, _METRIC_CLAMP)
        # Stacked pixel-major (channels_last strides), the layout softsplat works in.
        stacked = torch.cat([new_disp.permute(0, 2, 3, 1), feats.permute(0, 2, 3, 1)], dim=3)
        stacked = stacked.permute(0, 3, 1, 2) * valid
        out, mask = softsplat(stacked, flow, metric, valid)
        return out[:, :1], out[:, 1:], mask


def backward_grids(
    disp_cur: Tensor, T_prev_cur: Tensor, K_s: Tensor, baseline: Tensor, levels: int
) -> list[Tensor]:
    """Pixel-coordinate grids into the previous frame for ``levels`` resolutions.

    Level 0: back-project the current view with depth ``baseline fx / max(d, 0.01)``, move
    with ``T_prev_cur``, project with ``K_s``; non-finite coordinates become -1 one by one,
    and both coordinates become -1 where the depth in the previous camera is ``<= 0``.
    Level ``l + 1`` is ``0.5 * interpolate(grid_l, scale_factor=0.5, bilinear,
    align_corners=True)`` -- successive halving as in the reference, not a re-projection.

    Args:
        disp_cur: ``[B, 1, h, w]`` current disparity, positive pixels (detach it first).
        T_prev_cur: ``[B, 4, 4]`` maps current-camera points to the previous camera.
        K_s: ``[B, 3, 3]`` intrinsics at resolution ``(h, w)``.
        baseline: ``[B]`` metres.
        levels: number of grids (>= 1).

    Returns:
        list of ``[B, 2, h_l, w_l]`` float32 pixel coordinates ``(x, y)`` in the previous
        view at level ``l`` resolution.
    """
    _check("disp_cur", disp_cur, (None, 1, None, None))
    b, _, h, w = disp_cur.shape
    _check("T_prev_cur", T_prev_cur, (b, 4, 4))
    _check("K_s", K_s, (b, 3, 3))
    _check("baseline", baseline, (b,))
    if levels < 1:
        raise ValueError(f"backward_grids: levels must be >= 1, got {levels}")
    with torch.autocast(device_type=disp_cur.device.type, enabled=False):
        dtype = _dtype_of(disp_cur)
        disp_cur = disp_cur.to(dtype)
        T_prev_cur, K_s, baseline = T_prev_cur.to(dtype), K_s.to(dtype), baseline.to(dtype)
        moved = _transform(T_prev_cur, _backproject(disp_cur, K_s, baseline, _MIN_BACKWARD_DISP))
        xy = _project(K_s, moved)
        behind = (moved[:, 2:3] <= 0).expand_as(xy)
        grid = torch.where(behind, torch.full_like(xy, -1.0), xy).reshape(b, 2, h, w)
        grids = [grid]
        for _ in range(1, levels):
            grid = 0.5 * F.interpolate(grid, scale_factor=0.5, mode="bilinear", align_corners=True)
            grids.append(grid)
        return grids


def _sample(image: Tensor, grid: Tensor) -> Tensor:
    """Bilinear sample ``image [B, C, H, W]`` at pixel ``grid [B, 2, h, w]`` (align_corners, zeros)."""
    h, w = image.shape[-2:]
    gx = 2 * grid[:, 0] / (w - 1) - 1
    gy = 2 * grid[:, 1] / (h - 1) - 1
    norm = torch.stack([gx, gy], dim=-1)
    return F.grid_sample(image, norm, mode="bilinear", padding_mode="zeros", align_corners=True)


def warp_hidden_states(states: list[Tensor], grids: list[Tensor]) -> list[Tensor]:
    """Pull previous hidden states into the current view.

    Args:
        states: per level ``[B, C_l, h_l, w_l]`` previous hidden states (any float dtype).
        grids: per level ``[B, 2, h_l, w_l]`` pixel coordinates from :func:`backward_grids`.

    Returns:
        per level ``[B, C_l, h_l, w_l]`` float32: bilinear ``grid_sample`` with
        ``align_corners=True`` (pixel ``x`` -> ``2x / (w - 1) - 1``) and zero padding.
    """
    if len(states) != len(grids):
        raise ValueError(f"warp_hidden_states: {len(states)} states but {len(grids)} grids")
    out = []
    for level, (state, grid) in enumerate(zip(states, grids)):
        if state.dim() != 4 or grid.shape != (state.shape[0], 2, *state.shape[-2:]):
            raise ValueError(
                f"warp_hidden_states level {level}: state {tuple(state.shape)} and grid {tuple(grid.shape)} do not match"
            )
        with torch.autocast(device_type=state.device.type, enabled=False):
            dtype = _dtype_of(grid)
            out.append(_sample(state.to(dtype), grid.to(dtype)))
    return out
