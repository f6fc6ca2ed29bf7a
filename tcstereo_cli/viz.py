"""Pictures of disparity: colour maps, a colour bar, side-by-side panels, error maps.

Pure array functions (no file I/O). Every image here is ``[H, W, 3]`` uint8 RGB;
:func:`figure_png` gives a matplotlib figure's PNG bytes.

Colour maps are 256-entry look-up tables: a value ``v`` is drawn with entry
``round(255 * clip((v - vmin) / (vmax - vmin), 0, 1))``, so one fixed
``(vmin, vmax)`` gives the same value the same colour in every frame of a video.
Invalid disparities (``<= 0`` or non-finite) are black.

Maps: ``turbo``, ``inferno``, ``magma``, ``viridis``, ``jet``, ``plasma``
(OpenCV's tables) and ``kitti`` (the KITTI development kit's disparity colours:
black through blue, red, magenta, green, cyan and yellow to white).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "COLORMAPS",
    "ColourScale",
    "colorize_disparity",
    "colormap_lut",
    "colour_bar",
    "compose_panel",
    "error_map",
    "figure_png",
    "robust_range",
]

_CV2_MAPS = {
    "turbo": cv2.COLORMAP_TURBO,
    "inferno": cv2.COLORMAP_INFERNO,
    "magma": cv2.COLORMAP_MAGMA,
    "viridis": cv2.COLORMAP_VIRIDIS,
    "plasma": cv2.COLORMAP_PLASMA,
    "jet": cv2.COLORMAP_JET,
}
COLORMAPS: tuple[str, ...] = (*_CV2_MAPS, "kitti")

# KITTI devkit disparity colours: anchor colours (RGB in [0, 1]) and the relative
# width of the segment that blends each anchor into the next one.
_KITTI_ANCHORS = np.array(
    [[0, 0, 0], [0, 0, 1], [1, 0, 0], [1, 0, 1], [0, 1, 0], [0, 1, 1], [1, 1, 0], [1, 1, 1]], dtype=np.float64
)
_KITTI_WIDTHS = np.array([114, 185, 114, 174, 114, 185, 114], dtype=np.float64)


def _kitti_lut() -> np.ndarray:
    """256x3 uint8 table: piecewise-linear blend between consecutive KITTI anchors."""
    edges = np.concatenate([[0.0], np.cumsum(_KITTI_WIDTHS) / _KITTI_WIDTHS.sum()])
    t = np.linspace(0.0, 1.0, 256)
    seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(_KITTI_WIDTHS) - 1)
    frac = (t - edges[seg]) / (edges[seg + 1] - edges[seg])
    rgb = (1 - frac)[:, None] * _KITTI_ANCHORS[seg] + frac[:, None] * _KITTI_ANCHORS[seg + 1]
    return np.round(rgb * 255).astype(np.uint8)


@functools.lru_cache(maxsize=None)
def colormap_lut(cmap: str) -> np.ndarray:
    """The ``[256, 3]`` uint8 RGB table of colour map ``cmap`` (low values first).

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    if cmap == "kitti":
        lut = _kitti_lut()
    elif cmap in _CV2_MAPS:
        ramp = np.arange(256, dtype=np.uint8).reshape(256, 1)
        lut = cv2.applyColorMap(ramp, _CV2_MAPS[cmap])[:, 0, ::-1].copy()  # BGR -> RGB
    else:
        raise ValueError(f"unknown colour map {cmap!r}; choose from {', '.join(COLORMAPS)}")
    lut.flags.writeable = False
    return lut


def _lut_index(values: np.ndarray, vmin: float, vmax: float) -> np.ndarray:
    span = vmax - vmin if vmax > vmin else 1.0
    t = (np.asarray(values, dtype=np.float64) - vmin) / span
    return np.round(np.clip(np.nan_to_num(t), 0.0, 1.0) * 255).astype(np.intp)


def colorize_disparity(disp: np.ndarray, vmin: float, vmax: float, cmap: str = "turbo") -> np.ndarray:
    """Colour picture of a disparity map with a fixed value range.

    Args:
        disp: ``[H, W]`` float disparity, pixels; ``<= 0`` or non-finite = invalid.
        vmin, vmax: values drawn with the first / last colour of the map
            (values outside are clipped).
        cmap: a name from :data:`COLORMAPS`.
    Returns:
        ``[H, W, 3]`` uint8 RGB; invalid pixels black.
    """
    d = np.asarray(disp)
    if d.ndim != 2:
        raise ValueError(f"colorize_disparity: expected [H, W], got {list(d.shape)}")
    valid = np.isfinite(d) & (d > 0)
    out = colormap_lut(cmap)[_lut_index(np.where(valid, d, vmin), vmin, vmax)]
    out[~valid] = 0
    return out


def robust_range(
    disparity_iter: Iterable[np.ndarray],
    lo: float = 1.0,
    hi: float = 99.0,
    per_frame: int = 4096,
    capacity: int = 200_000,
    seed: int = 0,
    min_span: float = 1.0,
) -> tuple[float, float]:
    """Colour range of a whole sequence from percentiles of its valid disparities.

    Memory stays flat for any sequence length: each frame contributes at most
    ``per_frame`` evenly spaced valid pixels, which enter a reservoir sample of
    at most ``capacity`` values (fixed ``seed``: the same sequence always gives
    the same range).

    Args:
        disparity_iter: ``[H, W]`` float disparity maps (``<= 0`` = invalid).
        lo, hi: percentiles in ``[0, 100]``.
        min_span: smallest ``vmax - vmin``; a narrower range is widened around
            its centre (kept ``>= 0``), so a constant map is not drawn in one colour.
    Returns:
        ``(vmin, vmax)`` with ``vmax > vmin``; ``(0, 1)`` when nothing is valid.
    """
    if not 0 <= lo < hi <= 100:
        raise ValueError(f"robust_range: need 0 <= lo < hi <= 100, got lo={lo}, hi={hi}")
    rng = np.random.default_rng(seed)
    reservoir = np.empty(capacity, dtype=np.float32)
    seen = 0
    for disp in disparity_iter:
        d = np.asarray(disp, dtype=np.float32).ravel()
        vals = d[np.isfinite(d) & (d > 0)]
        if vals.size > per_frame:
            vals = vals[np.linspace(0, vals.size - 1, per_frame).astype(np.intp)]
        k = vals.size
        if k == 0:
            continue
        pos = np.arange(seen, seen + k)
        fits = pos < capacity
        reservoir[pos[fits]] = vals[fits]
        if not fits.all():  # Algorithm R: item number t replaces a random slot with probability capacity / (t + 1)
            late = pos[~fits]
            slot = rng.integers(0, late + 1)
            keep = slot < capacity
            reservoir[slot[keep]] = vals[~fits][keep]
        seen += k
    if seen == 0:
        return 0.0, 1.0
    sample = reservoir[: min(seen, capacity)]
    vmin, vmax = (float(v) for v in np.percentile(sample, [lo, hi]))
    if vmax - vmin < min_span:  # (nearly) constant disparity: centre a readable range on it
        mid = 0.5 * (vmin + vmax)
        vmin, vmax = max(0.0, mid - 0.5 * min_span), max(0.0, mid - 0.5 * min_span) + min_span
    return vmin, vmax


@dataclass(frozen=True)
class ColourScale:
    """A fixed value range drawn with a colour map, and the label of its bar.

    Attributes:
        vmin, vmax: range (values outside are clipped), e.g. pixels.
        cmap: name from :data:`COLORMAPS`.
        label: text above the colour bar.
    """

    vmin: float
    vmax: float
    cmap: str = "turbo"
    label: str = "disp [px]"


def _format_tick(v: float, span: float) -> str:
    if span >= 20:
        return f"{v:.0f}"
    if span >= 2:
        return f"{v:.1f}"
    return f"{v:.2f}"


@functools.lru_cache(maxsize=16)
def _colour_bar_cached(height: int, vmin: float, vmax: float, cmap: str, label: str) -> np.ndarray:
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = float(np.clip(height / 700.0, 0.28, 0.6))
    thick = 1
    (_, text_h), _ = cv2.getTextSize("0", font, scale, thick)
    margin = max(3, text_h)
    top, bottom = 2 * margin + text_h, margin
    strip_w = max(8, height // 30)
    n_ticks = int(np.clip((height - top - bottom) // (3 * text_h), 2, 6))
    ticks = np.linspace(vmin, vmax, n_ticks)
    labels = [_format_tick(v, vmax - vmin) for v in ticks]
    text_w = max(cv2.getTextSize(s, font, scale, thick)[0][0] for s in labels)
    label_w = cv2.getTextSize(label, font, scale, thick)[0][0]
    width = max(margin + strip_w + 4 + text_w + margin, label_w + 2 * margin)
    bar = np.zeros((height, width, 3), np.uint8)
    strip_h = max(1, height - top - bottom)
    # top row = vmax, bottom row = vmin
    ramp = np.linspace(vmax, vmin, strip_h)
    colours = colormap_lut(cmap)[_lut_index(ramp, vmin, vmax)]
    bar[top : top + strip_h, margin : margin + strip_w] = colours[:, None, :]
    white = (255, 255, 255)
    cv2.putText(bar, label, (margin, margin + text_h), font, scale, white, thick, cv2.LINE_AA)
    for v, s in zip(ticks, labels):
        y = top + int(round((vmax - v) / (vmax - vmin) * (strip_h - 1)))
        cv2.line(bar, (margin + strip_w, y), (margin + strip_w + 3, y), white, 1)
        y_text = int(np.clip(y + text_h // 2, top + text_h, height - 1))
        cv2.putText(bar, s, (margin + strip_w + 5, y_text), font, scale, white, thick, cv2.LINE_AA)
    bar.flags.writeable = False
    return bar


def colour_bar(height: int, vmin: float, vmax: float, cmap: str = "turbo", label: str = "disp [px]") -> np.ndarray:
    """A vertical colour bar with tick values, ``vmax`` at the top.

    Args:
        height: pixels (>= 16).
        vmin, vmax: the value range (``vmax > vmin``).
    Returns:
        ``[height, w, 3]`` uint8 RGB on black; ``w`` fits the tick labels.
    """
    if height < 16:
        raise ValueError(f"colour_bar: height must be >= 16, got {height}")
    if not vmax > vmin:
        raise ValueError(f"colour_bar: need vmax > vmin, got vmin={vmin}, vmax={vmax}")
    colormap_lut(cmap)  # validate the name
    return _colour_bar_cached(int(height), float(vmin), float(vmax), cmap, label).copy()


def _pad_to(img: np.ndarray, h: int, w: int) -> np.ndarray:
    return np.pad(img, ((0, h - img.shape[0]), (0, w - img.shape[1]), (0, 0)))


def compose_panel(
    left_rgb: np.ndarray | None,
    disp_rgb: np.ndarray,
    layout: str = "side",
    bar: ColourScale | None = None,
    extra: Sequence[np.ndarray] = (),
) -> np.ndarray:
    """One video frame from the left image, the colourised disparity and more panels.

    Layouts: ``"side"`` = ``[left | disparity | extra...]``, ``"stack"`` = left
    above disparity above the extras, ``"disp"`` = ``[disparity | extra...]``
    (``left_rgb`` unused). The colour bar of ``bar`` (if given) is appended at
    the right, as tall as the whole panel.

    Args:
        left_rgb: ``[H, W, 3]`` uint8 or ``None`` (only with ``layout="disp"``).
        disp_rgb: ``[H, W, 3]`` uint8.
        extra: further ``[H, W, 3]`` uint8 panels (e.g. an error map).
    Returns:
        ``[H', W', 3]`` uint8 RGB.
    """
    if layout not in ("side", "stack", "disp"):
        raise ValueError(f"compose_panel: layout must be 'side', 'stack' or 'disp', got {layout!r}")
    panels = [disp_rgb, *extra]
    if layout != "disp":
        if left_rgb is None:
            raise ValueError(f"compose_panel: layout {layout!r} needs the left image")
        panels.insert(0, left_rgb)
    shape = disp_rgb.shape
    for p in panels:
        if p.ndim != 3 or p.shape != shape or p.dtype != np.uint8:
            raise ValueError(f"compose_panel: panels must all be {list(shape)} uint8, got {list(p.shape)} {p.dtype}")
    body = np.concatenate(panels, axis=0 if layout == "stack" else 1)
    if bar is None:
        return body
    strip = colour_bar(max(16, body.shape[0]), bar.vmin, bar.vmax, bar.cmap, bar.label)
    h = max(body.shape[0], strip.shape[0])
    return np.concatenate([_pad_to(body, h, body.shape[1]), _pad_to(strip, h, strip.shape[1])], axis=1)


# Error colours: bin upper edges in pixels and their RGB colours, from dark blue
# (tiny error) through green and yellow to dark red (large error); log-spaced
# edges double from 3/16 px, so 3 px (the usual outlier threshold) is the
# boundary between the cool and the warm half.
_ERROR_EDGES = np.array([0.1875, 0.375, 0.75, 1.5, 3.0, 6.0, 12.0, 24.0, 48.0, np.inf])
_ERROR_COLOURS = np.array(
    [
        [49, 54, 149],
        [69, 117, 180],
        [116, 173, 209],
        [171, 217, 233],
        [224, 243, 248],
        [254, 224, 144],
        [253, 174, 97],
        [244, 109, 67],
        [215, 48, 39],
        [165, 0, 38],
    ],
    dtype=np.uint8,
)


def error_map(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Colour picture of the absolute disparity error ``|pred - gt|``.

    Pixels without ground truth (``gt <= 0`` or non-finite) are black; a
    missing prediction (``pred <= 0``) where ground truth exists counts as an
    error of ``gt`` (it is drawn, not hidden).

    Args:
        pred, gt: ``[H, W]`` float disparity, pixels.
    Returns:
        ``[H, W, 3]`` uint8 RGB with the colour bins of ``_ERROR_EDGES``.
    """
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.ndim != 2 or p.shape != g.shape:
        raise ValueError(f"error_map: pred and gt must be the same [H, W], got {list(p.shape)} and {list(g.shape)}")
    has_gt = np.isfinite(g) & (g > 0)
    p = np.where(np.isfinite(p) & (p > 0), p, 0.0)
    err = np.abs(p - np.where(has_gt, g, 0.0))
    out = _ERROR_COLOURS[np.searchsorted(_ERROR_EDGES, err, side="left")]
    out[~has_gt] = 0
    return out


def figure_png(fig: "Figure", dpi: int = 100) -> bytes:
    """A matplotlib figure (laid out tight) as PNG bytes, rendered in memory, so that a
    report's plots can be written with its other files at once (``io.atomic.atomic_files``)."""
    import io

    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()
