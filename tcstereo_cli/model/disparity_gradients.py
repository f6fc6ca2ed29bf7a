"""Parameter-free parts of the disparity-gradient space (dual-space refinement).

* :func:`forward_gradients` -- forward differences of a disparity map.
* :func:`plane_gradient_candidates` -- gradients of planes through a pixel and pairs of
  neighbours (16 candidates, dilations 1 and 2).
* :func:`propagation_candidates` -- 9 planar propagations from the 3x3 neighbourhood
  and the gradient differences.

Details are fixed by the ``unit/grad/*`` vectors of the compat test vector; see each
function.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["forward_gradients", "plane_gradient_candidates", "propagation_candidates"]


def forward_gradients(disp: Tensor) -> Tensor:
    """``disp [B, 1, h, w]`` -> ``[B, 2, h, w]`` forward differences ``(d(x+1)-d(x), d(y+1)-d(y))``
    with replicate padding (0 on the last column / row)."""
    raise NotImplementedError


def plane_gradient_candidates(disp: Tensor) -> Tensor:
    """Plane-fit gradient candidates ``[B, 2, 16, h, w]`` from neighbour pairs (see module)."""
    raise NotImplementedError


def propagation_candidates(disp: Tensor, grad: Tensor) -> tuple[Tensor, Tensor]:
    """Planar propagation from the 3x3 neighbours.

    Args:
        disp: ``[B, 1, h, w]`` disparity (replicate-padded at the border).
        grad: ``[B, 2, h, w]`` gradients (zero-padded at the border).
    Returns:
        ``(candidates [B, 9, h, w] = d_n + g_n . (p - p_n), grad_diff_abs [B, 18, h, w])``.
    """
    raise NotImplementedError
