"""Stereo-safe augmentation of training clips (SPEC section 5).

Every random parameter is drawn once per clip, so all ``T`` frames of a clip get the
same rescale, crop, colour change and eraser box (the temporal signal is kept).
Geometry stays rectified: both views are rescaled and cropped identically (no
vertical jitter, no flips), and the intrinsics follow the pixels.

A *clip* is a dict of tensors of one stereo clip:

* ``left``, ``right``: ``[T, 3, H, W]`` float32 RGB in ``[0, 255]``;
* ``disp``: ``[T, 1, H, W]`` float32 positive left disparity in pixels (0 = invalid);
* ``valid``: ``[T, 1, H, W]`` bool; optional ``occ``: ``[T, 1, H, W]`` bool;
* ``K``: ``[3, 3]`` float64 intrinsics of these pixels;
* other entries (``T_world_cam [T, 4, 4]``, ``baseline``) pass through unchanged.

Pixel convention: centre of the top-left pixel at ``(0, 0)``. Resizing by ``s`` maps a
coordinate ``x`` to ``(x + 0.5)·s − 0.5`` (what ``align_corners=False`` sampling does),
so ``fx' = s·fx`` and ``cx' = (cx + 0.5)·s − 0.5``; disparities scale by the horizontal
factor. Cropping at ``(x0, y0)`` gives ``cx' = cx − x0``, ``cy' = cy − y0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from tcstereo_cli.geometry.camera import StereoCalibration

__all__ = [
    "AugmentConfig",
    "ColorParams",
    "apply_color",
    "augment_clip",
    "color_jitter",
    "crop_clip",
    "erase_right",
    "hue_rotation_matrix",
    "random_rescale_crop",
    "rescale_clip",
    "sample_color",
]

Clip = dict[str, Tensor]

_LUMA = (0.299, 0.587, 0.114)


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation settings (defaults: the reference's dense-GT training, SPEC section 5).

    Attributes:
        crop: ``(H, W)`` output size of spatial augmentation, or None for no crop.
        spatial: whether to rescale and crop (off for clips generated at the crop size).
        rescale_prob: probability of a random rescale.
        log2_scale: range of the common ``log2`` scale factor.
        stretch_prob, log2_stretch: probability and ``±`` range of an extra per-axis
            ``log2`` factor.
        brightness, contrast: multiplicative ranges ``1 ± value``.
        saturation: range of the saturation factor.
        hue: ``±`` hue rotation, in turns (fraction of the colour circle).
        asymmetric_prob: probability that the right view gets its own colour parameters.
        eraser_prob: probability of occlusion boxes in the right view.
        eraser_boxes: ``(min, max)`` number of boxes.
        eraser_size: ``(min, max)`` box side in pixels (clipped to the image).
    """

    crop: tuple[int, int] | None = None
    spatial: bool = True
    rescale_prob: float = 1.0
    log2_scale: tuple[float, float] = (-0.2, 0.4)
    stretch_prob: float = 0.8
    log2_stretch: float = 0.2
    brightness: float = 0.4
    contrast: float = 0.4
    saturation: tuple[float, float] = (0.0, 1.4)
    hue: float = 0.5 / math.pi
    asymmetric_prob: float = 0.2
    eraser_prob: float = 0.5
    eraser_boxes: tuple[int, int] = (1, 2)
    eraser_size: tuple[int, int] = (50, 100)


@dataclass(frozen=True)
class ColorParams:
    """One colour change: ``brightness``, ``contrast``, ``saturation`` factors, ``hue`` in turns."""

    brightness: float = 1.0
    contrast: float = 1.0
    saturation: float = 1.0
    hue: float = 0.0


def _check_images(name: str, x: Tensor) -> None:
    if x.ndim != 4 or x.shape[1] != 3:
        raise ValueError(f"{name}: expected images [T, 3, H, W], got {list(x.shape)}")


def hue_rotation_matrix(turns: float) -> Tensor:
    """``[3, 3]`` float32 rotation of RGB about the grey axis ``(1, 1, 1)/√3`` by ``2π·turns``.

    Greys are fixed; a third of a turn maps red to green (Rodrigues' formula).
    """
    theta = 2.0 * math.pi * turns
    k = torch.full((3,), 1.0 / math.sqrt(3.0), dtype=torch.float64)
    kx = torch.tensor([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]], dtype=torch.float64)
    m = math.cos(theta) * torch.eye(3, dtype=torch.float64) + math.sin(theta) * kx
    m = m + (1.0 - math.cos(theta)) * torch.outer(k, k)
    return m.float()


def apply_color(images: Tensor, p: ColorParams) -> Tensor:
    """Brightness, contrast (about each frame's mean grey), saturation (about each
    pixel's grey), then hue rotation; clamped to ``[0, 255]`` after each step.

    Args:
        images: ``[T, 3, H, W]`` float RGB in ``[0, 255]``.
    Returns:
        ``[T, 3, H, W]`` float32.
    """
    _check_images("apply_color", images)
    luma = torch.tensor(_LUMA, dtype=torch.float32, device=images.device).view(1, 3, 1, 1)
    x = (images.float() * p.brightness).clamp(0, 255)
    mean = (x * luma).sum(1, keepdim=True).mean(dim=(2, 3), keepdim=True)
    x = ((x - mean) * p.contrast + mean).clamp(0, 255)
    grey = (x * luma).sum(1, keepdim=True)
    x = (grey + (x - grey) * p.saturation).clamp(0, 255)
    if p.hue != 0.0:
        m = hue_rotation_matrix(p.hue).to(x.device)
        x = torch.einsum("ij,tjhw->tihw", m, x).clamp(0, 255)
    return x


def sample_color(rng: np.random.Generator, cfg: AugmentConfig) -> ColorParams:
    """Draw one :class:`ColorParams` from the ranges of ``cfg``."""
    return ColorParams(
        brightness=float(rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)),
        contrast=float(rng.uniform(1 - cfg.contrast, 1 + cfg.contrast)),
        saturation=float(rng.uniform(*cfg.saturation)),
        hue=float(rng.uniform(-cfg.hue, cfg.hue)),
    )


def color_jitter(clip: Clip, rng: np.random.Generator, cfg: AugmentConfig) -> Clip:
    """Same colour change for both views, or (with ``asymmetric_prob``) one per view."""
    p_left = sample_color(rng, cfg)
    p_right = sample_color(rng, cfg) if rng.random() < cfg.asymmetric_prob else p_left
    return {**clip, "left": apply_color(clip["left"], p_left), "right": apply_color(clip["right"], p_right)}


def erase_right(clip: Clip, boxes: list[tuple[int, int, int, int]]) -> Clip:
    """Fill boxes of every right frame with that frame's mean colour (simulated occluders).

    Args:
        clip: see the module docstring.
        boxes: ``(x0, y0, w, h)`` in pixels; the same boxes in every frame.
    """
    right = clip["right"].clone()
    mean = right.mean(dim=(2, 3), keepdim=True)  # [T, 3, 1, 1], before any box is filled
    for x0, y0, w, h in boxes:
        right[:, :, y0 : y0 + h, x0 : x0 + w] = mean
    return {**clip, "right": right}


def _sample_boxes(rng: np.random.Generator, cfg: AugmentConfig, H: int, W: int) -> list[tuple[int, int, int, int]]:
    n = int(rng.integers(cfg.eraser_boxes[0], cfg.eraser_boxes[1] + 1))
    boxes = []
    for _ in range(n):
        w = min(int(rng.integers(cfg.eraser_size[0], cfg.eraser_size[1] + 1)), max(W // 2, 1))
        h = min(int(rng.integers(cfg.eraser_size[0], cfg.eraser_size[1] + 1)), max(H // 2, 1))
        x0 = int(rng.integers(0, W - w + 1))
        y0 = int(rng.integers(0, H - h + 1))
        boxes.append((x0, y0, w, h))
    return boxes


def _calibration(K: Tensor) -> StereoCalibration:
    """``K [3, 3]`` as a calibration (the baseline does not matter here)."""
    k = K.detach().cpu().double()
    return StereoCalibration(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), 1.0)


def _k_tensor(calib: StereoCalibration, like: Tensor) -> Tensor:
    return torch.from_numpy(calib.K).to(device=like.device, dtype=torch.float64)


def _resize(x: Tensor, size: tuple[int, int], mode: str) -> Tensor:
    if mode == "bilinear":
        return F.interpolate(x.float(), size=size, mode="bilinear", align_corners=False, antialias=True)
    return F.interpolate(x.float(), size=size, mode="nearest-exact")


def rescale_clip(clip: Clip, size: tuple[int, int]) -> Clip:
    """Resize every frame of both views to ``size = (H', W')`` with ``K`` and disparity updated.

    Images: bilinear (antialiased when shrinking). Disparity, ``valid`` and ``occ``:
    nearest (no values mixed across depth edges); disparity times ``W'/W``.
    ``fx *= W'/W``, ``cx = (cx + 0.5)·W'/W − 0.5`` (same for y with ``H'/H``), by
    :meth:`StereoCalibration.scaled`.
    """
    _check_images("rescale_clip", clip["left"])
    H, W = clip["left"].shape[-2:]
    Hn, Wn = size
    sx, sy = Wn / W, Hn / H
    out = dict(clip)
    out["left"] = _resize(clip["left"], size, "bilinear").clamp(0, 255)
    out["right"] = _resize(clip["right"], size, "bilinear").clamp(0, 255)
    out["disp"] = _resize(clip["disp"], size, "nearest") * sx
    out["valid"] = _resize(clip["valid"], size, "nearest") > 0.5
    if "occ" in clip:
        out["occ"] = _resize(clip["occ"], size, "nearest") > 0.5
    out["K"] = _k_tensor(_calibration(clip["K"]).scaled(sx, sy), clip["K"])
    return out


def crop_clip(clip: Clip, y0: int, x0: int, h: int, w: int) -> Clip:
    """Crop every frame of both views (and the per-pixel maps) to rows ``y0..y0+h-1``,
    columns ``x0..x0+w-1``; ``cx -= x0``, ``cy -= y0``."""
    H, W = clip["left"].shape[-2:]
    if y0 < 0 or x0 < 0 or y0 + h > H or x0 + w > W:
        raise ValueError(f"crop_clip: window {h}x{w} at ({y0}, {x0}) does not fit in {H}x{W}")
    out = dict(clip)
    for key in ("left", "right", "disp", "valid", "occ"):
        if key in clip:
            out[key] = clip[key][..., y0 : y0 + h, x0 : x0 + w]
    out["K"] = _k_tensor(_calibration(clip["K"]).shifted(-x0, -y0), clip["K"])
    return out


def random_rescale_crop(clip: Clip, rng: np.random.Generator, cfg: AugmentConfig) -> Clip:
    """Random rescale (kept at least ``crop + 8`` pixels on each axis), then a random crop."""
    if cfg.crop is None:
        raise ValueError("random_rescale_crop: AugmentConfig.crop is not set")
    ch, cw = cfg.crop
    H, W = clip["left"].shape[-2:]
    sx = sy = 1.0
    if rng.random() < cfg.rescale_prob:
        s = 2.0 ** rng.uniform(*cfg.log2_scale)
        sx = sy = s
        if rng.random() < cfg.stretch_prob:
            sx *= 2.0 ** rng.uniform(-cfg.log2_stretch, cfg.log2_stretch)
            sy *= 2.0 ** rng.uniform(-cfg.log2_stretch, cfg.log2_stretch)
        sx, sy = max(sx, (cw + 8) / W), max(sy, (ch + 8) / H)
    # without a rescale, an image smaller than the crop is still enlarged to fit it
    size = (max(int(round(H * sy)), ch), max(int(round(W * sx)), cw))
    if size != (H, W):
        clip = rescale_clip(clip, size)
    Hn, Wn = size
    y0 = int(rng.integers(0, Hn - ch + 1))
    x0 = int(rng.integers(0, Wn - cw + 1))
    return crop_clip(clip, y0, x0, ch, cw)


def augment_clip(clip: Clip, rng: np.random.Generator, cfg: AugmentConfig) -> Clip:
    """Rescale + crop (if ``cfg.spatial``), colour jitter, eraser: one draw per clip.

    Args:
        clip: see the module docstring.
        rng: the clip's generator (the caller seeds it for reproducible streams).
        cfg: settings.
    Returns:
        A new clip dict (inputs are not modified).
    """
    _check_images("augment_clip (left)", clip["left"])
    if clip["right"].shape != clip["left"].shape:
        raise ValueError(f"augment_clip: right {list(clip['right'].shape)} != left {list(clip['left'].shape)}")
    if cfg.spatial and cfg.crop is not None:
        clip = random_rescale_crop(clip, rng, cfg)
    clip = color_jitter(clip, rng, cfg)
    if rng.random() < cfg.eraser_prob:
        H, W = clip["right"].shape[-2:]
        clip = erase_right(clip, _sample_boxes(rng, cfg, H, W))
    return clip
