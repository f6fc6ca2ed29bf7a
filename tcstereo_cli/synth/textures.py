"""Texture bank of the synthetic renderer: photographs + procedural patterns, mip-mapped in one atlas.

Every texture is a ``S x S`` RGB tile (``S = 256``) with values in ``[0, 1]``.
Sources:

* photographs bundled in the scikit-image wheel (``skimage.data``; they load
  offline). ``stereo_motorcycle`` is deliberately left out: it is kept for
  evaluation.
* procedural patterns made from a fixed seed: multi-scale value noise, stripes,
  checkers, blobs, linear/radial gradients, and one flat (textureless) tile.

Mapping. A surface point gets real texture coordinates ``(u, v)`` (one unit =
one tile). The tile is repeated with *mirroring* (``u -> 1 - |(u mod 2) - 1|``),
so no texture has to be periodic and there are no seams.

Filtering. Each tile has a mip pyramid (2x2 box filter) down to 1x1; all levels
of all tiles live in one padded atlas, so a lookup is two bilinear
``grid_sample`` calls (trilinear mip-mapping). The caller chooses the level from
the pixel footprint (see :mod:`tcstereo_cli.synth.renderer`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["PHOTO_NAMES", "TILE", "TextureBank", "build_texture_bank", "texture_bank"]

TILE = 256  # texels per tile side at mip level 0
_PAD = 2  # texels of mirrored padding around every level (bilinear needs 1)
_BANK_SEED = 20240917  # procedural textures are fixed: the bank is the same in every process

# Photographs of skimage.data that ship inside the wheel (no download). No stereo pairs.
PHOTO_NAMES: tuple[str, ...] = (
    "astronaut", "camera", "coffee", "chelsea", "rocket", "coins", "brick", "grass", "gravel",
    "cell", "clock", "hubble_deep_field", "immunohistochemistry", "moon", "page", "text", "retina",
)


@dataclass(frozen=True)
class TextureBank:
    """All textures, mip-mapped, in one atlas tensor.

    Attributes:
        atlas: ``[1, 3, AH, AW]`` float32 in ``[0, 1]`` on the bank's device.
        names: name of each texture (``"photo:astronaut"``, ``"noise:2"``, ``"flat"``, ...).
        smooth: ``[N]`` bool numpy, textures without detail at the texel scale
            (flat, gradients, blobs, coarse noise); tests use them.
        origin: ``[N, L, 2]`` float32 tensor, atlas pixel of texel ``(0, 0)`` (inside the padding)
            of each texture and level, ``(x, y)``.
        levels: number of mip levels ``L`` (level ``l`` is ``TILE >> l`` texels wide).
    """

    atlas: torch.Tensor
    names: tuple[str, ...]
    smooth: np.ndarray
    origin: torch.Tensor
    levels: int

    @property
    def flat_id(self) -> int:
        """Index of the flat (textureless, white) texture."""
        return self.names.index("flat")

    def sample(self, tex: torch.Tensor, u: torch.Tensor, v: torch.Tensor, level: torch.Tensor) -> torch.Tensor:
        """Trilinear lookup.

        Args:
            tex: ``[M]`` long texture indices.
            u, v: ``[M]`` float texture coordinates (1 = one tile; mirrored repeat).
            level: ``[M]`` float mip level (0 = full resolution), clamped to the pyramid.
        Returns:
            ``[M, 3]`` float32 RGB in ``[0, 1]``.
        """
        if not (tex.shape == u.shape == v.shape == level.shape) or tex.dim() != 1:
            raise ValueError(f"TextureBank.sample: tex/u/v/level must be equal [M], got {[list(t.shape) for t in (tex, u, v, level)]}")
        if tex.numel() == 0:
            return torch.zeros(0, 3, device=self.atlas.device)
        m = 1.0 - torch.abs(torch.remainder(u, 2.0) - 1.0)
        n = 1.0 - torch.abs(torch.remainder(v, 2.0) - 1.0)
        level = level.clamp(0.0, self.levels - 1.0)
        l0 = level.floor().long().clamp(max=self.levels - 1)
        l1 = (l0 + 1).clamp(max=self.levels - 1)
        frac = (level - l0.to(level.dtype)).unsqueeze(1)
        return self._bilinear(tex, m, n, l0) * (1.0 - frac) + self._bilinear(tex, m, n, l1) * frac

    def _bilinear(self, tex: torch.Tensor, m: torch.Tensor, n: torch.Tensor, lev: torch.Tensor) -> torch.Tensor:
        _, _, ah, aw = self.atlas.shape
        org = self.origin[tex, lev]  # [M, 2]
        size = (TILE >> lev).to(m.dtype)
        # atlas pixel-edge coordinate of the sample; grid_sample(align_corners=False) wants edge/size*2-1
        gx = (org[:, 0] + m * size) / aw * 2.0 - 1.0
        gy = (org[:, 1] + n * size) / ah * 2.0 - 1.0
        grid = torch.stack([gx, gy], dim=1).view(1, 1, -1, 2)
        out = F.grid_sample(self.atlas, grid, mode="bilinear", padding_mode="border", align_corners=False)
        return out[0, :, 0, :].t()


# ----------------------------------------------------------------------------- tiles

def _photo_tile(name: str) -> np.ndarray:
    import skimage.data

    img = np.asarray(getattr(skimage.data, name)())
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    img = img[:, :, :3].astype(np.float32) / (255.0 if img.dtype == np.uint8 else max(float(img.max()), 1.0))
    h, w = img.shape[:2]
    s = TILE / min(h, w)
    img = cv2.resize(img, (max(TILE, round(w * s)), max(TILE, round(h * s))), interpolation=cv2.INTER_AREA)
    h, w = img.shape[:2]
    y0, x0 = (h - TILE) // 2, (w - TILE) // 2
    return np.clip(img[y0 : y0 + TILE, x0 : x0 + TILE], 0.0, 1.0)


def _colourise(g: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Map a ``[S, S]`` pattern in ``[0, 1]`` between two random colours -> ``[S, S, 3]``."""
    c0, c1 = rng.uniform(0.0, 1.0, 3), rng.uniform(0.0, 1.0, 3)
    return (c0[None, None] * (1.0 - g[:, :, None]) + c1[None, None] * g[:, :, None]).astype(np.float32)


def _normalise(g: np.ndarray) -> np.ndarray:
    return (g - g.min()) / max(float(g.max() - g.min()), 1e-6)


def _noise(rng: np.random.Generator, base: int, octaves: int, persistence: float) -> np.ndarray:
    g = np.zeros((TILE, TILE), np.float32)
    amp = 1.0
    for k in range(octaves):
        cells = base * 2**k
        grid = rng.uniform(-1.0, 1.0, (cells, cells)).astype(np.float32)
        g += amp * cv2.resize(grid, (TILE, TILE), interpolation=cv2.INTER_CUBIC)
        amp *= persistence
    return _normalise(g)


def _coords() -> tuple[np.ndarray, np.ndarray]:
    x, y = np.meshgrid(np.arange(TILE, dtype=np.float32) + 0.5, np.arange(TILE, dtype=np.float32) + 0.5)
    return x, y


def _stripes(rng: np.random.Generator, sharp: float) -> np.ndarray:
    x, y = _coords()
    ang = rng.uniform(0, math.pi)
    period = rng.uniform(10.0, 64.0)  # texels; >= 10 keeps the pattern band-limited at level 0
    s = np.sin(2 * math.pi * (x * math.cos(ang) + y * math.sin(ang)) / period)
    return _normalise(np.tanh(sharp * s))


def _checkers(rng: np.random.Generator) -> np.ndarray:
    period = int(rng.choice([16, 32, 64]))
    big = 4 * TILE  # render at 4x and area-downsample: anti-aliased squares
    x, y = np.meshgrid(np.arange(big), np.arange(big))
    c = (((x // (4 * period // 2)) + (y // (4 * period // 2))) % 2).astype(np.float32)
    return cv2.resize(c, (TILE, TILE), interpolation=cv2.INTER_AREA)


def _blobs(rng: np.random.Generator, count: int) -> np.ndarray:
    x, y = _coords()
    g = np.zeros((TILE, TILE), np.float32)
    for _ in range(count):
        cx, cy = rng.uniform(0, TILE, 2)
        sig = rng.uniform(12.0, 48.0)
        g += rng.uniform(-1, 1) * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sig * sig))
    return _normalise(g)


def _gradient(rng: np.random.Generator, radial: bool) -> np.ndarray:
    x, y = _coords()
    if radial:
        cx, cy = rng.uniform(0, TILE, 2)
        g = np.sqrt((x - cx) ** 2 + (y - cy) ** 2)
    else:
        ang = rng.uniform(0, 2 * math.pi)
        g = x * math.cos(ang) + y * math.sin(ang)
    return _normalise(g)


def _all_tiles() -> tuple[list[np.ndarray], list[str], list[bool]]:
    rng = np.random.default_rng(_BANK_SEED)
    tiles: list[np.ndarray] = []
    names: list[str] = []
    smooth: list[bool] = []

    def add(tile: np.ndarray, name: str, is_smooth: bool) -> None:
        tiles.append(np.ascontiguousarray(tile, dtype=np.float32))
        names.append(name)
        smooth.append(is_smooth)

    add(np.ones((TILE, TILE, 3), np.float32), "flat", True)
    for name in PHOTO_NAMES:
        add(_photo_tile(name), f"photo:{name}", False)
    for i, (base, octs, pers) in enumerate([(4, 6, 0.6), (8, 5, 0.5), (2, 7, 0.7), (16, 4, 0.55), (3, 2, 0.5)]):
        add(_colourise(_noise(rng, base, octs, pers), rng), f"noise:{i}", octs <= 2)
    for i, sharp in enumerate([1.0, 4.0, 12.0]):
        add(_colourise(_stripes(rng, sharp), rng), f"stripes:{i}", False)
    for i in range(2):
        add(_colourise(_checkers(rng), rng), f"checkers:{i}", False)
    for i, count in enumerate([6, 15, 30]):
        add(_colourise(_blobs(rng, count), rng), f"blobs:{i}", True)
    for i, radial in enumerate([False, False, True]):
        add(_colourise(_gradient(rng, radial), rng), f"gradient:{i}", True)
    return tiles, names, smooth


def _pad_symmetric(level: torch.Tensor) -> torch.Tensor:
    """``[3, s, s]`` -> ``[3, s + 2P, s + 2P]`` with mirrored (edge-repeating) borders, matching the mirrored mapping."""
    p = _PAD
    s = level.shape[-1]
    if s < p:  # the 1x1 level: a constant
        return level.expand(3, s + 2 * p, s + 2 * p).clone() if s == 1 else F.pad(level[None], (p,) * 4, mode="replicate")[0]
    x = torch.cat([level[..., :p].flip(-1), level, level[..., s - p :].flip(-1)], dim=-1)
    return torch.cat([x[..., :p, :].flip(-2), x, x[..., s - p :, :].flip(-2)], dim=-2)


def build_texture_bank(device: str | torch.device = "cpu") -> TextureBank:
    """Build the bank (about 0.5 s); prefer the cached :func:`texture_bank`."""
    tiles, names, smooth = _all_tiles()
    levels = int(math.log2(TILE)) + 1
    p = _PAD
    region_w = (TILE + 2 * p) + (TILE // 2 + 2 * p)
    right_h = sum((TILE >> lv) + 2 * p for lv in range(1, levels))
    region_h = max(TILE + 2 * p, right_h)
    cols = int(math.ceil(math.sqrt(len(tiles) * region_h / region_w)))
    rows = int(math.ceil(len(tiles) / cols))
    atlas = torch.zeros(3, rows * region_h, cols * region_w)
    origin = torch.zeros(len(tiles), levels, 2)
    for i, tile in enumerate(tiles):
        rx, ry = (i % cols) * region_w, (i // cols) * region_h
        lev = torch.from_numpy(tile).permute(2, 0, 1).contiguous()
        y_right = ry
        for lv in range(levels):
            if lv == 0:
                ox, oy = rx, ry
            else:
                lev = F.avg_pool2d(lev[None], 2)[0]
                ox, oy = rx + TILE + 2 * p, y_right
                y_right += (TILE >> lv) + 2 * p
            padded = _pad_symmetric(lev)
            atlas[:, oy : oy + padded.shape[1], ox : ox + padded.shape[2]] = padded
            origin[i, lv] = torch.tensor([ox + p, oy + p], dtype=torch.float32)
    return TextureBank(
        atlas=atlas[None].to(device), names=tuple(names), smooth=np.array(smooth), origin=origin.to(device), levels=levels
    )


@lru_cache(maxsize=4)
def _cached(device: str) -> TextureBank:
    return build_texture_bank(device)


def texture_bank(device: str | torch.device = "cpu") -> TextureBank:
    """The process-wide bank on ``device`` (built once per device)."""
    return _cached(str(torch.device(device)))
