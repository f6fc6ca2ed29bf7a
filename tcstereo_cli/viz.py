"""Pictures of disparity: colour maps, a colour bar, side-by-side panels, error maps.

Pure array functions (no file I/O). Every image here is ``[H, W, 3]`` uint8 RGB;
:func:`figure_png` gives a matplotlib figure's PNG bytes.

Colour maps are 256-entry look-up tables: a value ``v`` is drawn with entry
``round(255 * clip((v - vmin) / (vmax - vmin), 0, 1))``, so one fixed
``(vmin, vmax)`` gives the same value the same colour in every frame of a video.
Invalid disparities (``<= 0`` or non-finite) are :data:`INVALID_RGB`, a dark grey that no
map holds (black is the lowest colour of ``kitti``, ``inferno`` and ``magma``), and so are
the pixels of an error map without ground truth.

Maps: ``turbo``, ``inferno``, ``magma``, ``viridis``, ``jet``, ``plasma``
(OpenCV's tables) and ``kitti`` (the KITTI development kit's disparity colours:
black through blue, red, magenta, green, cyan and yellow to white).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "COLORMAPS",
    "ERROR_LABEL",
    "INVALID_RGB",
    "ColourScale",
    "colorize_disparity",
    "colormap_lut",
    "colour_bar",
    "compose_panel",
    "error_bar",
    "error_map",
    "figure_png",
    "format_range",
    "format_value",
    "format_values",
    "robust_range",
    "valid_disparity",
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

#: the colour of pixels with nothing to show (invalid disparity, no ground truth): a dark grey
#: 79 or more (summed over R, G, B) from every entry of every map in :data:`COLORMAPS` and
#: from every error colour, so that it reads as a hole in a lossy video too
INVALID_RGB: tuple[int, int, int] = (80, 80, 80)

#: the label of the error map's legend (:func:`error_bar`)
ERROR_LABEL = "|d-gt| [px]"

#: magnitudes from which :func:`format_value` writes ``%g`` rather than fixed-point digits
_FIXED_POINT_BELOW = 1e6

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


def valid_disparity(disp: np.ndarray) -> np.ndarray:
    """The valid pixels of a disparity map (finite and ``> 0``), bool, of its shape."""
    d = np.asarray(disp)
    return np.isfinite(d) & (d > 0)


def _span(vmin: float, vmax: float) -> float:
    """``vmax - vmin``, halved first so that numpy's floats do not overflow (inf past the largest float)."""
    return 2.0 * (0.5 * float(vmax) - 0.5 * float(vmin))


def _fraction(values: np.ndarray | float, vmin: float, vmax: float) -> np.ndarray:
    """Where ``values`` lie in ``[vmin, vmax]``: 0 at ``vmin``, 1 at ``vmax`` (not clipped). Halved
    first, which is exact, so that a span past the largest float (``-1e308, 1e308``) does not
    overflow to inf; a ``vmax <= vmin`` counts as a span of 1."""
    lo, hi = 0.5 * float(vmin), 0.5 * float(vmax)
    span = hi - lo if hi > lo else 0.5
    return (0.5 * np.asarray(values, dtype=np.float64) - lo) / span


def _lut_entries(fraction: np.ndarray) -> np.ndarray:
    """Table entries (0 to 255) of fractions of the range, clipped to it (NaN: entry 0)."""
    return np.round(np.clip(np.nan_to_num(fraction), 0.0, 1.0) * 255).astype(np.intp)


def _lut_index(values: np.ndarray, vmin: float, vmax: float) -> np.ndarray:
    """Table entries of ``values`` drawn with the range ``(vmin, vmax)``."""
    return _lut_entries(_fraction(values, vmin, vmax))


def colorize_disparity(disp: np.ndarray, vmin: float, vmax: float, cmap: str = "turbo") -> np.ndarray:
    """Colour picture of a disparity map with a fixed value range.

    Args:
        disp: ``[H, W]`` float disparity, pixels; ``<= 0`` or non-finite = invalid.
        vmin, vmax: values drawn with the first / last colour of the map
            (values outside are clipped).
        cmap: a name from :data:`COLORMAPS`.
    Returns:
        ``[H, W, 3]`` uint8 RGB; invalid pixels :data:`INVALID_RGB`.
    """
    d = np.asarray(disp)
    if d.ndim != 2:
        raise ValueError(f"colorize_disparity: expected [H, W], got {list(d.shape)}")
    valid = valid_disparity(d)
    out = colormap_lut(cmap)[_lut_index(np.where(valid, d, 0.0), vmin, vmax)]  # invalid ones replaced below
    out[~valid] = INVALID_RGB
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
        vals = d[valid_disparity(d)]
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


def format_value(value: float, decimals: int, significant: int = 6) -> str:
    """``value`` with ``decimals`` digits after the point (``"12.5"``), or from a magnitude of a
    million, which would otherwise take hundreds of digits, in ``%g`` form with ``significant``
    digits (``"-1e+308"``; ``"1000000.2"`` with 8)."""
    if abs(value) < _FIXED_POINT_BELOW:
        return f"{value:.{decimals}f}"
    return f"{value:.{significant}g}"


#: the most digits :func:`format_values` gives a label, after the point or in all: a float holds 17
_MOST_DIGITS = 17


def _digits_below_one(step: float) -> int:
    """Decimals that tell apart values ``step`` apart (``10 ** -decimals <= step``): 0 from a step of
    1, 1 from 0.1, 3 for 0.002; 0 for a step that is not a finite positive number."""
    if not (math.isfinite(step) and step > 0):
        return 0
    return max(0, math.ceil(-math.log10(step) - 1e-9))  # a hair under, so that 0.1 needs 1, not 2


def _significant_digits(values: Sequence[float], step: float) -> int:
    """Significant digits that tell apart values ``step`` apart, of the magnitude of the largest of
    ``values``: 8 for 1000000.2 beside 1000000.4 (a step of 0.2), 1 for -1e308 beside -6e307."""
    top = max((abs(v) for v in values), default=0.0)
    if top == 0 or not math.isfinite(top):
        return 1
    step_exp = math.floor(math.log10(step)) if math.isfinite(step) and step > 0 else math.floor(math.log10(top))
    return int(np.clip(math.floor(math.log10(top)) - step_exp + 1, 1, _MOST_DIGITS))


def format_values(values: Sequence[float], step: float, min_decimals: int = 0) -> list[str]:
    """Labels of ``values`` (a colour bar's ticks, the two ends of a range) that lie ``step`` or more
    apart, written by one rule: with the decimals the step needs (``0.000, 0.002, 0.004`` for ticks
    0.002 apart; at least ``min_decimals``), from a magnitude of a million with the significant
    digits it needs (``1000000, 1000000.2``; ``-1e+308``) (:func:`format_value`). Where rounding
    still writes two values alike, a digit more is given until they differ, or a float holds no more.
    ``-0`` is written ``0``."""
    decimals = max(min_decimals, _digits_below_one(step))
    significant = _significant_digits(values, step)
    while True:
        labels = [format_value(float(v), decimals, significant) for v in values]
        labels = [text.lstrip("-") if float(text) == 0 else text for text in labels]
        distinct = len(set(labels)) == len(set(float(v) for v in values))
        if distinct or (decimals >= _MOST_DIGITS and significant >= _MOST_DIGITS):
            return labels
        decimals, significant = min(decimals + 1, _MOST_DIGITS), min(significant + 1, _MOST_DIGITS)


#: a range's ends are written to a tenth of its span (:func:`format_range`)
_RANGE_PARTS = 10


def format_range(vmin: float, vmax: float) -> str:
    """``"vmin..vmax"`` as the commands and reports say a colour range (``"2.6..47.4"``,
    ``"0.000..0.010"``, ``"1000000..1000001"``): :func:`format_values` to a tenth of the span, with
    at least one decimal."""
    return "..".join(format_values([vmin, vmax], _span(vmin, vmax) / _RANGE_PARTS, min_decimals=1))


@dataclass(frozen=True)
class _BarLayout:
    """Where the parts of a vertical bar of ``height`` pixels go: the text scale and height, the
    margin, the top of the colour strip and its width and height."""

    scale: float
    text_h: int
    margin: int
    top: int
    strip_w: int
    strip_h: int


_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _bar_layout(height: int) -> _BarLayout:
    """The :class:`_BarLayout` of a bar ``height`` pixels tall: a label line above the strip."""
    scale = float(np.clip(height / 700.0, 0.28, 0.6))
    (_, text_h), _ = cv2.getTextSize("0", _FONT, scale, 1)
    margin = max(3, text_h)
    top = 2 * margin + text_h
    return _BarLayout(scale, text_h, margin, top, max(8, height // 30), max(1, height - top - margin))


def _draw_bar(height: int, label: str, colours: np.ndarray, ticks: Sequence[tuple[float, str]]) -> np.ndarray:
    """A vertical bar on black: ``label`` above a strip of ``colours`` (``[strip_h, 3]`` uint8,
    top row first, of :func:`_bar_layout`'s ``strip_h``), and ``ticks`` beside it, each
    ``(fraction of the strip from its bottom, text)``. Read-only."""
    lay = _bar_layout(height)
    white = (255, 255, 255)
    text_w = max([cv2.getTextSize(s, _FONT, lay.scale, 1)[0][0] for _, s in ticks] or [0])
    label_w = cv2.getTextSize(label, _FONT, lay.scale, 1)[0][0]
    width = max(lay.margin + lay.strip_w + 4 + text_w + lay.margin, label_w + 2 * lay.margin)
    bar = np.zeros((height, width, 3), np.uint8)
    bar[lay.top : lay.top + lay.strip_h, lay.margin : lay.margin + lay.strip_w] = colours[:, None, :]
    cv2.putText(bar, label, (lay.margin, lay.margin + lay.text_h), _FONT, lay.scale, white, 1, cv2.LINE_AA)
    x = lay.margin + lay.strip_w
    for fraction, text in ticks:
        y = lay.top + int(round((1.0 - fraction) * (lay.strip_h - 1)))
        cv2.line(bar, (x, y), (x + 3, y), white, 1)
        y_text = int(np.clip(y + lay.text_h // 2, lay.top + lay.text_h, height - 1))
        cv2.putText(bar, text, (x + 5, y_text), _FONT, lay.scale, white, 1, cv2.LINE_AA)
    bar.flags.writeable = False
    return bar


@functools.lru_cache(maxsize=16)
def _colour_bar_cached(height: int, vmin: float, vmax: float, cmap: str, label: str) -> np.ndarray:
    """:func:`colour_bar`, drawn once per size and range (a video draws it on every frame)."""
    lay = _bar_layout(height)
    n_ticks = int(np.clip(lay.strip_h // (3 * lay.text_h), 2, 6))
    fractions = np.linspace(0.0, 1.0, n_ticks)
    step = _span(vmin, vmax) / (n_ticks - 1)  # inf past the largest float: ticks then in %g form
    values = (1.0 - fractions) * vmin + fractions * vmax  # no overflow, unlike vmin + f * (vmax - vmin)
    ticks = list(zip(fractions.tolist(), format_values(values.tolist(), step)))
    colours = colormap_lut(cmap)[_lut_entries(np.linspace(1.0, 0.0, lay.strip_h))]
    return _draw_bar(height, label, colours, ticks)


def colour_bar(height: int, vmin: float, vmax: float, cmap: str = "turbo", label: str = "disp [px]") -> np.ndarray:
    """A vertical colour bar with tick values, ``vmax`` at the top.

    Args:
        height: pixels (>= 16).
        vmin, vmax: the value range (finite, ``vmax > vmin``).
    Returns:
        ``[height, w, 3]`` uint8 RGB on black; ``w`` fits the tick labels.
    """
    if height < 16:
        raise ValueError(f"colour_bar: height must be >= 16, got {height}")
    if not (np.isfinite(vmin) and np.isfinite(vmax) and vmax > vmin):
        raise ValueError(f"colour_bar: need finite vmin, vmax with vmax > vmin, got vmin={vmin}, vmax={vmax}")
    colormap_lut(cmap)  # validate the name
    return _colour_bar_cached(int(height), float(vmin), float(vmax), cmap, label).copy()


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
#: the bin whose lower edge, 3 px, is always labelled on the error bar
_OUTLIER_BIN = 5


@functools.lru_cache(maxsize=4)
def _error_bar_cached(height: int) -> np.ndarray:
    """:func:`error_bar`, drawn once per height."""
    lay = _bar_layout(height)
    n_bins = len(_ERROR_COLOURS)
    rows = (np.arange(lay.strip_h) + 0.5) / lay.strip_h  # from the top
    colours = _ERROR_COLOURS[np.minimum(((1.0 - rows) * n_bins).astype(np.intp), n_bins - 1)]
    step = max(1, int(np.ceil(1.5 * lay.text_h * n_bins / lay.strip_h)))  # labels at least 1.5 lines apart
    ticks = [(k / n_bins, f"{_ERROR_EDGES[k - 1]:.2g}") for k in range(1, n_bins)
             if (k - _OUTLIER_BIN) % step == 0]
    return _draw_bar(height, ERROR_LABEL, colours, ticks)


def error_bar(height: int) -> np.ndarray:
    """The legend of :func:`error_map`: its colour bins, the largest error at the top, each bin
    edge labelled in pixels (as many as fit; 3 px always), under :data:`ERROR_LABEL`.

    Args:
        height: pixels (>= 16).
    Returns:
        ``[height, w, 3]`` uint8 RGB on black.
    """
    if height < 16:
        raise ValueError(f"error_bar: height must be >= 16, got {height}")
    return _error_bar_cached(int(height)).copy()


def _pad_to(img: np.ndarray, h: int, w: int) -> np.ndarray:
    return np.pad(img, ((0, h - img.shape[0]), (0, w - img.shape[1]), (0, 0)))


def compose_panel(
    left_rgb: np.ndarray | None,
    disp_rgb: np.ndarray,
    layout: str = "side",
    bar: ColourScale | None = None,
    extra: Sequence[np.ndarray] = (),
    error_legend: bool = False,
) -> np.ndarray:
    """One video frame from the left image, the colourised disparity and more panels.

    Layouts: ``"side"`` = ``[left | disparity | extra...]``, ``"stack"`` = left
    above disparity above the extras, ``"disp"`` = ``[disparity | extra...]``
    (``left_rgb`` unused). The colour bar of ``bar`` (if given) is appended at
    the right, as tall as the whole panel, and with ``error_legend`` the legend of
    :func:`error_map` (:func:`error_bar`) after it.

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
    height = max(16, body.shape[0])
    strips = [colour_bar(height, bar.vmin, bar.vmax, bar.cmap, bar.label)] if bar is not None else []
    strips += [error_bar(height)] if error_legend else []
    if not strips:
        return body
    h = max(body.shape[0], height)
    return np.concatenate([_pad_to(p, h, p.shape[1]) for p in (body, *strips)], axis=1)


def error_map(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Colour picture of the absolute disparity error ``|pred - gt|``.

    Pixels without ground truth (``gt <= 0`` or non-finite) are :data:`INVALID_RGB`; a
    missing prediction (``pred <= 0``) where ground truth exists counts as an
    error of ``gt`` (it is drawn, not hidden).

    Args:
        pred, gt: ``[H, W]`` float disparity, pixels.
    Returns:
        ``[H, W, 3]`` uint8 RGB with the colour bins of ``_ERROR_EDGES`` (legend: :func:`error_bar`).
    """
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.ndim != 2 or p.shape != g.shape:
        raise ValueError(f"error_map: pred and gt must be the same [H, W], got {list(p.shape)} and {list(g.shape)}")
    has_gt = valid_disparity(g)
    p = np.where(valid_disparity(p), p, 0.0)
    err = np.abs(p - np.where(has_gt, g, 0.0))
    out = _ERROR_COLOURS[np.searchsorted(_ERROR_EDGES, err, side="left")]
    out[~has_gt] = INVALID_RGB
    return out


def figure_png(fig: "Figure", dpi: int = 100) -> bytes:
    """A matplotlib figure (laid out tight) as PNG bytes, rendered in memory, so that a
    report's plots can be written with its other files at once (``io.atomic.atomic_files``)."""
    import io

    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()
