"""Inputs that paired the views' frames wrongly without a word, and the inputs beside them that
must keep working.

* A frame saved twice in a folder (``000002.png`` and ``000002.jpg``) turned pairing by number off
  and shifted every later frame by one; it is refused naming both files.
* A damaged video that decodes one frame fewer than its header announces was offered ``--end``,
  which paired its later frames with the other view's next ones; the mismatch names the loss. An
  AVI whose damaged chunk ffmpeg stepped over (reading it in file order) numbered the frames after it
  one early, so ``--end`` paired them off by one: it is read by its index, and without an index such
  a loss is refused whatever ``--end``.
* A black first frame of a 16-bit stream set the sample depth to 8 bits, so every later frame of a
  12-bit camera was clipped to white; the first frame that shows the scene sets it. A nearly black
  one (sensor noise peaking at 70) still did: no frame within 8 bits decides, the first above does.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.io.frames import HalfFrameSource, open_frames, open_stereo


def _calib(path: Path, h: int, w: int) -> Path:
    """A calib.json for ``h`` x ``w`` frames (fx 50 px, baseline 0.1 m), written to ``path``."""
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.io.calib import write_calibration_json

    write_calibration_json(path, StereoCalibration(50.0, 50.0, (w - 1) / 2, (h - 1) / 2, 0.1))
    return path


def _one_error_line(result) -> str:
    """The one ``Error:`` line of a CLI run that failed with exit 1 and no traceback."""
    assert result.exit_code == 1, result.output
    assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output
    (line,) = [ln for ln in result.output.splitlines() if ln.startswith("Error")]
    return line


# --- one frame twice in a folder -------------------------------------------------------------

def _export_as_jpeg(png: Path, name: str | None = None) -> Path:
    """``png`` written again beside it as a JPEG (``name``, default its stem + ``.jpg``)."""
    jpg = png.with_name(name or f"{png.stem}.jpg")
    assert cv2.imwrite(str(jpg), cv2.imread(str(png)))
    return jpg


@pytest.mark.parametrize("view", ["left", "right"])
def test_a_frame_saved_twice_in_either_view_is_refused_naming_both_files(make_sequence, tmp_path, view):
    """left/000002.png and left/000002.jpg: the run said "left has 5 frames but right has 4 (--end 4
    ...)", and --end 4 paired left 000002.jpg with right 000002.png, then every later pair off by one."""
    seq = make_sequence(tmp_path / "seq", n_frames=4)
    folder = getattr(seq, view)
    _export_as_jpeg(folder / "000002.png")
    message = (f"{folder / '000002.jpg'} and {folder / '000002.png'} have the same frame number 2; keep one, or give a "
               f"quoted glob of one kind ('{folder / '*.png'}')")
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        open_stereo(seq.left, seq.right)
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        open_stereo(seq.left, seq.right, end=4)  # the old advice is no way round it
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "--calib", str(seq.calib), "--method",
                                      "sgbm", "--max-disp", "16", "--end", "4", "-q", "-o", str(tmp_path / "out")])
    assert _one_error_line(result) == f"Error: {message}"


def test_a_frame_number_written_with_other_zeros_or_a_name_in_two_formats_is_one_frame(tmp_path):
    """2.png beside 000002.png is frame 2 twice; a.png beside a.jpg (no number) is one frame twice."""
    (tmp_path / "padded").mkdir()
    for name in ("000000.png", "000001.png", "000002.png"):
        assert cv2.imwrite(str(tmp_path / "padded" / name), np.zeros((4, 5, 3), np.uint8))
    shutil.copy(tmp_path / "padded" / "000002.png", tmp_path / "padded" / "2.png")
    with pytest.raises(InputError, match=rf"^{re.escape(str(tmp_path / 'padded' / '000002.png'))} and "
                                         rf"{re.escape(str(tmp_path / 'padded' / '2.png'))} have the same "
                                         r"frame number 2; keep one$"):  # no glob of one suffix takes one
        open_frames(tmp_path / "padded")
    (tmp_path / "named").mkdir()
    for name in ("a.png", "b.png"):
        assert cv2.imwrite(str(tmp_path / "named" / name), np.zeros((4, 5, 3), np.uint8))
    assert len(open_frames(tmp_path / "named")) == 2  # names without numbers, each once: read in order
    _export_as_jpeg(tmp_path / "named" / "a.png")
    with pytest.raises(InputError, match=rf"^{re.escape(str(tmp_path / 'named' / 'a.jpg'))} and "
                                         rf"{re.escape(str(tmp_path / 'named' / 'a.png'))} have the same name a; "
                                         r"keep one, or give a quoted glob of one kind "
                                         rf"\('{re.escape(str(tmp_path / 'named'))}/\*\.(png|jpg)'\)$"):
        open_frames(tmp_path / "named")


def test_frames_that_share_a_number_but_not_a_name_still_open(tmp_path):
    """KITTI's image_2 holds both images of each pair (000000_10.png, 000000_11.png: frame number 0
    twice); names that are times are compared as written (1.5 and 1.05 are two times); a glob over
    two folders may match one name in each. All open as before; only a time saved twice is refused."""
    img = np.zeros((4, 5, 3), np.uint8)
    for view in ("image_2", "image_3"):
        (tmp_path / view).mkdir()
        for name in ("000000_10.png", "000000_11.png", "000001_10.png", "000001_11.png"):
            assert cv2.imwrite(str(tmp_path / view / name), img)
    left, right = open_stereo(tmp_path / "image_2", tmp_path / "image_3")
    assert [left.name(i) for i in range(len(left))] == ["000000_10.png", "000000_11.png", "000001_10.png",
                                                        "000001_11.png"]
    assert [right.name(i) for i in range(len(right))] == [left.name(i) for i in range(len(left))]
    (tmp_path / "timed").mkdir()
    for name in ("1.05.png", "1.5.png", "1.95.png"):
        assert cv2.imwrite(str(tmp_path / "timed" / name), img)
    timed = open_frames(tmp_path / "timed")
    np.testing.assert_allclose(timed.timestamps, [1.05, 1.5, 1.95])
    # numbers other than the frame number are compared as written: two cameras' frames, a name with a number
    # inside (they were refused as "the same frame number 2" and "the same name frame1_a")
    (tmp_path / "cams").mkdir()
    for name in ("cam1_000002.png", "cam01_000002.png", "frame1_a.png", "frame01_a.png"):
        assert cv2.imwrite(str(tmp_path / "cams" / name), img)
    assert len(open_frames(tmp_path / "cams")) == 4
    for scene in ("a", "b"):
        (tmp_path / "scenes" / scene).mkdir(parents=True)
        assert cv2.imwrite(str(tmp_path / "scenes" / scene / "000000.png"), img)
    assert len(open_frames(tmp_path / "scenes" / "*" / "*.png")) == 2
    _export_as_jpeg(tmp_path / "timed" / "1.5.png")
    with pytest.raises(InputError, match=rf"^{re.escape(str(tmp_path / 'timed' / '1.5.jpg'))} and "
                                         rf"{re.escape(str(tmp_path / 'timed' / '1.5.png'))} have the same name 1\.5; "
                                         r"keep one, or give a quoted glob of one kind "
                                         rf"\('{re.escape(str(tmp_path / 'timed' / '*.png'))}'\)$"):
        open_frames(tmp_path / "timed")


# --- a damaged video one frame short ---------------------------------------------------------

def _mjpg_avi(path: Path, n: int, seed: int = 0) -> Path:
    """An MJPG .avi of ``n`` 48x64 noise frames (cv2.VideoWriter); skips the test without the codec."""
    rng = np.random.default_rng(seed)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    if not writer.isOpened():
        pytest.skip("OpenCV cannot write MJPG .avi files here")
    for _ in range(n):
        writer.write(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))
    writer.release()
    return path


def _damage_one_frame(avi: Path, out: Path, k: int = 2) -> Path:
    """``avi`` with the chunk header of frame ``k`` (``00dc`` and its size) and the start of its JPEG
    zeroed, written to ``out``, as a stretch of zeros over a chunk boundary leaves it: ffmpeg decodes
    every frame but that one, with no error, and times the frames after it as if none were lost
    (a JPEG zeroed whole leaves a gap in the times instead, by which the views pair)."""
    data = bytearray(avi.read_bytes())
    start = [m.start() for m in re.finditer(rb"\xff\xd8\xff", bytes(data))][k] - 8  # the JPEG's chunk header
    assert data[start:start + 4] == b"00dc"
    data[start:start + 16] = bytes(16)
    out.write_bytes(bytes(data))
    return out


def _frames_of(video: Path) -> list[np.ndarray]:
    return [frame for _, frame in open_frames(video).iter_frames()]


def _without_index(avi: Path, out: Path) -> Path:
    """``avi`` with its index (``idx1``) renamed to a chunk nobody reads, as a file cut off before
    its index was written leaves it, written to ``out``."""
    data = bytearray(avi.read_bytes())
    at = data.rfind(b"idx1")
    data[at:at + 4] = b"JUNK"
    out.write_bytes(bytes(data))
    return out


def test_a_damaged_avi_is_read_by_its_index_and_its_frames_keep_their_places(tmp_path):
    """A 6-frame MJPG .avi whose frame 2's chunk header is damaged decoded 5 frames, timed 0.1 s
    apart (no gap to pair by): ffmpeg read it in file order, stepped over the chunk and numbered the
    file's frames 3-5 as 2-4, so the --end 5 it was offered paired them with the other view's 2-4.
    Read by its index, every frame is where the file has it, and the views pair frame by frame."""
    good = _mjpg_avi(tmp_path / "R.avi", 6)
    whole = _mjpg_avi(tmp_path / "L.avi", 6, seed=1)
    damaged = _damage_one_frame(whole, tmp_path / "Ld.avi")
    left, right = open_stereo(damaged, good, end=5)
    assert (len(left), len(right)) == (6, 6)
    assert all(np.array_equal(a, b) for a, b in zip(_frames_of(damaged), _frames_of(whole), strict=True))
    src = open_frames(damaged)
    np.testing.assert_allclose(src.timestamps, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert src.warnings == []
    assert (len(src), src.info.announced_frames, src.info.demuxed_frames, src.unplaced_losses()) == (6, 6, 6, 0)


def test_a_frame_lost_where_nothing_places_it_is_refused_whatever_the_end(tmp_path):
    """The same damage in an AVI without its index: ffmpeg reads it in file order, 5 of the 6 frames
    its header announces, the file's frames 3-5 as 2-4. --end 5 paired them off by one (exit 0); the
    pair is now refused, with --end or without, naming the file and its count, and a view of it
    alone warns."""
    good = _mjpg_avi(tmp_path / "R.avi", 6)
    whole = _mjpg_avi(tmp_path / "L.avi", 6, seed=1)
    damaged = _without_index(_damage_one_frame(whole, tmp_path / "Ld.avi"), tmp_path / "Ldn.avi")
    shifted = _frames_of(damaged)
    assert len(shifted) == 5 and np.array_equal(shifted[2], _frames_of(whole)[3])  # what --end 5 paired with frame 2
    lost = (f"{damaged} decoded 5 of the 6 frames its header announces, and no gap in its frame times shows where "
            "the lost one was (a damaged file)")
    said = f"left {lost}: from there on its frames would pair with later frames of right {good}, with or without --end"
    for end in (5, None):
        with pytest.raises(InputError, match=f"^{re.escape(said)}$"):
            open_stereo(damaged, good, end=end)
    with pytest.raises(InputError, match=f"^right {re.escape(lost)}: from there on its frames would pair with later "
                                         f"frames of left {re.escape(str(good))}, with or without --end$"):
        open_stereo(good, damaged, end=5)
    calib = _calib(tmp_path / "calib.json", 48, 64)
    result = CliRunner().invoke(cli, ["run", str(damaged), str(good), "--calib", str(calib), "--method", "sgbm",
                                      "--max-disp", "16", "--end", "5", "-q", "-o", str(tmp_path / "out")])
    assert _one_error_line(result) == f"Error: {said}"
    src = open_frames(damaged)
    assert src.warnings == [f"{damaged}: {lost[len(str(damaged)) + 1:]}: from there on, its frame k is a later frame "
                            "of the recording"]
    assert (len(src), src.info.announced_frames, src.info.demuxed_frames, src.time_gaps().size) == (5, 6, 5, 0)
    assert src.unplaced_losses() == 1
    assert HalfFrameSource(src, "sbs", "left").announced_frames == 6  # a view cut from it announces as it does


def test_a_last_frame_that_does_not_decode_keeps_the_end_it_is_offered(tmp_path):
    """The last JPEG of a 6-frame .avi zeroed: ffmpeg reads its packet but cannot decode it, so the
    5 frames before keep their places; the mismatch names the shortfall and --end 5 pairs them."""
    good = _mjpg_avi(tmp_path / "R.avi", 6)
    whole = _mjpg_avi(tmp_path / "L.avi", 6, seed=1)
    data = bytearray(whole.read_bytes())
    start = [m.start() for m in re.finditer(rb"\xff\xd8\xff", bytes(data))][5]
    stop = data.index(b"\xff\xd9", start) + 2
    data[start:stop] = bytes(stop - start)
    (damaged := tmp_path / "Ld.avi").write_bytes(bytes(data))
    said = (f"left {damaged} has 5 frames but right {good} has 6 (--end 5 uses the frames both have); left {damaged} "
            "decoded 5 of the 6 frames its header announces: if one was lost (a damaged file), the frames after it "
            "pair with the other view's next")
    with pytest.raises(InputError, match=f"^{re.escape(said)}$"):
        open_stereo(damaged, good)
    left, _ = open_stereo(damaged, good, end=5)
    assert all(np.array_equal(a, b) for a, b in zip(_frames_of(damaged), _frames_of(whole)[:5], strict=True))
    assert len(left) == 5
    src = open_frames(damaged)
    assert (len(src), src.info.announced_frames, src.info.demuxed_frames, src.unplaced_losses()) == (5, 6, 6, 0)


def test_a_header_that_counts_a_frame_too_many_by_its_rounding_keeps_the_end_hint(tmp_path):
    """A 4-frame 240 fps .mp4 lasts 0.0167 s, which ffmpeg gives as 0.02 s: 4.8 frames, announced
    as 5. That is the header's rounding (1/100 s, a frame at 240 fps), no lost frame: --end is
    offered as before and pairs the frames. (An .avi announces the count its RIFF header states,
    unrounded: tests/test_video_avi_header.py.)"""
    def mp4(path: Path, n: int) -> Path:
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 240, (64, 48))
        if not writer.isOpened():
            pytest.skip("OpenCV cannot write mp4v .mp4 files here")
        for k in range(n):
            writer.write(np.full((48, 64, 3), 40 * k, np.uint8))
        writer.release()
        return path

    left, right = mp4(tmp_path / "L.mp4", 4), mp4(tmp_path / "R.mp4", 6)
    with pytest.raises(InputError, match=rf"^left {re.escape(str(left))} has 4 frames but right "
                                         rf"{re.escape(str(right))} has 6 \(--end 4 uses the frames both have\); "
                                         r"left .* decoded 4 of the 5 "):
        open_stereo(left, right)
    assert len(open_stereo(left, right, end=4)[0]) == 4
    src = open_frames(left)
    assert (len(src), src.info.announced_frames, src.info.count_slack, src.unplaced_losses()) == (4, 5, 1, 0)


def test_videos_of_different_lengths_that_match_their_headers_keep_the_end_hint(tmp_path):
    """Two cameras that stopped on different frames (each file whole): --end is still offered."""
    left, right = _mjpg_avi(tmp_path / "L.avi", 6), _mjpg_avi(tmp_path / "R.avi", 4, seed=1)
    assert open_frames(right).info.announced_frames == 4
    with pytest.raises(InputError, match=rf"^left {re.escape(str(left))} has 6 frames but right "
                                         rf"{re.escape(str(right))} has 4 \(--end 4 uses the frames both have\)$"):
        open_stereo(left, right)
    assert len(open_stereo(left, right, end=4)[0]) == 6


# --- a black first frame of 16-bit frames ----------------------------------------------------

def _gray16(path: Path, values) -> None:
    assert cv2.imwrite(str(path), np.asarray(values, dtype=np.uint16))


@pytest.mark.parametrize("first_peak", [0, 39])
def test_a_black_first_frame_does_not_decide_the_depth_of_16_bit_samples(tmp_path, first_peak):
    """Frame 0 black (or peaking at 39) then 12-bit frames: the depth was 8 bits ("taken as 8-bit data"),
    every later frame clipped to white; frame 1, the first that shows the scene, now sets 12 bits."""
    for view, top in (("l", 3000), ("r", 4000)):
        (tmp_path / view).mkdir()
        _gray16(tmp_path / view / "000000.png", [[first_peak, 0], [0, 0]])
        _gray16(tmp_path / view / "000001.png", [[top, 1000], [0, 2048]])
        _gray16(tmp_path / view / "000002.png", [[4095, 0], [0, 100]])
    left, right = open_stereo(tmp_path / "l", tmp_path / "r")
    assert left.samples is right.samples
    assert (left.samples.bits, left.samples.auto, left.samples.peak, left.samples.reference) == (
        12, True, 4000, str(tmp_path / "r" / "000001.png"))
    frames = dict(left.iter_frames())
    np.testing.assert_array_equal(frames[1][..., 0], [[187, 62], [0, 128]])  # round(v * 255 / 4095)
    np.testing.assert_array_equal(frames[2][..., 0], [[255, 0], [0, 6]])
    assert left.samples.clipped == 0
    # a given depth is taken as given; from --start 1, frame 1 decides as the first frame used
    assert open_stereo(tmp_path / "l", tmp_path / "r", bit_depth=16)[0].samples.bits == 16
    later = open_stereo(tmp_path / "l", tmp_path / "r", start=1)[0].samples
    assert (later.bits, later.reference) == (12, str(tmp_path / "r" / "000001.png"))


def test_a_gray16_video_whose_first_frame_is_black_takes_its_depth_from_the_next(tmp_path):
    """A gray16 FFV1 video of a 10-bit camera whose frame 0 is black: it was read as 8-bit (frames 1
    and 2 white); frame 1's 1000 now sets 10 bits, and frame 2's 1100 is counted as clipped."""
    import subprocess

    import imageio_ffmpeg

    frames = tmp_path / "frames"
    frames.mkdir()
    _gray16(frames / "000000.png", np.zeros((16, 16)))
    for k in (1, 2):
        _gray16(frames / f"{k:06d}.png", np.full((16, 16), 900 + 100 * k))  # 10-bit samples
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-i", str(frames / "%06d.png"), "-c:v",
                    "ffv1", "-pix_fmt", "gray16le", str(tmp_path / "g16.mkv")], check=True)
    src = open_frames(tmp_path / "g16.mkv")
    assert (src.samples.bits, src.samples.peak, src.samples.reference) == (10, 1000, f"{tmp_path / 'g16.mkv'} frame 1")
    assert [int(img[0, 0, 0]) for _, img in src.iter_frames()] == [0, 249, 255]  # 1000, 1100 (clipped) of 1023
    assert src.samples.clipped == 1


def _noise_peaking_at_70(shape: tuple[int, int] = (16, 16)) -> np.ndarray:
    """A nearly black 16-bit frame: read noise 0-12 with two hot samples, the largest 70."""
    noise = np.random.default_rng(0).integers(0, 13, shape).astype(np.uint16)
    noise[3, 4], noise[9, 1] = 70, 61
    return noise


def test_a_nearly_black_first_frame_whose_noise_peaks_over_64_does_not_decide_the_depth(tmp_path):
    """Frame 0 black but for sensor noise peaking at 70, then a 12-bit scene (up to 4080): frame 0
    decided alone (70 is above the 64 a black frame stayed under), 8 bits, and every later frame was
    clipped (2048 -> 255, 2 images clipped). No frame whose samples all fit in 8 bits decides: the
    first holding one above 255 does, 12 bits."""
    scene = (np.arange(256).reshape(16, 16) * 16).astype(np.uint16)  # 0 .. 4080
    for view, top in (("l", 4080), ("r", 4000)):
        (tmp_path / view).mkdir()
        _gray16(tmp_path / view / "000000.png", _noise_peaking_at_70())
        for k in (1, 2):
            _gray16(tmp_path / view / f"{k:06d}.png", np.minimum(scene, top))
    left, right = open_stereo(tmp_path / "l", tmp_path / "r")
    samples = left.samples
    assert (samples.bits, samples.peak, samples.reference) == (12, 4080, str(tmp_path / "l" / "000001.png"))
    frames = dict(left.iter_frames())
    assert [int(frames[1][8, 0, 0]), int(frames[1][15, 15, 0]), int(frames[0].max())] == [128, 254, 4]
    assert left.samples.clipped == 0
    one = open_frames(tmp_path / "l")
    assert (one.samples.bits, one.samples.reference) == (12, str(tmp_path / "l" / "000001.png"))


def test_a_dim_first_frame_of_8_bit_samples_in_16_bit_files_stays_8_bit(tmp_path):
    """8-bit samples in 16-bit files whose frame 0 is dim (peak 70): no frame is above 255, so the
    stream stays 8-bit, set by frame 0, and its frames read as their samples, nothing clipped."""
    dim = _noise_peaking_at_70()
    for k, frame in enumerate((dim, dim * 3, np.minimum(dim * 4, 255))):
        _gray16(tmp_path / f"{k:06d}.png", frame)
    src = open_frames(tmp_path)
    assert (src.samples.bits, src.samples.peak, src.samples.reference) == (8, 70, str(tmp_path / "000000.png"))
    frames = dict(src.iter_frames())
    assert [int(frames[k].max()) for k in range(3)] == [70, 210, 255] and src.samples.clipped == 0
    np.testing.assert_array_equal(frames[0][..., 0], dim)


def test_a_frame_the_depth_look_cannot_read_is_refused_only_when_it_is_used(tmp_path):
    """A black frame 0, then a damaged file: the look for the frame that shows the depth refused the
    stream at open, though a run that ends before frame 1 never reads it; the frames read decide
    (8 bits), and the damaged one is refused where it is read."""
    _gray16(tmp_path / "000000.png", np.zeros((4, 4)))
    (tmp_path / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(40))
    _gray16(tmp_path / "000002.png", np.full((4, 4), 3000))
    src = open_frames(tmp_path)
    assert (src.samples.bits, src.samples.reference) == (8, str(tmp_path / "000000.png"))
    assert [i for i, _ in src.iter_frames(0, 1)] == [0]
    damaged = re.escape(str(tmp_path / "000001.png"))
    with pytest.raises(InputError, match=rf"^{damaged}: cannot decode image \(frame 1\)"):
        list(src.iter_frames())


def test_sixteen_bit_frames_dark_for_longer_than_is_read_keep_the_first_frame_s_depth(tmp_path):
    """61 black frames, then the scene: none of the first frame and the 60 after it that are read
    shows the scene, so the first frame's depth is kept (8 bits, the scene clipped later and warned
    about) instead of a refusal, which refused runs and exports that give --bit-depth too, and dark
    streams (a night scene) by their length; --bit-depth and a later --start still read it."""
    folder = tmp_path / "dark"
    folder.mkdir()
    for k in range(61):
        _gray16(folder / f"{k:06d}.png", [[k % 2, 0]])
    _gray16(folder / "000061.png", [[3000, 0]])
    dark = open_frames(folder)
    assert (dark.samples.bits, dark.samples.reference) == (8, str(folder / "000000.png"))
    assert open_frames(folder, first=1).samples.bits == 12  # frame 61 is the 60th after frame 1
    shutil.copytree(folder, tmp_path / "right")
    assert open_stereo(folder, tmp_path / "right", bit_depth=12)[0].samples.bits == 12


def test_a_run_on_12_bit_frames_after_a_black_one_finds_disparity(stereo_sequence, tmp_path):
    """The audit's run: 16-bit views (8-bit frames x 16) whose frame 0 is black gave 0 % valid
    disparity on every frame, exit 0; now the frames after it are read as 12-bit and match."""
    views = {}
    for view in ("left", "right"):
        views[view] = tmp_path / f"{view}16"
        views[view].mkdir()
        for f in sorted(getattr(stereo_sequence, view).glob("*.png")):
            img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED).astype(np.uint16) * 16
            assert cv2.imwrite(str(views[view] / f.name), img * 0 if f.name == "000000.png" else img)
    result = CliRunner().invoke(cli, ["run", str(views["left"]), str(views["right"]), "--calib",
                                      str(stereo_sequence.calib), "--method", "sgbm", "--max-disp", "16", "--no-video",
                                      "-q", "-o", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "out" / "run.json").read_text())
    assert doc["settings"]["inputs"]["bit_depth"] == 12
    assert [r["disparity"]["valid_pct"] > 50 for r in doc["per_frame"]] == [False, True, True, True]
