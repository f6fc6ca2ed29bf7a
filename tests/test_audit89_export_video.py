"""export-video: the frame rate with --left an image folder beside a run made from videos, the
--fps range, what --help says of --layout (and fuse's of the PLY it reads), and the range it reports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.io.disparity import write_disparity
from tcstereo_cli.io.video import probe_video


def _invoke(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_left_image_folder_beside_a_run_of_videos_plays_at_the_run_s_recorded_rate(make_sequence, tmp_path) -> None:
    """--left a folder of numbered images (no times) beside a run of 25 fps videos with --stride 2:
    the video plays at the rate of the frame times the run recorded, 12.5 fps (it played at 10),
    as without --left; a given --fps still wins."""
    import cv2

    from tcstereo_cli.io.video import VideoWriter

    seq = make_sequence(tmp_path / "seq", n_frames=4, height=24, width=32, disparity=3)
    for view in ("left", "right"):
        with VideoWriter(tmp_path / f"{view}.mp4", fps=25) as vw:
            for f in sorted(getattr(seq, view).glob("*.png")):
                vw.write(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
    out = tmp_path / "run"
    run = _invoke("run", tmp_path / "left.mp4", tmp_path / "right.mp4", "-o", out, "--method", "sgbm",
                  "--max-disp", "16", "--stride", "2", "--no-video", "-q")
    assert run.exit_code == 0, run.output
    for name, extra in (("folder", ["--left", seq.left]), ("disp", ["--layout", "disp"]), ("own", [])):
        result = _invoke("export-video", out, *extra, "-o", tmp_path / f"{name}.mp4", "-q")
        assert result.exit_code == 0, result.output
        assert probe_video(tmp_path / f"{name}.mp4").fps == 12.5, name
    result = _invoke("export-video", out, "--left", seq.left, "--fps", "3", "-o", tmp_path / "given.mp4", "-q")
    assert result.exit_code == 0 and probe_video(tmp_path / "given.mp4").fps == 3.0


def test_preview_fps_takes_the_left_frames_times_then_the_recorded_ones_then_10() -> None:
    from types import SimpleNamespace

    from tcstereo_cli.preview_video import DEFAULT_FPS, preview_fps

    timed = SimpleNamespace(timestamps=np.arange(6) / 30.0)  # a 30 fps video
    untimed = SimpleNamespace(timestamps=None)  # numbered images
    recorded = [0.0, 0.2, 0.4]
    assert preview_fps(timed, 3, recorded) == pytest.approx(10.0)  # its own, over the stride
    assert preview_fps(untimed, 3, recorded) == pytest.approx(5.0)  # the recorded frames' (already strided)
    assert preview_fps(None, 3, recorded) == pytest.approx(5.0)
    assert preview_fps(untimed, 3, None) == DEFAULT_FPS == preview_fps(None, 1, [])


@pytest.fixture
def disp_dir(tmp_path: Path) -> Path:
    d = tmp_path / "disp"
    for k in range(2):
        write_disparity(d / f"{k:06d}", np.full((24, 32), 5.0 + k, np.float32), ["npy"])
    return d


@pytest.mark.parametrize("fps", ["1e9", "1000", "0.0001"])
def test_an_fps_out_of_range_is_an_option_error(disp_dir: Path, tmp_path: Path, fps: str) -> None:
    """--fps 1e9 wrote a "1001k fps" file; 1000 reads back as 0 fps ("1k"): exit 2, nothing written."""
    result = _invoke("export-video", disp_dir, "--fps", fps, "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 2
    assert f"Invalid value for '--fps': {float(fps)} is not in the range 0.001<=x<1000.0." in result.output
    assert not (tmp_path / "v.mp4").exists()
    result = _invoke("export-video", disp_dir, "--fps", "999.5", "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 0 and probe_video(tmp_path / "v.mp4").fps == 999.5


def test_the_range_reported_has_the_digits_its_span_needs(disp_dir: Path, tmp_path: Path) -> None:
    """--range 0,0.01 was reported as "range 0.0..0.0 px"."""
    for given, said in (("0,0.01", "0.000..0.010"), ("1000000,1000001", "1000000..1000001"), ("10,12", "10.0..12.0")):
        result = _invoke("export-video", disp_dir, "--range", given, "-o", tmp_path / "v.mp4", "--overwrite", "-q")
        assert result.exit_code == 0, result.output
        assert f"2 frames, range {said} px, turbo" in result.output


def _help(command: str) -> str:
    """The help of ``command`` as one line of words (click wraps it)."""
    return " ".join(_invoke(command, "--help").output.split())


def test_help_says_the_default_layout_as_the_code_has_it() -> None:
    assert ("(default: side with --left, or for a `tcstereo run` folder whose left input still exists, beside that "
            "input; else disp)") in _help("export-video")
    assert "default: side with --left, else disp" not in _help("export-video")


def test_fuse_help_names_the_ply_it_reads() -> None:
    assert ("each a binary little-endian PLY (as tcstereo run --ply writes them; ASCII and big-endian PLY are "
            "refused)") in _help("fuse")
