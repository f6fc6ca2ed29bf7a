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

Every file is written atomically (:mod:`tcstereo_cli.io.atomic`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.io.atomic import atomic_dump, atomic_write
from tcstereo_cli.wording import inflect, plural

__all__ = [
    "DISPARITY_FORMATS",
    "KITTI_PNG_MAX",
    "frame_number",
    "kitti_png_clip_warning",
    "list_frame_files",
    "read_disparity",
    "read_disparity_png",
    "read_pfm",
    "read_ply",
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

    if not path.is_file():
        raise InputError(f"{path}: {what} file not found")
    data = np.frombuffer(path.read_bytes(), dtype=np.uint8)  # not np.fromfile: see io/frames.py _decode_image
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
    if not p.is_file():
        raise InputError(f"{p}: PFM file not found")
    raw = p.read_bytes()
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
    if w <= 0 or h <= 0 or scale == 0:
        raise InputError(f"{p}: invalid PFM header (width {w}, height {h}, scale {scale})")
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


def _read_npy_map(p: Path) -> np.ndarray:
    """The numeric array of the ``.npy`` disparity file ``p``.

    Raises:
        InputError: a missing or unreadable file, or one that holds no array of numbers (another
            kind of file named ``.npy``, Python objects, a cut-off array).
    """
    try:  # one open for the magic bytes and the array (no stat, no second open per map)
        f = p.open("rb")
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise InputError(f"{p}: disparity file not found") from None
    except OSError as err:
        raise InputError(f"{p}: cannot read disparity file ({err.strerror or err})") from None
    with f:
        try:
            head = f.read(len(_NPY_MAGIC))
        except OSError as err:
            raise InputError(f"{p}: cannot read disparity file ({err.strerror or err})") from None
        if head != _NPY_MAGIC:
            raise InputError(f"{p}: not a disparity array (not a NumPy .npy file)")
        try:
            f.seek(0)
            d = np.load(f, allow_pickle=False)
        except (ValueError, OSError) as err:
            raise InputError(f"{p}: not a disparity array ({err})") from None
    if d.dtype.kind not in "biuf":
        raise InputError(f"{p}: not a disparity array (it holds {d.dtype} values, not numbers)")
    return d


def read_disparity(path: str | Path) -> np.ndarray:
    """Read a disparity map by suffix (``.png`` KITTI, ``.npy``, ``.pfm``).

    Returns:
        ``[H, W]`` float32 pixels; invalid pixels (``<= 0``, NaN, inf) are ``0``.
    Raises:
        InputError: missing file, unknown suffix, not a single-channel map.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".png":
        return read_disparity_png(p)
    if suffix == ".npy":
        d = _read_npy_map(p)
    elif suffix == ".pfm":
        d = read_pfm(p)
    else:
        raise InputError(f"{p}: unsupported disparity file type {p.suffix!r} (expected .png, .npy or .pfm)")
    if d.ndim != 2:
        raise InputError(f"{p}: disparity must be a single-channel [H, W] map, got shape {list(d.shape)}")
    d = d.astype(np.float32)
    d[~(np.isfinite(d) & (d > 0))] = 0.0
    return d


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


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a binary little-endian PLY point cloud (as :func:`write_ply` writes it).

    Returns:
        ``(points [N, 3] float32, colors [N, 3] uint8 or None)``.
    Raises:
        InputError: missing or unreadable file, another PLY flavour (ASCII, big-endian, faces,
            property types other than float, double and uchar), no ``x y z``, or fewer bytes
            than the header promises.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: point cloud not found") from None
    except OSError as err:
        raise InputError(f"{p}: cannot read point cloud ({err.strerror or err})") from None
    end = raw.find(b"end_header\n")
    if not raw.startswith(b"ply\n") or end < 0:
        raise InputError(f"{p}: not a PLY file (no 'ply' ... 'end_header' header)")
    lines = raw[:end].decode("ascii", errors="replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise InputError(f"{p}: only binary little-endian PLY is read (as tcstereo run --ply writes it)")
    n, fields, element = None, [], None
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
    points = np.stack([rec[a] for a in "xyz"], axis=1).astype(np.float32)
    colour = ("red", "green", "blue")
    colors = np.stack([rec[c] for c in colour], axis=1).astype(np.uint8) if set(colour) <= set(names) else None
    return points, colors


def frame_number(path: str | Path) -> int | None:
    """The frame a file's name gives: the integer its stem ends with (``000012.png`` -> 12,
    ``frame_7.npy`` -> 7), or the leading one of KITTI 2012 / 2015 names (``000012_10.png`` ->
    12, its first image); None for a name without one."""
    stem = Path(path).stem
    m = _KITTI_STEM.match(stem) or _TRAILING_INT.search(stem)
    return None if m is None else int(m.group(1))


def list_frame_files(directory: str | Path, suffixes: Sequence[str] = (".png", ".npy", ".pfm")) -> dict[int, Path]:
    """Map frame index -> file for a prediction / ground-truth folder.

    The index is the file's :func:`frame_number`; files without one and hidden files are ignored. When several suffixes exist
    for one index, ``.npy`` wins over ``.pfm`` over ``.png``.

    Returns:
        ``{index: path}`` in increasing index order.
    Raises:
        InputError: the folder does not exist or is a file; two files of one suffix take the
            same index (``000012_10.png`` and ``000012_11.png``, ``7.png`` and ``frame_7.png``).
    """
    d = Path(directory)
    if d.is_file():
        raise InputError(f"{d}: a file, where a folder of frame files is needed (such as {d.parent})")
    if not d.is_dir():
        raise InputError(f"{d}: folder not found")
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
