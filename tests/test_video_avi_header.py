"""The frame count an AVI announces is the one its own header states.

A finished AVI cut short afterwards (a partial copy or download) loses its index, written last, and ffmpeg then guesses
its duration from the file's size: an 8-frame file cut to 60 % "announced" 5 frames, so the loss was
understated in the warning (``decoded 4 of the 5 frames its header announces``) and a file short by
more than the truncation rule allows was read. The count now comes from the RIFF header (the first
video stream's ``strh`` length, which an OpenDML file keeps for the whole file, checked against the
main header's ``avih`` count), and any doubt about the header falls back to the duration's estimate.
A whole AVI announces exactly its frames (a 240 fps one announced one fewer); other containers keep
the duration's count.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from test_frames_pairing_faults import _one_error_line  # the one Error: line of a failed CLI run
from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.io import video
from tcstereo_cli.io.frames import open_frames
from tcstereo_cli.io.video import VideoWriter, probe_video

H, W = 24, 32


def _mjpg_avi(path: Path, n: int = 8, fps: float = 10, seed: int = 0) -> Path:
    """An MJPG .avi of ``n`` ``H`` x ``W`` noise frames (cv2.VideoWriter); skips the test without the codec."""
    rng = np.random.default_rng(seed)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    if not writer.isOpened():
        pytest.skip("OpenCV cannot write MJPG .avi files here")
    for _ in range(n):
        writer.write(rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
    writer.release()
    return path


def _cut(path: Path, out: Path, fraction: float) -> Path:
    """The first ``fraction`` of the bytes of ``path``, written to ``out`` (a recording stopped early)."""
    data = path.read_bytes()
    out.write_bytes(data[:int(len(data) * fraction)])
    return out


# --- real files ------------------------------------------------------------------------------

def test_a_cut_avi_announces_its_header_s_count_and_is_refused_as_truncated(tmp_path: Path) -> None:
    """Cut to 60 %, the 8-frame file decodes 3 frames: it announced the 5 ffmpeg guessed from its
    size and was read; the header's 8 makes it more than 2 frames short, so it is refused."""
    cut = _cut(_mjpg_avi(tmp_path / "whole.avi"), tmp_path / "cut.avi", 0.6)
    info = probe_video(cut)
    assert info.announced_frames == 8 and info.header_count and info.n_frames < 6
    with pytest.raises(InputError, match=f"^{re.escape(str(cut))}: video is truncated: the header announces 8 "
                                         f"frames but decoding stops at frame {info.n_frames}$"):
        open_frames(cut)


def test_the_run_of_a_cut_avi_names_the_header_s_count(tmp_path: Path, make_sequence) -> None:
    """The audit's run: a cut left video beside a folder of the right views it holds."""
    seq = make_sequence(tmp_path / "seq", n_frames=8, height=H, width=W)
    writer = cv2.VideoWriter(str(tmp_path / "left.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    if not writer.isOpened():
        pytest.skip("OpenCV cannot write MJPG .avi files here")
    for image in sorted(seq.left.glob("*.png")):
        writer.write(cv2.imread(str(image)))
    writer.release()
    cut = _cut(tmp_path / "left.avi", tmp_path / "cut.avi", 0.6)
    n = probe_video(cut).n_frames
    (tmp_path / "right").mkdir()
    for image in sorted(seq.right.glob("*.png"))[:n]:
        (tmp_path / "right" / image.name).write_bytes(image.read_bytes())
    result = CliRunner().invoke(cli, ["run", str(cut), str(tmp_path / "right"), "--calib", str(seq.calib),
                                      "--method", "sgbm", "--max-disp", "16", "-q", "--no-video",
                                      "-o", str(tmp_path / "out")])
    assert _one_error_line(result) == (f"Error: {cut}: video is truncated: the header announces 8 frames but "
                                       f"decoding stops at frame {n}")


@pytest.mark.parametrize("fps", [10, 240])
def test_an_avi_cut_by_one_frame_is_warned_about_with_the_header_s_count(tmp_path: Path, fps: int) -> None:
    """Cut to 90 %, 7 of 8 frames decode: ffmpeg's guess announced 7 and nothing was said; the
    header's 8 names the lost frame, at 240 fps too (the header's count is not rounded)."""
    cut = _cut(_mjpg_avi(tmp_path / "whole.avi", fps=fps), tmp_path / "cut.avi", 0.9)
    src = open_frames(cut)
    assert (len(src), src.info.announced_frames, src.info.count_slack, src.unplaced_losses()) == (7, 8, 0, 1)
    assert f"{cut}: decoded 7 of the 8 frames its header announces, and no gap in its frame times shows where the " \
           "lost one was (a damaged file): from there on, its frame k is a later frame of the recording" \
           in src.warnings


@pytest.mark.parametrize("fps", [10, 240])
def test_a_whole_avi_announces_exactly_its_frames(tmp_path: Path, fps: int) -> None:
    """An undamaged 8-frame file announces 8 (at 240 fps its rounded duration announced 7)."""
    whole = _mjpg_avi(tmp_path / "whole.avi", fps=fps)
    src = open_frames(whole)
    assert (len(src), src.info.announced_frames, src.info.demuxed_frames, src.info.header_count) == (8, 8, 8, True)
    assert src.warnings == [] and src.unplaced_losses() == 0


def test_a_garbled_avi_header_falls_back_to_the_duration_s_count(tmp_path: Path) -> None:
    """A cut file whose OpenDML count (which ffmpeg does not read) disagrees with its stream's length:
    the header is in doubt, and the count is ffmpeg's duration times the frame rate, as before."""
    data = bytearray(_cut(_mjpg_avi(tmp_path / "whole.avi"), tmp_path / "cut.avi", 0.6).read_bytes())
    at = data.find(b"odml")  # ffmpeg keeps room for it in a JUNK chunk, a LIST once the file outgrows 1 GB
    if at < 8 or data[at - 8:at - 4] != b"JUNK" or data[at + 4:at + 8] != b"dmlh":
        pytest.skip("this OpenCV keeps no room for an OpenDML header")
    data[at - 8:at - 4] = b"LIST"
    struct.pack_into("<I", data, at + 12, 9)
    (garbled := tmp_path / "garbled.avi").write_bytes(bytes(data))
    gen, meta = video._open_reader(garbled)
    gen.close()
    info = probe_video(garbled)
    assert (info.announced_frames, info.header_count) == (round(meta["duration"] * meta["fps"]), False)
    assert info.announced_frames != 8


def test_another_container_keeps_the_duration_s_count(tmp_path: Path) -> None:
    """A 4-frame 240 fps mp4 lasts 0.0167 s, given as 0.02 s: it announces 5, within its slack."""
    with VideoWriter(tmp_path / "v.mp4", fps=240) as vw:
        for k in range(4):
            vw.write(np.full((H, W, 3), 40 * k, np.uint8))
    info = probe_video(tmp_path / "v.mp4")
    assert (info.n_frames, info.announced_frames, info.count_slack, info.header_count) == (4, 5, 1, False)


# --- hand-made headers -----------------------------------------------------------------------

def _chunk(fourcc: bytes, data: bytes) -> bytes:
    return fourcc + struct.pack("<I", len(data)) + data + b"\0" * (len(data) & 1)


def _list(kind: bytes, *chunks: bytes) -> bytes:
    return _chunk(b"LIST", kind + b"".join(chunks))


def _avih(total: int) -> bytes:
    """A 56-byte main header: 100 ms a frame, ``total`` frames, one stream, 32x24."""
    return _chunk(b"avih", struct.pack("<10I4I", 100000, 0, 0, 0x10, total, 0, 1, 0, W, H, 0, 0, 0, 0))


def _strh(kind: bytes = b"vids", length: int = 8, scale: int = 1, rate: int = 10, size: int = 56) -> bytes:
    head = struct.pack("<4s4sIHHIIIIIIII", kind, b"MJPG", 0, 0, 0, 0, scale, rate, 0, length, 0, 0xFFFFFFFF, 0)
    return _chunk(b"strh", (head + struct.pack("<4h", 0, 0, W, H))[:size])


def _avi(*hdrl: bytes, form: bytes = b"AVI ") -> bytes:
    """A RIFF of ``hdrl`` and a ``movi`` list announced longer than the file (as a cut file's is)."""
    body = form + _list(b"hdrl", *hdrl) + b"LIST" + struct.pack("<I", 100000) + b"movi00dc"
    return b"RIFF" + struct.pack("<I", len(body) + 100000) + body


_STRF = _chunk(b"strf", struct.pack("<IiiHH4sIiiII", 40, W, H, 1, 24, b"MJPG", W * H * 3, 0, 0, 0, 0))
_VIDS = _list(b"strl", _strh(), _STRF)


def _frames_of(tmp_path: Path, data: bytes) -> int | None:
    (path := tmp_path / "hand.avi").write_bytes(data)
    return video._avi_header_frames(path)


@pytest.mark.parametrize("data, frames", [
    (_avi(_avih(8), _VIDS), 8),
    # OpenDML: the main header counts the first RIFF chunk's frames, the stream's length and dmlh all
    (_avi(_avih(390), _list(b"strl", _strh(length=400), _STRF),
          _list(b"odml", _chunk(b"dmlh", struct.pack("<I", 400)))), 400),
    (_avi(_avih(8), _VIDS, _list(b"odml", _chunk(b"dmlh", bytes(248)))), 8),  # an unfilled dmlh (a small file)
    (_avi(_avih(8), _list(b"strl", _strh(b"auds", length=44100, rate=44100)), _VIDS), 8),  # the video stream's
    (_avi(_avih(8), _chunk(b"JUNK", bytes(4121)), _VIDS), 8),  # room kept for an index, of an odd size
    (_avi(_avih(8), _list(b"strl", _strh(size=48), _STRF)), 8),  # the older 48-byte stream header
], ids=["plain", "opendml", "unfilled-dmlh", "audio-first", "junk", "short-strh"])
def test_a_hand_made_avi_header_gives_the_video_stream_s_length(tmp_path: Path, data: bytes, frames: int) -> None:
    assert _frames_of(tmp_path, data) == frames


@pytest.mark.parametrize("data", [
    b"",
    b"RIFF",
    _avi(_avih(8), _VIDS)[:60],  # cut inside its header
    _avi(_avih(8), _VIDS, form=b"WAVE"),
    b"RIFX" + _avi(_avih(8), _VIDS)[4:],
    _avi(_VIDS),  # no main header
    _avi(_avih(8)),  # no stream
    _avi(_avih(8), _list(b"strl", _strh(b"auds"))),  # no video stream
    _avi(_avih(8), _list(b"strl", _STRF)),  # a stream list without its header
    _avi(_avih(8), _list(b"strl", _strh(size=40))),  # a stream header too short
    _avi(_chunk(b"avih", bytes(40)), _VIDS),  # a main header too short
    _avi(_avih(8), _list(b"strl", _strh(length=0), _STRF)),  # never filled in
    _avi(_avih(8), _list(b"strl", _strh(scale=0), _STRF)),  # no frame rate
    _avi(_avih(8), _list(b"strl", _strh(rate=0), _STRF)),
    _avi(_avih(9), _list(b"strl", _strh(length=8), _STRF)),  # a total below the first chunk's count
    _avi(_avih(8), _VIDS, _list(b"odml", _chunk(b"dmlh", struct.pack("<I", 9)))),  # counts that disagree
    _avi(_avih(8), b"strl" + struct.pack("<I", 10 ** 6), _VIDS),  # a chunk that overruns the header list
    _avi(_avih(8), _VIDS)[:16] + struct.pack("<I", 10 ** 6) + _avi(_avih(8), _VIDS)[20:],  # hdrl past the file
    b"RIFF" + struct.pack("<I", 10 ** 6) + b"AVI " + np.random.default_rng(1).bytes(4000),
    b"RIFF" + struct.pack("<I", 10 ** 6) + b"AVI " + _chunk(b"LIST", b"hd"),
], ids=["empty", "riff-only", "cut-header", "wave", "rifx", "no-avih", "no-strl", "no-vids", "no-strh",
        "short-strh", "short-avih", "zero-length", "zero-scale", "zero-rate", "below-avih", "dmlh-differs",
        "overrun", "hdrl-past-file", "garbage", "tiny-list"])
def test_a_garbled_avi_header_is_doubted(tmp_path: Path, data: bytes) -> None:
    """Any doubt gives ``None``, and :func:`probe_video` keeps the duration's count."""
    assert _frames_of(tmp_path, data) is None


def test_a_header_is_read_within_its_first_bytes(tmp_path: Path) -> None:
    """The header list is read from the file's first bytes only: one longer than they is doubted."""
    big = _avi(_avih(8), _chunk(b"JUNK", bytes(video._AVI_HEAD_BYTES)), _VIDS)
    assert _frames_of(tmp_path, big) is None
    assert _frames_of(tmp_path, _avi(_avih(8), _chunk(b"JUNK", bytes(video._AVI_HEAD_BYTES // 2)), _VIDS)) == 8
