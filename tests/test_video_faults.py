"""The video writer's faults: an output folder named like an option, ffmpeg's reason for a
failure (and nothing else of its log), an interrupted start, and the preview video's refusals
of disparity maps that cannot make one video."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.io import video
from tcstereo_cli.io.disparity import write_disparity, write_npy
from tcstereo_cli.io.video import VideoWriter, ffmpeg_failure, probe_video, read_video_frames
from tcstereo_cli.preview_video import render_disparity_video

H, W = 24, 32


def _frame(i: int, h: int = H, w: int = W) -> np.ndarray:
    f = np.zeros((h, w, 3), np.uint8)
    f[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    f[..., 2] = (60 + 40 * i) % 256
    return f


@pytest.mark.parametrize("folder", ["-v", "a:b"])
def test_a_relative_output_folder_named_like_an_option_or_a_protocol_is_written(tmp_path: Path, monkeypatch,
                                                                                 folder: str) -> None:
    """ffmpeg took the relative temporary ``-v/.clip.tmp-....mp4`` for an option and the write
    ended in a broken pipe (``a:b/...``: 'Protocol not found'); it now gets absolute paths, the
    reading back of the file included."""
    monkeypatch.chdir(tmp_path)
    with VideoWriter(Path(folder) / "clip.mp4", fps=5) as vw:
        for i in range(2):
            vw.write(_frame(i))
    info = probe_video(Path(folder) / "clip.mp4")
    assert (info.n_frames, info.size) == (2, (H, W))
    assert len(list(read_video_frames(Path(folder) / "clip.mp4"))) == 2
    assert [p.name for p in (tmp_path / folder).iterdir()] == ["clip.mp4"]


#: what ffmpeg 9 logs (``-loglevel level+warning``) when its output is on a read-only file system
_READ_ONLY_LOG = (
    "[out#0/mp4 @ 0x5595b50b6e80] [fatal] Error opening output /mnt/.v.tmp-0a1b2c3d.mp4: Read-only file system\n"
    "[error] Error opening output file /mnt/.v.tmp-0a1b2c3d.mp4.\n"
    "[fatal] Error opening output files: Read-only file system\n"
)


def test_ffmpeg_failure_is_the_system_reason_or_the_last_error_line() -> None:
    assert ffmpeg_failure(_READ_ONLY_LOG) == "Read-only file system"
    assert ffmpeg_failure("[out#0/mp4 @ 0x1] [error] Error writing trailer: No space left on device\n") == \
        "No space left on device"
    assert ffmpeg_failure("[in#0 @ 0x1] [warning] Packet corrupt (stream = 0, dts = 0).\n"
                          "[rawvideo @ 0x2] [error] Invalid buffer size, packet size 2000 < expected frame_size 2304\n") \
        == "Invalid buffer size, packet size 2000 < expected frame_size 2304"
    assert ffmpeg_failure("[in#0 @ 0x1] [warning] Packet corrupt (stream = 0, dts = 0).\n") is None


def _fake_ffmpeg(tmp_path: Path, monkeypatch, body: str) -> None:
    exe = tmp_path / "fake-ffmpeg"
    exe.write_text(f"#!/bin/sh\n{body}\n")
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    video.ffmpeg_exe()  # the real one checked (and cached) first
    monkeypatch.setattr(video, "ffmpeg_exe", lambda: str(exe))


def test_a_failing_ffmpeg_gives_its_reason_in_one_line_and_shows_nothing(tmp_path: Path, monkeypatch, capfd) -> None:
    """A read-only file system printed three ffmpeg lines and then 'cannot write v.mp4: [Errno 32]
    Broken pipe'; now nothing of ffmpeg's log, and the reason it gave."""
    log = tmp_path / "log.txt"
    log.write_text(_READ_ONLY_LOG)
    _fake_ffmpeg(tmp_path, monkeypatch, f"cat '{log}' >&2\nexit 226")
    out = tmp_path / "out"
    for frames in (1, 40):  # the pipe takes the first frame, or breaks at a later one
        capfd.readouterr()
        with pytest.raises(OutputError) as caught:
            with VideoWriter(out / "v.mp4", fps=10) as vw:
                for i in range(frames):
                    vw.write(_frame(i))
        assert str(caught.value) == f"cannot write {out / 'v.mp4'}: Read-only file system"
        assert capfd.readouterr() == ("", "")
        assert list(out.iterdir()) == []


def test_an_ffmpeg_killed_by_a_signal_is_named_by_the_signal(tmp_path: Path, monkeypatch) -> None:
    """A file size limit (``ulimit -f``) gave 'ffmpeg exited with status -25': the status of an end by
    SIGXFSZ, now named with what it means."""
    _fake_ffmpeg(tmp_path, monkeypatch, "sleep 0.2\nkill -XFSZ $$")  # it reads nothing: 40 frames fill the pipe
    out = tmp_path / "out"
    out.mkdir()
    for frames in (1, 40):  # killed after the frames are given (closing finds it), or while a write waits
        with pytest.raises(OutputError) as caught:
            with VideoWriter(out / "v.mp4", fps=10) as vw:
                for i in range(frames):
                    vw.write(_frame(i))
        assert str(caught.value) == f"cannot write {out / 'v.mp4'}: ffmpeg was killed by SIGXFSZ (file size limit exceeded)"
        assert list(out.iterdir()) == []
    assert video.ffmpeg_exit(-int(signal.SIGKILL)) == "ffmpeg was killed by SIGKILL (killed)"
    assert video.ffmpeg_exit(1) == "ffmpeg exited with status 1"


def test_the_real_ffmpeg_s_reason_is_named(tmp_path: Path, capfd) -> None:
    """A name of 245 characters leaves no room for the temporary's (ffmpeg cannot open it): 'Broken
    pipe' and ffmpeg's lines before."""
    target = tmp_path / ("v" * 241 + ".mp4")
    capfd.readouterr()
    with pytest.raises(OutputError) as caught:
        with VideoWriter(target, fps=10) as vw:
            for i in range(40):  # more than a pipe holds
                vw.write(_frame(i))
    assert str(caught.value) == f"cannot write {target}: File name too long"
    assert capfd.readouterr() == ("", "")
    assert list(tmp_path.iterdir()) == []


def _as_ctrl_c(signum, frame):
    raise KeyboardInterrupt  # what tcstereo's commands make of a SIGTERM


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_ffmpeg_starts_leaves_no_ffmpeg_and_no_temporary(tmp_path: Path, monkeypatch, signum) -> None:
    """Ctrl-C (or SIGTERM) while ffmpeg starts: Popen() lost the child, which ran on in its own
    process group and wrote the temporary after the writer had removed it. The signal now waits
    until the writer holds the child, which it stops and waits for before removing the file."""
    video.ffmpeg_exe()
    started: list[int] = []
    execute = subprocess.Popen._execute_child  # type: ignore[attr-defined]

    def signalled_after_fork(self, *args, **kwargs):
        execute(self, *args, **kwargs)
        started.append(self.pid)
        signal.raise_signal(signum)  # handled here, inside Popen(), unless held off
        started.append(0)

    # both as tcstereo's commands handle them; SIGINT too, which a process started in the background of a
    # shell without job control inherits ignored (CI launched so: the signal did nothing, and no Ctrl-C came)
    previous = {s: signal.signal(s, _as_ctrl_c) for s in (signal.SIGTERM, signal.SIGINT)}
    monkeypatch.setattr(subprocess.Popen, "_execute_child", signalled_after_fork)
    try:
        with pytest.raises(KeyboardInterrupt):
            with VideoWriter(tmp_path / "v.mp4", fps=10) as vw:
                vw.write(_frame(0))
        pid = started[0]
        assert not Path(f"/proc/{pid}").exists()  # ffmpeg has exited and been waited for
        assert list(tmp_path.iterdir()) == []
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for pid in started[:1]:  # an ffmpeg the writer left running: reaped here, not by a later test
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass


def test_exact_size_keeps_an_odd_size(tmp_path: Path) -> None:
    path = tmp_path / "odd.mp4"
    frames = [_frame(i, 17, 33) for i in range(2)]
    with VideoWriter(path, fps=10, exact_size=True) as vw:
        for f in frames:
            vw.write(f)
    info = probe_video(path)
    assert (info.size, info.pix_fmt) == ((17, 33), "yuv444p")
    back = list(read_video_frames(path))
    assert [b.shape for b in back] == [(17, 33, 3)] * 2
    assert np.abs(back[1].astype(int) - frames[1]).mean() < 3.0


def _disp_folder(root: Path, sizes: list[tuple[int, int]]) -> dict[int, Path]:
    root.mkdir()
    files = {}
    for i, (h, w) in enumerate(sizes):
        files[i] = write_disparity(root / f"{i:06d}", np.full((h, w), 5.0 + i, np.float32), formats=("npy",))[0]
    return files


@pytest.mark.parametrize("value_range", [None, (0.0, 10.0)])
def test_disparity_maps_of_another_size_are_refused_in_one_line(tmp_path: Path, value_range) -> None:
    """Frame 1 one column narrower: a ValueError from VideoWriter.write and a traceback before."""
    files = _disp_folder(tmp_path / "disp", [(120, 160), (120, 159), (120, 160)])
    out = tmp_path / "v.mp4"
    with pytest.raises(InputError) as caught:
        render_disparity_video(files, out, value_range=value_range, layout="disp")
    assert str(caught.value) == (f"{files[1]}: the disparity is 159x120, but {files[0]} is 160x120; "
                                 "the frames of a video have one size")
    assert list(tmp_path.iterdir()) == [tmp_path / "disp"]


def test_an_empty_disparity_map_is_refused(tmp_path: Path) -> None:
    (tmp_path / "disp").mkdir()
    empty = write_npy(tmp_path / "disp" / "000000.npy", np.zeros((0, 0), np.float32))
    with pytest.raises(InputError) as caught:
        render_disparity_video({0: empty}, tmp_path / "v.mp4", layout="disp")
    assert str(caught.value) == f"{empty}: the disparity map is empty (0x0)"
    assert not (tmp_path / "v.mp4").exists()


def test_ground_truth_sizes_are_width_by_height(tmp_path: Path) -> None:
    files = _disp_folder(tmp_path / "disp", [(120, 160)])
    gt = _disp_folder(tmp_path / "gt", [(120, 159)])
    with pytest.raises(InputError) as caught:
        render_disparity_video(files, tmp_path / "v.mp4", layout="disp", gt_files=gt)
    assert str(caught.value) == f"{gt[0]}: ground truth is 159x120 but the disparity {files[0]} is 160x120"


def test_a_left_frame_of_another_shape_is_named_with_its_folder(tmp_path: Path) -> None:
    from tcstereo_cli.io.disparity import write_png
    from tcstereo_cli.io.frames import open_frames

    files = _disp_folder(tmp_path / "disp", [(24, 32)])
    write_png(tmp_path / "left" / "000000.png", _frame(0, 32, 32))
    with pytest.raises(InputError) as caught:
        render_disparity_video(files, tmp_path / "v.mp4", left=open_frames(tmp_path / "left"))
    assert str(caught.value) == (f"{tmp_path / 'left' / '000000.png'}: the left frame is 32x32, not the shape of "
                                 f"the disparity {files[0]} (32x24)")
