"""Parameter-free parts of the disparity-gradient space (dual-space refinement).

Disparity ``d`` is in pixels at the map's own resolution; a gradient is the pair
``(dd/du, dd/dv)`` (``u`` = x right, ``v`` = y down), unitless. All functions run in
float32 (float64 stays float64) with autocast off and are differentiable.

* :func:`forward_gradients` -- forward differences (replicate padding, so 0 on the last
  column / row) -- the "current gradient" ``g`` fed to the gradient predictor and the
  ground-truth gradients of the loss; :func:`gradient_edge_mask` flags small gradients.
* :func:`plane_gradient_candidates` -- gradients of the planes through a pixel and pairs of
  its neighbours. The neighbours of ring ``r`` (dilation ``r``) are taken clockwise
  starting top-left, ``N_r = [UL, U, UR, R, DR, D, DL, L] * r``; the rings are
  concatenated (``8 * levels`` neighbours) and candidate ``k`` is the plane through the
  pixel, ``N[k]`` and ``N[(k + 2) mod 8 * levels]``. The wrap-around therefore pairs the last
  two neighbours of one ring with the first two of the next one (as the reference does).
  The disparity is zero-padded outside the image.
* :func:`propagation_candidates` -- the 9 planar propagations ``d_n + g_n . (p - p_n)``
  from the 3x3 neighbourhood (disparity replicate-padded, gradients zero-padded) and the
  gradient differences ``|g_p - g_n|``.

Neighbour order in the 3x3 outputs: row-major ``(dy, dx)`` for ``dy, dx`` in ``-1, 0, 1``
(index 4 is the pixel itself). These match the compat vector ``unit/grad/*``
(``grad_xy``, ``edge_mask``, ``grad_candidates_level2``, ``propagated``, ``grad_diff_abs``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "forward_gradients",
    "gradient_edge_mask",
    "plane_gradient_candidates",
    "propagation_candidates",
    "NEIGHBOURS_3X3",
]

#: ``(dx, dy)`` offsets of the 3x3 neighbourhood in output-channel order.
NEIGHBOURS_3X3: tuple[tuple[int, int], ...] = tuple((dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1))

# Clockwise ring starting top-left, (du, dv) at dilation 1.
_RING = ((-1, -1), (0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0))


def _check_disp(name: str, x: Tensor, channels: int) -> None:
    if x.dim() != 4 or x.shape[1] != channels:
        raise ValueError(f"{name}: expected shape [B, {channels}, h, w], got {tuple(x.shape)}")


def _precise(x: Tensor) -> Tensor:
    return x if x.dtype == torch.float64 else x.float()


def _shifted(padded: Tensor, pad: int, dx: int, dy: int, h: int, w: int) -> Tensor:
    """The value at ``(x + dx, y + dy)`` for every pixel, from a tensor padded by ``pad``."""
    return padded[:, :, pad + dy : pad + dy + h, pad + dx : pad + dx + w]


def forward_gradients(disp: Tensor) -> Tensor:
    """Forward differences of a disparity map.

    Args:
        disp: ``[B, 1, h, w]`` pixels.
    Returns:
        ``[B, 2, h, w]``: channel 0 ``d(x+1, y) - d(x, y)``, channel 1 ``d(x, y+1) - d(x, y)``;
        replicate padding, so the last column of channel 0 and the last row of channel 1
        are 0.

    Example:
        >>> forward_gradients(torch.tensor([[[[0.0, 1.0, 3.0]]]]))[0, 0].tolist()
        [[1.0, 2.0, 0.0]]
    """
    _check_disp("disp", disp, 1)
    with torch.autocast(device_type=disp.device.type, enabled=False):
        d = _precise(disp)
        padded = F.pad(d, [0, 1, 0, 1], mode="replicate")
        gx = padded[:, :, :-1, 1:] - d
        gy = padded[:, :, 1:, :-1] - d
        return torch.cat([gx, gy], dim=1)


def gradient_edge_mask(grad: Tensor, limit: float = 5.0) -> Tensor:
    """``[B, 2, h, w]`` gradients -> ``[B, 1, h, w]`` bool, True where ``|gx| < limit`` and
    ``|gy| < limit`` (masks depth edges out of gradient losses)."""
    _check_disp("grad", grad, 2)
    return (grad.abs() < limit).all(dim=1, keepdim=True)


def plane_gradient_candidates(disp: Tensor, levels: int = 2) -> Tensor:
    """Gradients of planes through each pixel and pairs of neighbours (see the module).

    For neighbour offsets ``x_i = (du_i, dv_i, d_i - d_0)`` the plane normal is
    ``n = x_1 x x_2`` and the gradient ``(-n_x / n_z, -n_y / n_z)`` (the paper's equation).

    Args:
        disp: ``[B, 1, h, w]`` pixels.
        levels: number of neighbour rings (dilations ``1..levels``); the reference uses 2.
    Returns:
        ``[B, 2, 8 * levels, h, w]`` (component, candidate, y, x).
    """
    _check_disp("disp", disp, 1)
    if levels < 1:
        raise ValueError(f"plane_gradient_candidates: levels must be >= 1, got {levels}")
    with torch.autocast(device_type=disp.device.type, enabled=False):
        d = _precise(disp)
        _, _, h, w = d.shape
        padded = F.pad(d, [levels] * 4)  # zeros outside the image
        offsets = [(du * r, dv * r) for r in range(1, levels + 1) for du, dv in _RING]
        rise = [_shifted(padded, levels, du, dv, h, w) - d for du, dv in offsets]
        count = len(offsets)
        grads = []
        for k in range(count):
            j = (k + 2) % count
            (u1, v1), (u2, v2) = offsets[k], offsets[j]
            d1, d2 = rise[k], rise[j]
            n_x = v1 * d2 - d1 * v2
            n_y = d1 * u2 - u1 * d2
            n_z = float(u1 * v2 - v1 * u2)
            grads.append(torch.cat([-n_x / n_z, -n_y / n_z], dim=1))  # [B, 2, h, w]
        return torch.stack(grads, dim=2)


def propagation_candidates(disp: Tensor, grad: Tensor) -> tuple[Tensor, Tensor]:
    """Planar propagation from the 3x3 neighbours (local planar hypothesis).

    Args:
        disp: ``[B, 1, h, w]`` disparity, pixels (replicate-padded at the border).
        grad: ``[B, 2, h, w]`` gradients ``(dd/du, dd/dv)`` (zero-padded at the border).
    Returns:
        ``(candidates [B, 9, h, w], grad_diff_abs [B, 18, h, w])``: for neighbour ``n`` at
        offset ``(dx, dy)`` (order :data:`NEIGHBOURS_3X3`), ``candidates[:, n] = d_n - dx g_n,x
        - dy g_n,y`` (``d_n + g_n . (p - p_n)``), ``grad_diff_abs[:, n] = |g_p,x - g_n,x|`` and
        ``grad_diff_abs[:, 9 + n] = |g_p,y - g_n,y|``.
    """
    _check_disp("disp", disp, 1)
    _check_disp("grad", grad, 2)
    if disp.shape[-2:] != grad.shape[-2:] or disp.shape[0] != grad.shape[0]:
        raise ValueError(f"disp {tuple(disp.shape)} and grad {tuple(grad.shape)} do not match")
    with torch.autocast(device_type=disp.device.type, enabled=False):
        d, g = _precise(disp), _precise(grad).to(_precise(disp).dtype)
        _, _, h, w = d.shape
        d_pad = F.pad(d, [1, 1, 1, 1], mode="replicate")
        g_pad = F.pad(g, [1, 1, 1, 1])
        candidates, diff_x, diff_y = [], [], []
        for dx, dy in NEIGHBOURS_3X3:
            d_n = _shifted(d_pad, 1, dx, dy, h, w)
            g_n = _shifted(g_pad, 1, dx, dy, h, w)
            candidates.append(d_n - dx * g_n[:, 0:1] - dy * g_n[:, 1:2])
            diff = (g - g_n).abs()
            diff_x.append(diff[:, 0:1])
            diff_y.append(diff[:, 1:2])
        return torch.cat(candidates, dim=1), torch.cat(diff_x + diff_y, dim=1)
