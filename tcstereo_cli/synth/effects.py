"""Sensor effects applied to rendered views: gain/bias/gamma, blur, noise, JPEG.

The two views get different effects (a real rig's cameras differ), drawn once per
sequence (or training clip) by :func:`sample_effects`, with ``s`` the preset's strength
and ``U(a, b)`` a uniform draw:

* shared by both views: a gain factor ``exp(U(-0.2, 0.2) s)``, a gamma factor
  ``exp(U(-0.15, 0.15) s)``, and whether JPEG is applied (probability ``0.5 s``);
* per view, from a range twice as wide on the right view as on the left (scale
  ``k`` = 1 right, 0.5 left): a further gain factor ``exp(U(-0.1, 0.1) s k)``, a bias
  ``U(-8, 8) s k`` grey levels and a further gamma factor ``exp(U(-0.1, 0.1) s k)``;
* per view, drawn independently from the *same* range for both views (not
  stronger on the right): blur ``sigma = max(0, U(-0.3, 1.0) s)`` px (none at or below
  0.05), noise ``sigma = U(0, 4) s`` grey levels (the noise drawn afresh every frame)
  and, when JPEG is applied, its quality, an integer in 40..94.

Ground truth is not touched by any effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["ViewEffects", "apply_effects", "sample_effects"]


@dataclass(frozen=True)
class ViewEffects:
    """Effects of one camera.

    Attributes:
        gain: multiplier on linear intensity. bias: added, grey levels.
        gamma: exponent on intensity normalised to ``[0, 1]``.
        blur_sigma: Gaussian blur, pixels (0 = none).
        noise_sigma: additive Gaussian noise, grey levels (0 = none).
        jpeg_quality: JPEG round trip quality 1..100 (0 = none).
    """

    gain: float = 1.0
    bias: float = 0.0
    gamma: float = 1.0
    blur_sigma: float = 0.0
    noise_sigma: float = 0.0
    jpeg_quality: int = 0

    @property
    def is_identity(self) -> bool:
        return self == ViewEffects()


def sample_effects(rng: np.random.Generator, strength: float) -> tuple[ViewEffects, ViewEffects]:
    """Random effects of the left and right view; ``strength`` 0 gives identities, 1 strong effects."""
    if strength <= 0:
        return ViewEffects(), ViewEffects()
    s = float(strength)
    shared_gain = math.exp(rng.uniform(-0.2, 0.2) * s)
    shared_gamma = math.exp(rng.uniform(-0.15, 0.15) * s)
    use_jpeg = rng.uniform() < 0.5 * s

    def one(extra: float) -> ViewEffects:
        return ViewEffects(
            gain=shared_gain * math.exp(rng.uniform(-0.1, 0.1) * s * extra),
            bias=rng.uniform(-8, 8) * s * extra,
            gamma=shared_gamma * math.exp(rng.uniform(-0.1, 0.1) * s * extra),
            blur_sigma=max(0.0, rng.uniform(-0.3, 1.0) * s),
            noise_sigma=rng.uniform(0.0, 4.0) * s,
            jpeg_quality=int(rng.integers(40, 95)) if use_jpeg else 0,
        )

    return one(0.5), one(1.0)


def _gaussian_kernel(sigma: float, device: torch.device) -> torch.Tensor:
    radius = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-radius, radius + 1, dtype=torch.float32, device=device)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def apply_effects(rgb: torch.Tensor, fx: ViewEffects, generator: torch.Generator | None = None) -> torch.Tensor:
    """Apply one camera's effects.

    Args:
        rgb: ``[B, 3, H, W]`` float32 in ``[0, 255]``.
        fx: the effects.
        generator: CPU generator for the noise (the noise is drawn on the CPU so
            a seed gives the same noise on every device).
    Returns:
        ``[B, 3, H, W]`` float32 in ``[0, 255]``.
    """
    if rgb.dim() != 4 or rgb.shape[1] != 3:
        raise ValueError(f"apply_effects: expected [B, 3, H, W], got {list(rgb.shape)}")
    if fx.is_identity:
        return rgb
    x = (rgb / 255.0).clamp(0, 1) ** fx.gamma * 255.0 * fx.gain + fx.bias
    if fx.blur_sigma > 0.05:
        k = _gaussian_kernel(fx.blur_sigma, rgb.device)
        r = k.numel() // 2
        b, c, h, w = x.shape
        y = F.pad(x.reshape(b * c, 1, h, w), (r, r, r, r), mode="replicate")
        y = F.conv2d(y, k.view(1, 1, 1, -1))
        x = F.conv2d(y, k.view(1, 1, -1, 1)).view(b, c, h, w)
    if fx.noise_sigma > 0:
        noise = torch.randn(x.shape, generator=generator, dtype=torch.float32) * fx.noise_sigma
        x = x + noise.to(x.device)
    x = x.clamp(0, 255)
    if fx.jpeg_quality > 0:
        out = []
        for img in x.round().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy():
            ok, buf = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, fx.jpeg_quality])
            out.append(cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1].copy())
        x = torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2).float().to(rgb.device)
    return x
