"""io/disparity.py: KITTI PNG, PFM, NPY, depth PNG, PLY and folder listing."""

import os
import signal
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.io.disparity import (
    list_frame_files,
    read_disparity,
    read_disparity_png,
    read_pfm,
    write_depth,
    write_disparity,
    write_disparity_png,
    write_pfm,
    write_ply,
)


def test_kitti_png_exact_for_multiples_of_1_256(tmp_path):
    d = np.array([[0.0, 1.0 / 256, 10.5], [100.25, 255.99609375, 37.0]], dtype=np.float32)  # all k / 256
    p = write_disparity_png(tmp_path / "d.png", d)
    raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    np.testing.assert_array_equal(raw, [[0, 1, 2688], [25664, 65535, 9472]])
    back = read_disparity_png(p)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, d)


def test_kitti_png_rounding_invalid_and_clipping(tmp_path):
    rng = np.random.default_rng(0)
    d = rng.uniform(0.1, 200, size=(6, 8)).astype(np.float32)
    d[0, :4] = [0.0, -2.0, np.nan, np.inf]
    d[1, 0] = 300.0  # above 65535 / 256
    d[1, 1] = 1e-4  # tiny but valid: must not become 0
    back = read_disparity_png(write_disparity_png(tmp_path / "d.png", d))
    np.testing.assert_array_equal(back[0, :4], 0.0)
    assert back[1, 0] == np.float32(65535 / 256)
    assert back[1, 1] == np.float32(1 / 256)
    rest = np.ones_like(d, dtype=bool)
    rest[0, :4] = rest[1, :2] = False
    assert np.max(np.abs(back[rest] - d[rest])) <= 0.5 / 256 + 1e-6


def test_read_disparity_png_rejects_8bit(tmp_path):
    cv2.imwrite(str(tmp_path / "x.png"), np.zeros((2, 2), np.uint8))
    with pytest.raises(InputError, match="16-bit single channel, got uint8"):
        read_disparity_png(tmp_path / "x.png")


def test_read_disparity_png_empty_or_truncated_file_is_an_input_error(tmp_path):
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(InputError, match=r"empty\.png: cannot decode disparity PNG"):
        read_disparity_png(tmp_path / "empty.png")
    ok, buf = cv2.imencode(".png", np.full((4, 4), 256, np.uint16))
    (tmp_path / "cut.png").write_bytes(buf.tobytes()[:20])
    with pytest.raises(InputError, match=r"cut\.png: cannot decode disparity PNG"):
        read_disparity_png(tmp_path / "cut.png")


def test_pfm_round_trip_and_layout(tmp_path):
    d = np.arange(6, dtype=np.float32).reshape(2, 3) + 0.5
    p = write_pfm(tmp_path / "d.pfm", d)
    raw = p.read_bytes()
    assert raw.startswith(b"Pf\n3 2\n-1.0\n")
    body = np.frombuffer(raw[len(b"Pf\n3 2\n-1.0\n"):], dtype="<f4")
    np.testing.assert_array_equal(body, [3.5, 4.5, 5.5, 0.5, 1.5, 2.5])  # bottom row first
    np.testing.assert_array_equal(read_pfm(p), d)
    rgb = np.random.default_rng(1).normal(size=(3, 4, 3)).astype(np.float32)
    np.testing.assert_array_equal(read_pfm(write_pfm(tmp_path / "c.pfm", rgb)), rgb)


def test_pfm_big_endian_read(tmp_path):
    d = np.array([[1.0, 2.0], [3.0, np.inf]], dtype=np.float32)
    data = b"Pf\n2 2\n1.0\n" + np.flipud(d).astype(">f4").tobytes()
    (tmp_path / "be.pfm").write_bytes(data)
    np.testing.assert_array_equal(read_pfm(tmp_path / "be.pfm"), d)
    # read_disparity maps inf (Middlebury's invalid) to 0
    np.testing.assert_array_equal(read_disparity(tmp_path / "be.pfm"), [[1.0, 2.0], [3.0, 0.0]])


def test_pfm_with_crlf_header_lines(tmp_path):
    """A header written with Windows line ends: the data starts after the scale's ``\\r\\n``, not
    at its ``\\n`` (which read as the first byte gave 2.0000153 and -8.97e-44 here)."""
    d = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], dtype=np.float32)
    (tmp_path / "crlf.pfm").write_bytes(b"Pf\r\n3 2\r\n-1.0\r\n" + np.flipud(d).astype("<f4").tobytes())
    np.testing.assert_array_equal(read_pfm(tmp_path / "crlf.pfm"), d)
    # a first data byte of 0x0A after a one-byte (LF) header is data: 0x0A0D... little-endian floats
    e = np.frombuffer(b"\r\n\x00\x00" * 6, dtype="<f4").reshape(2, 3)
    (tmp_path / "lf.pfm").write_bytes(b"Pf\n3 2\n-1.0\n" + np.flipud(e).tobytes())
    np.testing.assert_array_equal(read_pfm(tmp_path / "lf.pfm"), e)


def test_pfm_errors(tmp_path):
    (tmp_path / "t.pfm").write_bytes(b"Pf\n4 4\n-1.0\n" + b"\x00" * 10)
    with pytest.raises(InputError, match=r"truncated PFM data \(10 bytes, expected 64\)"):
        read_pfm(tmp_path / "t.pfm")
    (tmp_path / "n.pfm").write_bytes(b"P6\n4 4\n255\n")
    with pytest.raises(InputError, match="not a PFM file"):
        read_pfm(tmp_path / "n.pfm")


def test_write_disparity_all_formats_agree(tmp_path):
    d = np.array([[1.25, 0.0], [np.nan, 64.5]], dtype=np.float32)
    paths = write_disparity(tmp_path / "disp" / "000012", d, ["png", "npy", "pfm"])
    assert [p.name for p in paths] == ["000012.png", "000012.npy", "000012.pfm"]
    expected = np.array([[1.25, 0.0], [0.0, 64.5]], dtype=np.float32)
    for p in paths:
        np.testing.assert_array_equal(read_disparity(p), expected)
    assert np.load(paths[1]).dtype == np.float32
    with pytest.raises(ValueError, match="unknown format"):
        write_disparity(tmp_path / "x", d, ["exr"])
    with pytest.raises(ValueError, match=r"\[H, W\] array, got shape \[2, 2, 1\]"):
        write_disparity(tmp_path / "x", d[..., None], ["png"])


def test_write_depth_npy_and_millimetre_png(tmp_path):
    z = np.array([[1.2345, 0.0, -1.0], [70.0, np.nan, 0.0004]], dtype=np.float32)
    npy, png = write_depth(tmp_path / "000003", z)
    np.testing.assert_array_equal(np.load(npy), np.array([[1.2345, 0, 0], [70.0, 0, 0.0004]], dtype=np.float32))
    mm = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert mm.dtype == np.uint16
    # 1.2345 m -> 1234 or 1235 mm (float32 of 1.2345 is 1.23450005), 70 m beyond the PNG's range: invalid
    # there (not a saturated 65535, which would read as 65.5 m), 0.4 mm stays valid as 1
    np.testing.assert_array_equal(mm, [[1235, 0, 0], [0, 0, 1]])
    _, png = write_depth(tmp_path / "000004", np.array([[65.535, 65.536]], np.float32))
    np.testing.assert_array_equal(cv2.imread(str(png), cv2.IMREAD_UNCHANGED), [[65535, 0]])


def test_write_ply_binary_layout(tmp_path):
    pts = np.array([[0.0, 1.0, 2.0], [-1.5, 0.25, 3.0]])
    cols = np.array([[255, 0, 10], [1, 2, 3]], dtype=np.uint8)
    raw = write_ply(tmp_path / "c.ply", pts, cols).read_bytes()
    header_end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:header_end].decode("ascii")
    assert "format binary_little_endian 1.0\nelement vertex 2\n" in header
    assert header.endswith("property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    body = raw[header_end:]
    assert len(body) == 2 * 15
    assert struct.unpack("<fffBBB", body[:15]) == (0.0, 1.0, 2.0, 255, 0, 10)
    assert struct.unpack("<fffBBB", body[15:]) == (-1.5, 0.25, 3.0, 1, 2, 3)
    raw_nc = write_ply(tmp_path / "n.ply", pts).read_bytes()
    assert b"red" not in raw_nc and len(raw_nc[raw_nc.index(b"end_header\n") + 11:]) == 2 * 12
    with pytest.raises(ValueError, match=r"colors \[2, 3\] uint8"):
        write_ply(tmp_path / "bad.ply", pts, cols.astype(np.float32))


def test_list_frame_files_keys_and_preference(tmp_path):
    for name in ["000012.png", "000012.npy", "000002.png", "000002.pfm", "000010.pfm", "frame_7.png", "notes.txt", "readme.png", ".000001.tmp-ab.png"]:
        (tmp_path / name).write_bytes(b"")
    files = list_frame_files(tmp_path)
    assert list(files) == [2, 7, 10, 12]
    assert {k: v.name for k, v in files.items()} == {2: "000002.pfm", 7: "frame_7.png", 10: "000010.pfm", 12: "000012.npy"}
    assert {k: v.name for k, v in list_frame_files(tmp_path, (".png",)).items()} == {2: "000002.png", 7: "frame_7.png", 12: "000012.png"}
    with pytest.raises(InputError, match="folder not found"):
        list_frame_files(tmp_path / "missing")


def test_list_frame_files_reads_kitti_names_and_refuses_two_files_for_one_frame(tmp_path):
    """KITTI 2015's disp_occ_0/000003_10.png is frame 3 (not 10 for every file); a folder that
    holds two files of one frame is an error, not one of them picked."""
    kitti = tmp_path / "kitti"
    kitti.mkdir()
    for i in range(4):
        (kitti / f"{i:06d}_10.png").write_bytes(b"")
    assert {k: v.name for k, v in list_frame_files(kitti).items()} == {i: f"{i:06d}_10.png" for i in range(4)}
    (kitti / "000002_11.png").write_bytes(b"")  # the pair's second image, as in image_2/
    with pytest.raises(InputError, match=r"kitti: 000002_10\.png and 000002_11\.png are both frame 2"):
        list_frame_files(kitti)
    same = tmp_path / "same"
    same.mkdir()
    for name in ("7.png", "frame_7.png", "7.npy"):
        (same / name).write_bytes(b"")
    with pytest.raises(InputError, match="7.png and frame_7.png are both frame 7"):
        list_frame_files(same)
    assert list_frame_files(same, (".npy",))[7].name == "7.npy"


def test_read_disparity_errors(tmp_path):
    with pytest.raises(InputError, match="unsupported disparity file type '.exr'"):
        read_disparity(tmp_path / "a.exr")
    np.save(tmp_path / "a.npy", np.zeros((2, 2, 2), np.float32))
    with pytest.raises(InputError, match=r"single-channel \[H, W\] map, got shape \[2, 2, 2\]"):
        read_disparity(tmp_path / "a.npy")
    with pytest.raises(InputError, match="not found"):
        read_disparity(tmp_path / "b.png")


def test_read_disparity_says_a_npy_that_holds_no_numbers_is_not_a_disparity_array(tmp_path):
    """Any file named .npy gave numpy's "This file contains pickled (object) data. If you trust
    the file ..." advice, and an array of text a traceback."""
    (tmp_path / "junk.npy").write_bytes(b"junk\n")
    np.save(tmp_path / "objects.npy", np.array([[{}, None]], dtype=object), allow_pickle=True)
    np.save(tmp_path / "text.npy", np.array([["a", "b"]]))
    refusals = {
        "junk.npy": "not a disparity array (not a NumPy .npy file)",
        "objects.npy": "not a disparity array (it holds object values; a disparity map holds float or integer numbers)",
        "text.npy": "not a disparity array (it holds <U1 values; a disparity map holds float or integer numbers)",
    }
    for name, message in refusals.items():
        with pytest.raises(InputError) as err:
            read_disparity(tmp_path / name)
        assert str(err.value) == f"{tmp_path / name}: {message}"


def test_list_frame_files_says_a_file_is_no_folder(tmp_path):
    """export-video r1/disp/000000.npy said "folder not found" of a file that exists."""
    (tmp_path / "000000.npy").write_bytes(b"")
    with pytest.raises(InputError) as err:
        list_frame_files(tmp_path / "000000.npy")
    assert str(err.value) == (f"{tmp_path / '000000.npy'}: a file, where a folder of frame files is needed "
                              f"(such as {tmp_path})")


def test_one_channel_and_one_vertex_are_singular(tmp_path):
    """"with 1 channel(s)" and "1 vertices of 15 bytes announced"."""
    cv2.imwrite(str(tmp_path / "x.png"), np.zeros((2, 2), np.uint8))
    with pytest.raises(InputError, match="16-bit single channel, got uint8 with 1 channel$"):
        read_disparity_png(tmp_path / "x.png")
    from tcstereo_cli.io.disparity import read_ply

    whole = write_ply(tmp_path / "a.ply", np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8)).read_bytes()
    (tmp_path / "short.ply").write_bytes(whole[:-14])
    with pytest.raises(InputError, match="short.ply: 1 vertex of 15 bytes announced, 1 byte follows$"):
        read_ply(tmp_path / "short.ply")


def test_an_npy_map_is_read_through_one_open_file(tmp_path, monkeypatch):
    """The magic bytes, the header and the array come from one open handle: no stat by name, no second open."""
    import pathlib

    d = np.array([[1.5, 0.0], [2.0, -1.0]], np.float32)
    np.save(tmp_path / "d.npy", d)
    opened, stats = [], []
    real_open, real_load, real_is_file = os.open, np.load, pathlib.Path.is_file
    monkeypatch.setattr(os, "open", lambda name, *a, **k: opened.append(Path(name)) or real_open(name, *a, **k))
    monkeypatch.setattr(pathlib.Path, "is_file", lambda self, *a, **k: stats.append(self) or real_is_file(self, *a, **k))

    def load(f, *a, **k):
        if isinstance(f, (str, pathlib.Path)):  # np.load opening the file itself
            opened.append(f)
        return real_load(f, *a, **k)

    monkeypatch.setattr(np, "load", load)
    np.testing.assert_array_equal(read_disparity(tmp_path / "d.npy"), [[1.5, 0.0], [2.0, 0.0]])
    assert opened == [tmp_path / "d.npy"] and stats == [], (opened, stats)
    monkeypatch.undo()
    with pytest.raises(InputError, match=r"nope\.npy: disparity file not found"):
        read_disparity(tmp_path / "nope.npy")
    (tmp_path / "dir.npy").mkdir()
    with pytest.raises(InputError, match=r"dir\.npy: is a folder, not a disparity file$"):
        read_disparity(tmp_path / "dir.npy")
    (tmp_path / "text.npy").write_text("hello")
    with pytest.raises(InputError, match=r"text\.npy: not a disparity array \(not a NumPy \.npy file\)"):
        read_disparity(tmp_path / "text.npy")


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="needs signal.setitimer (POSIX)")
def test_an_interrupt_while_reading_is_a_keyboard_interrupt(tmp_path: Path) -> None:
    """A Ctrl-C landing inside np.fromfile's conversion of a Path came out as a SystemError (28 of
    3000 timed interrupts of PNG reads), which the commands do not take as an interrupt: a traceback
    and exit 1 instead of 130. 1000 interrupts at random moments of disparity and image reads must
    each arrive as KeyboardInterrupt."""
    from tcstereo_cli.io.frames import read_rgb

    png = tmp_path / "d.png"
    write_disparity_png(png, np.full((60, 80), 12.5, np.float32))
    image = tmp_path / "i.png"
    cv2.imwrite(str(image), np.zeros((60, 80, 3), np.uint8))

    def stop(*args: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, stop)
    rng = np.random.default_rng(0)
    outcomes: dict[str, int] = {}
    try:
        for k in range(1000):
            try:
                signal.setitimer(signal.ITIMER_REAL, float(rng.uniform(1e-5, 1e-3)))
                for _ in range(200):
                    read_disparity(png) if k % 2 else read_rgb(image)
                outcome = "finished"
            except KeyboardInterrupt:
                outcome = "KeyboardInterrupt"
            except SystemError:
                outcome = "SystemError"
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
    finally:
        signal.signal(signal.SIGALRM, previous)
    assert "SystemError" not in outcomes, outcomes
    assert outcomes.get("KeyboardInterrupt", 0) > 900, outcomes
