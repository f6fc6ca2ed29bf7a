"""Pad images to a multiple of ``divis_by`` (replicate, 'sintel' centring) and unpad."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor

__all__ = ["InputPadder"]


class InputPadder:
    """Pads ``[B, C, H, W]`` tensors so that ``H`` and ``W`` become multiples of ``divis_by``.

    Total padding ``ph = (-H) mod divis_by``, ``pw = (-W) mod divis_by``: left ``pw // 2``,
    right the rest, top ``ph // 2``, bottom the rest, replicate mode (the reference's
    'sintel' mode). Pixel ``(x, y)`` of the input is pixel ``(x + left, y + top)`` of the
    padded image, so the padded intrinsics have ``cx + left, cy + top``: see :attr:`shift`.

    Args:
        shape: the input's shape, ``(..., H, W)``.
        divis_by: the required divisor (32 for the 1/4-res model with 3 GRU levels).

    Example:
        >>> p = InputPadder((1, 3, 375, 1242))
        >>> p.padded_size, p.shift
        ((384, 1248), (3, 4))
    """

    def __init__(self, shape: tuple[int, ...], divis_by: int = 32) -> None:
        if len(shape) < 2 or divis_by < 1:
            raise ValueError(f"InputPadder: need a shape (..., H, W) and divis_by >= 1, got {shape}, {divis_by}")
        self.height, self.width = int(shape[-2]), int(shape[-1])
        ph = (-self.height) % divis_by
        pw = (-self.width) % divis_by
        self.left, self.right = pw // 2, pw - pw // 2
        self.top, self.bottom = ph // 2, ph - ph // 2

    @property
    def shift(self) -> tuple[int, int]:
        """``(left, top)`` padding in pixels, to add to ``(cx, cy)``."""
        return self.left, self.top

    @property
    def padded_size(self) -> tuple[int, int]:
        """``(H_pad, W_pad)``."""
        return self.height + self.top + self.bottom, self.width + self.left + self.right

    def pad(self, *tensors: Tensor) -> list[Tensor]:
        """Replicate-pad each ``[B, C, H, W]`` tensor to ``[B, C, H_pad, W_pad]``.

        Where nothing needs padding the tensors themselves are returned (no copy).
        """
        out = []
        sides = [self.left, self.right, self.top, self.bottom]
        for t in tensors:
            if t.dim() != 4 or tuple(t.shape[-2:]) != (self.height, self.width):
                raise ValueError(
                    f"InputPadder.pad: expected [B, C, {self.height}, {self.width}], got {tuple(t.shape)}"
                )
            out.append(F.pad(t, sides, mode="replicate") if any(sides) else t)
        return out

    def unpad(self, x: Tensor) -> Tensor:
        """Crop ``[..., H_pad, W_pad]`` back to ``[..., H, W]``."""
        if tuple(x.shape[-2:]) != self.padded_size:
            raise ValueError(f"InputPadder.unpad: expected [..., {self.padded_size}], got {tuple(x.shape)}")
        return x[..., self.top : self.top + self.height, self.left : self.left + self.width]
