"""Hostile input files: each gives one line naming the file (and frame), reads nothing it need
not, and neither hangs nor allocates what a header merely claims.

Every hostile file here is small: a header that claims a huge array or image, a FIFO, a link.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io import frames as frames_module
from tcstereo_cli.io.disparity import (
    file_kind,
    png_damage,
    read_disparity,
    read_disparity_png,
    read_npy,
    read_pfm,
    read_ply,
    write_disparity_png,
    write_pfm,
    write_ply,
)
from tcstereo_cli.io.frames import IMAGE_SIDE_PX, open_frames, open_stereo
from tcstereo_cli.resize import FRAME_SIDE_PX

needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo (POSIX)")


@contextlib.contextmanager
def _within(seconds: int) -> Iterator[None]:
    """Fail, not hang, when the block takes longer than ``seconds`` (a read blocked on a FIFO)."""
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def stop(signum: int, frame: object) -> None:
        raise TimeoutError(f"still running after {seconds} s")

    old = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _refusal(call, *args) -> str:  # noqa: ANN001
    with _within(20), pytest.raises(InputError) as err:
        call(*args)
    message = str(err.value)
    assert "\n" not in message
    return message


def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _png_claiming(width: int, height: int) -> bytes:
    """A PNG of a few dozen bytes whose header announces an RGB image of ``width`` x ``height``."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", zlib.compress(b"\0" * 64))
            + _png_chunk(b"IEND", b""))


def _npy_claiming(shape: tuple[int, ...], dtype: str = "<f4", data: int = 100) -> bytes:
    """A .npy file whose header announces ``shape`` of ``dtype``, followed by ``data`` bytes."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue() + b"\0" * data


def _frame_folders(root: Path, n: int = 3, h: int = 24, w: int = 32) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    for view in ("L", "R"):
        (root / view).mkdir(parents=True)
        for k in range(n):
            assert cv2.imwrite(str(root / view / f"{k:06d}.png"), rng.integers(0, 255, (h, w, 3), np.uint8))
    return root / "L", root / "R"


# 1. PFM


def test_a_pfm_scale_that_is_not_finite_is_refused(tmp_path):
    """A NaN scale is not < 0: little-endian data was read as big-endian (EPE 8.85e35 in eval)."""
    raw = write_pfm(tmp_path / "ok.pfm", np.full((2, 3), 1.5, np.float32)).read_bytes()
    for scale in ("nan", "inf", "-inf"):
        bad = tmp_path / f"{scale}.pfm"
        bad.write_bytes(raw.replace(b"\n-1.0\n", f"\n{scale}\n".encode()))
        message = _refusal(read_pfm, bad)
        assert message.startswith(f"{bad}: invalid PFM header (width 3, height 2, scale {float(scale)};"), message
        assert "finite non-zero" in _refusal(read_disparity, bad)


# 2, 3. .npy


def test_a_npy_whose_header_claims_more_than_the_file_holds_is_refused_unread(tmp_path, monkeypatch):
    """A (200000, 200000) float32 header on 100 bytes ended in numpy's _ArrayMemoryError traceback."""
    bomb = tmp_path / "000001.npy"
    bomb.write_bytes(_npy_claiming((200000, 200000)))
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("np.load was reached"))
    assert _refusal(read_disparity, bomb) == (
        f"{bomb}: not a disparity array (its header announces [200000, 200000] float32, 160000000000 bytes, but the "
        "file holds 100 bytes after it)")
    assert _refusal(read_npy, bomb, "flow").startswith(f"{bomb}: not a flow array (its header announces")
    bomb.write_bytes(_npy_claiming((2, 3), "<f8", 47))  # one byte short
    assert _refusal(read_disparity, bomb).endswith("[2, 3] float64, 48 bytes, but the file holds 47 bytes after it)")


def test_a_boolean_npy_is_not_taken_for_a_disparity_map(tmp_path):
    path = tmp_path / "000001.npy"
    np.save(path, np.ones((4, 5), bool))
    assert _refusal(read_disparity, path) == (f"{path}: not a disparity array (it holds bool values; a disparity "
                                              "map holds float or integer numbers)")
    np.save(path, np.ones((4, 5), np.uint16))
    assert read_disparity(path).dtype == np.float32  # integers are numbers


# 4. PLY


def test_a_ply_property_declared_twice_is_named(tmp_path):
    path = write_ply(tmp_path / "c.ply", np.zeros((2, 3), np.float32))
    raw = path.read_bytes()
    path.write_bytes(raw.replace(b"property float z\n", b"property float z\nproperty float z\n"))
    assert _refusal(read_ply, path) == f"{path} line 7: property 'z' is declared twice (first on line 6)"


# 5. images larger than their file


def test_a_frame_whose_header_gives_another_size_is_refused_before_it_is_decoded(tmp_path, monkeypatch):
    """A 750 KB all-zero 16000x16000 PNG as frame 1 of a 32x24 sequence took RSS to 1.6 GB."""
    left, right = _frame_folders(tmp_path)
    (left / "000001.png").write_bytes(_png_claiming(16000, 16000))
    decoded: list[int] = []
    real = cv2.imdecode
    monkeypatch.setattr(cv2, "imdecode", lambda data, flags: decoded.append(data.size) or real(data, flags))
    views = open_stereo(left, right)
    frames = views[0].iter_frames()
    assert next(frames)[0] == 0
    count = len(decoded)
    with pytest.raises(InputError) as err:
        next(frames)
    assert str(err.value) == (f"{left / '000001.png'}: image is 16000x16000 but the first frame used, 000000.png, "
                              "is 32x24 (frame 1)")
    assert len(decoded) == count  # refused from its header
    # a JPEG (its header read by Pillow) of another size, too
    ok, jpeg = cv2.imencode(".jpg", np.zeros((30, 40, 3), np.uint8))
    (left / "000001.png").unlink()
    (left / "000001.jpg").write_bytes(jpeg.tobytes())
    source, count = open_frames(left), len(decoded)
    with pytest.raises(InputError, match=r"000001\.jpg: image is 40x30 but the first frame used, 000000\.png, is "
                                         r"32x24 \(frame 1\)$"):
        list(source.iter_frames())
    assert len(decoded) == count + 1  # frame 0 only


def test_an_image_beyond_the_frames_side_limit_is_refused_before_it_is_decoded(tmp_path, monkeypatch):
    assert IMAGE_SIDE_PX == FRAME_SIDE_PX[1]
    path = tmp_path / "000000.png"
    path.write_bytes(_png_claiming(IMAGE_SIDE_PX + 1, 16))
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("cv2.imdecode was reached"))
    assert _refusal(lambda: open_frames(tmp_path).size) == (
        f"{path}: image is {IMAGE_SIDE_PX + 1}x16 (frame 0); images are read up to {IMAGE_SIDE_PX} px a side")


# 6. entries that are no regular files


@needs_fifo
def test_a_fifo_among_the_frames_or_given_as_a_file_is_refused_without_blocking(tmp_path):
    left, right = _frame_folders(tmp_path)
    os.mkfifo(left / "000009.png")
    assert _refusal(open_stereo, left, right) == f"{left / '000009.png'}: is a FIFO, not an image file"
    assert _refusal(open_frames, left / "000009.png") == f"{left / '000009.png'}: is a FIFO, not an image file"
    assert _refusal(frames_module.read_rgb, left / "000009.png", 9) == (
        f"{left / '000009.png'}: is a FIFO, not an image (frame 9)")
    for name, reader, what in (("v.mp4", open_frames, "a video file"), ("d.npy", read_disparity, "a disparity file"),
                               ("d.pfm", read_pfm, "a PFM file"), ("d.png", read_disparity_png, "a disparity file"),
                               ("c.ply", read_ply, "a point cloud")):
        os.mkfifo(tmp_path / name)
        assert _refusal(reader, tmp_path / name) == f"{tmp_path / name}: is a FIFO, not {what}"


@needs_fifo
def test_a_fifo_given_as_weights_is_named_by_every_reader_of_weights(tmp_path):
    """A FIFO given as --weights said "checkpoint file not found", and ``info --weights`` handed it to torch."""
    from click.testing import CliRunner

    from tcstereo_cli.bench import BenchConfig, check_weights
    from tcstereo_cli.cli.main import cli
    from tcstereo_cli.errors import CheckpointError
    from tcstereo_cli.methods.tcstereo import _load_model
    from tcstereo_cli.model.weights import load_checkpoint

    fifo = tmp_path / "w.pt"
    os.mkfifo(fifo)
    line = f"{fifo}: is a FIFO, not a checkpoint file"
    for call in (lambda: load_checkpoint(fifo), lambda: _load_model(fifo, None)):
        with _within(20), pytest.raises(CheckpointError) as err:
            call()
        assert str(err.value) == line
    with _within(20):
        result = CliRunner().invoke(cli, ["info", "--weights", str(fifo)])
    assert result.exit_code != 0 and isinstance(result.exception, (SystemExit, type(None)))
    assert line in result.output and "Traceback" not in result.output
    for weights, why in ((fifo, line), (tmp_path / "nope.pt", f"{tmp_path / 'nope.pt'}: checkpoint file not found")):
        with _within(20), pytest.raises(CheckpointError) as err:  # bench refuses it before anything runs
            check_weights(BenchConfig(out_dir=tmp_path / "out", methods=("tcstereo",), weights=weights))
        assert str(err.value) == f"--weights {why}"


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
def test_a_link_to_dev_zero_is_refused_not_read_for_ever(tmp_path):
    """A link to /dev/zero given as a video said "video file not found"."""
    for name, reader, what in (("v.mp4", open_frames, "a video file"), ("d.npy", read_disparity, "a disparity file"),
                               ("d.pfm", read_pfm, "a PFM file"), ("c.ply", read_ply, "a point cloud")):
        (tmp_path / name).symlink_to("/dev/zero")
        assert _refusal(reader, tmp_path / name) == f"{tmp_path / name}: is a character device, not {what}"


def test_broken_and_looping_links_are_named(tmp_path):
    """c_loop/L: a link to itself among the frames gave "left has 5 frames but right has 4"."""
    left, right = _frame_folders(tmp_path)
    (left / "000009.png").symlink_to("000009.png")
    assert _refusal(open_stereo, left, right) == (
        f"{left / '000009.png'}: is a looping symbolic link (to 000009.png), not an image file")
    (left / "000009.png").unlink()
    (left / "000009.png").symlink_to("gone.png")
    assert _refusal(open_stereo, left, right) == (
        f"{left / '000009.png'}: is a broken symbolic link (to gone.png), not an image file")
    (tmp_path / "v.mp4").symlink_to("gone.mp4")
    assert _refusal(open_frames, tmp_path / "v.mp4") == (
        f"{tmp_path / 'v.mp4'}: is a broken symbolic link (to gone.mp4), not a file or folder")
    assert file_kind(tmp_path / "nothing") == "missing" and file_kind(left / "000000.png") == "file"
    assert file_kind(left) == "a folder"


# 7. libpng's own line


def test_a_truncated_png_is_refused_in_one_line_with_nothing_from_libpng(tmp_path, capfd):
    """libpng printed "libpng error: PNG input buffer is incomplete" on stderr before our line."""
    left, _ = _frame_folders(tmp_path, n=2)
    whole = (left / "000001.png").read_bytes()
    (left / "000001.png").write_bytes(whole[:len(whole) // 2])
    with pytest.raises(InputError) as err:
        list(open_frames(left).iter_frames())
    assert str(err.value).startswith(f"{left / '000001.png'}: cannot decode image (frame 1): the file is cut off "
                                     "inside its 'IDAT' chunk"), str(err.value)
    disp = write_disparity_png(tmp_path / "d.png", np.ones((8, 8), np.float32)).read_bytes()
    (tmp_path / "d.png").write_bytes(disp[:-12])  # no IEND
    assert _refusal(read_disparity, tmp_path / "d.png") == (
        f"{tmp_path / 'd.png'}: cannot decode disparity PNG: the file is cut off before its IEND chunk "
        f"({len(disp) - 12} bytes)")
    assert capfd.readouterr().err == ""


def test_png_damage_finds_what_libpng_refuses(tmp_path):
    ok, buf = cv2.imencode(".png", np.arange(300, dtype=np.uint8).reshape(10, 10, 3))
    data = buf.tobytes()
    assert png_damage(data) is None and png_damage(data + b"trailing") is None and png_damage(b"GIF89a") is None
    flipped = bytearray(data)
    flipped[45] ^= 1  # inside the IDAT chunk's data (it starts at byte 33, after the signature and IHDR)
    assert png_damage(bytes(flipped)) == "its 'IDAT' chunk is damaged (CRC mismatch at byte 33)"
    for cut in range(8, len(data)):
        assert png_damage(data[:cut]) is not None, cut
