"""Input frames, streamed one at a time, from a video file, an image folder or a glob.

:func:`open_frames` returns a :class:`FrameSource`; its :meth:`~FrameSource.iter_frames`
yields ``(index, image)`` with ``image`` an ``[H, W, 3]`` uint8 RGB array, whatever
the file held: grayscale is replicated to three channels and alpha is dropped. Nothing is
loaded ahead: a sequence of any length needs the memory of one frame.

16-bit images are scaled to 8 bits by one :class:`SampleRange` per stream, ``round(v * 255 /
(2**bits - 1))``. Cameras often store 10- or 12-bit samples in 16-bit files; taken as 16-bit
they would come out nearly black. So the sample depth is read off one frame, the first that shows
it: the smallest of :data:`AUTO_BIT_DEPTHS` that holds that frame's largest sample
(:func:`share_sample_range`; ``tcstereo run --bit-depth`` sets it). That frame is the first frame
used (:meth:`FrameSource.use_from`: frame 0, or a run's ``--start``) unless all its samples fit in
8 bits: such a frame may as well be a dark frame of a deeper camera (a lens cap, sensor noise that
peaks at 70, a first exposure in the dark) as 8-bit data, so the first of the next
:data:`_SCENE_FRAMES` frames that holds a sample above 255 decides (:func:`_scene_peak`), and a
stream none of whose first frames does is 8-bit. Both
views of a rig share one range, so a pixel value means the same in both. The first frame used
also gives the size every frame must have, and a JPEG's EXIF orientation. When one view is
grey and the other colour there, the colour one is read as grey (:class:`GreySource`), as matching a
grey view against a colour one degrades the disparity; and any later pair of frames that still mixes
a grey frame with a colour one (a frame stored otherwise than its view's first) has its colour frame
read as its luma, pair by pair, by :func:`iter_pairs` (what each file stores decides, as its decoding
says, so a colour camera's frame of a grey scene stays a colour frame).

Image folders (and glob matches) are ordered by natural sort (``2.png`` before
``10.png``); hidden files (names starting with ``.``) are skipped, other files that are not
images too, with a warning. Files named by their
time, as datasets that pair frames with TUM poses name them, carry that time
(:func:`timestamps_from_names`), and are ordered by it; a pose file at another rate is
then matched to the frames by time. Files named by frame number (``000012.png``) carry that
number (:attr:`ImageFilesSource.numbers`): two folders whose numbers part (a frame missing
inside one) are paired by it (:func:`pair_by_number`). A frame saved twice in a folder
(``000002.png`` and ``000002.jpg``) is refused, naming both files (:func:`_one_frame_twice`). A
file holding several images (a multi-page TIFF, an animation) is refused, and so is a frame
whose header (read before it is decoded: a small file can hold a huge image) gives another size
than the first frame used's, or a side beyond :data:`IMAGE_SIDE_PX`. Only regular files are
read: a FIFO, a device or a broken link among the frames is refused by name.

Stereo cameras often record both views in one frame. :func:`open_stereo` opens either
two sources or one whose frames hold the pair side by side (``sbs``: left view in the
left half) or one above the other (``tb``: left view on top), as a
:class:`HalfFrameSource` for each view.
"""

from __future__ import annotations

import contextlib
import glob as globlib
import math
import os
import re
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from itertools import islice, zip_longest
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.disparity import check_regular, file_kind, frame_number, png_damage, png_size, read_regular
from tcstereo_cli.io.video import VIDEO_SUFFIXES, probe_video, read_video_frames
from tcstereo_cli.wording import inflect, plural

if TYPE_CHECKING:
    from tcstereo_cli.geometry.rectify import Rectification

__all__ = [
    "DECODE_SIDE_PX",
    "IMAGE_SIDE_PX",
    "IMAGE_SUFFIXES",
    "STEREO_LAYOUTS",
    "FrameSource",
    "GreySource",
    "HalfFrameSource",
    "ImageFilesSource",
    "AUTO_BIT_DEPTHS",
    "BIT_DEPTHS",
    "MappedSource",
    "MixedPairs",
    "SampleRange",
    "SubsetSource",
    "VideoFileSource",
    "check_stereo_pair",
    "dropped_frames",
    "holds_both_views",
    "is_asl_folder",
    "is_glob",
    "iter_pairs",
    "open_frames",
    "open_stereo",
    "pair_by_number",
    "pair_by_time",
    "pair_views",
    "read_rgb",
    "read_side_px",
    "rectified_source",
    "share_sample_range",
    "timestamps_from_names",
    "to_rgb_uint8",
    "usual_interval",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm", ".pnm", ".pbm")
#: formats whose files can hold several images (pages, animation frames), counted by ``cv2.imcount``
_MULTI_IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".webp")
#: how the two views reach us: two sources, or one with both views side by side / top and bottom
STEREO_LAYOUTS = ("pair", "sbs", "tb")
#: the two views as datasets keep them inside one folder, ``(left, right, which pair)``, in the order a
#: folder given as LEFT alone names them: KITTI odometry / 2012 / 2015, KITTI 2012's colour, KITTI raw
#: (``..._sync``), TartanAir (``Pnnn``), Middlebury / ETH3D (one scene), ours (``tcstereo synth``)
_PAIRS_INSIDE = (
    ("image_2", "image_3", "colour"), ("image_0", "image_1", "grey"), ("colored_0", "colored_1", "colour"),
    ("image_02/data", "image_03/data", "colour"), ("image_00/data", "image_01/data", "grey"),
    ("image_left", "image_right", ""), ("im0.png", "im1.png", ""), ("left", "right", ""),
)


#: the sample depths ``--bit-depth`` takes for 16-bit images
BIT_DEPTHS = (8, 10, 12, 14, 16)
#: those the first frame's largest sample picks from. Not 14: a 16-bit first frame that peaks under
#: a quarter of the range (a dim scene) is common, and taking it as 14-bit would clip brighter frames.
AUTO_BIT_DEPTHS = (8, 10, 12, 16)
#: a 16-bit frame whose largest sample is below this (8 bits hold all its samples) does not tell the
#: samples' depth: it is as likely a dark frame of a 10-, 12- or 16-bit camera (a lens cap, a first
#: exposure in the dark, sensor noise peaking at 70) as a frame of 8-bit data, and taken as 8-bit it
#: would clip every later frame of a 12-bit camera to white. A frame at or above it needs more than 8
#: bits, whatever else it shows; a stream of 8-bit data has no such frame, so it stays 8-bit.
_SCENE_PEAK = 1 << AUTO_BIT_DEPTHS[0]
#: how many frames after a first frame used within 8 bits are read for one above them (2 s at 30 fps)
_SCENE_FRAMES = 60


@dataclass
class SampleRange:
    """How a stream's 16-bit samples become 8-bit: ``2**bits - 1`` is white.

    Attributes:
        bits: significant bits of the samples (:data:`BIT_DEPTHS`).
        auto: ``bits`` was read off the largest sample of the first frame used, or of the first
            frame after it above 8 bits when that one is within them (not given; :func:`share_sample_range`).
        peak: the largest sample seen so far (-1: none yet).
        first_clipped: the first image seen with samples above the range (:attr:`clipped`).
        reference: the frame whose largest sample gave the range (for messages; "" for none).
    """

    bits: int = 16
    auto: bool = False
    peak: int = -1
    first_clipped: str = ""
    reference: str = ""
    _clipped: dict[str, None] = field(default_factory=dict, init=False, repr=False)  # in the order first seen

    @property
    def white(self) -> int:
        return (1 << self.bits) - 1

    @property
    def clipped(self) -> int:
        """Images with samples above the range (set to white), each counted once however often it
        is read (a run reads its left frames again for the preview video)."""
        return len(self._clipped)

    def mark(self) -> tuple[int, int]:
        """Where the count stands now, without a copy: ``(peak, images clipped so far)`` (they only grow),
        for :meth:`seen_at` later (a run's resume point)."""
        return self.peak, len(self._clipped)

    def seen_at(self, mark: tuple[int, int]) -> dict[str, object]:
        """What had been seen at ``mark`` (:meth:`mark`): ``{"peak": int, "clipped": [image names, in the
        order first seen]}``, for :meth:`add_seen` in a run that goes on without reading those frames."""
        return {"peak": mark[0], "clipped": list(self._clipped)[: mark[1]]}

    def add_seen(self, seen: dict[str, object]) -> None:
        """Count what :meth:`seen_at` gave as seen before what this range has seen itself (a resumed run
        does not read again the frames before its resume point).

        Raises:
            ValueError: ``seen`` is not what :meth:`seen_at` gives.
        """
        peak, names = seen.get("peak"), seen.get("clipped")
        if type(peak) is not int or not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ValueError("samples: not what SampleRange.seen_at gives")
        self.peak = max(self.peak, peak)
        self._clipped = {**dict.fromkeys(names), **self._clipped}
        self.first_clipped = next(iter(self._clipped), "")

    def to_uint8(self, img: np.ndarray, where: str) -> np.ndarray:
        """``img`` (uint16, any shape) as uint8, ``round(v * 255 / white)``; ``where`` names the
        image, one name per image (clipped images are counted by it)."""
        top = int(img.max(initial=0))
        self.peak = max(self.peak, top)
        white = self.white
        if top > white:
            self._clipped[where] = None
            self.first_clipped = self.first_clipped or where
            img = np.minimum(img, white)
        return ((img.astype(np.uint32) * 255 + white // 2) // white).astype(np.uint8)


def to_rgb_uint8(img: np.ndarray, where: str, samples: SampleRange | None = None) -> np.ndarray:
    """``[H, W, 3]`` uint8 RGB from an image as OpenCV decodes it (BGR / BGRA / gray, 8 or 16 bit);
    16-bit samples are scaled by ``samples`` (default: full 16-bit range). Alpha is dropped
    first, so only colour samples count in the range (an opaque alpha is the 16-bit white)."""
    import cv2

    if img.ndim == 3 and img.shape[2] in (2, 4):  # gray + alpha, BGRA
        img = img[:, :, : img.shape[2] - 1]
    if img.dtype == np.uint16:
        img = (samples or SampleRange()).to_uint8(img, where)
    elif img.dtype != np.uint8:
        raise InputError(f"{where}: unsupported pixel type {img.dtype} (expected 8- or 16-bit)")
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    channels = img.shape[2]
    if channels == 1:
        return np.repeat(img, 3, axis=2)
    if channels == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    raise InputError(f"{where}: unsupported number of channels {channels}")


def read_rgb(
    path: str | Path, frame: int | None = None, samples: SampleRange | None = None,
    like: tuple[tuple[int, int], Path] | None = None, side_px: int | None = None,
) -> np.ndarray:
    """Decode one image file to ``[H, W, 3]`` uint8 RGB.

    Args:
        path: image file.
        frame: frame index, quoted in error messages.
        samples: the range of 16-bit samples (default: the full 16 bits).
        like: ``((H, W), first)``: the size the image must have, and the file (the first frame used)
            that gave it; checked against the file's header before decoding where the header says.
        side_px: the largest side read (:func:`read_side_px`); None: :data:`IMAGE_SIDE_PX`.
    Raises:
        InputError: e.g. ``"left/000012.png: cannot decode image (frame 12)"``; a file holding
            several images (a multi-page TIFF); an image of another size than ``like``, or larger
            than ``side_px`` a side.
    """
    return to_rgb_uint8(_decode_image(Path(path), frame, like, side_px), _image_where(Path(path), frame), samples)


def _image_where(path: Path, frame: int | None) -> str:
    """An image file for a message: ``left/000012.png (frame 12)``, or the path alone without a frame index."""
    return f"{path} (frame {frame})" if frame is not None else str(path)


#: how many :func:`_opencv_errors_only` blocks are open (streams being read), and OpenCV's log level before the first
_quiet_opencv: list[int] = [0, 0]


@contextlib.contextmanager
def _opencv_errors_only() -> Iterator[None]:
    """Let OpenCV log only errors meanwhile, then restore its level: libtiff's warnings about a
    file's tags (an RGBA TIFF that ``cv2.imwrite`` wrote) would otherwise reach the terminal once
    per image, though the image reads as it should.

    OpenCV's level is process-wide, so it is set when the first such block opens and restored when
    the last one closes: a stream read (:meth:`ImageFilesSource._frames`) holds one around its
    frame loop, and the images it decodes inside it leave the level alone; two views read in
    turn, each its own block, restore it once both are done."""
    import cv2

    if _quiet_opencv[0] == 0:
        level = cv2.utils.logging.getLogLevel()
        _quiet_opencv[1] = level
        cv2.utils.logging.setLogLevel(min(level, cv2.utils.logging.LOG_LEVEL_ERROR))
    _quiet_opencv[0] += 1
    try:
        yield
    finally:
        _quiet_opencv[0] -= 1
        if _quiet_opencv[0] == 0:
            cv2.utils.logging.setLogLevel(_quiet_opencv[1])


#: the largest side of an image file read, pixels: that of the frames the methods take
#: (:data:`tcstereo_cli.resize.FRAME_SIDE_PX`, not imported here: it imports OpenCV), checked from
#: the file's header before it is decoded (an all-black 16000x16000 PNG is 750 KB, 1.5 GB decoded).
#: Frames a run shrinks (``--scale`` below 1) are read up to the side it brings within it
#: (:func:`read_side_px`), and :data:`DECODE_SIDE_PX` at most.
IMAGE_SIDE_PX = 8192
#: the largest side of an image file decoded whatever ``--scale``: the guard against a small file
#: that decodes huge (16384 x 16384 px are 0.8 GB as 8-bit RGB, 1.6 GB as 16-bit); it reads an 8K
#: view side by side with its pair (15360 x 4320) and frames twice the methods' side at ``--scale 0.5``
DECODE_SIDE_PX = 2 * IMAGE_SIDE_PX


def read_side_px(scale: float = 1.0) -> int:
    """The largest side of an image file read for frames a run resizes by ``scale`` (``--scale``)
    before the methods take them: :data:`IMAGE_SIDE_PX`, or, for a ``scale`` below 1, the largest
    side it brings within :data:`IMAGE_SIDE_PX` (as :func:`tcstereo_cli.resize.scaled_size` rounds),
    :data:`DECODE_SIDE_PX` at most. ``read_side_px(0.5)`` is 16384; ``read_side_px(0.8)`` is 10240.

    Raises:
        ValueError: ``scale`` is not a positive finite number.
    """
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"read_side_px: scale must be a positive number, got {scale}")
    if scale >= 1:
        return IMAGE_SIDE_PX
    side = min(DECODE_SIDE_PX, int((IMAGE_SIDE_PX + 0.5) / scale) + 1)
    while round(side * scale) > IMAGE_SIDE_PX:
        side -= 1
    return side


def _side_said(side_px: int) -> str:
    """How far images are read (``side_px``, :func:`read_side_px`), for a message: ``images are
    read up to 8192 px a side``, and what a larger limit comes from."""
    if side_px == IMAGE_SIDE_PX:
        return f"images are read up to {IMAGE_SIDE_PX} px a side"
    if side_px >= DECODE_SIDE_PX:
        return f"images are decoded up to {DECODE_SIDE_PX} px a side, whatever --scale"
    return f"images are read up to {side_px} px a side at this --scale, which brings them to {IMAGE_SIDE_PX}"


def _header_size(path: Path, raw: bytes, tag: str, side_px: int = IMAGE_SIDE_PX) -> tuple[int, int] | None:
    """``(H, W)`` of image file ``path`` (of bytes ``raw``) from its header, nothing decoded: a PNG's
    own (refused when damaged, :func:`~tcstereo_cli.io.disparity.png_damage`: libpng would print
    its error on stderr), others as Pillow reads them; None when Pillow cannot read it (OpenCV may).
    ``side_px``: the largest side read, for the message of an image Pillow finds too large."""
    import io
    import warnings

    damage = png_damage(raw)
    if damage is not None:
        raise InputError(f"{path}: cannot decode image{tag}: {damage}")
    if (size := png_size(raw)) is not None:
        return size
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a large image (DecompressionBombWarning): only its header is read
            with Image.open(io.BytesIO(raw)) as img:
                w, h = img.size
    except Image.DecompressionBombError:  # more pixels than IMAGE_SIDE_PX squared: too large, whatever its sides
        raise InputError(f"{path}: image of more than {2 * Image.MAX_IMAGE_PIXELS} pixels{tag}; "
                         f"{_side_said(side_px)}") from None
    except Exception:  # noqa: BLE001 - a file Pillow cannot read: OpenCV decides
        return None
    return h, w


def _check_size(
    path: Path, frame: int | None, size: tuple[int, int], like: tuple[tuple[int, int], Path] | None,
    side_px: int = IMAGE_SIDE_PX,
) -> None:
    """Refuse image ``path`` of ``size`` ``(H, W)`` when it is not the size ``like`` gives (see
    :func:`read_rgb`), or larger than ``side_px`` a side."""
    (h, w), tag = size, f" (frame {frame})" if frame is not None else ""
    if like is not None and size != like[0]:
        (h0, w0), first = like
        raise InputError(f"{path}: image is {w}x{h} but the first frame used, {first.name}, is {w0}x{h0}{tag}")
    if max(h, w) > side_px:
        raise InputError(f"{path}: image is {w}x{h}{tag}; {_side_said(side_px)}")


def _decode_image(
    path: Path, frame: int | None, like: tuple[tuple[int, int], Path] | None = None, side_px: int | None = None
) -> np.ndarray:
    """One image file as OpenCV decodes it (``[H, W]`` or ``[H, W, C]``, BGR(A), uint8 or uint16),
    its size checked (``like``, :func:`read_rgb`; at most ``side_px`` a side, None: :data:`IMAGE_SIDE_PX`)
    from its header before it is decoded.

    Raises:
        InputError: an unreadable, non-regular or undecodable file, one holding several images, one
            of another size (see :func:`read_rgb`).
    """
    import cv2

    tag = f" (frame {frame})" if frame is not None else ""
    side_px = IMAGE_SIDE_PX if side_px is None else side_px
    # read in Python, not by np.fromfile: a Ctrl-C that lands inside np.fromfile's conversion of the
    # path came out as a SystemError (about 1 in 100 interrupts of a read), not a KeyboardInterrupt
    raw = read_regular(path, "image", tag)
    stored = _header_size(path, raw, tag, side_px)
    if stored is not None:
        _check_size(path, frame, stored, like, side_px)
    data = np.frombuffer(raw, dtype=np.uint8)
    with _opencv_errors_only():
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if img is None:
            raise InputError(f"{path}: cannot decode image{tag}")
        if path.suffix.lower() in _MULTI_IMAGE_SUFFIXES and (pages := cv2.imcount(str(path))) > 1:
            raise InputError(f"{path}: holds {pages} pages (images){tag}; only single-image files are read: "
                             "split it into a folder of images, one per frame")
    _check_size(path, frame, img.shape[:2], like, side_px)  # a header Pillow could not read
    return img


def _stored_channels(img: np.ndarray) -> int:
    """Colour channels of an image as OpenCV decodes it, alpha not counted: 1 (grey) or 3."""
    return 1 if img.ndim == 2 or img.shape[2] <= 2 else 3


class FrameSource(ABC):
    """A finite sequence of RGB frames, read lazily.

    Attributes:
        path: the folder, glob pattern or video file it reads.
        samples: how its 16-bit frames become 8-bit (:func:`share_sample_range`); None for
            8-bit frames and videos of a stated sample depth.
        first: the frame that stands for all (:meth:`use_from`): its size is every frame's, its
            largest sample sets the sample range.
    """

    path: Path
    samples: SampleRange | None = None
    first: int = 0

    @abstractmethod
    def __len__(self) -> int:
        """Number of frames."""

    @property
    @abstractmethod
    def size(self) -> tuple[int, int]:
        """``(H, W)`` of every frame, pixels."""

    @abstractmethod
    def name(self, i: int) -> str:
        """A short human-readable label of frame ``i`` (file name, or video name and index)."""

    @property
    @abstractmethod
    def timestamps(self) -> np.ndarray | None:
        """``[N]`` float64 seconds (video: ``i / fps``), or ``None`` for images."""

    @abstractmethod
    def _frames(self, start: int, stop: int, stride: int) -> Iterator[tuple[int, np.ndarray]]:
        """The frames of ``range(start, stop, stride)``, arguments already checked."""

    def iter_frames(self, start: int = 0, stop: int | None = None, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(i, frame)`` for ``i`` in ``range(start, min(stop, len), stride)``.

        ``frame`` is ``[H, W, 3]`` uint8 RGB (both views of a pair, in step: :func:`iter_pairs`).

        Raises:
            ValueError: negative ``start`` or non-positive ``stride``.
            InputError: an undecodable frame, a size change, a truncated video.
        """
        if start < 0 or stride < 1:
            raise ValueError(f"iter_frames: need start >= 0 and stride >= 1, got start={start}, stride={stride}")
        n = len(self)
        stop = n if stop is None else min(stop, n)
        return self._frames(start, stop, stride)

    @property
    def announced_frames(self) -> int | None:
        """How many frames the file's header announces (a video's container,
        :attr:`~tcstereo_cli.io.video.VideoInfo.announced_frames`), which :meth:`__len__` falls short
        of when frames were lost; None when no header announces them."""
        return None

    def first_frame_peak(self) -> int | None:
        """The largest sample of the first frame used (:attr:`first`) when its file holds 16-bit
        samples, else None."""
        return None

    def use_from(self, first: int) -> None:
        """Take frame ``first``, the first one a run uses (``--start``), as the frame that stands for
        all (:attr:`first`): the size every frame must have, the largest sample that sets the range of
        16-bit samples (:func:`share_sample_range`, called after), the EXIF orientation reported. A
        ``first`` past the last frame takes the last (the caller refuses such a start). Sources
        that read their first frame when opened (a bag's topic) keep frame 0."""

    def stored_channels(self) -> int | None:
        """Colour channels of the first frame used as stored, alpha not counted: 1 (grey) or 3
        (colour); None when not known."""
        return None

    def frame_channels(self, i: int) -> int | None:
        """Colour channels of frame ``i`` as stored (or as read, for a view read as grey), alpha not
        counted, once it was read: 1 (grey) or 3 (colour); None when not known. Those of the first frame
        used (:meth:`stored_channels`) for sources whose frames are all stored alike (a video's pixel
        format, a bag topic's first message); an image sequence says each file's
        (:meth:`ImageFilesSource.frame_channels`)."""
        return self.stored_channels()

    @property
    def display_path(self) -> str:
        """The view for a message about all its frames: its :attr:`path` (a bag's topic adds its name)."""
        return str(self.path)

    def where(self, i: int) -> str:
        """Frame ``i`` for a message, with its folder: ``left/000000.png``, or ``clips/a.mp4 frame 3``
        (a video's and a bag's labels start with their file's name)."""
        name = self.name(i)
        inside = self.path.is_dir() and not name.startswith(f"{self.path.name} ")
        return str((self.path if inside else self.path.parent) / name)

    def input_index(self, i: int) -> int:
        """The index of frame ``i`` in the video, folder or bag it comes from: ``i``, but not after
        two views were paired and frames left out (:class:`SubsetSource`)."""
        return i

    @property
    def warnings(self) -> list[str]:
        """What the user should know about how the frames were read (a video's display rotation
        left out, its decoding errors); empty when nothing."""
        return []

    def __repr__(self) -> str:
        h, w = self.size
        return f"{type(self).__name__}({str(self.path)!r}, {len(self)} frames, {w}x{h})"


#: integer file names at least this large are times (epoch seconds from 1973 on), smaller ones frame numbers
_EPOCH_MIN = 1e8
#: (smallest value, divisor to seconds) of integer times, largest first: ns, us, ms, s since the epoch
_EPOCH_UNITS = ((1e17, 1e9), (1e14, 1e6), (1e11, 1e3), (_EPOCH_MIN, 1.0))


def timestamps_from_names(files: list[Path]) -> np.ndarray | None:
    """``[N]`` seconds read from the file names, or ``None`` when the names are not all times.

    A name (without its suffix) is a time when it is a decimal number (seconds, as TUM
    RGB-D names its frames: ``1305031102.175304.png``) or an integer of at least 1e8,
    read as nanoseconds from 1e17 (EuRoC: ``1403636579763555584.png``), microseconds from
    1e14, milliseconds from 1e11, else seconds. Smaller integers (``000012.png``) are frame
    numbers. Every name must be a time of the same kind, and no two the same.
    """
    times = [_name_time(f.stem) for f in files]
    if not times or None in times or len({kind for kind, _ in times}) != 1:
        return None
    numbers = [number for _, number in times]
    if times[0][0] == "integer":
        divisor = next(d for lo, d in _EPOCH_UNITS if min(numbers) >= lo)
        numbers = [v / divisor for v in numbers]
    values = np.array(numbers, dtype=np.float64)
    if len(np.unique(values)) != len(values):
        return None
    return values


_TRAILING_DIGITS = re.compile(r"\d+$")


def _name_time(stem: str) -> tuple[str, int | float] | None:
    """A file name (without its suffix) read as a time, as :func:`timestamps_from_names` reads each
    name: ``("decimal", seconds)`` for a finite decimal number, ``("integer", n)`` for an integer of
    at least 1e8 (its unit follows from the smallest of all names), or ``None``."""
    try:
        if "." in stem:
            seconds = float(stem)
            return ("decimal", seconds) if math.isfinite(seconds) else None
        if stem.isdigit() and int(stem) >= _EPOCH_MIN:
            return "integer", int(stem)
    except ValueError:  # not a number after all ("1.2.3", a digit int() does not read)
        pass
    return None


def _is_time(stem: str) -> bool:
    """Whether a file name (without its suffix) is a time (:func:`_name_time`)."""
    return _name_time(stem) is not None


def _one_frame_twice(files: list[Path]) -> tuple[Path, Path, str] | None:
    """Two of ``files`` that hold one frame, and what they share (``frame number 2``, ``name a``);
    None when no two do. Two files of one folder hold one frame when their names are the same but
    for the suffix (``000002.png`` and ``000002.jpg``: a frame exported twice, which would shift
    every later frame by one) or the zeros that pad the frame number their names end with
    (``2.png``, ``000002.png``); other numbers in a name are compared as written (``cam1_2``,
    ``cam01_2`` are two cameras' frames), and so are names that are times
    (:func:`timestamps_from_names`: ``1.5``, ``1.05`` are two times). The two images of a KITTI pair
    (``000002_10.png``, ``000002_11.png``) are two frames: their names differ past the frame number;
    so are files of two folders a glob matched."""
    seen: dict[tuple[str, str], Path] = {}
    for f in files:
        parent, name = os.path.split(str(f))  # not f.parent and f.stem: a folder may hold 100,000 files
        stem = os.path.splitext(name)[0]  # of an image file, whose name ends with its suffix
        timed = _is_time(stem)  # each name on its own: timestamps_from_names reads none where a time is saved twice
        key = (parent, stem if timed else _TRAILING_DIGITS.sub(lambda m: str(int(m.group())), stem))
        if key in seen:
            number = None if timed else frame_number(f)
            return seen[key], f, f"name {f.stem}" if number is None else f"frame number {number}"
        seen[key] = f
    return None


#: EXIF Orientation values other than 1 (as stored): how the file asks to be shown
_EXIF_TURNS = {2: "mirrored", 3: "turned by 180 degrees", 4: "mirrored upside down",
               5: "mirrored and turned by 270 degrees", 6: "turned by 90 degrees",
               7: "mirrored and turned by 90 degrees", 8: "turned by 270 degrees"}


def _exif_orientation(path: Path) -> int | None:
    """The EXIF Orientation tag of a JPEG file (Pillow reads the header only), or None."""
    import warnings

    from PIL import Image

    if path.suffix.lower() not in (".jpg", ".jpeg"):
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # a large image: only its header is read
            with Image.open(path) as img:
                value = img.getexif().get(0x0112)
    except Exception:  # noqa: BLE001 - a file Pillow cannot read (OpenCV may) has no orientation to report
        return None
    return value if isinstance(value, int) else None


class _StoredFrames(FrameSource):
    """Frames of files it reads itself (images, a video), whose first frame used is any frame (:meth:`use_from`)."""

    def use_from(self, first: int) -> None:
        self.first = _frame_within(first, len(self))


def _frame_within(i: int, n: int) -> int:
    """Frame ``i`` of ``n``, the last one for an ``i`` past them (the first for a negative one)."""
    return min(max(i, 0), n - 1)


@dataclass(frozen=True)
class _Reference:
    """What the first frame used of an image source holds (:meth:`ImageFilesSource._reference`).

    Attributes:
        frame: its index.
        size: ``(H, W)``.
        peak: its largest sample when 16-bit, else None.
        channels: colour channels as stored (:func:`_stored_channels`).
    """

    frame: int
    size: tuple[int, int]
    peak: int | None
    channels: int


#: how many decoded frames' stored channels an image sequence keeps (:meth:`ImageFilesSource.frame_channels`)
_CHANNELS_KEPT = 8


class ImageFilesSource(_StoredFrames):
    """Frames from a list of image files (a folder or glob matches, naturally sorted).

    Files named by their time are put in the order of their times. The first frame used
    (:meth:`~FrameSource.use_from`) is read when its size, samples or channels are first asked for.

    Args:
        path: the folder or pattern.
        files: the image files.
        skipped: other files of the folder (or matches) that are not images, named in :attr:`warnings`.
        side_px: the largest side of an image read (:func:`read_side_px`: a run's ``--scale`` below 1
            reads larger ones than :data:`IMAGE_SIDE_PX`).
    Raises:
        InputError: two files hold one frame (:func:`_one_frame_twice`).
    """

    def __init__(self, path: Path, files: list[Path], skipped: Sequence[Path] = (), side_px: int = IMAGE_SIDE_PX
                 ) -> None:
        if not files:
            raise ValueError("ImageFilesSource: needs at least one file")
        if (twice := _one_frame_twice(files)) is not None:
            first, second, shared = twice
            kinds = Counter(f.suffix for f in files if f.parent == first.parent)
            glob = (f", or give a quoted glob of one kind ('{first.parent / ('*' + kinds.most_common(1)[0][0])}')"
                    if first.suffix != second.suffix else "")  # of one suffix, no glob takes one of them
            raise InputError(f"{first} and {second} have the same {shared}; keep one{glob}")
        self.path = path
        self.skipped = list(skipped)
        self.side_px = side_px
        times = timestamps_from_names(files)
        order = np.argsort(times, kind="stable") if times is not None else np.arange(len(files))
        self.files = [files[i] for i in order]
        self._timestamps = None if times is None else times[order]
        self._first: _Reference | None = None
        self._orientation: tuple[int, int] | None = None  # (frame, its EXIF Orientation)
        self._numbers: list[int] | None | int = -1
        self._channels: dict[int, int] = {}  # the stored channels of the frames decoded last, by index

    def __len__(self) -> int:
        return len(self.files)

    def _reference(self) -> _Reference:
        """What the first frame used (:attr:`first`) holds, read once per choice of it."""
        if self._first is None or self._first.frame != self.first:
            k = self.first
            img = _decode_image(self.files[k], k, side_px=self.side_px)
            probe = SampleRange()
            h, w = to_rgb_uint8(img, _image_where(self.files[k], k), probe).shape[:2]
            self._first = _Reference(k, (h, w), probe.peak if probe.peak >= 0 else None, _stored_channels(img))
        return self._first

    @property
    def size(self) -> tuple[int, int]:
        return self._reference().size

    def name(self, i: int) -> str:
        return self.files[i].name

    def where(self, i: int) -> str:
        return str(self.files[i])

    def stored_channels(self) -> int | None:
        return self._reference().channels

    def frame_channels(self, i: int) -> int | None:
        """The channels of frame ``i``'s file as :func:`_stored_channels` gave them when it was decoded
        (one of the last :data:`_CHANNELS_KEPT` frames); None for a frame not read."""
        return self._channels.get(i)

    def _read(self, i: int) -> np.ndarray:
        """Frame ``i`` decoded (:func:`read_rgb`, its size checked against the first frame used's), its
        stored channels noted for :meth:`frame_channels`."""
        like = (self.size, self.files[self.first])  # a frame of another size is refused before it is decoded
        img = _decode_image(self.files[i], i, like, self.side_px)
        self._channels[i] = _stored_channels(img)
        while len(self._channels) > _CHANNELS_KEPT:
            del self._channels[next(iter(self._channels))]
        return to_rgb_uint8(img, _image_where(self.files[i], i), self.samples)

    @property
    def timestamps(self) -> np.ndarray | None:
        """The times in the file names (:func:`timestamps_from_names`), or ``None``."""
        return self._timestamps

    @property
    def numbers(self) -> list[int] | None:
        """Each file's :func:`~tcstereo_cli.io.disparity.frame_number` (the integer the name ends
        with, ``left_0012.png`` -> 12; KITTI's ``000012_10.png`` -> 12);
        None unless every name carries one, increasing from file to file and below the times
        of :func:`timestamps_from_names` (files named by time have times, not numbers)."""
        if self._numbers == -1:  # not read yet
            found = [frame_number(f) for f in self.files] if self._timestamps is None else [None]
            numbers = [n for n in found if n is not None]
            ok = len(numbers) == len(found) and all(b > a for a, b in zip(numbers, numbers[1:]))
            self._numbers = numbers if ok and numbers[-1] < _EPOCH_MIN else None
        return self._numbers

    def input_index(self, i: int) -> int:
        """The number in frame ``i``'s file name when the files are numbered
        (:attr:`numbers`: ground truth and pose files of a dataset count frames by it), else ``i``."""
        numbers = self.numbers
        return i if numbers is None else numbers[i]

    @property
    def warnings(self) -> list[str]:
        """Files of the folder that are not images (left out), and an EXIF Orientation of the first
        frame used, a JPEG (its frames are read as stored, not turned)."""
        found = []
        if self.skipped:
            found.append(f"{self.path}: {plural(len(self.skipped), 'file')} that {inflect(len(self.skipped), 'is', 'are')} not images "
                         f"({' '.join(IMAGE_SUFFIXES)}) {inflect(len(self.skipped), 'is', 'are')} left out, "
                         f"e.g. {self.skipped[0].name}")
        if self._orientation is None or self._orientation[0] != self.first:  # not read for this frame yet
            self._orientation = (self.first, _exif_orientation(self.files[self.first]) or 1)
        turn = self._orientation[1]
        if turn in _EXIF_TURNS:
            h, w = self.size
            found.append(f"{self.files[self.first]}: its EXIF Orientation {turn} asks for it to be shown "
                         f"{_EXIF_TURNS[turn]}; the images are read as stored ({w}x{h}), the pixels a "
                         "calibration of the camera describes (cv2.imread turns them by default, so a calibration "
                         "made from images it read may describe the turned pixels)")
        return found

    def first_frame_peak(self) -> int | None:
        return self._reference().peak

    def _frames(self, start: int, stop: int, stride: int) -> Iterator[tuple[int, np.ndarray]]:
        with _opencv_errors_only():  # once for the stream, not per image (OpenCV's level is process-wide)
            for i in range(start, stop, stride):
                yield i, self._read(i)


#: a frame more than this many usual intervals after the one before follows a gap in the times
_GAP_INTERVALS = 1.5
#: intervals within this share of the usual one are regular; a gap within it of a whole number of them is a drop
_JITTER = 0.25
#: gaps are dropped frames only while they are at most this share of the intervals (else the rate varies)
_MOST_GAPS = 1 / 3


def usual_interval(steps: np.ndarray) -> float:
    """The usual one of the intervals ``steps`` (``[N]`` seconds): their lower median, an interval
    that occurs (the median of an even count may be none of them); 0.0 for none."""
    return float(np.sort(steps)[(steps.size - 1) // 2]) if steps.size else 0.0


def dropped_frames(times: Sequence[float] | np.ndarray) -> np.ndarray:
    """Indices ``[K]`` of the frames that come after frames a camera of a steady rate dropped.

    With frames at ``times`` (``[N]`` seconds, increasing), frames were dropped before one that
    comes more than 1.5 usual intervals (:func:`usual_interval`) after the one before, by close
    to a whole number of the regular intervals, in a stream whose other intervals are regular
    (within a quarter of the usual one) and at least twice as many as such gaps. Empty for a
    stream of a variable rate (intervals that alternate or wander): its long intervals are its
    timing, not lost frames.
    """
    steps = np.diff(np.asarray(times, dtype=np.float64))
    usual = usual_interval(steps)
    if usual <= 0:
        return np.zeros(0, np.int64)
    gap = steps > _GAP_INTERVALS * usual
    regular = steps[~gap]
    if np.any(np.abs(regular - usual) > _JITTER * usual) or gap.sum() > _MOST_GAPS * steps.size:
        return np.zeros(0, np.int64)
    intervals = steps[gap] / regular.mean()
    whole = np.abs(intervals - np.round(intervals)) <= _JITTER
    return np.flatnonzero(gap)[whole] + 1


class VideoFileSource(_StoredFrames):
    """Frames decoded from a video file by ffmpeg, one at a time.

    The frame count is exact (counted by decoding once at open). A file that
    decodes to clearly fewer frames than its header announces (more than
    ``max(2, 1%)`` short) is rejected as truncated, and so is one whose frames change size; a file
    short by fewer is read (a header may count a frame or two too many), and
    :func:`check_stereo_pair` names it when the two views' lengths differ, refusing the pair when
    the loss is more than the header's rounding explains and no gap in the frame times places it
    (:meth:`unplaced_losses`, a warning too).
    Frames are the stored pixels (a display rotation is left out) at their recorded times; the
    rotation, the errors ffmpeg met while decoding and dropped frames (:func:`dropped_frames`)
    are :attr:`warnings`.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.info = probe_video(path)
        self._first_peak: tuple[int, int] | None = None  # (frame, its largest sample)
        changed = next((k for k, hw in enumerate(self.info.sizes) if hw != self.info.size), None)
        if changed is not None:  # ffmpeg would scale it to the first frame's size
            (h, w), (h0, w0) = self.info.sizes[changed], self.info.size
            raise InputError(f"{path}: frame {changed} is {w}x{h} but the first frame is {w0}x{h0}")
        announced = self.info.announced_frames
        if announced is not None and self.info.n_frames < announced - max(2, announced // 100):
            raise InputError(
                f"{path}: video is truncated: the header announces {announced} frames "
                f"but decoding stops at frame {self.info.n_frames}"
            )

    def __len__(self) -> int:
        return self.info.n_frames

    @property
    def announced_frames(self) -> int | None:
        return self.info.announced_frames

    @property
    def size(self) -> tuple[int, int]:
        return self.info.size

    def name(self, i: int) -> str:
        return f"{self.path.name} frame {i}"

    def where(self, i: int) -> str:
        """``clips/a.mp4 frame 3``: the label starts with the file's name, so it goes beside the file
        (no look at the file system, as the base class takes, once per frame of a 16-bit video)."""
        return str(self.path.parent / self.name(i))

    @property
    def timestamps(self) -> np.ndarray | None:
        """Each frame's time: its presentation time after the container's start, or ``start + i / fps``
        when ffmpeg did not report them."""
        if len(self.info.times) == len(self):
            return self.info.start_s + np.asarray(self.info.times, dtype=np.float64)
        if self.info.fps <= 0:
            return None
        return self.info.start_s + np.arange(len(self), dtype=np.float64) / self.info.fps

    @property
    def warnings(self) -> list[str]:
        info, found = self.info, []
        if info.rotation_deg:
            h, w = info.size
            found.append(f"{self.path}: the file asks to be shown turned by {info.rotation_deg:g} degrees; its frames "
                         f"are read as stored ({w}x{h}), the pixels a calibration of the camera describes")
        if info.decode_errors:
            found.append(f"{self.path}: ffmpeg reported decoding errors ({'; '.join(info.decode_errors)}): some "
                         "frames may be damaged")
        gaps = self.time_gaps()
        if gaps.size:
            k = int(gaps[0])
            steps = np.diff(np.asarray(info.times, dtype=np.float64))
            found.append(f"{self.path}: frame {k} comes {steps[k - 1]:.3f} s after frame {k - 1}, where frames are "
                         f"{usual_interval(steps):.3f} s apart ({plural(gaps.size, 'such gap')}): frames were dropped")
        if self.unplaced_losses():
            found.append(f"{self.path}: {self._unplaced_said()}: from there on, its frame k is a later frame of the "
                         "recording")
        return found

    def time_gaps(self) -> np.ndarray:
        """Indices of the frames after dropped ones (:func:`dropped_frames`); empty when ffmpeg
        reported no times."""
        return dropped_frames(self.info.times)

    def unplaced_losses(self) -> int:
        """How many frames were lost where nothing says: frames the header announces, beyond its
        rounding (:attr:`~tcstereo_cli.io.video.VideoInfo.count_slack`), that ffmpeg found no packet
        for (:attr:`~tcstereo_cli.io.video.VideoInfo.demuxed_frames`), less those a gap in the frame
        times places (:meth:`time_gaps`; the gaps that frames read but not decoded leave are theirs).
        Such a loss (an AVI damaged without its index: read in file order, the frames after the loss
        are numbered and timed one early) makes frame k of the file a later frame of the recording
        from an unknown frame on. A frame read but not decoded keeps its place: the frames after it
        keep their times (a gap), or it was among the last. 0 when none."""
        info = self.info
        if info.announced_frames is None:
            return 0
        read = max(len(self), info.demuxed_frames if info.demuxed_frames is not None else len(self))
        missing = info.announced_frames - info.count_slack - read
        if missing <= 0:
            return 0
        gaps = self.time_gaps()
        if gaps.size:
            steps = np.diff(np.asarray(info.times, dtype=np.float64))
            usual = usual_interval(steps)
            in_gaps = sum(int(round(steps[k - 1] / usual)) - 1 for k in gaps)
            missing -= max(0, in_gaps - (read - len(self)))  # less the frames read but not decoded
        return max(0, missing)

    def _unplaced_said(self) -> str:
        """``decoded 5 of the 6 frames its header announces, and no gap ...``: the
        :meth:`unplaced_losses`, for a message."""
        lost = self.unplaced_losses()
        where = "where the lost one was" if lost == 1 else f"where the {lost} lost ones were"
        return (f"decoded {len(self)} of the {self.info.announced_frames} frames its header announces, and no gap in "
                f"its frame times shows {where} (a damaged file)")

    def stored_channels(self) -> int | None:
        if not self.info.pix_fmt:
            return None
        return 1 if self.info.pix_fmt.startswith(("gray", "ya", "mono")) else 3

    def first_frame_peak(self) -> int | None:
        """The largest sample of the first frame used, decoded up to it, when the video is wide."""
        if not self.info.wide:
            return None
        if self._first_peak is None or self._first_peak[0] != self.first:
            frames = read_video_frames(self.path, wide=True)
            try:
                frame = next(islice(frames, self.first, None), None)
            finally:
                frames.close()
            if frame is None:
                raise InputError(f"{self.path}: video ended before frame {self.first}, expected {len(self)} frames "
                                 "(truncated or corrupt)")
            self._first_peak = (self.first, int(frame.max(initial=0)))
        return self._first_peak[1]

    def _frames(self, start: int, stop: int, stride: int) -> Iterator[tuple[int, np.ndarray]]:
        if start >= stop:
            return
        frames = read_video_frames(self.path, wide=self.info.wide)
        samples = self.samples or SampleRange()
        i = -1
        try:
            for i, frame in enumerate(frames):
                if i >= stop:
                    return
                if i >= start and (i - start) % stride == 0:
                    yield i, samples.to_uint8(frame, self.where(i)) if self.info.wide else frame
        finally:
            frames.close()
        if i + 1 < stop:
            raise InputError(
                f"{self.path}: video ended at frame {i + 1}, expected {len(self)} frames (truncated or corrupt)"
            )


class _DerivedSource(FrameSource):
    """A source made from another, ``inner``: the frames' sample range, channels and warnings are
    its, with ``note`` (a warning, "" for none) added."""

    inner: FrameSource
    note: str = ""

    @property  # type: ignore[override]
    def samples(self) -> SampleRange | None:
        return self.inner.samples

    @property
    def warnings(self) -> list[str]:
        return self.inner.warnings + ([self.note] if self.note else [])

    def _inner_index(self, i: int) -> int:
        """The index in ``inner`` of frame ``i``."""
        return i

    def input_index(self, i: int) -> int:
        return self.inner.input_index(self._inner_index(i))

    def use_from(self, first: int) -> None:
        self.first = _frame_within(first, len(self))
        self.inner.use_from(self._inner_index(self.first))

    def stored_channels(self) -> int | None:
        return self.inner.stored_channels()

    def frame_channels(self, i: int) -> int | None:
        return self.inner.frame_channels(self._inner_index(i))

    @property
    def display_path(self) -> str:
        return self.inner.display_path


class MappedSource(_DerivedSource):
    """A source whose frames pass through a function, read lazily (``tcstereo run`` rectifies
    raw views this way; :class:`HalfFrameSource` cuts out one view).

    Args:
        inner: the source.
        fn: ``[H, W, 3]`` uint8 -> ``[H', W', 3]`` uint8.
        label: what ``fn`` does, for frame names (``"rectified"``).
        size: ``(H', W')`` of ``fn``'s frames (default: the inner size, kept).
    """

    def __init__(
        self, inner: FrameSource, fn: Callable[[np.ndarray], np.ndarray], label: str, size: tuple[int, int] | None = None
    ) -> None:
        self.inner, self.fn, self.label = inner, fn, label
        self.path = inner.path
        self._size = size

    def __len__(self) -> int:
        return len(self.inner)

    @property
    def announced_frames(self) -> int | None:
        return self.inner.announced_frames

    @property
    def size(self) -> tuple[int, int]:
        return self.inner.size if self._size is None else self._size

    def name(self, i: int) -> str:
        return f"{self.inner.name(i)} ({self.label})"

    @property
    def timestamps(self) -> np.ndarray | None:
        return self.inner.timestamps

    def _frames(self, start: int, stop: int, stride: int) -> Iterator[tuple[int, np.ndarray]]:
        for i, frame in self.inner.iter_frames(start, stop, stride):
            yield i, self.fn(frame)


def _luma(frame: np.ndarray) -> np.ndarray:
    """The luma of ``[H, W, 3]`` uint8 RGB (``cv2.COLOR_RGB2GRAY``, BT.601) in all three channels, ``[H, W, 3]`` uint8."""
    import cv2

    return np.repeat(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)[:, :, None], 3, axis=2)


class GreySource(MappedSource):
    """A colour view read as grey: each frame's luma in all three channels, as a grey view's frames
    are (its grey replicated), so that the two views of a rig whose other camera is grey match.
    The frames keep their inner names (run.json records them; eval finds ground truth by them).

    Args:
        inner: the colour view.
        note: a warning to add to ``inner``'s; "" for none.
    """

    def __init__(self, inner: FrameSource, note: str = "") -> None:
        super().__init__(inner, _luma, "grey")
        self.note = note

    def name(self, i: int) -> str:
        return self.inner.name(i)

    def stored_channels(self) -> int | None:
        return 1

    def frame_channels(self, i: int) -> int | None:
        return 1


class MixedPairs:
    """The pairs of two views whose colour frame :func:`iter_pairs` read as its luma beside a grey one,
    which the first frame used did not show (a camera that stored one frame grey, one that stored its
    first frame grey and the others in colour: :func:`_same_channels` decided from the first alone),
    each counted once however often it is read, for one warning after (:meth:`warnings`).

    Args:
        left, right: the two views read.
    """

    def __init__(self, left: FrameSource, right: FrameSource) -> None:
        self.left, self.right = left, right
        self._read: dict[str, set[int]] = {}  # by view, the frames read as luma
        self._first: tuple[int, str] | None = None  # the first of them, and its view

    def add(self, i: int, side: str) -> None:
        """Frame ``i`` of view ``side`` (``"left"``, ``"right"``) was read as its luma."""
        self._read.setdefault(side, set()).add(i)
        if self._first is None or i < self._first[0]:
            self._first = (i, side)

    def warnings(self) -> list[str]:
        """One warning on the pairs read whose colour frame was read as its luma, with how many of
        each view's and the first of them (its two files); empty when none was read."""
        if self._first is None:
            return []
        i, side = self._first
        n = sum(len(frames) for frames in self._read.values())  # a pair's colour frame is in one view
        views = {"left": self.left, "right": self.right}
        colour, grey = views[side], views["right" if side == "left" else "left"]
        read_grey = "read as grey" if isinstance(grey, GreySource) else "grey"
        if len(self._read) == 1:
            which = f"the {side} frame of {'each' if n > 1 else 'it'} is read"
        else:
            which = (f"the colour frame of each is read (the left one in {len(self._read['left'])}, the right one "
                     f"in {len(self._read['right'])})")
        return [f"{plural(n, 'pair')} of frames of left {self.left.display_path} and right "
                f"{self.right.display_path} {inflect(n, 'mixes', 'mix')} a colour frame with a grey one, which the "
                f"first frame used does not show: the first is frame {i}, {colour.where(i)} (colour) beside "
                f"{grey.where(i)} ({read_grey}); {which} as its luma in all three channels, as a grey frame "
                "matched against a colour one gives worse disparity"]


def iter_pairs(left: FrameSource, right: FrameSource, start: int = 0, stop: int | None = None, stride: int = 1,
               mixed: MixedPairs | None = None) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """``(i, left frame, right frame)`` of the two views read in step (:meth:`FrameSource.iter_frames`),
    each pair matched alike: the colour frame of a pair whose other frame is stored grey (or read as
    grey, :class:`GreySource`) is its luma in all three channels (:func:`_luma`), decided once both are
    decoded, by what each file stores (:meth:`FrameSource.frame_channels`: a colour camera's frame of a
    grey scene, three equal channels, stays a colour frame). The first frame used has already decided
    which view, if either, is read as grey (:func:`open_stereo`); the pairs that still mix are added to
    ``mixed`` for its warning."""
    pairs = zip(left.iter_frames(start, stop, stride), right.iter_frames(start, stop, stride))
    for (i, frame_l), (_, frame_r) in pairs:
        channels = left.frame_channels(i), right.frame_channels(i)
        if None not in channels and channels[0] != channels[1]:
            side = "left" if channels[0] == 3 else "right"
            frame_l, frame_r = (_luma(frame_l), frame_r) if side == "left" else (frame_l, _luma(frame_r))
            if mixed is not None:
                mixed.add(i, side)
        yield i, frame_l, frame_r


def rectified_source(inner: FrameSource, rect: "Rectification", view: str) -> MappedSource:
    """The frames of one raw camera (``view`` ``left`` or ``right``) rectified by ``rect``."""
    return MappedSource(inner, partial(rect.remap, view=view), "rectified")


class HalfFrameSource(MappedSource):
    """One view of a source whose frames hold both: a half of each frame, read lazily.

    Each view decodes the combined frames itself (a few milliseconds per frame for a
    video, next to the network's hundreds).

    Args:
        inner: the source of the combined frames.
        layout: ``sbs`` (halves side by side) or ``tb`` (top and bottom).
        view: ``left`` (the left or top half) or ``right`` (the right or bottom half).
    Raises:
        InputError: the frames cannot be split in two equal halves (odd width or height).
    """

    def __init__(self, inner: FrameSource, layout: str, view: str) -> None:
        if layout not in ("sbs", "tb") or view not in ("left", "right"):
            raise ValueError(f"HalfFrameSource: layout sbs|tb and view left|right, got {layout!r}, {view!r}")
        h, w = inner.size
        axis, length = (1, w) if layout == "sbs" else (0, h)
        if length % 2:
            what = "width" if layout == "sbs" else "height"
            raise InputError(f"{inner.path}: frames are {w}x{h}; a {layout} stereo frame needs an even {what}")
        self.layout, self.view = layout, view
        half = length // 2
        lo = 0 if view == "left" else half
        cut = (slice(None), slice(lo, lo + half)) if axis == 1 else (slice(lo, lo + half), slice(None))
        super().__init__(inner, lambda frame: np.ascontiguousarray(frame[cut]), f"{view} view",
                         (h, half) if axis == 1 else (half, w))


class SubsetSource(_DerivedSource):
    """Some frames of a source, renumbered ``0 .. len - 1`` (the frames two cameras both have).

    Args:
        inner: the source.
        keep: ``[M]`` increasing indices of ``inner``'s frames.
        note: a warning to add to ``inner``'s (which frames were left out, and why); "" for none.
    """

    def __init__(self, inner: FrameSource, keep: np.ndarray, note: str = "") -> None:
        self.inner, self.keep, self.note = inner, np.asarray(keep, dtype=np.int64), note
        self.path = inner.path

    def __len__(self) -> int:
        return len(self.keep)

    @property
    def size(self) -> tuple[int, int]:
        return self.inner.size

    def name(self, i: int) -> str:
        return self.inner.name(self._inner_index(i))

    def _inner_index(self, i: int) -> int:
        return int(self.keep[i])

    @property
    def timestamps(self) -> np.ndarray | None:
        t = self.inner.timestamps
        return None if t is None else t[self.keep]

    def _frames(self, start: int, stop: int, stride: int) -> Iterator[tuple[int, np.ndarray]]:
        wanted = {int(self.keep[i]): i for i in range(start, stop, stride)}
        if not wanted:
            return
        for j, frame in self.inner.iter_frames(min(wanted), max(wanted) + 1):
            if j in wanted:
                yield wanted[j], frame


def pair_by_time(t_left: np.ndarray, t_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(left [M], right [M])`` of the frames that pair up: each left frame with the
    nearest right one, kept when they are within a third of the median frame interval; a right
    frame pairs with the first left frame only."""
    if len(t_left) == 0 or len(t_right) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    steps = np.diff(t_left) if len(t_left) > 1 else np.diff(t_right)
    tol = float(np.median(steps)) / 3.0 if steps.size else np.inf
    j = np.searchsorted(t_right, t_left).clip(0, len(t_right) - 1)
    before = (j - 1).clip(0)
    j = np.where(np.abs(t_right[before] - t_left) < np.abs(t_right[j] - t_left), before, j)
    close = np.abs(t_right[j] - t_left) <= tol
    if not close.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    left, right = np.flatnonzero(close), j[close]
    first = np.concatenate([[True], np.diff(right) > 0])  # uneven intervals: a right frame pairs once
    return left[first], right[first]


def _kept_pairs(left: FrameSource, right: FrameSource, keep_l: np.ndarray, keep_r: np.ndarray,
                matched: str) -> tuple[FrameSource, FrameSource]:
    """The frames ``keep_l`` / ``keep_r`` (``[M]`` indices) of two views, in step, with a warning on the
    left one saying how many of each view were left out; ``matched`` says how frames pair up."""
    note = (f"{len(left) - len(keep_l)} of {len(left)} frames of {left.display_path} and {len(right) - len(keep_r)} of "
            f"{len(right)} of {right.display_path} have no frame of the other view {matched} and are left out; "
            f"the {len(keep_l)} pairs are numbered 0-{len(keep_l) - 1}")
    return SubsetSource(left, keep_l, note), SubsetSource(right, keep_r)


def pair_views(left: FrameSource, right: FrameSource) -> tuple[FrameSource, FrameSource]:
    """The frames two timed views both have (:func:`pair_by_time`), as two sources in step; the
    views themselves when every frame pairs, or when either has no times.

    Raises:
        InputError: no frame pairs up.
    """
    if left.timestamps is None or right.timestamps is None:
        return left, right
    keep_l, keep_r = pair_by_time(left.timestamps, right.timestamps)
    if len(keep_l) == 0:
        raise InputError(f"{left.name(0)} and {right.name(0)}: no frames of the two views have the same time")
    if len(keep_l) == len(left) == len(right):
        return left, right
    return _kept_pairs(left, right, keep_l, keep_r, "at their time")


def _numbers_part(left: FrameSource, right: FrameSource) -> int | None:
    """The first frame index at which the frame numbers in two views' file names differ
    (:attr:`ImageFilesSource.numbers`), among the frames both have; None when they agree there
    (the shorter view is the longer one cut at its end), or when either view has no numbers."""
    nl = left.numbers if isinstance(left, ImageFilesSource) else None
    nr = right.numbers if isinstance(right, ImageFilesSource) else None
    if nl is None or nr is None:
        return None
    return next((k for k, (a, b) in enumerate(zip(nl, nr)) if a != b), None)


def pair_by_number(left: ImageFilesSource, right: ImageFilesSource) -> tuple[FrameSource, FrameSource]:
    """The frames two numbered views both have (:attr:`ImageFilesSource.numbers`), as two
    sources in step, when the numbers say frames were lost: a gap in either view's own
    numbering (a dropped frame), or a shorter view whose numbers all lie in the longer one's
    (a later start) while the two part (:func:`_numbers_part`). The views themselves
    otherwise: views numbered without gaps stay paired in order, as two cameras may number
    their files each from its own start.

    Raises:
        InputError: no frame number is in both views.
    """
    nl, nr = left.numbers or [], right.numbers or []
    part = _numbers_part(left, right)
    if part is None:
        return left, right
    gaps = any(b - a > 1 for view in (nl, nr) for a, b in zip(view, view[1:]))
    shorter, longer = sorted((set(nl), set(nr)), key=len)
    if not gaps and (len(nl) == len(nr) or not shorter <= longer):
        return left, right
    at_l, at_r = {n: i for i, n in enumerate(nl)}, {n: i for i, n in enumerate(nr)}
    both = sorted(at_l.keys() & at_r.keys())
    if not both:
        raise InputError(f"{left.path} and {right.path}: no frame number is in the file names of both views")
    keep_l, keep_r = np.array([at_l[n] for n in both]), np.array([at_r[n] for n in both])
    alone = next((f"left {left.name(k)}" for k, n in enumerate(nl) if n not in at_r), None) or next(
        f"right {right.name(k)}" for k, n in enumerate(nr) if n not in at_l)
    return _kept_pairs(left, right, keep_l, keep_r, f"with their number (e.g. {alone})")


def share_sample_range(sources: Sequence[FrameSource], bits: int | None = None, stop: int | None = None
                       ) -> SampleRange | None:
    """Give the sources (the views of one rig, before pairing or cutting) one range of 16-bit samples.

    Args:
        sources: the sources as opened (not :class:`MappedSource` / :class:`SubsetSource`), their
            first frame used chosen (:meth:`FrameSource.use_from`).
        bits: the samples' depth (``--bit-depth``, one of :data:`BIT_DEPTHS`); None: the smallest of
            :data:`AUTO_BIT_DEPTHS` that holds the largest sample of the sources' first frames used,
            or, when all their samples fit in 8 bits (under :data:`_SCENE_PEAK`), of the first frames
            after them that hold one above (:func:`_scene_peak`).
        stop: the frames after the first used that may decide end before this index (a run's
            ``--end``: frames it does not process are not read for it); None: the sources' ends.
    Returns:
        The shared range; None when no source holds 16-bit frames.
    Raises:
        InputError: ``bits`` with 8-bit frames only, or below a sample of a first frame used.
    """
    high = [(s, peak) for s in sources if (peak := s.first_frame_peak()) is not None]
    if not high:
        if bits is not None:
            first = sources[0]
            held = (f"is a {first.info.pix_fmt} video, whose samples ffmpeg scales itself"
                    if isinstance(first, VideoFileSource) else "holds 8-bit frames")
            raise InputError(f"--bit-depth {bits}: {first.path} {held}; the option is for 16-bit image files, "
                             "videos (gray16, rgb48) and bag messages")
        return None
    brightest, peak = max(high, key=lambda item: item[1])
    reference = brightest.where(brightest.first)
    auto = bits is None
    if bits is None:
        if peak < _SCENE_PEAK:
            reference, peak = _scene_peak([s for s, _ in high], reference, peak, stop)
        bits = next(b for b in AUTO_BIT_DEPTHS if peak < 1 << b)
    elif bits not in BIT_DEPTHS:
        raise ValueError(f"share_sample_range: bits must be one of {BIT_DEPTHS}, got {bits}")
    elif peak >= 1 << bits:
        raise InputError(f"--bit-depth {bits}: the first frame used, {reference}, holds the sample {peak}, "
                         f"above the {bits}-bit white level {(1 << bits) - 1}")
    shared = SampleRange(bits, auto, peak, reference=reference)
    for source, _ in high:
        source.samples = shared
    return shared


def _scene_peak(sources: Sequence[FrameSource], reference: str, peak: int, stop: int | None = None
                ) -> tuple[str, int]:
    """The frame that shows the samples' depth, and its largest sample, for sources of 16-bit frames
    whose first frames used hold no sample above 8 bits (the brightest, ``reference``, peaks at
    ``peak``, under :data:`_SCENE_PEAK`): the first frame after them, of any source (the brightest of
    those of one index), whose largest sample is :data:`_SCENE_PEAK` or more, among the next
    :data:`_SCENE_FRAMES` of each, before ``stop``. ``(reference, peak)`` when none of those is: a stream of 8-bit
    data, or one dark to its end (a night scene), keeps the 8 bits its first frame gives, and one
    whose scene comes later has its brighter samples clipped to white and counted for a warning
    (:attr:`SampleRange.clipped`); ``--bit-depth`` sets such a stream's depth, so the look refuses
    no stream. A frame that cannot be read (a damaged
    file, another size) ends the look: the frames read so far decide, and the frame is refused
    when a run comes to it (one that ends before it is not). The frames are read through a full
    16-bit range, each source's :attr:`~FrameSource.samples` meanwhile (restored after).
    """
    kept = [source.samples for source in sources]
    probes = [SampleRange() for _ in sources]  # 16 bits: nothing is clipped, each frame's largest sample is kept
    for source, probe in zip(sources, probes):
        source.samples = probe
    ends = [source.first + 1 + _SCENE_FRAMES if stop is None else min(stop, source.first + 1 + _SCENE_FRAMES)
            for source in sources]
    streams = [source.iter_frames(source.first + 1, end) for source, end in zip(sources, ends)]
    try:
        for step in zip_longest(*streams):
            shown = [(probe.peak, source.where(got[0])) for source, probe, got in zip(sources, probes, step)
                     if got is not None and probe.peak >= _SCENE_PEAK]
            if shown:
                found, where = max(shown)
                return where, found
    except InputError:
        pass  # a frame the look cannot read ends it; the run refuses that frame if it comes to it
    finally:
        for stream in streams:
            stream.close()
        for source, samples in zip(sources, kept):
            source.samples = samples
    return reference, peak


def is_glob(text: str | Path) -> bool:
    """Whether ``text`` is written as a glob pattern (it holds ``*``, ``?`` or ``[``), which
    :func:`open_frames` expands where no file or folder has that name."""
    return any(c in str(text) for c in "*?[")


def is_asl_folder(path: str | Path) -> bool:
    """Whether ``path`` is an ASL / EuRoC ``mav0`` folder with both cameras' images
    (``cam0/data``, ``cam1/data``)."""
    return all((Path(path) / cam / "data").is_dir() for cam in ("cam0", "cam1"))


def holds_both_views(path: str | Path) -> bool:
    """Whether :func:`open_stereo` reads both views, paired by time, from ``path`` alone: a ROS bag
    or an ASL / EuRoC ``mav0`` folder."""
    from tcstereo_cli.io.rosbag import is_bag

    return is_bag(path) or is_asl_folder(path)


def open_stereo(
    left: str | Path,
    right: str | Path | None = None,
    layout: str = "pair",
    end: int | None = None,
    topics: tuple[str, ...] | None = None,
    bit_depth: int | None = None,
    start: int = 0,
    scale: float = 1.0,
) -> tuple[FrameSource, FrameSource]:
    """Open the two views, checked to match (:func:`check_stereo_pair`), with one range of
    16-bit samples (:func:`share_sample_range`), read off frame ``start`` of the views; a colour
    view beside a grey one is read as grey (:func:`_same_channels`); read them with :func:`iter_pairs`,
    as ``tcstereo run`` does, and each colour frame of a later pair whose other frame is grey is too.

    ``start``, ``end`` and ``scale`` say which frames a run will use and how it will resize them, for
    the checks and the sample range only: the views returned hold every frame of the views as paired
    (``len``), at the size they are read (``size``). ``iter_pairs(left, right, start, stop, stride)``
    reads the frames of ``range(start, stop, stride)``, indexed so; resizing them, and the calibration
    with them (:meth:`~tcstereo_cli.geometry.camera.StereoCalibration.scaled`), is the caller's, as
    :func:`~tcstereo_cli.pipeline.run_sequence` does (:func:`~tcstereo_cli.resize.resize_image`).

    Args:
        left, right: with ``layout="pair"``, the two sources (see :func:`open_frames`);
            with ``sbs`` or ``tb``, ``left`` holds both views and ``right`` must be None.
            A ROS bag ``left`` (:mod:`tcstereo_cli.io.rosbag`) holds both views too: its two
            image topics (``pair``) or one of combined frames (``sbs``, ``tb``); so does an ASL /
            EuRoC ``mav0`` folder (``cam0/data``, ``cam1/data``). The views of a bag or ``mav0``,
            and two image folders whose file names are times, are paired by time (:func:`pair_views`);
            so are two videos when either has a gap in its frame times (a dropped frame). Two image
            folders named by frame number whose numbers part are paired by number (:func:`pair_by_number`).
        layout: one of :data:`STEREO_LAYOUTS`.
        end: the index the frames a run uses stop before (``--end``; None: the views' ends): views
            of different length are accepted when both hold the frames before it
            (:func:`check_stereo_pair`), and the automatic bit depth of 16-bit frames looks at no
            frame from it on (:func:`share_sample_range`). No frame is left out.
        topics: the bag's topics of the views (``(left, right)``, or one with ``sbs``/``tb``);
            None: the bag's image topics.
        bit_depth: the depth of 16-bit samples (``--bit-depth``); None: read off frame ``start``.
        start: the first frame a run uses (``--start``, counted in the views as paired), which stands
            for all (:meth:`FrameSource.use_from`): its size, its largest sample, its EXIF orientation,
            its colour channels. No frame before it is left out.
        scale: the factor a run resizes the frames by (``--scale``), which only sets how large an
            image file may be: up to :func:`read_side_px` of it a side (larger than
            :data:`IMAGE_SIDE_PX` for a ``scale`` below 1, which brings them within it). No frame is
            resized.
    Returns:
        ``(left view, right view)``.
    Raises:
        InputError: what :func:`open_frames` raises; a second source with a combined layout
            or none without (naming the two views a dataset's folder holds, :data:`_PAIRS_INSIDE`,
            when ``left`` is one); views of different length or size; ``topics`` without a bag;
            what :func:`share_sample_range` raises.
    """
    if layout not in STEREO_LAYOUTS:
        raise ValueError(f"open_stereo: layout must be one of {', '.join(STEREO_LAYOUTS)}, got {layout!r}")
    from tcstereo_cli.io import rosbag

    side_px = read_side_px(scale)
    bag = rosbag.is_bag(left)
    if topics is not None and not bag:
        raise InputError(f"--topics: {left} is not a ROS bag (.bag, .db3, .mcap or a ROS 2 bag folder)")
    if bag and right is not None:
        raise InputError(f"{left} is a ROS bag, which holds both views; give no RIGHT ({right})")
    by_time = True  # views of a bag or mav0 folder, and time-named folders, are paired by time
    if bag and layout == "pair":
        opened: tuple[FrameSource, ...] = rosbag.bag_view_sources(left, topics)
    elif layout == "pair" and right is None and is_asl_folder(left):
        opened = (_open_source(Path(left) / "cam0" / "data", side_px),
                  _open_source(Path(left) / "cam1" / "data", side_px))
    elif layout == "pair":
        if right is None:
            if not Path(left).exists() and not is_glob(left):
                raise InputError(f"{left}: no such file or folder")
            raise InputError(f"{left}: no RIGHT view given{_pair_inside_hint(Path(left))}")
        if Path(left).resolve() == Path(right).resolve():
            raise InputError(f"LEFT and RIGHT are the same source ({left}): the two views of the rig are needed")
        opened = _open_source(left, side_px), _open_source(right, side_px)
        # time-named folders always; two videos when a frame was dropped, which would shift every later pair
        videos = [v for v in opened if isinstance(v, VideoFileSource)]
        by_time = (all(isinstance(v, ImageFilesSource) and v.timestamps is not None for v in opened)
                   or len(videos) == 2 and any(v.time_gaps().size for v in videos))
    else:
        if right is not None:
            raise InputError(f"--stereo-layout {layout}: {left} holds both views; give no RIGHT ({right})")
        opened = (rosbag.open_bag_topic(left, topics) if bag else _open_source(left, side_px),)
    if len(opened) == 1:
        opened[0].use_from(start)
        share_sample_range(opened, bit_depth, end)
        views = HalfFrameSource(opened[0], layout, "left"), HalfFrameSource(opened[0], layout, "right")
    else:
        if by_time:
            views = pair_views(*opened)
        elif all(isinstance(v, ImageFilesSource) for v in opened):
            views = pair_by_number(*opened)  # type: ignore[arg-type]
        else:
            views = opened[0], opened[1]
        for view in views:  # the paired views' frame start: another frame of an input that lost some
            view.use_from(start)
        share_sample_range(opened, bit_depth, end)
    check_stereo_pair(*views, end=end)
    return _same_channels(*views)


def _pair_inside_hint(folder: Path) -> str:
    """What to say of a LEFT given without RIGHT: the views a dataset keeps inside it
    (:data:`_PAIRS_INSIDE`, ``sequences/00/image_2 sequences/00/image_3``), each pair of those it
    holds as the paths to pass; else that ``--stereo-layout`` reads frames holding both views."""
    found = [(folder / a, folder / b, kind) for a, b, kind in _PAIRS_INSIDE
             if all(_is_image(v) or v.is_dir() for v in (folder / a, folder / b))] if folder.is_dir() else []
    if not found:
        return " (or pass --stereo-layout sbs / tb for frames holding both views)"
    pairs = [(f"{a} {b}", f" ({kind})" if kind else "") for a, b, kind in found]
    return (f"; the folder holds the two views: pass {pairs[0][0]} as LEFT RIGHT{pairs[0][1]}"
            + "".join(f", or {views}{kind}" for views, kind in pairs[1:]))


def _same_channels(left: FrameSource, right: FrameSource) -> tuple[FrameSource, FrameSource]:
    """The two views, the colour one read as grey (:class:`GreySource`, with a warning naming
    both) when the other is stored grey in the first frame used: matched against a grey view, a colour
    one's three channels give worse disparity than its luma. The views themselves when their channels
    agree there or are not known. A later pair whose frames are stored otherwise, one grey and one
    colour, has its colour frame read as its luma too when the views are read by :func:`iter_pairs`."""
    channels = left.stored_channels(), right.stored_channels()
    if None not in channels and channels[0] != channels[1]:
        kinds = ["grey" if c == 1 else "colour" for c in channels]
        note = (f"left {left.display_path} holds {kinds[0]} frames but right {right.display_path} {kinds[1]} ones: "
                "both views are read "
                f"as grey, the {'left' if kinds[0] == 'colour' else 'right'} one's luma in all three channels, as a "
                "grey view matched against a colour one gives worse disparity")
        left, right = (left, GreySource(right, note)) if channels[0] == 1 else (GreySource(left, note), right)
    return left, right


def _is_image(p: Path) -> bool:
    """An image file by its suffix, not hidden, no folder; a FIFO, a device and a broken link too
    (:func:`_image_files` refuses them)."""
    if p.suffix.lower() not in IMAGE_SUFFIXES or p.name.startswith("."):
        return False
    return p.is_file() or not p.is_dir() and (p.is_symlink() or p.exists())


def _folder_files(folder: Path) -> tuple[list[Path], list[Path]]:
    """The images (:func:`_is_image`) and the other files, hidden ones left out, of ``folder``, each
    naturally sorted (:func:`_natural`): one listing, whose entries say what they are without a look-up
    by name of each file (:func:`os.scandir`: a folder of 100,000 frames is not stat-ed 300,000 times).

    Raises:
        InputError: an image that is no regular file, as :func:`_image_files`.
    """
    images: list[str] = []
    others: list[str] = []
    with os.scandir(folder) as entries:
        for entry in entries:
            if entry.name.startswith("."):
                continue
            image = os.path.splitext(entry.name)[1].lower() in IMAGE_SUFFIXES
            try:
                kind = "file" if entry.is_file() else "folder" if entry.is_dir() else "other"  # links followed
            except OSError:  # a looping link, one into a folder that cannot be searched
                kind = "other"
            if kind == "file":  # a regular file, or a link to one
                (images if image else others).append(entry.name)
            elif image and kind == "other":
                check_regular(folder / entry.name, "image file")  # a FIFO, a device, a broken link: refused

    def ordered(names: list[str]) -> list[Path]:  # the names are of one folder: ordered before they are paths
        order = _numbered_order(names)
        return [folder / names[k] for k in order] if order is not None else _natural([folder / n for n in names])

    return ordered(images), ordered(others)


def _image_files(paths: list[Path]) -> list[Path]:
    """The images of ``paths`` (:func:`_is_image`), naturally sorted.

    Raises:
        InputError: one is no regular file (a FIFO, whose read would wait for a writer; ``/dev/zero``;
            a broken link, most likely a frame lost by mistake, which would shift the frames after it).
    """
    files = [p for p in paths if _is_image(p)]
    for p in files:
        check_regular(p, "image file")
    return _natural(files)


def _not_images(paths: list[Path]) -> list[Path]:
    """The files of ``paths`` that are neither images nor hidden (left out with a warning), naturally sorted."""
    return _natural([p for p in paths if p.is_file() and not p.name.startswith(".") and not _is_image(p)])


#: a file name that is a prefix and a number: ``000012``, ``frame_12``, ``left12``
_PREFIX_NUMBER = re.compile(r"(\D*)(\d+)")


def _numbered_order(names: list[str]) -> list[int] | None:
    """The natural order (indices) of file names that are one prefix and a number, of one suffix
    (``000012.png``, ``frame_12.png``: the usual frame folder), by their numbers; None for other names.
    natsort's order of such names is the same (its keys of them are their numbers; a tie, ``2.png``
    and ``02.png``, which :class:`ImageFilesSource` refuses, is put by the name here), and takes seconds
    for 100,000 of them."""
    split = [os.path.splitext(name) for name in names]
    if len(names) < 2 or len({suffix for _, suffix in split}) != 1:
        return None
    parts = [_PREFIX_NUMBER.fullmatch(stem) for stem, _ in split]
    if not all(parts) or len({m.group(1) for m in parts}) != 1:  # type: ignore[union-attr]
        return None
    keys = [(int(m.group(2)), m.group(2)) for m in parts]  # type: ignore[union-attr]
    return sorted(range(len(names)), key=keys.__getitem__)


def _natural(paths: list[Path]) -> list[Path]:
    """``paths`` in natural order (``2.png`` before ``10.png``): natsort's path order, or for the
    numbered files of one folder :func:`_numbered_order`."""
    split = [os.path.split(str(p)) for p in paths]
    if len({folder for folder, _ in split}) == 1 and (order := _numbered_order([n for _, n in split])) is not None:
        return [paths[k] for k in order]
    import natsort

    return natsort.natsorted(paths, key=str, alg=natsort.ns.PATH)


def open_frames(path: str | Path, first: int = 0, scale: float = 1.0) -> FrameSource:
    """Open a video file, an image folder, a single image or a glob pattern, with its own range
    of 16-bit samples read off frame ``first`` (:func:`share_sample_range`).

    Args:
        path: a video file (:data:`~tcstereo_cli.io.video.VIDEO_SUFFIXES`); folder of images
            (:data:`IMAGE_SUFFIXES`; other files are left out, with a warning); one image; or a
            pattern such as ``"left/*.png"``.
        first: the first frame used (:meth:`FrameSource.use_from`).
        scale: what the frames are resized by before they are processed (``--scale``): images are
            read up to :func:`read_side_px` of it a side.
    Returns:
        A :class:`FrameSource`.
    Raises:
        InputError: missing path, empty folder (naming its ``data/`` subfolder when that holds the
            images, as KITTI raw's ``image_02/data``), no glob match, unsupported file type,
            unreadable or truncated video, a file holding several images (:func:`read_rgb`).
    """
    source = _open_source(path, read_side_px(scale))
    source.use_from(first)
    share_sample_range([source], None)
    return source


def _open_source(path: str | Path, side_px: int = IMAGE_SIDE_PX) -> FrameSource:
    """The source of :func:`open_frames`, none of its frames read yet (its first frame used and
    sample range not chosen); images are read up to ``side_px`` a side."""
    text = str(path)
    p = Path(path)
    if not p.exists() and is_glob(text):
        matches = [Path(m) for m in globlib.glob(text, recursive=True)]
        files = _image_files(matches)
        if not files:
            raise InputError(f"{text}: the pattern matches no image files ({' '.join(IMAGE_SUFFIXES)})")
        return ImageFilesSource(p, files, _not_images(matches), side_px)
    if not p.exists():
        kind = file_kind(p)  # a broken link, a looping one
        raise InputError(f"{p}: no such file or folder" if kind == "missing" else
                         f"{p}: is {kind}, not a file or folder")
    if p.is_dir():
        files, others = _folder_files(p)
        if not files:
            raise InputError(f"{p}: folder contains no images ({' '.join(IMAGE_SUFFIXES)}){_images_below_hint(p)}")
        return ImageFilesSource(p, files, others, side_px)
    suffix = p.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        return VideoFileSource(p)
    if suffix in IMAGE_SUFFIXES:
        check_regular(p, "image file")
        return ImageFilesSource(p, [p], side_px=side_px)
    raise InputError(
        f"{p}: unsupported file type {p.suffix!r} (expected a video {' '.join(VIDEO_SUFFIXES)}, "
        "an image folder or a glob pattern)"
    )


def _images_below_hint(folder: Path) -> str:
    """For a folder without images: the ``data/`` subfolder that holds them, as KITTI raw
    (``image_02/data``) and EuRoC (``cam0/data``) keep them, to pass instead; else nothing."""
    data = folder / "data"
    n = sum(1 for c in data.iterdir() if _is_image(c)) if data.is_dir() else 0
    return f"; its data/ subfolder holds {plural(n, 'image')}: pass {data}" if n else ""


def check_stereo_pair(
    left: FrameSource, right: FrameSource, end: int | None = None, end_option: str = "--end"
) -> None:
    """Raise :class:`InputError` unless both views have the same frame size and count.

    Args:
        end: only the frames before this index are used: views of different length
            are accepted when both have them (two cameras seldom stop on the same frame).
        end_option: the option that sets ``end``, named in the error where it helps: not when
            the views' frame numbers part before the end of the shorter (:func:`_numbers_part`).
            A view that decoded fewer frames than its header announces
            (:attr:`FrameSource.announced_frames`) is named beside it: a damaged video, whose frames
            after the lost one would pair with the other view's next, or a header that counts a
            frame too many (an undamaged 240 fps file's duration, rounded, did).
    Raises:
        InputError: views of different length (and ``end`` past the shorter, or None); a view of a
            video that lost frames where nothing places them (:meth:`VideoFileSource.unplaced_losses`)
            beside a view of another length, whatever ``end``: frame k of it is not the other's
            frame k from an unknown frame on; views of different size or frame rate.
    """
    n = min(len(left), len(right))
    if len(left) != len(right):
        sides = (("left", left), ("right", right))
        for (side, view), (other_side, other) in (sides, sides[::-1]):
            video = _video_of(view)
            if video is not None and video.unplaced_losses():
                raise InputError(f"{side} {view.display_path} {video._unplaced_said()}: from there on its frames "
                                 f"would pair with later frames of {other_side} {other.display_path}, with or without "
                                 f"{end_option}")
    if len(left) != len(right) and (end is None or end > n):
        part = _numbers_part(left, right)
        hint = (f"{end_option} {n} uses the frames both have" if part is None else
                f"their file names part at frame {part}, {left.name(part)} and {right.name(part)}: "
                "a frame is missing inside one view")
        short = [f"{side} {v.display_path} decoded {len(v)} of the {v.announced_frames} frames its header announces: "
                 "if one was lost (a damaged file), the frames after it pair with the other view's next"
                 for side, v in (("left", left), ("right", right)) if (v.announced_frames or 0) > len(v)]
        raise InputError(f"left {left.display_path} has {plural(len(left), 'frame')} but right "
                         f"{right.display_path} has {len(right)} ({hint})" + "".join(f"; {t}" for t in short[:1]))
    if left.size != right.size:
        (lh, lw), (rh, rw) = left.size, right.size
        raise InputError(f"left {left.display_path} frames are {lw}x{lh} but right {right.display_path} frames "
                         f"are {rw}x{rh}")
    rates = [v.info.fps if isinstance(v, VideoFileSource) else 0.0 for v in (left, right)]
    if all(r > 0 for r in rates) and abs(rates[0] - rates[1]) > 0.005 * max(rates):
        raise InputError(f"left {left.display_path} runs at {rates[0]:g} fps but right {right.display_path} at "
                         f"{rates[1]:g} fps: "
                         "frame k of one is not frame k of the other")


def _video_of(view: FrameSource) -> VideoFileSource | None:
    """The video whose frames ``view`` is, one to one (a :class:`MappedSource` of it: a half of
    its frames, its frames as grey or rectified); None for other sources."""
    while isinstance(view, MappedSource):
        view = view.inner
    return view if isinstance(view, VideoFileSource) else None
