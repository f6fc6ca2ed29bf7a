"""``tcstereo export-video``: frame count, layouts, fixed range, ground-truth error panel, bad options."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.io.disparity import write_disparity
from tcstereo_cli.io.video import probe_video, read_video_frames
from tcstereo_cli.viz import colormap_lut


@pytest.fixture
def disp_dir(tmp_path):
    """Three 32x48 disparity maps: frame k is k + 10 on the left half, 0 (invalid) on the right half."""
    d = tmp_path / "disp"
    for k in range(3):
        disp = np.zeros((32, 48), np.float32)
        disp[:, :24] = k + 10
        write_disparity(d / f"{k:06d}", disp, ["npy"])
    return d


def _export(*args):
    return CliRunner().invoke(cli, ["export-video", *map(str, args)])


def test_export_disp_only_with_fixed_range(disp_dir, tmp_path):
    out = tmp_path / "v.mp4"
    result = _export(disp_dir, "-o", out, "--range", "10,12", "--fps", "5", "--colormap", "viridis", "-q")
    assert result.exit_code == 0, result.output
    assert "3 frames, range 10.00..12.00 px" in result.output
    info = probe_video(out)
    assert info.n_frames == 3 and info.size[0] == 32 and info.fps == pytest.approx(5)
    frames = list(read_video_frames(out))
    lut = colormap_lut("viridis").astype(int)
    # frame k shows value 10 + k on the left half: entries 0, 128, 255 of the table (lossy video: tolerance)
    for k, entry in enumerate((0, 128, 255)):
        np.testing.assert_allclose(frames[k][16, 8].astype(int), lut[entry], atol=12)
        assert frames[k][16, 36].max() < 20  # invalid half stays black


def test_export_side_by_side_from_a_run_folder_with_gt(stereo_sequence, tmp_path):
    seq = stereo_sequence
    run_out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(run_out), "--method", "sgbm",
                                 "--max-disp", "16", "--no-video", "-q", "--stride", "2"])
    assert r.exit_code == 0, r.output
    gt = tmp_path / "gt"
    for i in range(4):
        write_disparity(gt / f"{i:06d}", np.full((48, 64), float(seq.disparity), np.float32), ["png"])
    out = tmp_path / "side.mp4"
    result = _export(run_out, "-o", out, "--gt", gt, "-q")  # --left defaults to the run's left input
    assert result.exit_code == 0, result.output
    info = probe_video(out)
    assert info.n_frames == 2  # frames 0 and 2 of the run
    assert info.size[0] == 48 and info.size[1] > 3 * 64  # left | disparity | error | bar
    stacked = tmp_path / "stack.mp4"
    result = _export(run_out / "disp", "--left", seq.left, "-o", stacked, "--layout", "stack", "-q")
    assert result.exit_code == 0, result.output
    assert probe_video(stacked).size[0] == 96


@pytest.mark.parametrize(
    "extra, code, fragment",
    [
        (["--range", "5"], 2, "MIN,MAX"),
        (["--range", "9,3"], 2, "MAX must be greater"),
        (["--layout", "side"], 2, "--layout side needs --left"),
        (["--colormap", "rainbow"], 2, "rainbow"),
    ],
)
def test_export_bad_options(disp_dir, tmp_path, extra, code, fragment):
    result = _export(disp_dir, "-o", tmp_path / "v.mp4", *extra)
    assert result.exit_code == code and isinstance(result.exception, SystemExit)
    assert fragment in result.output and "Traceback" not in result.output
    assert not (tmp_path / "v.mp4").exists()


def test_export_refuses_to_write_over_an_input_or_a_name_other_than_mp4(disp_dir, stereo_sequence, tmp_path):
    first = disp_dir / "000000.npy"
    before = first.read_bytes()
    result = _export(disp_dir, "-o", first.with_suffix(".mp4"))  # not an input: fine
    assert result.exit_code == 0, result.output
    for out, fragment in ((tmp_path / "v.avi", "the video is an MP4 file; name it .mp4"),
                          (first, "the video is an MP4 file")):
        result = _export(disp_dir, "-o", out)
        assert result.exit_code == 2 and fragment in result.output, result.output
    video = tmp_path / "left.mp4"
    assert _export(disp_dir, "-o", video, "-q").exit_code == 0
    before_video = video.read_bytes()
    result = _export(disp_dir, "--left", video, "-o", video)
    assert result.exit_code == 2 and "is one of the inputs; write the result elsewhere" in result.output
    assert video.read_bytes() == before_video and first.read_bytes() == before


def test_export_refuses_left_frames_of_another_shape(disp_dir, make_sequence, tmp_path):
    # 32x48 disparity; 48x48 frames would be squashed onto it, 64x96 ones are the same shape
    square = make_sequence(tmp_path / "square", n_frames=3, height=48, width=48)
    result = _export(disp_dir, "--left", square.left, "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 1 and "the left frame is 48x48, not the shape of the disparity" in result.output
    assert not (tmp_path / "v.mp4").exists()
    double = make_sequence(tmp_path / "double", n_frames=3, height=64, width=96)
    assert _export(disp_dir, "--left", double.left, "-o", tmp_path / "v.mp4", "-q").exit_code == 0


def test_export_empty_or_missing_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    result = _export(tmp_path / "empty", "-o", tmp_path / "v.mp4")
    assert result.exit_code == 1 and "no disparity files" in result.output
    result = _export(tmp_path / "missing", "-o", tmp_path / "v.mp4")
    assert result.exit_code == 1 and "folder not found" in result.output and "Traceback" not in result.output


def test_export_left_with_too_few_frames(disp_dir, make_sequence, tmp_path):
    seq = make_sequence(tmp_path / "short", n_frames=2, height=32, width=48)
    result = _export(disp_dir, "--left", seq.left, "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 1 and "has 2 frames but there is disparity for frame 2" in result.output
    assert not (tmp_path / "v.mp4").exists()


def test_export_of_a_side_by_side_run_shows_the_left_view(stereo_sequence, tmp_path):
    import cv2

    seq = stereo_sequence
    sbs = tmp_path / "sbs"
    sbs.mkdir()
    for lp, rp in zip(sorted(seq.left.iterdir()), sorted(seq.right.iterdir())):
        assert cv2.imwrite(str(sbs / lp.name), np.concatenate([cv2.imread(str(lp)), cv2.imread(str(rp))], axis=1))
    run_out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["run", str(sbs), "--stereo-layout", "sbs", "-o", str(run_out), "--method", "sgbm",
                                 "--max-disp", "16", "--no-video", "-q"])
    assert r.exit_code == 0, r.output
    side, disp_only = tmp_path / "side.mp4", tmp_path / "disp.mp4"
    assert _export(run_out, "-o", side, "-q").exit_code == 0
    assert _export(run_out, "-o", disp_only, "--layout", "disp", "-q").exit_code == 0
    # the left panel is one 64 px view, not the 128 px frame holding both
    assert probe_video(side).size[1] - probe_video(disp_only).size[1] == 64


def _views_without_right_frame_2(root, views: tuple[str, str], names: list[str]) -> None:
    """Frames of 64x48 whose brightness (40 + 50 k) tells their index k, named ``names``, in the
    folders ``views`` (left, right) under ``root``; the right view lacks frame 2."""
    import cv2

    x = np.arange(64)
    for cam in views:
        (root / cam).mkdir(parents=True)
        for k, name in enumerate(names):
            if cam == views[1] and k == 2:
                continue
            img = np.tile((40 + 50 * k + 10 * np.sin(x / 3.0)).astype(np.uint8), (48, 1))
            cv2.imwrite(str(root / cam / name), img)


def test_export_video_of_a_run_s_disp_folder_shows_the_left_frames_the_run_paired(tmp_path):
    """The right camera lost frame 2, so the run's outputs 0, 1, 2 are left frames 0, 1, 3 (paired
    by file number): given the run's disp/ and --left, the panel showed left frames 0, 1, 2."""
    _views_without_right_frame_2(tmp_path, ("left", "right"), [f"{k:06d}.png" for k in range(4)])
    out = tmp_path / "out"
    run = CliRunner().invoke(cli, ["run", str(tmp_path / "left"), str(tmp_path / "right"), "-o", str(out), "--method",
                                   "sgbm", "--max-disp", "16", "--no-video", "-q"])
    assert run.exit_code == 0, run.output
    for k, given in enumerate(([out / "disp", "--left", tmp_path / "left"], [out / "disp"])):
        result = _export(*given, "-o", tmp_path / f"v{k}.mp4", "-q")
        assert result.exit_code == 0 and "3 frames" in result.output, result.output
        frames = read_video_frames(tmp_path / f"v{k}.mp4")
        means = [float(f[:48, :64].mean()) for f in frames]
        frames.close()
        np.testing.assert_allclose(means, [40, 90, 190], atol=6)  # left frames 0, 1 and 3


@pytest.mark.parametrize("layout", ["mav0", "two folders"])
def test_export_video_of_a_run_paired_by_time_shows_the_paired_left_frames(tmp_path, layout):
    """The right camera dropped frame 2, so the run's frame 2 is the left camera's frame 3: the
    panel must show that one (a mav0 folder, or two folders of images named by time)."""
    import numpy as np

    from tcstereo_cli.io.video import read_video_frames

    times = [1403636579763555584 + 50_000_000 * k for k in range(4)]
    views = {"mav0": ("mav0/cam0/data", "mav0/cam1/data"), "two folders": ("left", "right")}[layout]
    _views_without_right_frame_2(tmp_path, views, [f"{t}.png" for t in times])
    out = tmp_path / "out"
    inputs = [str(tmp_path / "mav0")] if layout == "mav0" else [str(tmp_path / "left"), str(tmp_path / "right")]
    run = CliRunner().invoke(cli, ["run", *inputs, "-o", str(out), "--method", "sgbm", "--max-disp", "16",
                                   "--fx", "50", "--fy", "50", "--cx", "31.5", "--cy", "23.5", "--baseline", "0.1", "-q"])
    assert run.exit_code == 0, run.output
    # run.json names the images of each output frame: output 2 is frame 3 of both cameras
    records = json.loads((out / "run.json").read_text())["per_frame"]
    assert [r["input"] for r in records] == [[f"{times[k]}.png"] * 2 for k in (0, 1, 3)]
    result = CliRunner().invoke(cli, ["export-video", str(out), "-o", str(tmp_path / "v.mp4"), "-q"])
    assert result.exit_code == 0 and "3 frames" in result.output, result.output
    frames = read_video_frames(tmp_path / "v.mp4")
    means = [float(f[:48, :64].mean()) for f in frames]
    frames.close()
    np.testing.assert_allclose(means, [40, 90, 190], atol=6)  # cam0 frames 0, 1 and 3
    if layout == "two folders":  # the run's own left input given as --left: shown as the run paired it
        result = CliRunner().invoke(cli, ["export-video", str(out), "--left", str(tmp_path / "left"),
                                          "-o", str(tmp_path / "w.mp4"), "-q"])
        assert result.exit_code == 0 and "3 frames" in result.output, result.output
        frames = read_video_frames(tmp_path / "w.mp4")
        np.testing.assert_allclose([float(f[:48, :64].mean()) for f in frames], [40, 90, 190], atol=6)
        frames.close()


def test_export_video_of_a_16_bit_run_scales_the_left_frames_as_the_run_did(tmp_path):
    """The run read both views as 12-bit (the right view's 4000 sets it; the left alone would be
    10-bit), or as 14-bit when told: the panel shows the left frames at the run's range."""
    import cv2

    x = np.arange(64)
    for view in ("left", "right"):
        (tmp_path / view).mkdir()
        for k in range(3):
            img = np.tile((800 + 200 * np.sin((x + (3 if view == "right" else 0)) / 3.0)).astype(np.uint16), (48, 1))
            if view == "right":
                img[0, 0] = 4000
            cv2.imwrite(str(tmp_path / view / f"{k:06d}.png"), img)
    for given, bits in ((), 12), (("--bit-depth", "14"), 14):
        out = tmp_path / f"out{bits}"
        run = CliRunner().invoke(cli, ["run", str(tmp_path / "left"), str(tmp_path / "right"), "-o", str(out),
                                       "--method", "sgbm", "--max-disp", "16", "--no-video", "-q", *given])
        assert run.exit_code == 0, run.output
        assert json.loads((out / "run.json").read_text())["settings"]["inputs"]["bit_depth"] == bits
        result = CliRunner().invoke(cli, ["export-video", str(out), "-o", str(tmp_path / f"v{bits}.mp4"), "-q"])
        assert result.exit_code == 0, result.output
        frames = read_video_frames(tmp_path / f"v{bits}.mp4")
        means = [float(f[:48, :64].mean()) for f in frames]
        frames.close()
        # 800 * 255 / 4095 = 49.8 and 800 * 255 / 16383 = 12.5; the left alone would be 10-bit: 199
        np.testing.assert_allclose(means, 800 * 255 / ((1 << bits) - 1), atol=4)


def test_export_video_of_a_run_plays_at_the_run_s_frame_rate(stereo_sequence, tmp_path):
    """A run of 25 fps videos: its export plays at 25 fps (12.5 with --stride 2), not at 10, with or
    without the left frames shown."""
    import cv2

    from tcstereo_cli.io.video import VideoWriter

    seq = stereo_sequence
    for view in ("left", "right"):
        with VideoWriter(tmp_path / f"{view}.mp4", fps=25) as vw:
            for f in sorted(getattr(seq, view).glob("*.png")):
                vw.write(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
    for stride, fps in ((1, 25.0), (2, 12.5)):
        out = tmp_path / f"run{stride}"
        run = CliRunner().invoke(cli, ["run", str(tmp_path / "left.mp4"), str(tmp_path / "right.mp4"), "-o", str(out),
                                       "--method", "sgbm", "--max-disp", "16", "--stride", str(stride), "-q"])
        assert run.exit_code == 0, run.output
        assert probe_video(out / "disparity.mp4").fps == fps
        assert _export(out, "-o", tmp_path / f"v{stride}.mp4", "-q").exit_code == 0
        assert probe_video(tmp_path / f"v{stride}.mp4").fps == fps
    assert _export(out, "-o", tmp_path / "given.mp4", "--fps", "5", "-q").exit_code == 0
    assert probe_video(tmp_path / "given.mp4").fps == 5.0
    # no left frames shown: the frame times the run recorded give the rate
    assert _export(out, "-o", tmp_path / "disp.mp4", "--layout", "disp", "-q").exit_code == 0
    assert probe_video(tmp_path / "disp.mp4").fps == 12.5
    # a plain folder of disparity files (not a run's disp/, which is taken as the run) has no times
    plain = tmp_path / "plain"
    shutil.copytree(out / "disp", plain)
    assert _export(plain, "-o", tmp_path / "plain.mp4", "-q").exit_code == 0
    assert probe_video(tmp_path / "plain.mp4").fps == 10.0
    # ... but with the left video beside it, the files' numbers (0, 2) give the stride
    result = _export(plain, "--left", tmp_path / "left.mp4", "-o", tmp_path / "left.mp4x.mp4", "-q")
    assert result.exit_code == 0, result.output
    assert probe_video(tmp_path / "left.mp4x.mp4").fps == 12.5
