"""Video files through the ffmpeg binary shipped with ``imageio-ffmpeg``.

* :class:`VideoWriter` writes RGB uint8 frames to an H.264 mp4 (``libx264``,
  ``yuv420p``; ``yuv444p`` for odd sizes kept exact), atomically: a hidden temporary
  file is renamed onto the target when the writer closes without error. ffmpeg's log
  is kept from the terminal and read for the reason of a failure.
* :func:`probe_video` and :func:`read_video_frames` read a video, one frame at a
  time (a video is never loaded whole); :mod:`tcstereo_cli.io.frames` builds
  its video :class:`FrameSource` on them. Both read an AVI by its index
  (:data:`_INPUT_PARAMS`), so that each frame has the time the index gives it: read in file
  order, ffmpeg steps over a damaged chunk and times the frames after it one frame early. The
  frames an AVI announces are the count its header states (:func:`_avi_header_frames`), which a
  finished file cut short afterwards (a partial copy) keeps where ffmpeg's duration of it is a guess (a
  recording stopped before its writer closed it has no count in its header: its duration is used).
"""

from __future__ import annotations

import codecs
import contextlib
import errno
import functools
import os
import re
import signal
import struct
import subprocess
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from tcstereo_cli.errors import InputError, OutputError, TcstereoError
from tcstereo_cli.io.atomic import atomic_path
from tcstereo_cli.io.disparity import check_regular

__all__ = ["MAX_FPS", "MIN_FPS", "VIDEO_SUFFIXES", "VideoInfo", "VideoWriter", "ffmpeg_exe", "ffmpeg_exit",
           "ffmpeg_failure", "probe_video", "read_video_frames"]

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".ts", ".webm")


def _one_line(err: BaseException) -> str:
    """First line of an error (imageio-ffmpeg puts ffmpeg's whole stderr after it)."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    return lines[0] if lines else type(err).__name__


@dataclass(frozen=True)
class VideoInfo:
    """What a video file announces and holds.

    Attributes:
        n_frames: number of decodable frames (counted by ffmpeg).
        fps: frames per second.
        size: ``(H, W)`` of the frames as stored: a display rotation the file asks for (a
            phone held upright) is not applied, as a camera's calibration describes the
            stored pixels.
        announced_frames: the frame count an AVI's own header states (:func:`_avi_header_frames`),
            else ``round(duration * fps)`` from the container header; ``None`` when it gives
            neither, or holds other streams (audio), whose duration may be the longer one. ffmpeg
            gives the duration to 1/100 s, so an undamaged file other than an AVI may announce up
            to :attr:`count_slack` frames more than it holds (a 240 fps mp4 does); an AVI's
            count is exact (:attr:`header_count`), and stays whole when the file is cut (ffmpeg's
            duration of a cut AVI, which lost its index, is guessed from the file's size).
        start_s: the container's start time, seconds (frame ``i`` is at ``start_s + i / fps``).
        rotation_deg: the display rotation the file asks for, degrees (0: none).
        decode_errors: the first distinct errors ffmpeg reported while decoding (a damaged
            frame, a cut file); empty for a clean file.
        times: each frame's presentation time from ``start_s``, seconds (a variable-rate
            video's gaps show here); empty when ffmpeg did not report them.
        sizes: ``(H, W)`` of each decoded frame as stored (a stream can change size mid-way);
            empty when not reported.
        pix_fmt: the stream's pixel format as ffmpeg names it (``yuv420p``, ``gray16le``).
        demuxed_frames: the stream's packets (one a frame) that ffmpeg read from the file, or
            ``None`` when it did not say: more than :attr:`n_frames` when some did not decode (each
            such frame leaves a gap in :attr:`times`, or was among the last); fewer than
            :attr:`announced_frames` when the file lost some (an AVI damaged without its index, whose
            frames after the loss are timed one frame early).
        header_count: whether :attr:`announced_frames` is the frame count an AVI's header states,
            not one read from a rounded duration.
    """

    n_frames: int
    fps: float
    size: tuple[int, int]
    announced_frames: int | None
    start_s: float = 0.0
    rotation_deg: float = 0.0
    decode_errors: tuple[str, ...] = ()
    times: tuple[float, ...] = ()
    sizes: tuple[tuple[int, int], ...] = ()
    pix_fmt: str = ""
    demuxed_frames: int | None = None
    header_count: bool = False

    @property
    def wide(self) -> bool:
        """Whether its samples are 16-bit words that need not use all 16 bits (``gray16``,
        ``rgb48``, the planar ``gbrp16`` FFV1 stores ``rgb48`` as, 16-bit planar YUV, ...):
        ffmpeg would keep their top 8 bits, so a camera's 10- or 12-bit samples would come out
        dark. Such a video is read as ``rgb48le`` and ranged as 16-bit images are. Formats that
        state their depth (``yuv420p10le``, ``gray12le``, ``gbrp12le``) are scaled by ffmpeg and
        are not wide."""
        return _WIDE_PIX_FMT.fullmatch(self.pix_fmt) is not None

    @property
    def count_slack(self) -> int:
        """How many frames :attr:`announced_frames` may count beyond the frames of an undamaged
        file: the duration it is read from is rounded to 1/100 s, ``0.005 * fps`` frames either
        way, so 0 up to 99 fps, 1 from 100 fps (a 4-frame 240 fps mp4 lasts 0.0167 s, given as
        0.02 s: 4.8 frames, announced as 5). 0 for an AVI's header count (:attr:`header_count`),
        which is not rounded."""
        if self.header_count:
            return 0
        return int(0.005 * self.fps + 0.5) if self.fps > 0 else 0


#: pixel formats of 16-bit words of unstated sample depth: packed (``rgb48le``) and planar
#: (``gbrp16le``, ``gbrap16le``) RGB, grey, and planar YUV (``yuv444p16le``, ``yuva420p16le``),
#: whose conversion to ``rgb48le`` keeps the samples' scale
_WIDE_PIX_FMT = re.compile(r"(gray16|ya16|rgb48|bgr48|rgba64|bgra64|gbra?p16|yuva?4[0-4][0-4]p16)(le|be)")


#: the oldest ffmpeg that takes the options used here (``-fps_mode``: 5.1)
MIN_FFMPEG = (5, 1)


@functools.cache
def ffmpeg_exe() -> str:
    """The ffmpeg binary ``imageio-ffmpeg`` finds (its own, or ``IMAGEIO_FFMPEG_EXE``), checked to
    run and to be :data:`MIN_FFMPEG` or newer (a build named by its git revision is taken).

    Raises:
        TcstereoError: none found, it does not run, or it is too old; one line saying what to do.
    """
    import imageio_ffmpeg

    try:
        exe = imageio_ffmpeg.get_ffmpeg_exe()
        version = imageio_ffmpeg.get_ffmpeg_version()
    except (OSError, RuntimeError, subprocess.SubprocessError) as err:
        raise TcstereoError(f"no working ffmpeg for video ({_one_line(err)}); reinstall imageio-ffmpeg, "
                            "which ships one, or point IMAGEIO_FFMPEG_EXE at ffmpeg 5.1 or newer") from None
    found = re.match(r"n?(\d+)\.(\d+)", version)
    if found is not None and tuple(map(int, found.groups())) < MIN_FFMPEG:
        raise TcstereoError(f"{exe} is ffmpeg {version}; video needs ffmpeg {MIN_FFMPEG[0]}.{MIN_FFMPEG[1]} or newer "
                            "(pip install -U imageio-ffmpeg ships one; or set IMAGEIO_FFMPEG_EXE)")
    return exe


#: ffmpeg reads the stored pixels (its default turns frames by the file's display rotation), and an
#: AVI by its index (``sortdts``, which only the AVI demuxer reads): read in file order, as it is by
#: default, a chunk whose header is damaged is stepped over and the frames after it are numbered,
#: and timed, one frame early, so frame k of the file came out as frame k - 1 of the video and paired
#: with the other view's k - 1 without a word. By the index each frame keeps its place: a damaged
#: frame still decodes, or leaves a gap in the frame times by which the views are paired. An AVI
#: without an index (cut off before it) is read in file order, and a frame lost in it is named
#: where the views are paired (:func:`tcstereo_cli.io.frames.check_stereo_pair`).
_INPUT_PARAMS = ["-noautorotate", "-fflags", "+sortdts"]
_MAX_ERRORS = 3  # distinct decoding errors kept


def _ffmpeg_path(path: Path) -> str:
    """``path`` as ffmpeg is to take it: absolute, so that a relative name is neither an option
    (``-v/clip.mp4``) nor a protocol (``a:b/clip.mp4``, ``Protocol not found``)."""
    return str(path.absolute())


def _open_reader(path: Path, wide: bool = False) -> tuple[Any, dict[str, Any]]:
    """ffmpeg's frames of ``path`` as ``rgb24`` bytes, or ``rgb48le`` when ``wide``, and its metadata."""
    import imageio_ffmpeg

    check_regular(path, "video file")  # ffmpeg would wait for a FIFO's writer, and read /dev/zero for ever
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the video file is empty")
    ffmpeg_exe()
    # passthrough: each decoded frame once; ffmpeg's default for a pipe duplicates frames to fill
    # the gaps of a variable-rate video, so frame k would not be the k-th recorded one
    gen = imageio_ffmpeg.read_frames(_ffmpeg_path(path), pix_fmt="rgb48le" if wide else "rgb24", bpp=6 if wide else 3,
                                     input_params=_INPUT_PARAMS, output_params=["-fps_mode", "passthrough"])
    try:
        meta = next(gen)
    except (OSError, RuntimeError, StopIteration) as err:
        gen.close()
        raise InputError(f"{path}: {_unreadable(err, path)}") from None
    return gen, meta


def _unreadable(err: BaseException, path: Path) -> str:
    """Why ffmpeg could not open the video ``path``, from imageio-ffmpeg's error (ffmpeg's log follows
    its first line): the file holds no video stream (an audio file), is no video file at all
    (:func:`_not_a_video`), or that first line (for an MP4 without its index, ``moov``, imageio-ffmpeg's
    explanation that the recording was interrupted)."""
    log = str(err)
    kinds = re.findall(r"^\s*Stream #\d+:\d+\S*: (\w+):", log, flags=re.MULTILINE)
    if kinds and "Video" not in kinds:
        return f"the file holds no video stream, only {' and '.join(dict.fromkeys(k.lower() for k in kinds))}"
    holds = _not_a_video(path, "moov atom not found" in log or path.suffix.lower() in _MP4_SUFFIXES)
    if holds is not None:
        return f"cannot read video: not a video file ({holds})"
    return f"cannot read video ({_one_line(err)})"


#: bytes read from the start of a file ffmpeg cannot open, to tell what it holds (:func:`_not_a_video`)
_HEAD_BYTES = 512
#: the names of ISO-BMFF (MP4) and QuickTime files; ``.m4v`` is also ffmpeg's raw MPEG-4 video, which has no boxes
_MP4_SUFFIXES = (".mp4", ".mov")
#: the boxes an ISO-BMFF file (MP4, ``ftyp`` first) or a QuickTime one (older files start with another
#: top-level atom) can begin with
_BMFF_FIRST_BOXES = frozenset((b"ftyp", b"styp", b"moov", b"mdat", b"free", b"skip", b"wide", b"pnot", b"uuid"))


def _not_a_video(path: Path, as_mp4: bool) -> str | None:
    """What a file ffmpeg cannot open holds instead of a video, told from its first
    :data:`_HEAD_BYTES`: text (``it holds text, beginning ...``), or, for a file named or taken as an
    MP4 / QuickTime file (``as_mp4``: :data:`_MP4_SUFFIXES`, or ffmpeg found no ``moov`` in it), bytes
    that are no box of one (:data:`_BMFF_FIRST_BOXES`). None for a file that may be a damaged video:
    an MP4 that starts with its ``ftyp`` box and lacks its index is a recording cut off before the
    index was written, which imageio-ffmpeg explains."""
    try:
        with path.open("rb") as f:
            head = f.read(_HEAD_BYTES)
    except OSError:
        return None
    text = _text_start(head)
    if text is not None:
        return f"it holds text, beginning {text!r}" if text else "it holds only blank text"
    if not as_mp4:
        return None
    size = struct.unpack(">I", head[:4])[0] if len(head) >= 8 else None
    if size is not None and head[4:8] in _BMFF_FIRST_BOXES and (size in (0, 1) or size >= 8):
        return None
    if not head.strip(b"\0"):
        return f"its first {len(head)} bytes are zero, where an MP4 starts with its ftyp box"
    return "no MP4 / QuickTime box at its start, where an MP4 starts with its ftyp box"


def _text_start(head: bytes) -> str | None:
    """The first line of ``head`` (at most 40 characters; ``""`` where it is blank) where it is text:
    UTF-8 (a character cut at its end aside) of printable characters and white space; else None."""
    try:
        text = codecs.getincrementaldecoder("utf-8-sig")().decode(head, final=False)
    except UnicodeDecodeError:
        return None
    if not text or not all(c.isprintable() or c in "\t\n\r\f\v" for c in text):
        return None
    lines = text.strip().splitlines()
    return lines[0].strip()[:40] if lines else ""


@dataclass(frozen=True)
class _Scan:
    """What decoding the whole video stream once says (:func:`_scan`)."""

    n_frames: int
    start_s: float
    rotation_deg: float
    other_streams: bool
    errors: tuple[str, ...]
    times: tuple[float, ...]
    sizes: tuple[tuple[int, int], ...]
    pix_fmt: str
    packets: int | None


_FRAME_LINE = re.compile(r"\bn:\s*\d+\s+pts:\s*-?\d+\s+pts_time:(\S+).*?\ss:(\d+)x(\d+)\s")
#: ffmpeg's count (at ``verbose``) of the packets it read of the stream decoded
_PACKETS_LINE = re.compile(r"Input stream #\d+:\d+ \(video\): (\d+) packets read")


def _scan(path: Path) -> _Scan:
    """Decode the first video stream once (``ffmpeg -f null``, through ``showinfo``) and read its
    log, each line tagged with its level: the frame count, each frame's time and size, the start
    time, the display rotation, whether other streams exist, the errors the decoder reported, and
    the packets read (``verbose``).

    Raises:
        InputError: ffmpeg fails, or reports no frame count.
    """
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-loglevel", "level+verbose", *_INPUT_PARAMS,
           "-i", _ffmpeg_path(path), "-map", "0:v:0", "-vf", "showinfo", "-fps_mode", "passthrough", "-f", "null", "-"]
    done = subprocess.run(cmd, capture_output=True, text=True, errors="replace")
    lines = done.stderr.splitlines()
    errors = list(dict.fromkeys(
        re.sub(r"^(\[[^]]* @ [^]]*\] )+", "", ln).split("] ", 1)[-1].strip()
        for ln in lines if "[error] " in ln or "[fatal] " in ln
    ))
    counts = re.findall(r"frame=\s*(\d+)", done.stderr)
    if done.returncode != 0 or not counts:
        raise InputError(f"{path}: cannot count video frames ({errors[0] if errors else 'ffmpeg failed'})")
    shown = [m.groups() for m in map(_FRAME_LINE.search, lines) if m is not None]
    start = re.search(r"Duration: [^,]*, start: (-?[\d.]+)", done.stderr)
    rotation = re.search(r"rotation of (-?[\d.]+) degrees", done.stderr)
    # "Video: h264 (High), 1 reference frame (avc1 / 0x31637661), yuv420p(...)": verbose names the references
    pix_fmt = re.search(r"Stream #\d+:\d+\S*: Video: [^,]+, (?:\d+ reference frames?[^,]*, )?(\w+)", done.stderr)
    packets = [int(k) for k in _PACKETS_LINE.findall(done.stderr)]  # the mapped stream's; 0 for others
    return _Scan(
        n_frames=int(counts[-1]),
        start_s=float(start.group(1)) if start else 0.0,
        rotation_deg=float(rotation.group(1)) if rotation else 0.0,
        other_streams=any(re.search(r"Stream #\d+:\d+.*: (Audio|Subtitle|Data|Attachment):", ln) for ln in lines),
        errors=tuple(errors[:_MAX_ERRORS]),
        times=tuple(float(t) for t, _, _ in shown),
        sizes=tuple((int(h), int(w)) for _, w, h in shown),
        pix_fmt=pix_fmt.group(1) if pix_fmt else "",
        packets=max(packets) if packets else None,
    )


#: bytes read from the start of an AVI for its header (:func:`_avi_header_frames`): the main and
#: stream headers, with the room writers keep in them for an OpenDML index, take a few KB
_AVI_HEAD_BYTES = 64 * 1024


def _riff_chunks(data: bytes, start: int, stop: int) -> Iterator[tuple[bytes, int, int]]:
    """The chunks of a RIFF list held in ``data[start:stop]``: ``(id, first byte, end)`` of each
    one's data (a ``LIST``'s data starts with its type). The walk stops at a chunk that does not
    fit whole, after yielding it with its end past ``stop`` (a caller doubts it, or stops there)."""
    at = start
    while at + 8 <= stop:
        fourcc, size = data[at:at + 4], struct.unpack_from("<I", data, at + 4)[0]
        end = at + 8 + size
        yield fourcc, at + 8, end
        if end > stop:
            return
        at = end + (size & 1)  # chunks are padded to an even length


def _avi_header_frames(path: Path) -> int | None:
    """The frame count the header of an AVI file (a RIFF ``AVI `` form) states, read from its first
    :data:`_AVI_HEAD_BYTES`: the length (``dwLength``) of its first video stream's header (``strh``
    of type ``vids``), which an OpenDML file (over 1 GB) keeps for the whole file where the main
    header's ``dwTotalFrames`` (``avih``) counts only its first RIFF chunk's frames. A cut file
    keeps it (a finished file cut short afterwards, a partial copy): ffmpeg, without the index written
    last, guesses the duration from the file's size. A writer fills the counts in as it closes the file,
    so a recording stopped before that has 0 there, and gets ``None``.

    ``None`` for a file that is no AVI, and for any doubt about its header: one cut short or whose
    chunks overrun it, no main or video stream header, a length of 0 (a writer that never came back
    to fill it in) or below the main header's count, no frame rate, or an OpenDML count (``dmlh``)
    that differs from the length.
    """
    try:
        with path.open("rb") as f:
            head = f.read(_AVI_HEAD_BYTES)
    except OSError:
        return None
    if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
        return None
    hdrl = next(((a, e) for fourcc, a, e in _riff_chunks(head, 12, len(head))
                 if fourcc == b"LIST" and head[a:a + 4] == b"hdrl"), None)
    if hdrl is None or hdrl[1] > len(head):
        return None
    first_riff = length = rate = dml = None
    for fourcc, a, e in _riff_chunks(head, hdrl[0] + 4, hdrl[1]):
        if e > hdrl[1]:
            return None  # a chunk overruns the header list
        kind = head[a:a + 4] if fourcc == b"LIST" else b""
        if fourcc == b"avih" and e - a >= 56 and first_riff is None:
            first_riff = struct.unpack_from("<I", head, a + 16)[0]
        elif kind == b"strl" and length is None:
            strh = next(((sa, se) for sub, sa, se in _riff_chunks(head, a + 4, e) if sub == b"strh"), None)
            if strh is None or strh[1] > e or strh[1] - strh[0] < 48:
                return None
            if head[strh[0]:strh[0] + 4] == b"vids":
                scale, rate, _start, length = struct.unpack_from("<4I", head, strh[0] + 20)
                rate = rate if scale > 0 else 0
        elif kind == b"odml":
            dmlh = next(((sa, se) for sub, sa, se in _riff_chunks(head, a + 4, e) if sub == b"dmlh"), None)
            if dmlh is not None and dmlh[1] <= e and dmlh[1] - dmlh[0] >= 4:
                dml = struct.unpack_from("<I", head, dmlh[0])[0]
    if first_riff is None or not length or not rate or length < first_riff or dml not in (None, 0, length):
        return None
    return length


def probe_video(path: str | Path) -> VideoInfo:
    """Frame count, rate, size and the rest of :class:`VideoInfo` of a video (decodes it once
    to count frames exactly; an AVI's announced frames are its header's count).

    Raises:
        InputError: missing or unreadable file, one that is no regular file (a FIFO, a device), or
            a video with no frames.
    """
    p = Path(path)
    gen, meta = _open_reader(p)
    gen.close()
    scan = _scan(p)
    fps = float(meta.get("fps") or 0.0)
    w, h = meta["size"]
    duration = meta.get("duration")
    announced = None if scan.other_streams else _avi_header_frames(p)
    from_header = announced is not None
    if announced is None and duration and fps > 0 and not scan.other_streams:
        announced = int(round(float(duration) * fps))
    if scan.n_frames <= 0:
        raise InputError(f"{p}: video contains no frames")
    rotation = scan.rotation_deg % 360.0
    return VideoInfo(n_frames=scan.n_frames, fps=fps, size=(int(h), int(w)), announced_frames=announced,
                     start_s=scan.start_s, rotation_deg=0.0 if rotation in (0.0, 360.0) else rotation,
                     decode_errors=scan.errors, times=scan.times, sizes=scan.sizes, pix_fmt=scan.pix_fmt,
                     demuxed_frames=scan.packets, header_count=from_header)


def read_video_frames(path: str | Path, wide: bool = False) -> Iterator[np.ndarray]:
    """Yield the frames of a video one at a time, ``[H, W, 3]`` RGB: uint8, or the 16-bit words
    as uint16 when ``wide`` (:attr:`VideoInfo.wide`).

    The ffmpeg process is stopped when the generator is closed or dropped.

    Raises:
        InputError: missing or unreadable file, or a decoding failure.
    """
    p = Path(path)
    gen, meta = _open_reader(p, wide)
    w, h = meta["size"]
    dtype = np.dtype("<u2" if wide else np.uint8)
    size = w * h * 3 * dtype.itemsize
    try:
        for buf in gen:
            if len(buf) != size:
                raise InputError(f"{p}: incomplete frame from ffmpeg ({len(buf)} of {size} bytes)")
            yield np.frombuffer(buf, dtype=dtype).reshape(h, w, 3).astype(dtype.newbyteorder("="))
    except (OSError, RuntimeError) as err:
        raise InputError(f"{p}: cannot decode video ({_one_line(err)})") from None
    finally:
        gen.close()


#: seconds an aborted writer waits for the ffmpeg it stopped to exit (it then deletes the temporary)
_STOP_S = 10.0
#: what ffmpeg says at these levels is what stopped it
_FAILED_LINE = re.compile(r"\[(error|fatal|panic)\] (.*)")
_OS_REASONS = frozenset(filter(None, (os.strerror(code) for code in errno.errorcode)))


def ffmpeg_failure(log: str) -> str | None:
    """The reason in ffmpeg's log (``-loglevel level+...``) of a failure, or ``None`` when it
    logged no error: the system's reason where a line ends in one (``Error opening output files:
    Read-only file system`` gives ``Read-only file system``), else its last error line."""
    failed = [m.group(2).strip() for m in map(_FAILED_LINE.search, log.splitlines()) if m is not None]
    for line in failed:
        reason = line.rsplit(": ", 1)[-1].rstrip(".")
        if reason in _OS_REASONS:
            return reason
    return failed[-1] if failed else None


def ffmpeg_exit(code: int) -> str:
    """How an ffmpeg that failed ended, from its exit ``code``: ``ffmpeg exited with status 1``, or
    for a negative one (:mod:`subprocess`'s end by a signal) the signal, by name and meaning:
    ``ffmpeg was killed by SIGXFSZ (file size limit exceeded)``."""
    if code >= 0:
        return f"ffmpeg exited with status {code}"
    try:
        sig = signal.Signals(-code)
    except ValueError:
        return f"ffmpeg was killed by signal {-code}"
    meaning = signal.strsignal(sig) or ""
    return f"ffmpeg was killed by {sig.name}" + (f" ({meaning[:1].lower()}{meaning[1:]})" if meaning else "")


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM off while a child process starts, then deliver them.

    A Ctrl-C (or a SIGTERM taken as one) raised between the fork and the moment ``Popen`` returns
    would lose the child's id, so nothing could stop the ffmpeg that goes on to write its file.
    Only the main thread handles signals; elsewhere nothing is held.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    kept = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        for signum in kept:
            signal.signal(signum, lambda signum, frame: held.append(signum))
        yield
    finally:
        for signum, handler in kept.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        for signum in dict.fromkeys(held):
            signal.raise_signal(signum)  # now handled as it would have been


class _Encoder:
    """One ffmpeg process encoding the raw frames it reads from its stdin.

    Its log goes to an unnamed temporary file, read for the reason of a failure and shown nowhere.
    It runs in its own session, so a Ctrl-C at the terminal reaches only this process, which then
    stops it (:meth:`kill`) and waits for it to exit before the temporary video is deleted: an
    ffmpeg still starting would otherwise create the file after that.
    """

    def __init__(self) -> None:
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None

    def start(self, cmd: list[str]) -> None:
        """Start ``cmd``; a Ctrl-C or SIGTERM while it starts comes once :meth:`kill` can stop it."""
        self._log = tempfile.TemporaryFile()
        with _signals_held():
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log,
                                          start_new_session=True)

    def send(self, frame: np.ndarray) -> None:
        """Write one frame's bytes to ffmpeg (``BrokenPipeError`` once it has stopped)."""
        assert self._proc is not None and self._proc.stdin is not None
        self._proc.stdin.write(memoryview(frame).cast("B"))

    def close(self) -> None:
        """Let ffmpeg finish the file and exit.

        Raises:
            RuntimeError: ffmpeg failed; the message is its reason (:func:`ffmpeg_failure`).
        """
        assert self._proc is not None and self._proc.stdin is not None
        try:
            self._proc.stdin.close()  # flushed: ffmpeg encodes what it holds and exits
        except BrokenPipeError:
            pass  # ffmpeg stopped already: its exit status says whether it failed
        code = self._proc.wait()
        if code != 0:
            raise RuntimeError(self.reason(wait=False) or ffmpeg_exit(code))
        self._close_log()

    def reason(self, wait: bool = True) -> str | None:
        """Why ffmpeg failed: the signal that ended it (:func:`ffmpeg_exit`: a file size limit's
        ``SIGXFSZ``), else the reason in its log (:func:`ffmpeg_failure`; ``None`` when it logged no
        error). With ``wait``, once it has exited (at most :data:`_STOP_S`), as a broken pipe comes
        before its last words."""
        if self._proc is not None and wait:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(_STOP_S)
        code = None if self._proc is None else self._proc.poll()
        if code is not None and code < 0:
            return ffmpeg_exit(code)
        if self._log is None:
            return None
        self._log.seek(0)
        return ffmpeg_failure(self._log.read().decode("utf-8", "replace"))

    def kill(self) -> None:
        """Stop ffmpeg and wait (at most :data:`_STOP_S`) until it has exited."""
        proc = self._proc
        if proc is not None:
            with contextlib.suppress(OSError):
                proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(_STOP_S)
            if proc.stdin is not None:
                with contextlib.suppress(OSError):
                    proc.stdin.close()
        self._close_log()

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


#: the slowest frame rate a video is written at when one is asked for (``export-video --fps``): a
#: frame each 1000 s; ffmpeg's MP4 muxer fails from about 1e-5 fps
MIN_FPS = 0.001
#: the frame rates a video is written at when one is asked for lie below this: ffmpeg gives a rate
#: of whole thousands as ``1k fps``, which :func:`probe_video` reads back as 0 fps, and a preview
#: shown faster than a thousand frames a second is a typo (``--fps 1e9`` wrote a "1001k fps" file)
MAX_FPS = 1000.0


class VideoWriter:
    """Write RGB uint8 frames to an mp4 file (H.264, yuv420p), atomically.

    The frame size is fixed by the first frame. yuv420p needs even sizes, so
    frames with an odd height or width get their last row / column repeated
    once at the bottom / right (a copy, not black, so chroma subsampling does
    not bleed a dark edge into the picture); with ``exact_size`` they are kept
    as they are and encoded as yuv444p instead (H.264 High 4:4:4, which fewer
    players show, but which reads back at the frames' size). Nothing appears at ``path`` until :meth:`close` (or the
    end of the ``with`` block) succeeds; on an exception the partial file is
    removed. A writer given no frames writes no file. The file's index (``moov``) comes before
    its frames (``mdat``), so that it plays on the web while it downloads. What ffmpeg logs is
    shown nowhere: a failure is an :class:`OutputError` naming its reason.

    Example:
        >>> with VideoWriter(out_dir / "disparity.mp4", fps=10) as vw:  # doctest: +SKIP
        ...     for frame in frames:
        ...         vw.write(frame)

    Args:
        path: target ``.mp4`` file.
        fps: frame rate.
        quality: libx264 quality on imageio-ffmpeg's 0 (worst) .. 10 (best) scale.
        exact_size: encode frames of an odd size as they are (yuv444p), not padded.
    """

    def __init__(self, path: str | Path, fps: float = 10, quality: float = 8, exact_size: bool = False) -> None:
        if fps <= 0:
            raise ValueError(f"VideoWriter: fps must be positive, got {fps}")
        if not 0 <= quality <= 10:
            raise ValueError(f"VideoWriter: quality must be in [0, 10], got {quality}")
        self.path = Path(path)
        self.fps = float(fps)
        self.quality = float(quality)
        self.exact_size = exact_size
        self.n_written = 0
        self._size: tuple[int, int] | None = None  # (H, W) of the frames given
        self._pad = (0, 0)  # rows, columns added to each frame
        self._stack = contextlib.ExitStack()
        self._gen: Any = None  # the _Encoder
        self._tmp: Path | None = None  # the temporary file ffmpeg writes
        self._closed = False

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort(exc_type, exc, tb)

    def _command(self, tmp: Path, h: int, w: int) -> list[str]:
        """ffmpeg's command line: the options ``imageio_ffmpeg.write_frames`` gives, ``-movflags
        +faststart`` (the index, ``moov``, before the frames, ``mdat``, so that a browser plays the
        file while it downloads), its log tagged with levels, and the temporary as an absolute path
        (:func:`_ffmpeg_path`: ``-o -out`` was taken for an option)."""
        odd = bool(h % 2 or w % 2)
        pix_fmt = "yuv444p" if odd and self.exact_size else "yuv420p"
        self._pad = (0, 0) if pix_fmt == "yuv444p" else (h % 2, w % 2)
        fps = Fraction(self.fps).limit_denominator()
        return [ffmpeg_exe(), "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{w + self._pad[1]}x{h + self._pad[0]}",
                "-pix_fmt", "rgb24", "-r", str(fps), "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", pix_fmt,
                "-crf", str(int((1 - self.quality / 10.0) * 51)), "-movflags", "+faststart",
                "-loglevel", "level+warning", _ffmpeg_path(tmp)]

    def _start(self, h: int, w: int) -> None:
        ffmpeg_exe()
        tmp = self._tmp = self._stack.enter_context(atomic_path(self.path, ".mp4"))
        self._gen = _Encoder()
        try:
            self._gen.start(self._command(tmp, h, w))
        except OSError as err:
            self._abort(type(err), err, err.__traceback__)
            raise OutputError(f"cannot write {self.path}: cannot start ffmpeg ({_one_line(err)})") from None

    def write(self, frame: np.ndarray) -> None:
        """Append one frame, ``[H, W, 3]`` uint8 RGB (same size as the first frame)."""
        if self._closed:
            raise ValueError(f"VideoWriter: {self.path} is already closed")
        f = np.asarray(frame)
        if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
            raise ValueError(f"VideoWriter: expected an [H, W, 3] uint8 frame, got {list(f.shape)} {f.dtype}")
        h, w = f.shape[:2]
        if self._size is None:
            self._size = (h, w)
            self._start(h, w)
        elif self._size != (h, w):
            raise ValueError(
                f"VideoWriter: frame {self.n_written} is {h}x{w}, the first frame was {self._size[0]}x{self._size[1]}"
            )
        if self._pad != (0, 0):
            f = np.pad(f, ((0, self._pad[0]), (0, self._pad[1]), (0, 0)), mode="edge")
        try:
            self._gen.send(np.ascontiguousarray(f))
        except OSError as err:  # a broken pipe: ffmpeg stopped, and its log says why
            reason = self._why(err)
            self._abort(type(err), err, err.__traceback__)
            raise OutputError(f"cannot write {self.path}: {reason}") from None
        self.n_written += 1

    def _why(self, err: BaseException) -> str:
        """What stopped ffmpeg: the reason it logged, a full disk (its pipe then breaks), or the
        error's first line."""
        import shutil

        reason = getattr(self._gen, "reason", None)
        if reason is not None and (said := reason()) is not None:
            return said
        try:
            if shutil.disk_usage(self.path.parent).free < 1 << 20:
                return "No space left on device"
        except OSError:
            pass
        return _one_line(err)

    def close(self) -> None:
        """Finish the file and move it into place (no file if no frame was written)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._gen is not None:
                self._gen.close()  # ffmpeg flushes and exits
                self._check_finished()
        except BaseException as err:  # an interrupted finish, too, stops ffmpeg and removes the temporary
            reason = self._why(err) if isinstance(err, (OSError, RuntimeError)) else ""
            self._abort(type(err), err, err.__traceback__)
            if reason:
                raise OutputError(f"cannot write {self.path}: {reason}") from None
            raise
        self._stack.close()

    def _check_finished(self) -> None:
        """Raise :class:`OutputError` unless the temporary file opens as a video: ffmpeg does not
        report a failed finish (a full disk cuts the index an mp4 writes last) to the pipe."""
        if self._tmp is None:
            return
        try:
            gen, _ = _open_reader(self._tmp)
            gen.close()
        except InputError as err:
            raise OutputError(f"cannot write {self.path}: ffmpeg did not finish the file ({self._why(err)})") from None

    def _abort(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        """Stop ffmpeg, wait for it to exit (bounded), and delete the temporary file; the target
        is not touched."""
        self._closed = True
        try:
            if self._gen is not None:
                with contextlib.suppress(Exception):
                    self._gen.kill()
                self._gen = None
        finally:  # a second Ctrl-C during the wait still removes the temporary
            with contextlib.suppress(Exception):
                self._stack.__exit__(exc_type, exc, tb)
