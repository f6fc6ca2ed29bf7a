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
from tcstereo_cli.viz import _ERROR_COLOURS, INVALID_RGB, colormap_lut
from test_run_lock_holder import holder_said  # the holder a refusal names on this file system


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
    assert "3 frames, range 10.0..12.0 px, viridis" in result.output  # one decimal, as tcstereo run says it
    info = probe_video(out)
    assert info.n_frames == 3 and info.size[0] == 32 and info.fps == pytest.approx(5)
    frames = list(read_video_frames(out))
    lut = colormap_lut("viridis").astype(int)
    # frame k shows value 10 + k on the left half: entries 0, 128, 255 of the table (lossy video: tolerance)
    for k, entry in enumerate((0, 128, 255)):
        np.testing.assert_allclose(frames[k][16, 8].astype(int), lut[entry], atol=12)
        np.testing.assert_allclose(frames[k][16, 36].astype(int), INVALID_RGB, atol=12)  # invalid half: grey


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
        (["--range", "0,inf"], 2, "expected MIN,MAX (two finite numbers), got '0,inf'"),
        (["--range", "-5,nan"], 2, "expected MIN,MAX (two finite numbers), got '-5,nan'"),
        (["--range", "-inf,5"], 2, "two finite numbers"),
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


def _sgbm_run(left, right, out, *options):
    """``tcstereo run LEFT RIGHT -o OUT --method sgbm --max-disp 16 -q OPTIONS``; asserts it succeeded."""
    result = CliRunner().invoke(cli, ["run", str(left), str(right), "-o", str(out), "--method", "sgbm",
                                      "--max-disp", "16", "-q", *map(str, options)])
    assert result.exit_code == 0, result.output
    return out


def _as_videos(seq, folder, fps=25):
    """The two views of ``seq`` as ``folder/left.mp4`` and ``folder/right.mp4``."""
    import cv2

    from tcstereo_cli.io.video import VideoWriter

    for view in ("left", "right"):
        with VideoWriter(folder / f"{view}.mp4", fps=fps) as vw:
            for f in sorted(getattr(seq, view).glob("*.png")):
                vw.write(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
    return folder / "left.mp4", folder / "right.mp4"


def test_export_video_of_another_left_input_pairs_it_as_the_run_recorded(tmp_path):
    """The right camera lost frame 2, so the run's frame 2 is left frame 3: another left input than
    the run's (a copy of its folder, a video of it) was paired by position, showing frame 2 there."""
    import cv2

    from tcstereo_cli.io.video import VideoWriter

    _views_without_right_frame_2(tmp_path, ("left", "right"), [f"{k:06d}.png" for k in range(4)])
    out = _sgbm_run(tmp_path / "left", tmp_path / "right", tmp_path / "out", "--no-video")
    shutil.copytree(tmp_path / "left", tmp_path / "copy")
    with VideoWriter(tmp_path / "left_video.mp4", fps=10) as vw:
        for f in sorted((tmp_path / "left").iterdir()):
            vw.write(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
    for k, other in enumerate((tmp_path / "copy", tmp_path / "left_video.mp4")):
        result = _export(out, "--left", other, "-o", tmp_path / f"v{k}.mp4", "-q")
        assert result.exit_code == 0 and "3 frames" in result.output, result.output
        frames = read_video_frames(tmp_path / f"v{k}.mp4")
        means = [float(f[:48, :64].mean()) for f in frames]
        frames.close()
        np.testing.assert_allclose(means, [40, 90, 190], atol=8)  # left frames 0, 1 and 3
    short = tmp_path / "short"
    short.mkdir()
    for k in range(3):
        shutil.copy(tmp_path / "left" / f"{k:06d}.png", short)
    result = _export(out, "--left", short, "-o", tmp_path / "short.mp4", "-q")
    assert result.exit_code == 1 and f"{short}: no frame 3, the left input of the run's frame 2" in result.output


def test_export_video_pairs_ground_truth_by_the_run_s_input_frames(tmp_path):
    """Ground truth numbered as the inputs: the run's frame 2 is input frame 3, whose ground truth
    it is scored against in eval; export-video found none for it (and said nothing)."""
    _views_without_right_frame_2(tmp_path, ("left", "right"), [f"{k:06d}.png" for k in range(4)])
    out = _sgbm_run(tmp_path / "left", tmp_path / "right", tmp_path / "out", "--no-video")
    write_disparity(tmp_path / "gt" / "000003", np.full((48, 64), 5.0, np.float32), ["npy"])
    result = _export(out, "--gt", tmp_path / "gt", "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 0, result.output
    assert f"warning: {tmp_path / 'gt'}: no ground truth for 2 frames of 3 (frames 0, 1)" in result.output


def test_export_refuses_every_input_and_file_of_the_run_as_output(stereo_sequence, tmp_path):
    """-o the run's right input video was written over (exit 0), and so were its calibration and pose
    files, files in its input folders and in its disp/; its left input alone was refused."""
    left, right = _as_videos(stereo_sequence, tmp_path)
    videos = _sgbm_run(left, right, tmp_path / "videos")
    calib, poses = tmp_path / "calib.mp4", tmp_path / "poses.mp4"  # any name will do for the run
    shutil.copy(stereo_sequence.calib, calib)
    shutil.copy(stereo_sequence.poses_tum, poses)
    folders = _sgbm_run(stereo_sequence.left, stereo_sequence.right, tmp_path / "folders", "--calib", calib,
                        "--poses", poses, "--pose-format", "tum")
    kept = {path: path.read_bytes() for path in (left, right, calib, poses)}
    for run, target, what in ((videos, right, f"is {right}, an input of the run {videos}"),
                              (videos, left, f"is {left}, an input of the run {videos}"),
                              (folders, calib, f"is {calib}, an input of the run {folders}"),
                              (folders, poses, f"is {poses}, an input of the run {folders}"),
                              (folders, stereo_sequence.right / "x.mp4",
                               f"is in {stereo_sequence.right}, an input of the run {folders}"),
                              (folders, folders / "disp" / "x.mp4", f"is in the disp/ folder of the run {folders}")):
        result = _export(run, "-o", target, "-q")
        assert result.exit_code == 2 and what in result.output, (target, result.output)
        assert f"write the result elsewhere (such as {run / 'export.mp4'})" in result.output
        assert "Traceback" not in result.output
    assert all(path.read_bytes() == data for path, data in kept.items())
    assert not (stereo_sequence.right / "x.mp4").exists() and not (folders / "disp" / "x.mp4").exists()


def test_export_refuses_an_existing_output_without_overwrite(disp_dir, stereo_sequence, tmp_path):
    """An existing -o (the run's own disparity.mp4 too) was replaced silently."""
    out = tmp_path / "v.mp4"
    assert _export(disp_dir, "-o", out, "-q").exit_code == 0
    before = out.read_bytes()
    result = _export(disp_dir, "-o", out, "--colormap", "kitti", "-q")
    assert result.exit_code == 1 and f"{out} exists; pass --overwrite to replace it" in result.output
    assert out.read_bytes() == before
    result = _export(disp_dir, "-o", out, "--colormap", "kitti", "--overwrite", "-q")
    assert result.exit_code == 0 and out.read_bytes() != before
    run = _sgbm_run(stereo_sequence.left, stereo_sequence.right, tmp_path / "run")
    preview = run / "disparity.mp4"
    before = preview.read_bytes()
    result = _export(run, "-o", preview, "-q")
    assert result.exit_code == 1 and f"{preview} exists; pass --overwrite" in result.output
    assert preview.read_bytes() == before
    assert _export(run, "-o", preview, "--overwrite", "--colormap", "jet", "-q").exit_code == 0


def test_a_video_exported_as_the_run_s_own_is_recorded_so_overwrite_and_resume_remove_it(stereo_sequence,
                                                                                         tmp_path):
    """A run made with --no-video, then ``export-video RUN -o RUN/disparity.mp4``: run.json still said
    ``"video": null``, so ``run --overwrite --no-video`` left the old run's video beside the new
    frames, and a ``--resume --no-video`` kept a video of the frames done before, silently."""
    from tcstereo_cli.run_folder import FolderLock

    seq = stereo_sequence
    run = _sgbm_run(seq.left, seq.right, tmp_path / "run", "--no-video")
    preview = run / "disparity.mp4"
    assert _export(run, "-o", preview, "--colormap", "jet", "-q").exit_code == 0
    doc = json.loads((run / "run.json").read_text())
    assert doc["video"] == {"path": "disparity.mp4", "frames": 4, "range": doc["video"]["range"], "colormap": "jet",
                            "layout": "side", "by": "export-video"}
    assert "`disparity.mp4`" in (run / "report.md").read_text()
    assert _export(run, "-o", tmp_path / "again.mp4", "-q").output.strip().endswith("jet")  # the run's colour map
    _sgbm_run(seq.left, seq.right, run, "--no-video", "--overwrite", "--end", "2")
    assert not preview.exists() and json.loads((run / "run.json").read_text())["video"] is None
    # a resume that writes frames removes it as stale, and says so
    assert _export(run, "-o", preview, "-q").exit_code == 0
    (run / "disp" / "000001.png").unlink()
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(run), "--method", "sgbm",
                                      "--max-disp", "16", "--no-video", "--end", "2", "--resume"])
    assert result.exit_code == 0, result.output
    assert not preview.exists() and f"removed the earlier {preview} of 2 frames" in result.output
    # a folder a run holds is refused, before anything is rendered
    with FolderLock(run, command="tcstereo run"):  # as a run holds it
        result = _export(run, "-o", preview, "--overwrite", "-q")
    assert result.exit_code == 1 and f"{run} is in use by another {holder_said(run, 'tcstereo run')}" in result.output


def test_export_with_a_range_past_the_largest_float(disp_dir, tmp_path):
    """--range -1e308,1e308: a span of inf, which crashed in viz (NaN to int)."""
    result = _export(disp_dir, "-o", tmp_path / "v.mp4", "--range", "-1e308,1e308", "-q")
    assert result.exit_code == 0 and "Traceback" not in result.output, result.output
    assert "3 frames, range -1e+308..1e+308 px" in result.output


def test_export_with_ground_truth_of_a_sequence_folder_or_of_no_frame_shown(disp_dir, tmp_path):
    """--gt SEQ (a synth sequence: its disp/, as eval takes it) gave an error panel of no ground truth;
    an empty folder, or ground truth of other frames, too (exit 0); a frame without it went unsaid."""
    seq = tmp_path / "seq"
    shutil.copytree(disp_dir, seq / "disp")
    (seq / "left").mkdir()
    result = _export(disp_dir, "--gt", seq, "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 0 and "warning" not in result.output, result.output
    frames = list(read_video_frames(tmp_path / "v.mp4"))
    for f in frames:  # disparity | error (0 where there is ground truth) | bars
        np.testing.assert_allclose(f[16, 48 + 8].astype(int), _ERROR_COLOURS[0], atol=12)
        np.testing.assert_allclose(f[16, 48 + 36].astype(int), INVALID_RGB, atol=12)  # no ground truth there
    (tmp_path / "empty").mkdir()
    result = _export(disp_dir, "--gt", tmp_path / "empty", "-o", tmp_path / "e.mp4", "-q")
    assert result.exit_code == 1 and f"{tmp_path / 'empty'}: no ground-truth disparity files" in result.output
    other = tmp_path / "other"
    for k in (7, 8):
        write_disparity(other / f"{k:06d}", np.full((32, 48), 10.0, np.float32), ["npy"])
    result = _export(disp_dir, "--gt", other, "-o", tmp_path / "o.mp4", "-q")
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert (f"{other}: no ground truth for any of the 3 frames shown (it holds frames 7, 8; the disparity is of "
            "frames 0, 1, 2)") in result.output
    assert not (tmp_path / "e.mp4").exists() and not (tmp_path / "o.mp4").exists()
    (seq / "disp" / "000001.npy").unlink()
    result = _export(disp_dir, "--gt", seq, "-o", tmp_path / "p.mp4", "-q")
    assert result.exit_code == 0
    assert f"warning: {seq / 'disp'}: no ground truth for 1 frame of 3 (frame 1); its error panel is left blank" \
        in result.output


def test_export_of_an_unfinished_run_or_one_missing_a_frame_says_so(stereo_sequence, tmp_path):
    """A run recorded as unfinished, or whose disparity file of a finished frame is gone, was
    exported without a word; the gone file is refused (the video would jump from frame 1 to 3)."""
    run = _sgbm_run(stereo_sequence.left, stereo_sequence.right, tmp_path / "run", "--no-video")
    record = json.loads((run / "run.json").read_text())
    record["complete"] = False
    record["frames_done"], record["per_frame"] = record["frames_done"][:2], record["per_frame"][:2]
    (run / "run.json").write_text(json.dumps(record))
    result = _export(run, "-o", tmp_path / "u.mp4", "-q")
    assert result.exit_code == 0, result.output
    assert f"warning: the run in {run} did not finish: 2 of its 4 frames are done, and the video shows those" \
        in result.output
    assert "2 frames, range" in result.output  # not frames 2 and 3, written after the record
    record["complete"] = True
    record["frames_done"] = [0, 1, 2, 3]
    (run / "run.json").write_text(json.dumps(record))
    (run / "disp" / "000002.png").unlink()
    result = _export(run, "-o", tmp_path / "m.mp4", "-q")
    assert result.exit_code == 1 and not (tmp_path / "m.mp4").exists()
    assert result.output == (f"Error: {run / 'disp'}: 1 frame the run finished has no disparity file here (frame 2), "
                             "so the video would jump over it; put it back, or copy the maps to show into a folder "
                             "outside the run and export that\n")


def test_export_of_a_run_whose_left_input_is_gone_or_made_in_kitti_colours(stereo_sequence, tmp_path):
    """The run's left input moved away: the video silently became disparity only, and --layout side
    asked for --left alone; a run made with --colormap kitti was re-exported in turbo."""
    run = _sgbm_run(stereo_sequence.left, stereo_sequence.right, tmp_path / "run", "--colormap", "kitti")
    result = _export(run, "-o", tmp_path / "k.mp4", "-q")
    assert result.exit_code == 0 and result.output.rstrip().endswith("px, kitti"), result.output
    assert _export(run, "-o", tmp_path / "t.mp4", "--colormap", "turbo", "-q").output.rstrip().endswith("turbo")
    left = stereo_sequence.left
    left.rename(tmp_path / "moved")
    result = _export(run, "-o", tmp_path / "d.mp4", "-q")
    assert result.exit_code == 0, result.output
    assert f"warning: {left}: the run's left input no longer exists; the video shows the disparity only" \
        in result.output
    result = _export(run, "-o", tmp_path / "s.mp4", "--layout", "side", "-q")
    assert result.exit_code == 2 and f"the run's left input {left} no longer exists; give --left" in result.output


def test_export_says_which_disparity_maps_hold_no_valid_pixel(tmp_path):
    """Maps of zeros and negatives: "range 0.00..1.00 px", exit 0, without a word."""
    folder = tmp_path / "d"
    for k, value in enumerate((0.0, -4.0, 0.0)):
        write_disparity(folder / f"{k:06d}", np.full((32, 48), value, np.float32), ["npy"])
    result = _export(folder, "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 0
    assert (f"warning: {folder}: no valid pixel (> 0 and finite) in any of the 3 disparity maps: the video shows "
            "only invalid pixels, and its colour range is a stand-in") in result.output
    write_disparity(folder / "000001", np.full((32, 48), 9.0, np.float32), ["npy"])
    result = _export(folder, "-o", tmp_path / "w.mp4", "-q")
    assert result.exit_code == 0
    assert (f"warning: {folder}: no valid pixel (> 0 and finite) in 2 disparity maps of 3 (frames 0, 2, the first "
            f"{folder / '000000.npy'})") in result.output


def test_export_with_ground_truth_adds_the_error_legend(tmp_path):
    """The error panel had no legend: with --gt a bar of the error colours follows the colour bar
    (dark red, the largest error's colour, is in neither viridis nor this error panel)."""
    folder = tmp_path / "d"
    for k in range(2):
        write_disparity(folder / f"{k:06d}", np.full((128, 64), 10.0 + k, np.float32), ["npy"])
    plain, with_gt = tmp_path / "p.mp4", tmp_path / "g.mp4"
    assert _export(folder, "-o", plain, "--range", "10,12", "--colormap", "viridis", "-q").exit_code == 0
    result = _export(folder, "-o", with_gt, "--range", "10,12", "--colormap", "viridis", "--gt", folder, "-q")
    assert result.exit_code == 0, result.output
    frames = list(read_video_frames(with_gt))
    bars = frames[0][:, 2 * 64:].astype(int)  # right of the disparity and error panels
    assert np.abs(bars - _ERROR_COLOURS[-1]).sum(axis=2).min() < 40
    from tcstereo_cli.viz import error_bar

    width = probe_video(plain).size[1]
    assert probe_video(with_gt).size[1] - width in (64 + error_bar(128).shape[1] + d for d in (-1, 0, 1))  # even


def test_export_of_one_frame_says_1_frame(disp_dir, tmp_path):
    """A video of one frame was "1 frames"."""
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(disp_dir / "000000.npy", one)
    result = _export(one, "-o", tmp_path / "one.mp4", "-q")
    assert result.exit_code == 0 and "one.mp4: 1 frame, range" in result.output, result.output


def _views_with_right_starting_late(root, depth: int = 8) -> None:
    """Frames 0..3 of 64x48 in ``root/left`` and ``root/right`` (the right view lacks frame 0: its
    camera started late, so a run's frames 0, 1, 2 are left frames 1, 2, 3). 8-bit: the brightness
    40 + 50 k tells frame k; 16-bit: samples about 800 (10-bit), but left frame 0 holds a 4000 (12-bit)."""
    import cv2

    x = np.arange(64)
    for cam in ("left", "right"):
        (root / cam).mkdir(parents=True)
        for k in range(4):
            if cam == "right" and k == 0:
                continue
            if depth == 8:
                img = np.tile((40 + 50 * k + 10 * np.sin(x / 3.0)).astype(np.uint8), (48, 1))
            else:
                img = np.tile((800 + 200 * np.sin((x + (3 if cam == "right" else 0)) / 3.0)).astype(np.uint16),
                              (48, 1))
                if cam == "left" and k == 0:
                    img[0, 0] = 4000
            cv2.imwrite(str(root / cam / f"{k:06d}.png"), img)


def test_export_video_of_another_left_input_when_the_right_view_starts_late(tmp_path):
    """The right camera started a frame late, so the run's frames 0, 1, 2 are left frames 1, 2, 3
    (left_input_index i + 1, evenly stepped): another left input (a copy of the run's) showed
    frames 0, 1, 2 beside them."""
    _views_with_right_starting_late(tmp_path)
    out = _sgbm_run(tmp_path / "left", tmp_path / "right", tmp_path / "out", "--no-video")
    shutil.copytree(tmp_path / "left", tmp_path / "copy")
    for k, given in enumerate(([], ["--left", tmp_path / "copy"])):
        result = _export(out, *given, "-o", tmp_path / f"v{k}.mp4", "-q")
        assert result.exit_code == 0 and "3 frames" in result.output, result.output
        frames = read_video_frames(tmp_path / f"v{k}.mp4")
        means = [float(f[:48, :64].mean()) for f in frames]
        frames.close()
        np.testing.assert_allclose(means, [90, 140, 190], atol=6)  # left frames 1, 2 and 3


def test_export_video_of_another_16_bit_left_input_reads_its_range_off_the_first_frame_shown(tmp_path):
    """The run's first frame is left frame 1 (the right view started late): another left input had
    its 16-bit range read off its frame 0, which is not shown (12-bit by its 4000, not 10-bit)."""
    _views_with_right_starting_late(tmp_path, depth=16)
    out = _sgbm_run(tmp_path / "left", tmp_path / "right", tmp_path / "out", "--no-video")
    shutil.copytree(tmp_path / "left", tmp_path / "copy")
    result = _export(out, "--left", tmp_path / "copy", "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 0 and "3 frames" in result.output, result.output
    frames = read_video_frames(tmp_path / "v.mp4")
    means = [float(f[:48, :64].mean()) for f in frames]
    frames.close()
    np.testing.assert_allclose(means, 800 * 255 / 1023, atol=4)  # 10-bit: 199; 12-bit would be 50


def test_export_video_of_a_link_to_a_run_s_disp_folder_pairs_as_the_run(tmp_path):
    """A link (of another name) to a run's disp/ was taken as a plain folder of maps: --left paired
    its frames in order, where the run's frame 2 is left frame 3 (the right camera lost frame 2)."""
    _views_without_right_frame_2(tmp_path, ("left", "right"), [f"{k:06d}.png" for k in range(4)])
    out = _sgbm_run(tmp_path / "left", tmp_path / "right", tmp_path / "out", "--no-video")
    (tmp_path / "maps").symlink_to(out / "disp", target_is_directory=True)
    result = _export(tmp_path / "maps", "--left", tmp_path / "left", "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 0 and "3 frames" in result.output, result.output
    frames = read_video_frames(tmp_path / "v.mp4")
    means = [float(f[:48, :64].mean()) for f in frames]
    frames.close()
    np.testing.assert_allclose(means, [40, 90, 190], atol=6)  # left frames 0, 1 and 3


def test_export_refuses_a_run_none_of_whose_finished_frames_has_its_file(stereo_sequence, tmp_path):
    """Every disparity file of the run's finished frames is gone: the run is refused, in the words
    fuse uses for its clouds."""
    run = _sgbm_run(stereo_sequence.left, stereo_sequence.right, tmp_path / "run", "--no-video")
    record = json.loads((run / "run.json").read_text())
    record["frames_done"] = [0, 1]
    (run / "run.json").write_text(json.dumps(record))
    for k in (0, 1):
        (run / "disp" / f"{k:06d}.png").unlink()
    result = _export(run, "-o", tmp_path / "v.mp4", "-q")
    assert result.exit_code == 1
    assert f"Error: {run / 'disp'}: none of the 2 frames the run finished has its disparity file here" in result.output


def test_export_video_refuses_another_run_s_own_video(stereo_sequence, tmp_path):
    """``export-video A -o B/disparity.mp4 --overwrite`` replaced B's own video with A's frames while
    B's run.json still recorded B's, and B's lock was not taken."""
    seq = stereo_sequence
    a = _sgbm_run(seq.left, seq.right, tmp_path / "A", "--end", "2")
    b = _sgbm_run(seq.left, seq.right, tmp_path / "B")
    before, record = (b / "disparity.mp4").read_bytes(), (b / "run.json").read_bytes()
    result = _export(a, "-o", b / "disparity.mp4", "--overwrite", "-q")
    assert result.exit_code == 2
    assert result.output.splitlines()[-1] == (f"Error: Invalid value for -o: {b / 'disparity.mp4'} is the disparity.mp4 "
                                              f"of the run {b}; write the result elsewhere (such as {b / 'export.mp4'}) "
                                              "(see 'cli export-video --help')")
    assert (b / "disparity.mp4").read_bytes() == before and (b / "run.json").read_bytes() == record
    assert _export(b, "-o", b / "disparity.mp4", "--overwrite", "-q").exit_code == 0  # B's own, rendered from B
