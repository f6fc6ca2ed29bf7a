"""Pad images to a multiple of ``divis_by`` (replicate, 'sintel' centring) and unpad."""

from __future__ import annotations

from torch import Tensor

__all__ = ["InputPadder"]


class InputPadder:
    """Pads ``[..., H, W]`` tensors so ``H`` and ``W`` are multiples of ``divis_by``.

    Total padding ``ph = (-H) mod d``, ``pw = (-W) mod d``: left ``pw // 2``, right the
    rest, top ``ph // 2``, bottom the rest, replicate mode. The principal point of the
    padded images is ``(cx + left, cy + top)``: see :attr:`shift`.
    """

    def __init__(self, shape: tuple[int, ...], divis_by: int = 32) -> None:
        raise NotImplementedError

    @property
    def shift(self) -> tuple[int, int]:
        """``(left, top)`` padding in pixels, to add to ``(cx, cy)``."""
        raise NotImplementedError

    def pad(self, *tensors: Tensor) -> list[Tensor]:
        """Replicate-pad each ``[B, C, H, W]`` tensor."""
        raise NotImplementedError

    def unpad(self, x: Tensor) -> Tensor:
        """Crop ``[..., H_pad, W_pad]`` back to ``[..., H, W]``."""
        raise NotImplementedError
