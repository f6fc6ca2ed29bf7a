"""The preview video of a run: each left frame beside its colourised disparity, with one colour
range for the whole sequence (:func:`render_disparity_video`), and the frame rate to play it at."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.disparity import read_disparity
from tcstereo_cli.io.frames import FrameSource
from tcstereo_cli.io.video import VideoWriter
from tcstereo_cli.resize import resize_image
from tcstereo_cli.viz import (
    INVALID_RGB,
    ColourScale,
    colorize_disparity,
    compose_panel,
    error_map,
    robust_range,
    valid_disparity,
)
from tcstereo_cli.wording import plural

__all__ = ["DEFAULT_FPS", "ProgressCallback", "VideoResult", "index_stride", "preview_fps", "rate_of_times",
           "render_disparity_video", "source_fps"]

ProgressCallback = Callable[[str, int, int], None]
"""``progress(phase, done, total)``; phase is ``"replay"``, ``"frames"`` or ``"video"``."""


DEFAULT_FPS = 10.0  # preview frame rate when the input has none (image folders)


@dataclass
class VideoResult:
    """A rendered preview: ``path``, ``n_frames``, the colour range ``(vmin, vmax)`` used, and
    ``empty_frames``, the frame indices whose disparity holds no valid pixel (all drawn invalid)."""

    path: Path
    n_frames: int
    vmin: float
    vmax: float
    empty_frames: list[int] = field(default_factory=list)


def source_fps(source: FrameSource, stride: int) -> float:
    """Frame rate of every ``stride``-th frame of ``source``, from its times (a video's, or those
    in the file names); :data:`DEFAULT_FPS` without times."""
    return rate_of_times(source.timestamps, stride)


def _times_rate(times: Sequence[float] | np.ndarray | None, stride: int) -> float | None:
    """Frames per second of every ``stride``-th of frames at increasing ``times`` (seconds), from
    their median interval; None for fewer than two times, or times that do not increase."""
    if times is not None and len(times) > 1:
        dt = float(np.median(np.diff(np.asarray(times, dtype=np.float64))))
        if dt > 0:
            return 1.0 / (dt * stride)
    return None


def rate_of_times(times: Sequence[float] | np.ndarray | None, stride: int = 1) -> float:
    """Frames per second of every ``stride``-th of frames at increasing ``times`` (seconds), from
    their median interval; :data:`DEFAULT_FPS` for fewer than two times."""
    rate = _times_rate(times, stride)
    return DEFAULT_FPS if rate is None else rate


def preview_fps(left: FrameSource | None, stride: int, recorded_times: Sequence[float] | None) -> float:
    """The frame rate of a preview video when none is asked for (``export-video`` without
    ``--fps``): that of every ``stride``-th frame of the ``left`` frames shown, from their own times
    (a video's, or those in its files' names); without such times (numbered images, or no
    ``left``), that of ``recorded_times`` (seconds, increasing: the times a run recorded of the
    frames shown, already every ``stride``-th); else :data:`DEFAULT_FPS`."""
    own = _times_rate(left.timestamps, stride) if left is not None else None
    return own if own is not None else rate_of_times(recorded_times)


def index_stride(indices: Sequence[int]) -> int:
    """The stride of sorted frame ``indices`` (those a run with ``--stride`` wrote): the greatest
    common divisor of their steps; 1 for fewer than two."""
    return max(1, int(np.gcd.reduce(np.diff(indices)))) if len(indices) > 1 else 1


def _progression(indices: Sequence[int]) -> tuple[int, int, int]:
    """``(start, stop, stride)`` of a ``range`` covering sorted ``indices``."""
    return indices[0], indices[-1] + 1, index_stride(indices)


def _left_frames(left: FrameSource, indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray]]:
    """The frames of ``indices`` (increasing) from ``left``, streamed."""
    if any(b <= a for a, b in zip(indices, indices[1:])):
        raise ValueError(f"_left_frames: the frame indices must increase, got {list(indices)}")
    if indices[-1] >= len(left):
        raise InputError(f"{left.path} has {plural(len(left), 'frame')} but there is disparity for frame {indices[-1]}")
    wanted = set(indices)
    start, stop, stride = _progression(indices)
    for i, img in left.iter_frames(start, stop, stride):
        if i in wanted:
            yield i, img


def _size(shape: tuple[int, ...]) -> str:
    """``WIDTHxHEIGHT`` of an ``(H, W)`` shape."""
    return f"{shape[1]}x{shape[0]}"


def _read_map(path: Path, first: tuple[Path, tuple[int, ...]] | None = None) -> np.ndarray:
    """A disparity map, refused when empty or (given the ``first`` file and its shape) of
    another size than that one: a video's frames all have one size."""
    disp = read_disparity(path)
    if disp.size == 0:
        raise InputError(f"{path}: the disparity map is empty ({_size(disp.shape)})")
    if first is not None and disp.shape != first[1]:
        raise InputError(f"{path}: the disparity is {_size(disp.shape)}, but {first[0]} is {_size(first[1])}; "
                         "the frames of a video have one size")
    return disp


def _check_same_shape(frame_hw: tuple[int, ...], disp_hw: tuple[int, ...], frame: Callable[[], str], disp: str) -> None:
    """Refuse a left frame that resizing would stretch onto the disparity (another aspect ratio);
    one of another size but the same shape is the run's frame before ``--scale``. ``frame()``
    names the left frame, asked only for the message."""
    (fh, fw), (dh, dw) = frame_hw, disp_hw
    if abs(fh * dw / fw - dh) > max(2.0, 0.02 * dh):
        raise InputError(f"{frame()}: the left frame is {fw}x{fh}, not the shape of the disparity {disp} ({dw}x{dh})")


def render_disparity_video(
    disp_files: Mapping[int, Path],
    out_path: Path,
    fps: float = DEFAULT_FPS,
    left: FrameSource | None = None,
    colormap: str = "turbo",
    value_range: tuple[float, float] | None = None,
    layout: str = "side",
    gt_files: Mapping[int, Path] | None = None,
    progress: ProgressCallback | None = None,
    left_frames: Mapping[int, int] | None = None,
) -> VideoResult:
    """Render a preview video from disparity files with one colour range for all frames.

    Args:
        disp_files: ``{frame index: disparity file}`` (png/npy/pfm).
        out_path: the ``.mp4`` to write (atomically).
        fps: frame rate.
        left: the left frames (indexed like ``disp_files`` unless ``left_frames``
            says otherwise; resized to the disparity size), or ``None`` (then
            ``layout`` must be ``"disp"``).
        colormap: a name from :data:`tcstereo_cli.viz.COLORMAPS`.
        value_range: ``(vmin, vmax)`` pixels, or ``None`` for the 1st / 99th
            percentiles of the whole sequence (read in a first pass).
        layout: ``"side"``, ``"stack"`` or ``"disp"`` (see :func:`compose_panel`).
        gt_files: ``{frame index: ground-truth disparity}``; adds an error panel and
            its legend (frames without ground truth get one of
            :data:`~tcstereo_cli.viz.INVALID_RGB`, the colour of no ground truth).
        left_frames: ``{frame index of disp_files: index of its frame in left}``,
            increasing with the frame index (a run that left input frames out);
            ``None``: the same index.
    Returns:
        :class:`VideoResult`.
    Raises:
        InputError: no disparity files, unreadable or empty files, disparity maps of
            different sizes, too few left frames, ground truth of another size.
    """
    indices = sorted(disp_files)
    if not indices:
        raise InputError("no disparity files to render")
    if layout != "disp" and left is None:
        raise InputError(f"layout {layout!r} needs the left frames (--left)")
    first_disp = _read_map(disp_files[indices[0]])
    first = (disp_files[indices[0]], first_disp.shape)
    del first_disp
    if value_range is None:
        vmin, vmax = robust_range(_read_map(disp_files[i], first) for i in indices)
    else:
        vmin, vmax = (float(v) for v in value_range)
        if not (math.isfinite(vmin) and math.isfinite(vmax) and vmax > vmin):
            raise InputError(f"colour range: need two finite numbers with MAX > MIN, got {vmin:g},{vmax:g}")
    scale = ColourScale(vmin, vmax, colormap)
    lefts = None
    if layout != "disp" and left is not None:
        lefts = _left_frames(left, [i if left_frames is None else left_frames[i] for i in indices])
    empty: list[int] = []
    with VideoWriter(out_path, fps=fps) as writer:
        for k, i in enumerate(indices):
            disp = _read_map(disp_files[i], first)
            if not valid_disparity(disp).any():
                empty.append(i)
            rgb = None
            if lefts is not None:
                j, img = next(lefts)
                _check_same_shape(img.shape[:2], disp.shape, lambda: left.where(j), str(disp_files[i]))  # type: ignore[arg-type]
                rgb = resize_image(img, disp.shape)
            extra = []
            if gt_files is not None:
                if i in gt_files:
                    gt = read_disparity(gt_files[i])
                    if gt.shape != disp.shape:
                        raise InputError(
                            f"{gt_files[i]}: ground truth is {_size(gt.shape)} but the disparity "
                            f"{disp_files[i]} is {_size(disp.shape)}"
                        )
                    extra.append(error_map(disp, gt))
                else:
                    extra.append(np.full((*disp.shape, 3), INVALID_RGB, np.uint8))
            panel = compose_panel(rgb, colorize_disparity(disp, vmin, vmax, colormap), layout, bar=scale, extra=extra,
                                  error_legend=gt_files is not None)
            writer.write(panel)
            if progress is not None:
                progress("video", k + 1, len(indices))
    return VideoResult(Path(out_path), len(indices), vmin, vmax, empty)
