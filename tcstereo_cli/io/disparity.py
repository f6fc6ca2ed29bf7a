"""Disparity, depth and point-cloud files.

* **KITTI PNG**: uint16 ``round(d * 256)``, ``0`` = invalid. Valid disparities
  are clamped to ``[1, 65535] / 256`` so a tiny positive value stays valid and a
  huge one saturates at 255.996 px.
* **NPY**: float32 ``[H, W]`` disparity in pixels, ``0`` = invalid.
* **PFM**: ``Pf`` (one channel) / ``PF`` (three), header ``W H`` and a scale
  whose sign gives the byte order (negative = little endian); rows are stored
  bottom to top.
* **Depth**: float32 ``.npy`` metres and uint16 ``.png`` millimetres
  (``0`` = invalid, and in the PNG also farther than 65.535 m).
* **PLY**: binary little-endian, float32 ``x y z`` (+ uint8 ``red green blue``); :func:`read_ply`
  reads such files back, whatever order their properties are in.

Every file is written atomically (:mod:`tcstereo_cli.io.atomic`). Files are read only when they
are regular files (:func:`open_regular`: a FIFO would block the read, ``/dev/zero`` never end
it), and a ``.npy`` only when its header's array fits in the file (:func:`read_npy`).
"""

from __future__ import annotations

import errno
import math
import os
import re
import stat
import struct
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.io.atomic import atomic_dump, atomic_write
from tcstereo_cli.wording import inflect, plural

__all__ = [
    "DEPTH_FILES",
    "DISPARITY_FORMATS",
    "KITTI_PNG_MAX",
    "check_regular",
    "depth_folder_refusal",
    "disparity_of",
    "file_kind",
    "frame_number",
    "kitti_png_clip_warning",
    "list_frame_files",
    "no_frame_files",
    "open_regular",
    "png_damage",
    "png_size",
    "read_disparity",
    "read_stored_disparity",
    "read_disparity_png",
    "read_npy",
    "read_pfm",
    "read_ply",
    "read_regular",
    "refuse_a_depth_folder",
    "sequence_disparity_folder",
    "write_depth",
    "write_disparity",
    "write_disparity_png",
    "write_npy",
    "write_pfm",
    "write_ply",
    "write_png",
]

DISPARITY_FORMATS = ("png", "npy", "pfm")
KITTI_SCALE = 256.0
#: the largest disparity a KITTI PNG holds, px (65535 / 256); larger ones are stored as this
KITTI_PNG_MAX = 65535 / KITTI_SCALE
_PREFERENCE = (".npy", ".pfm", ".png")  # most precise first
_TRAILING_INT = re.compile(r"(\d+)$")
_KITTI_STEM = re.compile(r"^(\d+)_1[01]$")  # KITTI 2012 / 2015: 000012_10 is frame 12 (its first image)
_NPY_MAGIC = b"\x93NUMPY"  # how every .npy file begins
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"  # how every PNG file begins


def _mode_kind(mode: int) -> str:
    """What a file of stat ``mode`` is, for a message: ``"file"`` (regular), else ``"a folder"``,
    ``"a FIFO"``, ``"a character device"`` (``/dev/zero``), ``"a block device"``, ``"a socket"``,
    ``"a special file"``."""
    if stat.S_ISREG(mode):
        return "file"
    for test, kind in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "a special file"


def file_kind(path: str | Path) -> str:
    """What ``path`` is, links followed: ``"file"`` (a regular file), ``"missing"`` (nothing of that
    name), ``"inaccessible (Permission denied)"`` (it cannot be looked at), or, for a message
    (``f"{path}: is {kind}"``), ``"a folder"``, ``"a FIFO"``, ``"a character device"``, ``"a block
    device"``, ``"a socket"``, ``"a broken symbolic link (to gone.png)"``, ``"a looping symbolic
    link (to 000009.png)"``."""
    try:
        return _mode_kind(os.stat(path).st_mode)
    except OSError as err:
        try:
            target = os.readlink(path)
        except OSError:  # not a link: nothing there, or a folder on the way that cannot be searched
            missing = isinstance(err, (FileNotFoundError, NotADirectoryError))
            return "missing" if missing else f"inaccessible ({err.strerror or err})"
        link = "a looping symbolic link" if err.errno == errno.ELOOP else "a broken symbolic link"
        return f"{link} (to {target})"


def _a(what: str) -> str:
    """``what`` with its indefinite article (``an image``, ``a video file``)."""
    return f"{'an' if what[:1] in 'aeiou' else 'a'} {what}"


def _refusal(path: Path, kind: str, what: str, tag: str) -> InputError:
    """The error for ``path``, of :func:`file_kind` ``kind`` (not ``"file"``), read as ``what``."""
    if kind == "missing":
        return InputError(f"{path}: {what} not found{tag}")
    if kind.startswith("inaccessible ("):
        return InputError(f"{path}: cannot read {what}{tag}: {kind[len('inaccessible ('):-1]}")
    return InputError(f"{path}: is {kind}, not {_a(what)}{tag}")


def check_regular(path: str | Path, what: str, tag: str = "") -> None:
    """Refuse ``path`` unless it is a regular file (links followed): a FIFO would block a read
    until a writer came, ``/dev/zero`` never end one.

    Args:
        what: the file's kind for messages (``"video file"``, ``"image"``).
        tag: added after ``what`` (``" (frame 3)"``).
    Raises:
        InputError: ``a.mp4: video file not found``, ``a.mp4: is a FIFO, not a video file``,
            ``a.mp4: is a broken symbolic link (to gone.mp4), not a video file``.
    """
    kind = file_kind(path)
    if kind != "file":
        raise _refusal(Path(path), kind, what, tag)


def open_regular(path: str | Path, what: str, tag: str = "") -> BinaryIO:
    """``path`` opened for binary reading, once it is known to be a regular file (links followed).

    A FIFO is opened without waiting for a writer, and refused, as :func:`check_regular` does;
    but with one open and one ``fstat`` of it, no look-up by name (a folder of thousands of maps
    is read at one open each).

    Raises:
        InputError: what :func:`check_regular` raises; ``d.npy: cannot read disparity file:
            Permission denied``.
    """
    p = Path(path)
    nonblocking = getattr(os, "O_NONBLOCK", 0)  # a FIFO opens at once; a regular file reads as without it
    try:
        f = open(p, "rb", opener=lambda name, flags: os.open(name, flags | nonblocking))  # noqa: SIM115
    except OSError as err:
        check_regular(p, what, tag)
        raise InputError(f"{p}: cannot read {what}{tag}: {err.strerror or err}") from None
    kind = _mode_kind(os.fstat(f.fileno()).st_mode)
    if kind != "file":
        f.close()
        raise _refusal(p, kind, what, tag)
    return f


def read_regular(path: str | Path, what: str, tag: str = "") -> bytes:
    """The bytes of the regular file ``path`` (:func:`open_regular`, whose errors it raises)."""
    with open_regular(path, what, tag) as f:
        try:
            return f.read()
        except OSError as err:
            raise InputError(f"{path}: cannot read {what}{tag}: {err.strerror or err}") from None


def png_size(data: bytes) -> tuple[int, int] | None:
    """``(H, W)`` of a PNG from its header (the IHDR chunk), nothing decoded; None when ``data`` is
    not PNG (or too short to say)."""
    if not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR" or len(data) < 24:
        return None
    w, h = struct.unpack(">II", data[16:24])
    return h, w


def png_damage(data: bytes) -> str | None:
    """Why libpng would refuse PNG ``data``, found by walking its chunks (nothing decoded): a file
    cut off (a chunk that runs past the end, no IEND) or a critical chunk whose CRC is wrong; None
    when the chunks are whole, or ``data`` is not PNG. libpng writes its own line to stderr before
    failing (``libpng error: PNG input buffer is incomplete``), so damaged files are refused before
    they reach it; a fault inside the compressed data is left to the decoder."""
    if not data.startswith(_PNG_SIGNATURE):
        return None
    pos = len(_PNG_SIGNATURE)
    while pos + 8 <= len(data):
        (length,), kind = struct.unpack(">I", data[pos:pos + 4]), data[pos + 4:pos + 8]
        if not kind.isalpha():  # chunk types are four ASCII letters
            return f"it holds no PNG chunk at byte {pos}"
        name = kind.decode("ascii")
        end = pos + 12 + length
        if end > len(data):
            return f"the file is cut off inside its {name!r} chunk ({len(data)} bytes, the chunk ends at byte {end})"
        critical = kind[:1].isupper()
        if critical and zlib.crc32(data[pos + 4:end - 4]) != struct.unpack(">I", data[end - 4:end])[0]:
            return f"its {name!r} chunk is damaged (CRC mismatch at byte {pos})"
        if kind == b"IEND":
            return None
        pos = end
    return f"the file is cut off before its IEND chunk ({len(data)} bytes)"


def _check_map(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2:
        raise ValueError(f"{name}: expected an [H, W] array, got shape {list(a.shape)}")
    return a


def _quantise(values: np.ndarray, scale: float) -> np.ndarray:
    """uint16 ``round(v * scale)``; invalid (``<= 0`` / non-finite) -> 0, valid clamped to [1, 65535]."""
    v = np.asarray(values, dtype=np.float64)
    valid = np.isfinite(v) & (v > 0)
    out = np.zeros(v.shape, dtype=np.uint16)
    out[valid] = np.clip(np.round(v[valid] * scale), 1, 65535).astype(np.uint16)
    return out


def _read_uint16_png(path: Path, what: str) -> np.ndarray:
    import cv2

    raw = read_regular(path, f"{what} file")
    damage = png_damage(raw)
    if damage is not None:
        raise InputError(f"{path}: cannot decode {what} PNG: {damage}")
    data = np.frombuffer(raw, dtype=np.uint8)  # not np.fromfile: see io/frames.py _decode_image
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None  # imdecode asserts on no bytes
    if img is None:
        raise InputError(f"{path}: cannot decode {what} PNG")
    if img.dtype != np.uint16 or img.ndim != 2:
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise InputError(
            f"{path}: {what} PNG must be 16-bit single channel, got {img.dtype} with {plural(channels, 'channel')}"
        )
    return img


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write a uint8/uint16 ``[H, W]`` or RGB ``[H, W, 3]`` image as PNG, atomically."""
    import cv2

    img = np.asarray(image)
    if img.dtype not in (np.uint8, np.uint16) or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ValueError(f"write_png: expected uint8/uint16 [H, W] or [H, W, 3], got {list(img.shape)} {img.dtype}")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, encoded = cv2.imencode(".png", img)
    if not ok:
        raise OutputError(f"cannot write {path}: the PNG encoder failed")
    return atomic_dump(path, lambda f: f.write(encoded.tobytes()))


def write_npy(path: str | Path, array: np.ndarray) -> Path:
    """Write an array with ``np.save`` atomically (``path`` should end in ``.npy``)."""
    return atomic_dump(path, lambda f: np.save(f, np.asarray(array), allow_pickle=False))


def kitti_png_clip_warning(peak: float, frame: int, folder: str | Path) -> str | None:
    """What to say when disparity written as KITTI PNGs into ``folder`` peaked at ``peak`` px (in
    ``frame``): None up to :data:`KITTI_PNG_MAX`."""
    if not peak > KITTI_PNG_MAX:
        return None
    return (f"the disparity reaches {peak:.1f} px (frame {frame}), beyond the {KITTI_PNG_MAX:.3f} px a KITTI PNG "
            f"holds: the .png files in {folder} hold {KITTI_PNG_MAX:.3f} there (.npy and .pfm keep every value)")


def write_disparity_png(path: str | Path, disp: np.ndarray) -> Path:
    """Write ``[H, W]`` disparity (pixels) as a KITTI uint16 PNG, ``0`` = invalid; values above
    :data:`KITTI_PNG_MAX` are stored as it."""
    return write_png(path, _quantise(_check_map("write_disparity_png", disp), KITTI_SCALE))


def read_disparity_png(path: str | Path) -> np.ndarray:
    """Read a KITTI uint16 disparity PNG: ``[H, W]`` float32 pixels (``value / 256``, ``0`` = invalid)."""
    return (_read_uint16_png(Path(path), "disparity").astype(np.float32) / np.float32(KITTI_SCALE)).astype(np.float32)


def write_pfm(path: str | Path, data: np.ndarray) -> Path:
    """Write ``[H, W]`` (``Pf``) or ``[H, W, 3]`` (``PF``) float32 as little-endian PFM, atomically."""
    a = np.asarray(data, dtype=np.float32)
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ValueError(f"write_pfm: expected [H, W] or [H, W, 3], got {list(a.shape)}")
    h, w = a.shape[:2]
    header = f"{'PF' if a.ndim == 3 else 'Pf'}\n{w} {h}\n-1.0\n".encode("ascii")
    body = np.ascontiguousarray(np.flipud(a), dtype="<f4").tobytes()
    with atomic_write(path, "wb") as f:
        f.write(header)
        f.write(body)
    return Path(path)


def read_pfm(path: str | Path) -> np.ndarray:
    """Read a PFM file (either byte order): ``[H, W]`` or ``[H, W, 3]`` float32, top row first.

    Values are returned as stored (Middlebury uses ``inf`` for invalid pixels).
    """
    p = Path(path)
    raw = read_regular(p, "PFM file")
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:  # kind, width, height, scale; separated by whitespace
        while pos < len(raw) and raw[pos:pos + 1].isspace():
            pos += 1
        if raw[pos:pos + 1] == b"#":  # comment line in the header
            pos = raw.find(b"\n", pos) + 1 or len(raw)
            continue
        end = pos
        while end < len(raw) and not raw[end:end + 1].isspace():
            end += 1
        if end == pos:
            raise InputError(f"{p}: truncated PFM header")
        tokens.append(raw[pos:end])
        pos = end
    kind = tokens[0]
    if kind not in (b"Pf", b"PF"):
        raise InputError(f"{p}: not a PFM file (header {kind[:8]!r}, expected 'Pf' or 'PF')")
    try:
        w, h, scale = int(tokens[1]), int(tokens[2]), float(tokens[3])
    except ValueError:
        raise InputError(f"{p}: malformed PFM header {b' '.join(tokens[1:4]).decode('ascii', 'replace')!r}") from None
    if w <= 0 or h <= 0 or scale == 0 or not math.isfinite(scale):  # the scale's sign is the byte order
        raise InputError(f"{p}: invalid PFM header (width {w}, height {h}, scale {scale}; the scale must be a "
                         "finite non-zero number, negative for little endian)")
    channels = 3 if kind == b"PF" else 1
    count = w * h * channels
    # one whitespace byte ends the header; a header written with CRLF line ends has two
    pos += 2 if raw[pos:pos + 2] == b"\r\n" and len(raw) - pos - 2 >= 4 * count else 1
    if len(raw) - pos < 4 * count:
        raise InputError(f"{p}: truncated PFM data ({len(raw) - pos} bytes, expected {4 * count})")
    dtype = "<f4" if scale < 0 else ">f4"
    a = np.frombuffer(raw, dtype=dtype, count=count, offset=pos).astype(np.float32)
    a = a.reshape((h, w, 3) if channels == 3 else (h, w))
    return np.ascontiguousarray(np.flipud(a))


def read_npy(path: str | Path, what: str = "disparity") -> np.ndarray:
    """The array of numbers in the ``.npy`` file ``path``, its header read first: nothing is
    allocated for an array larger than the file (a header can announce any shape), nor for one
    of other values. Eval's flow and other ``.npy`` inputs read through it too.

    Args:
        what: what the array is, for messages (``"disparity"``, ``"flow"``).
    Raises:
        InputError: a missing, unreadable or non-regular file (:func:`open_regular`), or one that
            holds no array of float or integer numbers (another kind of file named ``.npy``,
            booleans, text, Python objects, an array cut off or larger than the file).
    """
    p = Path(path)
    with open_regular(p, f"{what} file") as f:  # one open for the magic bytes, the header and the array
        try:
            head = f.read(len(_NPY_MAGIC))
        except OSError as err:
            raise InputError(f"{p}: cannot read {what} file: {err.strerror or err}") from None
        if head != _NPY_MAGIC:
            raise InputError(f"{p}: not {_a(what)} array (not a NumPy .npy file)")
        fmt = np.lib.format
        try:
            f.seek(0)
            version = fmt.read_magic(f)
            # 3.0 differs from 2.0 only in the encoding of field names (of structured arrays, refused below)
            shape, _, dtype = (fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0)(f)
        except (ValueError, OSError) as err:
            raise InputError(f"{p}: not {_a(what)} array ({err})") from None
        if dtype.kind not in "iuf":
            raise InputError(f"{p}: not {_a(what)} array (it holds {dtype} values; {_a(what)} map holds float or "
                             "integer numbers)")
        need, held = math.prod(shape) * dtype.itemsize, os.fstat(f.fileno()).st_size - f.tell()
        if need > held:
            raise InputError(f"{p}: not {_a(what)} array (its header announces {list(shape)} {dtype}, "
                             f"{plural(need, 'byte')}, but the file holds {plural(held, 'byte')} after it)")
        try:
            f.seek(0)
            return np.load(f, allow_pickle=False)
        except (ValueError, OSError) as err:
            raise InputError(f"{p}: not {_a(what)} array ({err})") from None


def read_stored_disparity(path: str | Path) -> np.ndarray:
    """A disparity map by suffix (``.png`` KITTI, ``.npy``, ``.pfm``) with its values as stored:
    ``[H, W]`` (a KITTI PNG: float32 ``value / 256``; ``.npy`` and ``.pfm``: their own dtype, NaN,
    inf and negative values kept). :func:`read_disparity` makes holes of the values that are no
    disparity; eval counts them first.

    Raises:
        InputError: missing file, unknown suffix, not a single-channel map.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".png":
        return read_disparity_png(p)
    if suffix == ".npy":
        d = read_npy(p)
    elif suffix == ".pfm":
        d = read_pfm(p)
    else:
        raise InputError(f"{p}: unsupported disparity file type {p.suffix!r} (expected .png, .npy or .pfm)")
    if d.ndim != 2:
        raise InputError(f"{p}: disparity must be a single-channel [H, W] map, got shape {list(d.shape)}")
    return d


def disparity_of(stored: np.ndarray) -> np.ndarray:
    """``[H, W]`` float32 disparity of a map as stored (:func:`read_stored_disparity`): values that
    are no disparity (``<= 0``, NaN, inf) are ``0``, invalid."""
    d = np.asarray(stored).astype(np.float32)
    d[~(np.isfinite(d) & (d > 0))] = 0.0
    return d


def read_disparity(path: str | Path) -> np.ndarray:
    """Read a disparity map by suffix (``.png`` KITTI, ``.npy``, ``.pfm``).

    Returns:
        ``[H, W]`` float32 pixels; invalid pixels (``<= 0``, NaN, inf) are ``0``.
    Raises:
        InputError: missing file, unknown suffix, not a single-channel map.
    """
    return disparity_of(read_stored_disparity(path))


def _with_suffix(stem: str | Path, suffix: str) -> Path:
    return Path(f"{stem}{suffix}")


def write_disparity(stem: str | Path, disp: np.ndarray, formats: Sequence[str] = ("png",)) -> list[Path]:
    """Write ``[H, W]`` disparity (pixels) as ``stem.png`` / ``stem.npy`` / ``stem.pfm``.

    Args:
        stem: path without suffix, e.g. ``OUT/disp/000012``.
        disp: ``[H, W]`` float disparity, pixels; ``<= 0`` / non-finite = invalid.
        formats: any of ``"png"`` (KITTI uint16), ``"npy"`` (float32), ``"pfm"`` (float32).
    Returns:
        The paths written, in the order of ``formats``.
    """
    d = _check_map("write_disparity", disp).astype(np.float32)
    unknown = [f for f in formats if f not in DISPARITY_FORMATS]
    if unknown:
        raise ValueError(f"write_disparity: unknown format(s) {unknown}, expected some of {list(DISPARITY_FORMATS)}")
    clean = np.where(np.isfinite(d) & (d > 0), d, np.float32(0))
    out = []
    for fmt in formats:
        path = _with_suffix(stem, "." + fmt)
        if fmt == "png":
            write_disparity_png(path, clean)
        elif fmt == "npy":
            write_npy(path, clean)
        else:
            write_pfm(path, clean)
        out.append(path)
    return out


MAX_DEPTH_PNG_M = 65.535  # the farthest depth a uint16 millimetre PNG holds
#: what a run's depth files hold (:func:`write_depth`), as messages and the report say it
DEPTH_FILES = ".npy metres, .png millimetres"


def write_depth(stem: str | Path, depth_m: np.ndarray) -> list[Path]:
    """Write ``[H, W]`` depth (metres) as ``stem.npy`` (float32) and ``stem.png`` (uint16 mm).

    Invalid depth (``<= 0`` / non-finite) is ``0`` in both. The PNG holds up to 65535 mm; a
    farther pixel is ``0`` there too (a saturated 65535 would read as a true 65.5 m), and
    only the ``.npy`` keeps its depth.
    """
    z = _check_map("write_depth", depth_m).astype(np.float32)
    clean = np.where(np.isfinite(z) & (z > 0), z, np.float32(0))
    npy, png = _with_suffix(stem, ".npy"), _with_suffix(stem, ".png")
    write_npy(npy, clean)
    write_png(png, _quantise(np.where(clean <= MAX_DEPTH_PNG_M, clean, np.float32(0)), 1000.0))
    return [npy, png]


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Write a point cloud as binary little-endian PLY, atomically.

    Args:
        points: ``[N, 3]`` float, metres (stored as float32).
        colors: ``[N, 3]`` uint8 RGB, or ``None`` for no colour.
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"write_ply: expected points [N, 3], got {list(pts.shape)}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        col = np.asarray(colors)
        if col.shape != pts.shape or col.dtype != np.uint8:
            raise ValueError(f"write_ply: expected colors [{pts.shape[0]}, 3] uint8, got {list(col.shape)} {col.dtype}")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(pts.shape[0], dtype=fields)
    for axis, name in enumerate("xyz"):
        rec[name] = pts[:, axis]
    if colors is not None:
        for axis, name in enumerate(("red", "green", "blue")):
            rec[name] = col[:, axis]
    props = "".join(
        f"property {'float' if dt == '<f4' else 'uchar'} {name}\n" for name, dt in fields
    )
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {pts.shape[0]}\n{props}end_header\n"
    with atomic_write(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())
    return Path(path)


_PLY_TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8", "uchar": "u1", "uint8": "u1"}
_PLY_COLOURS = ("red", "green", "blue")


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a binary little-endian PLY point cloud (as :func:`write_ply` writes it).

    Returns:
        ``(points [N, 3] float32, colors [N, 3] uint8 or None)``; colours only when ``red green
        blue`` are all there.
    Raises:
        InputError: missing, unreadable or non-regular file, another PLY flavour (ASCII, big-endian,
            faces, property types other than float, double and uchar), a ``red``, ``green`` or
            ``blue`` that is not uchar (float colours have no one scale: 0..1 or 0..255), a property
            declared twice, no ``x y z``, fewer bytes than the header promises, or a finite double
            coordinate beyond float32 (:func:`_ply_points`).
    """
    p = Path(path)
    raw = read_regular(p, "point cloud")
    end = raw.find(b"end_header\n")
    if not raw.startswith(b"ply\n") or end < 0:
        raise InputError(f"{p}: not a PLY file (no 'ply' ... 'end_header' header)")
    lines = raw[:end].decode("ascii", errors="replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise InputError(f"{p}: only binary little-endian PLY is read (as tcstereo run --ply writes it)")
    n, fields, element = None, [], None
    declared: dict[str, int] = {}  # property -> its line
    for lineno, line in enumerate(lines, start=1):
        words = line.split()
        if words[:1] == ["element"]:
            element = words[1] if len(words) > 1 else None
            if element != "vertex" or len(words) != 3 or not words[2].isdigit():
                raise InputError(f"{p} line {lineno}: only one 'element vertex N' is read, got {line!r}")
            n = int(words[2])
        elif words[:1] == ["property"]:
            if len(words) != 3 or words[1] not in _PLY_TYPES:
                raise InputError(f"{p} line {lineno}: property {line!r} is not float, double or uchar")
            if words[2] in _PLY_COLOURS and _PLY_TYPES[words[1]] != "u1":
                raise InputError(f"{p} line {lineno}: the colour {words[2]!r} is {words[1]}; only uchar colours "
                                 "(0 to 255) are read")
            if words[2] in declared:
                raise InputError(f"{p} line {lineno}: property {words[2]!r} is declared twice (first on line "
                                 f"{declared[words[2]]})")
            declared[words[2]] = lineno
            fields.append((words[2], _PLY_TYPES[words[1]]))
    names = [f for f, _ in fields]
    if n is None or not {"x", "y", "z"} <= set(names):
        raise InputError(f"{p}: the header has no 'element vertex' with x, y and z")
    dtype = np.dtype(fields)
    body = raw[end + len(b"end_header\n"):]
    if len(body) < n * dtype.itemsize:
        raise InputError(f"{p}: {plural(n, 'vertex', 'vertices')} of {plural(dtype.itemsize, 'byte')} announced, "
                         f"{plural(len(body), 'byte')} {inflect(len(body), 'follows', 'follow')}")
    rec = np.frombuffer(body, dtype=dtype, count=n)
    colors = np.stack([rec[c] for c in _PLY_COLOURS], axis=1) if set(_PLY_COLOURS) <= set(names) else None
    return _ply_points(p, rec), colors


def _ply_points(p: Path, rec: np.ndarray) -> np.ndarray:
    """``[N, 3]`` float32 ``x y z`` of the vertices ``rec`` of the PLY file ``p``. NaN and inf stay
    NaN and inf (``tcstereo fuse`` leaves such points out, counted).

    Raises:
        InputError: a double coordinate that is finite but beyond the range of float32
            (``|v| > 3.4e38``), naming the first such vertex (counted from 1): as float32 it would
            become inf, and be called not finite.
    """
    points = np.stack([rec[a] for a in "xyz"], axis=1)
    with np.errstate(over="ignore"):
        narrow = points.astype(np.float32)
    too_large = np.isfinite(points) & ~np.isfinite(narrow)
    if too_large.any():
        vertex, axis = (int(k[0]) for k in np.nonzero(too_large))
        raise InputError(f"{p}: vertex {vertex + 1} of {len(points)} has {'xyz'[axis]} = {points[vertex, axis]:g}, "
                         f"beyond the range of float32 (+-{float(np.finfo(np.float32).max):.3g}) the clouds are "
                         "read in")
    return narrow


def frame_number(path: str | Path) -> int | None:
    """The frame a file's name gives: the integer its stem ends with (``000012.png`` -> 12,
    ``frame_7.npy`` -> 7), or the leading one of KITTI 2012 / 2015 names (``000012_10.png`` ->
    12, its first image); None for a name without one."""
    stem = (path if isinstance(path, Path) else Path(path)).stem
    m = _KITTI_STEM.match(stem) or _TRAILING_INT.search(stem)
    return None if m is None else int(m.group(1))


def no_frame_files(directory: str | Path, suffixes: Sequence[str] = (".png", ".npy", ".pfm")) -> str:
    """What to say of a folder where :func:`list_frame_files` found no frame's file: ``"pred: no
    disparity files (.png, .npy, .pfm)"``, or, when it holds such files whose names carry no frame
    number (a benchmark's ``disp0SGBM.pfm``), that they need one."""
    d = Path(directory)
    wanted = {s.lower() for s in suffixes}
    unnumbered = sorted(f.name for f in d.iterdir() if f.suffix.lower() in wanted and not f.name.startswith("."))
    if not unnumbered:
        return f"{d}: no disparity files ({', '.join(suffixes)})"
    shown = ", ".join(unnumbered[:3]) + (", ..." if len(unnumbered) > 3 else "")
    return (f"{d}: no disparity file named by its frame number (000012.png, frame_7.npy): {shown} "
            f"{inflect(len(unnumbered), 'has', 'have')} none; rename the maps by the frames they are of")


def sequence_disparity_folder(root: str | Path) -> Path | None:
    """The ground-truth disparity folder of a sequence root, as eval takes ``--gt``: the ``disp/``
    of a `tcstereo synth` sequence (and of any folder laid out as one); None for a folder without one."""
    disp = Path(root) / "disp"
    return disp if disp.is_dir() else None


def _as_named(folder: Path, real: Path) -> Path:
    """``real`` (a resolved folder above ``folder``) as the user wrote it, ``folder``'s parent, when
    that is it; else ``real``."""
    return folder.parent if folder.parent.resolve() == real else real


def depth_folder_refusal(folder: str | Path) -> str | None:
    """What to say of ``folder`` when it holds depth maps, which read as disparity would be taken for
    pixels: the ``depth/`` folder of a ``tcstereo run`` (its record, run.json, beside it:
    :func:`~tcstereo_cli.run_folder.run_folder_of`; the run's depth, :data:`DEPTH_FILES`, with
    ``--depth``) or of a sequence root (:func:`sequence_disparity_folder`: a `tcstereo synth`
    sequence's ``.npy`` metres beside its ``disp/``), links followed; one line naming what it holds
    and the disparity folder beside it. None for another folder."""
    from tcstereo_cli.run_folder import run_folder_of  # run_folder reads disparity with this module

    d = Path(folder)
    run = run_folder_of(d, ("depth",), itself=False)
    if run is not None:
        return (f"{d}: the depth maps of the run {run} ({DEPTH_FILES}), not disparity; "
                f"its disparity maps are in {run / 'disp'} (or give the run folder {run})")
    real = d.resolve()
    if real.name != "depth" or sequence_disparity_folder(real.parent) is None:
        return None
    root = _as_named(d, real.parent)
    return (f"{d}: the depth maps (metres) of the sequence {root}, not disparity; its disparity maps are in "
            f"{root / 'disp'}")


def refuse_a_depth_folder(folder: str | Path) -> None:
    """Refuse a folder of depth maps where disparity maps are read (:func:`depth_folder_refusal`).

    Raises:
        InputError: ``run/depth: the depth maps of the run run (.npy metres, .png millimetres), not
            disparity; its disparity maps are in run/disp (or give the run folder run)``.
    """
    if (said := depth_folder_refusal(folder)) is not None:
        raise InputError(said)


def _holds_frame_files(folder: Path, suffixes: Sequence[str]) -> bool:
    """Whether ``folder`` holds frame files :func:`list_frame_files` would list (for a hint)."""
    try:
        return bool(list_frame_files(folder, suffixes))
    except InputError:
        return False


def list_frame_files(directory: str | Path, suffixes: Sequence[str] = (".png", ".npy", ".pfm")) -> dict[int, Path]:
    """Map frame index -> file for a prediction / ground-truth folder.

    The index is the file's :func:`frame_number`; files without one and hidden files are ignored. When several suffixes exist
    for one index, ``.npy`` wins over ``.pfm`` over ``.png``.

    Returns:
        ``{index: path}`` in increasing index order.
    Raises:
        InputError: the folder does not exist or is a file; it holds the depth maps of a run or a
            sequence (:func:`refuse_a_depth_folder`: export-video and eval would draw and score
            metres as pixels); two files of one suffix take the same index (``000012_10.png`` and
            ``000012_11.png``, ``7.png`` and ``frame_7.png``).
    """
    d = Path(directory)
    if d.is_file():
        # its folder, when that holds frames or is a run's (export-video and eval take a run folder)
        hint = (f" (such as {d.parent})" if _holds_frame_files(d.parent, suffixes)
                or _holds_frame_files(d.parent / "disp", suffixes) else "")
        raise InputError(f"{d}: a file, where a folder of frame files is needed{hint}")
    if not d.is_dir():
        raise InputError(f"{d}: folder not found")
    refuse_a_depth_folder(d)
    wanted = {s.lower() for s in suffixes}
    rank = {s: _PREFERENCE.index(s) if s in _PREFERENCE else len(_PREFERENCE) for s in wanted}
    best: dict[int, Path] = {}
    seen: dict[tuple[int, str], Path] = {}
    for f in sorted(d.iterdir()):
        suffix = f.suffix.lower()
        if suffix not in wanted or f.name.startswith(".") or not f.is_file():
            continue
        idx = frame_number(f)
        if idx is None:
            continue
        if (idx, suffix) in seen:
            raise InputError(f"{d}: {seen[idx, suffix].name} and {f.name} are both frame {idx}; "
                             "keep one of them in the folder")
        seen[idx, suffix] = f
        if idx not in best or rank[suffix] < rank[best[idx].suffix.lower()]:
            best[idx] = f
    return dict(sorted(best.items()))
