"""``tcstereo run`` end to end with click's CliRunner: outputs, values, and each bad input's one-line error."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.io.disparity import read_disparity


def _run(*args: str):
    return CliRunner().invoke(cli, ["run", *map(str, args)])


def _base(seq, out: Path, *extra: str) -> list[str]:
    return [seq.left, seq.right, "-o", out, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16", "-q", *extra]


def _assert_one_line_error(result, *fragments: str, code: int = 1) -> str:
    """Non-zero exit through SystemExit, no traceback, one ``Error:`` line holding every fragment."""
    assert result.exit_code == code, result.output
    assert isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error")]
    assert len(errors) == 1, result.output
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    return errors[0]


def test_run_end_to_end(stereo_sequence, tmp_path):
    seq = stereo_sequence
    out = tmp_path / "out"
    result = _run(*_base(seq, out, "--format", "png,npy", "--depth", "--poses", seq.poses_tum))
    assert result.exit_code == 0, result.output
    assert "4 frames with sgbm" in result.output and "ms/frame" in result.output
    assert sorted(p.name for p in (out / "disp").iterdir()) == [
        f"{i:06d}.{ext}" for i in range(4) for ext in ("npy", "png")
    ]
    for i in range(4):
        npy = np.load(out / "disp" / f"{i:06d}.npy")
        png = read_disparity(out / "disp" / f"{i:06d}.png")
        np.testing.assert_allclose(png, npy, atol=1 / 256 + 1e-7)
        valid = npy > 0
        assert abs(float(np.median(npy[valid])) - seq.disparity) <= 1.0
        depth = np.load(out / "depth" / f"{i:06d}.npy")
        np.testing.assert_allclose(depth[valid], 50.0 * 0.1 / npy[valid], rtol=1e-6)
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is True
    assert doc["settings"]["poses"] == {"path": str(seq.poses_tum.resolve()), "format": "tum", "count": 4,
                                        "sha256": hashlib.sha256(seq.poses_tum.read_bytes()).hexdigest()}
    assert doc["settings"]["calibration_source"] == str(seq.calib.resolve())
    assert (out / "disparity.mp4").stat().st_size > 0


def test_run_without_video_with_flags_calibration_and_progress(stereo_sequence, tmp_path):
    seq = stereo_sequence
    out = tmp_path / "out"
    result = _run(seq.left, seq.right, "-o", out, "--method", "sgbm", "--max-disp", "16", "--no-video", "--fill",
                  "--fx", "50", "--fy", "50", "--cx", "31.5", "--cy", "23.5", "--baseline", "0.1", "--ply")
    assert result.exit_code == 0, result.output
    assert "frames/s" in result.output  # the progress bar (stderr)
    assert not (out / "disparity.mp4").exists()
    assert (out / "ply" / "000003.ply").is_file()
    d = read_disparity(out / "disp" / "000000.png")
    assert np.all(d > 0)  # --fill reached the method
    doc = json.loads((out / "run.json").read_text())
    assert doc["settings"]["calibration_source"] == "flags"
    assert doc["settings"]["method"]["options"] == {"fill": True, "max_disp": 16.0}


def test_progress_rates_under_one_a_second_read_as_seconds_each():
    """A slow run (13.9 s a frame) showed "0.1 frames/s", and one slower still "0.0 frames/s"."""
    from tcstereo_cli.cli.options import rate_text

    assert rate_text(2.54) == "2.5 frames/s"
    assert rate_text(1 / 13.9) == "13.9 s/frame"
    assert rate_text(0.5, "clouds") == "2.0 s/cloud"
    assert rate_text(1.62, "steps") == "1.6 steps/s"
    assert rate_text(None) == rate_text(0.0) == ""


def test_default_method_is_sgbm_without_network_weights(stereo_sequence, tmp_path, monkeypatch):
    from tcstereo_cli.methods import tcstereo

    monkeypatch.setattr(tcstereo, "has_default_weights", lambda: False)
    seq = stereo_sequence
    result = _run(seq.left, seq.right, "-o", tmp_path / "o", "--max-disp", "16", "--no-video", "-q")
    assert result.exit_code == 0, result.output
    assert "with sgbm" in result.output


def _combined(seq, folder: Path, axis: int) -> Path:
    """The sequence's two views in one image per frame: side by side (axis 1) or top and bottom (axis 0)."""
    import cv2

    folder.mkdir()
    for lp, rp in zip(sorted(seq.left.iterdir()), sorted(seq.right.iterdir())):
        assert cv2.imwrite(str(folder / lp.name), np.concatenate([cv2.imread(str(lp)), cv2.imread(str(rp))], axis))
    return folder


def test_frames_holding_both_views_give_the_pair_s_disparity(stereo_sequence, tmp_path):
    seq = stereo_sequence
    pair = tmp_path / "pair"
    assert _run(*_base(seq, pair, "--format", "npy", "--no-video")).exit_code == 0
    for layout, axis in (("sbs", 1), ("tb", 0)):
        out = tmp_path / layout
        both = _combined(seq, tmp_path / f"in_{layout}", axis)
        result = _run(both, "--stereo-layout", layout, *_base(seq, out, "--format", "npy", "--no-video")[2:])
        assert result.exit_code == 0, result.output
        for i in range(4):
            np.testing.assert_array_equal(np.load(out / "disp" / f"{i:06d}.npy"), np.load(pair / "disp" / f"{i:06d}.npy"))
        inputs = json.loads((out / "run.json").read_text())["settings"]["inputs"]
        assert inputs["stereo_layout"] == layout and inputs["left"]["size"] == [48, 64]
    _assert_one_line_error(_run(tmp_path / "in_sbs", "-o", tmp_path / "x", "-q", "--method", "sgbm"),
                           "in_sbs: no RIGHT view given", "--stereo-layout sbs / tb")
    _assert_one_line_error(_run(tmp_path / "in_sbs", seq.right, "--stereo-layout", "sbs", "-o", tmp_path / "y", "-q"),
                           "--stereo-layout sbs:", "holds both views; give no RIGHT")


def test_kitti_calibration_takes_the_pair_of_the_frames_folder(stereo_sequence, tmp_path):
    """Frames in KITTI's colour-camera folders get P2/P3 of calib.txt: baseline 20 / 50 = 0.4 m,
    where the grey pair P0/P1 has 10 / 50 = 0.2 m."""
    seq = stereo_sequence
    kitti = tmp_path / "sequences" / "00"
    kitti.mkdir(parents=True)
    (kitti / "image_2").symlink_to(seq.left, target_is_directory=True)
    (kitti / "image_3").symlink_to(seq.right, target_is_directory=True)
    row = "50 0 {cx} {t} 0 50 {cy} 0 0 0 1 0"
    rows = [row.format(cx=seq.cx, cy=seq.cy, t=t) for t in (0, -10, 0, -20)]
    (kitti / "calib.txt").write_text("".join(f"P{i}: {r}\n" for i, r in enumerate(rows)))
    out = tmp_path / "out"
    result = _run(kitti / "image_2", kitti / "image_3", "-o", out, "--calib", kitti / "calib.txt", "--method", "sgbm",
                  "--max-disp", "16", "-q", "--no-video")
    assert result.exit_code == 0, result.output
    assert json.loads((out / "run.json").read_text())["settings"]["calibration"]["baseline_m"] == pytest.approx(0.4)


def test_missing_input(stereo_sequence, tmp_path):
    seq = stereo_sequence
    result = _run(tmp_path / "nowhere", seq.right, "-o", tmp_path / "o", "-q", "--method", "sgbm")
    _assert_one_line_error(result, "nowhere", "no such file")


def test_frame_counts_differ(stereo_sequence, make_sequence, tmp_path):
    other = make_sequence(tmp_path / "other", n_frames=3)
    result = _run(stereo_sequence.left, other.right, "-o", tmp_path / "o", "-q", "--method", "sgbm")
    _assert_one_line_error(result, "has 4 frames", "has 3", "(--end 3 uses the frames both have)")
    # as the hint says: the frames both views have
    result = _run(stereo_sequence.left, other.right, "-o", tmp_path / "o", "-q", "--method", "sgbm", "--end", "3",
                  "--no-video")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "o" / "disp").iterdir()) == ["000000.png", "000001.png", "000002.png"]
    _assert_one_line_error(_run(stereo_sequence.left, other.right, "-o", tmp_path / "o4", "-q", "--method", "sgbm",
                                "--end", "4"), "has 4 frames", "has 3")


def test_frame_sizes_differ(stereo_sequence, make_sequence, tmp_path):
    other = make_sequence(tmp_path / "other", width=48)
    result = _run(stereo_sequence.left, other.right, "-o", tmp_path / "o", "-q", "--method", "sgbm")
    _assert_one_line_error(result, "frames are 64x48 but right", "frames are 48x48")  # width x height


def test_empty_folder(stereo_sequence, tmp_path):
    (tmp_path / "empty").mkdir()
    result = _run(tmp_path / "empty", stereo_sequence.right, "-o", tmp_path / "o", "-q", "--method", "sgbm")
    _assert_one_line_error(result, "empty", "contains no images")


def _tum_lines(n: int) -> list[str]:
    return [f"{0.1 * t:.1f} {0.04 * t} 0 0 0 0 0 1" for t in range(n)]


@pytest.mark.parametrize(
    "lines, fragments",
    [
        (_tum_lines(2) + ["0.2 0.08 0 0 1"] + _tum_lines(4)[3:], ["line 3", "expected 8 numbers"]),
        (_tum_lines(3), ["3 poses for 4 frames"]),
        (_tum_lines(2) + ["0.2 nan 0 0 0 0 0 1", "0.3 0 0 0 0 0 0 1"], ["line 3", "NaN"]),
        (["# comment", "1 0 0 0 0 2 0 0 0 0 1 0"] + ["1 0 0 0 0 1 0 0 0 0 1 0"] * 3, ["line 2"]),
    ],
    ids=["malformed-line", "wrong-count", "nan", "not-orthonormal"],
)
def test_bad_pose_files(stereo_sequence, tmp_path, lines, fragments):
    poses = tmp_path / "poses.txt"
    poses.write_text("\n".join(lines) + "\n")
    result = _run(*_base(stereo_sequence, tmp_path / "o", "--poses", poses))
    _assert_one_line_error(result, str(poses), *fragments)
    assert not (tmp_path / "o" / "disp").exists()  # nothing written before the inputs are checked


def test_a_tum_file_named_csv_is_refused_naming_the_format_to_give(stereo_sequence, tmp_path):
    """run detected the format itself and passed it on, so the reader's hint that the format was
    guessed from the name (and which --pose-format reads the file) never reached run's users."""
    poses = tmp_path / "traj.csv"
    poses.write_text("\n".join(_tum_lines(4)) + "\n")
    result = _run(*_base(stereo_sequence, tmp_path / "o", "--poses", poses))
    _assert_one_line_error(result, str(poses), "the format was guessed from the name .csv", "--pose-format tum")


def test_video_with_too_few_timed_poses(tmp_path):
    """Video frames take the TUM pose nearest in time; a file that ends early is named with the
    first frame it leaves without a pose (the sample video runs at 10 frames/s; frame 4, 0.1 s
    after the last pose, is within reach although 0.4 - 0.3 > 0.1 in binary)."""
    sample = Path(__file__).resolve().parents[1] / "sample_data"
    poses = tmp_path / "short.txt"
    poses.write_text("".join(line + "\n" for line in (sample / "poses_tum.txt").read_text().splitlines()[:5]))
    result = _run(sample / "left.mp4", sample / "right.mp4", "--calib", sample / "calib.json", "--poses", poses,
                  "--method", "sgbm", "-o", tmp_path / "o", "-q")
    _assert_one_line_error(result, str(poses), "19 of 24 frames have no pose within 0.1 s", "the first: frame 5",
                           "t=0.000000-0.300000 s")
    assert not (tmp_path / "o" / "disp").exists()


def test_images_named_by_time_take_the_nearest_pose_of_a_faster_pose_file(stereo_sequence, tmp_path):
    import shutil

    seq = stereo_sequence
    t0 = 1305031102.0
    times = [t0 + 0.1 * i for i in range(4)]
    views = []
    for side in ("left", "right"):  # frames 0-3 renamed by their time, 10 Hz
        d = tmp_path / side
        d.mkdir()
        for i, f in enumerate(sorted(getattr(seq, side).iterdir())):
            shutil.copyfile(f, d / f"{times[i]:.6f}.png")
        views.append(d)
    fast = tmp_path / "fast.txt"  # 30 Hz, and offset by 10 ms: three poses per frame, none at its time
    fast.write_text("".join(f"{t0 + 0.01 + k / 30:.6f} {0.04 * k / 3:.6f} 0 0 0 0 0 1\n" for k in range(12)))
    out = tmp_path / "o"
    result = _run(views[0], views[1], "-o", out, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16",
                  "-q", "--no-video", "--poses", fast)
    assert result.exit_code == 0, result.output
    late = tmp_path / "late.txt"  # poses from the third frame's time on
    late.write_text("".join(f"{t0 + 0.2 + k / 30:.6f} 0 0 0 0 0 0 1\n" for k in range(12)))
    _assert_one_line_error(
        _run(views[0], views[1], "-o", tmp_path / "o2", "--calib", seq.calib, "--method", "sgbm", "-q", "--poses", late),
        "late.txt: 2 of 4 frames have no pose within", f"(the first: frame 0, t={t0:.6f} s",
    )
    auto = tmp_path / "auto"
    result = _run(views[0], views[1], "-o", auto, "--calib", seq.calib, "--method", "sgbm", "--max-disp", "16",
                  "-q", "--no-video", "--poses", "auto")
    assert result.exit_code == 0, result.output
    written = [float(line.split()[0]) for line in (auto / "poses_tum.txt").read_text().splitlines()
               if line and not line.startswith("#")]
    np.testing.assert_allclose(written, times, rtol=0, atol=1e-6)  # the frames' own times


def test_poses_without_calibration(stereo_sequence, tmp_path):
    seq = stereo_sequence
    result = _run(seq.left, seq.right, "-o", tmp_path / "o", "--method", "sgbm", "-q", "--poses", seq.poses_kitti)
    _assert_one_line_error(result, "poses given without calibration")


@pytest.mark.parametrize("flag, value", [("--baseline", "0"), ("--fx", "-5")])
def test_non_positive_calibration_flags(stereo_sequence, tmp_path, flag, value):
    seq = stereo_sequence
    values = {"--fx": "50", "--fy": "50", "--cx": "31.5", "--cy": "23.5", "--baseline": "0.1", flag: value}
    args = [seq.left, seq.right, "-o", tmp_path / "o", "--method", "sgbm", "-q"]
    for k, v in values.items():
        args += [k, v]
    line = _assert_one_line_error(_run(*args), "must be positive", code=2)
    assert flag.lstrip("-") in line or "focal" in line


def test_non_positive_baseline_in_calibration_file(stereo_sequence, tmp_path):
    calib = tmp_path / "calib.json"
    calib.write_text(json.dumps({"fx": 50, "fy": 50, "cx": 31.5, "cy": 23.5, "baseline": -0.1}))
    seq = stereo_sequence
    result = _run(seq.left, seq.right, "-o", tmp_path / "o", "--method", "sgbm", "-q", "--calib", calib)
    _assert_one_line_error(result, "baseline")


def test_incomplete_calibration_flags_are_a_usage_error(stereo_sequence, tmp_path):
    seq = stereo_sequence
    result = _run(seq.left, seq.right, "-o", tmp_path / "o", "-q", "--fx", "50", "--baseline", "0.1")
    _assert_one_line_error(result, "missing --fy --cx --cy", code=2)


def test_network_option_with_sgbm_is_refused(stereo_sequence, tmp_path):
    result = _run(*_base(stereo_sequence, tmp_path / "o", "--weights", tmp_path / "w.pt"))
    _assert_one_line_error(result, "method 'sgbm' does not take --weights")


def test_sgbm_block_size_is_an_option_and_must_be_odd(stereo_sequence, tmp_path):
    _assert_one_line_error(_run(*_base(stereo_sequence, tmp_path / "a", "--block-size", "4")),  # a value: exit 2
                           "Invalid value for '--block-size': must be odd, 1 to 17", "got 4", code=2)
    assert not (tmp_path / "a").exists()
    result = _run(*_base(stereo_sequence, tmp_path / "b", "--block-size", "7", "--no-video"))
    assert result.exit_code == 0, result.output
    options = json.loads((tmp_path / "b" / "run.json").read_text())["settings"]["method"]["options"]
    assert options == {"max_disp": 16.0, "block_size": 7}
    # the option the error of a wrong one lists exists
    _assert_one_line_error(_run(*_base(stereo_sequence, tmp_path / "c", "--iters", "3")),
                           "(it takes: --max-disp, --fill, --block-size)")


def test_unknown_method_and_bad_format_are_usage_errors(stereo_sequence, tmp_path):
    seq = stereo_sequence
    _assert_one_line_error(_run(seq.left, seq.right, "--method", "magic"), "unknown method 'magic'", code=2)
    _assert_one_line_error(_run(*_base(seq, tmp_path / "o", "--format", "png,jpg")), "png,npy,pfm", code=2)


def test_unwritable_output_folder(stereo_sequence, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running with privileges that ignore directory permissions (root)")
        result = _run(*_base(stereo_sequence, locked / "out"))
        _assert_one_line_error(result, str(locked / "out"))
        result = _run(*_base(stereo_sequence, locked))
        _assert_one_line_error(result, "not writable")
    finally:
        locked.chmod(0o700)


def test_interrupt_exits_130_and_resume_completes_the_same_outputs(stereo_sequence, tmp_path, monkeypatch):
    from tcstereo_cli.methods import sgbm

    seq = stereo_sequence
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert _run(*_base(seq, ref, "--format", "png,npy")).exit_code == 0
    real_step = sgbm.SGBMMethod.step
    calls = []

    def interrupted(self, *args, **kwargs):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(1)
        return real_step(self, *args, **kwargs)

    monkeypatch.setattr(sgbm.SGBMMethod, "step", interrupted)
    result = _run(*_base(seq, out, "--format", "png,npy"))
    assert result.exit_code == 130 and "Traceback" not in result.output
    assert result.output.endswith(f"{out / 'run.json'} records the frames done; the same command with --resume goes "
                                  "on from there\ninterrupted\n")
    assert json.loads((out / "run.json").read_text())["complete"] is False
    assert "| complete | no (interrupted) |" in (out / "report.md").read_text()  # until the run is complete
    monkeypatch.setattr(sgbm.SGBMMethod, "step", real_step)
    result = _run(*_base(seq, out, "--format", "png,npy", "--resume"))
    assert result.exit_code == 0, result.output
    assert "2 written now" in result.output
    assert "# tcstereo run, 4 of 4 frames" in (out / "report.md").read_text()
    for p in sorted(ref.rglob("*")):
        if p.is_file() and p.name not in ("run.json", "report.md"):  # these two record times
            assert (out / p.relative_to(ref)).read_bytes() == p.read_bytes(), p.name
    # resuming with other options is refused with one line
    result = _run(*_base(seq, out, "--format", "png", "--resume"))
    _assert_one_line_error(result, "was made with other options: --format png,npy then png; give the same options")


def test_output_folder_refusing_files_is_reported(stereo_sequence, tmp_path, monkeypatch):
    """The same check as above, simulated so that it also runs as root."""
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    result = _run(*_base(stereo_sequence, tmp_path / "o"))
    _assert_one_line_error(result, f"output folder {tmp_path / 'o'} is not writable: Permission denied")


def test_disk_full_keeps_finished_frames_and_marks_the_run_incomplete(stereo_sequence, tmp_path, monkeypatch):
    real_save = np.save
    calls = []

    def save(file, arr, *args, **kwargs):
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        calls.append(1)
        return real_save(file, arr, *args, **kwargs)

    monkeypatch.setattr(np, "save", save)
    out = tmp_path / "o"
    result = _run(*_base(stereo_sequence, out, "--format", "npy"))
    _assert_one_line_error(result, "cannot write", "000002.npy", "No space left on device")
    assert sorted(p.name for p in (out / "disp").iterdir()) == ["000000.npy", "000001.npy"]  # no partial file
    doc = json.loads((out / "run.json").read_text())
    assert doc["complete"] is False and doc["frames_done"] == [0, 1] and "No space left" in doc["error"]


def test_bit_depth_is_refused_for_8_bit_frames_and_given_to_16_bit_ones(stereo_sequence, tmp_path):
    import cv2

    _assert_one_line_error(_run(*_base(stereo_sequence, tmp_path / "a", "--bit-depth", "12")),
                           "--bit-depth 12:", "holds 8-bit frames; the option is for 16-bit image files")
    assert not (tmp_path / "a").exists()
    for view in ("left", "right"):
        (tmp_path / view).mkdir()
        for f in sorted(getattr(stereo_sequence, view).glob("*.png")):
            cv2.imwrite(str(tmp_path / view / f.name), cv2.imread(str(f), cv2.IMREAD_UNCHANGED).astype(np.uint16) * 16)
    seq16 = [tmp_path / "left", tmp_path / "right", *_base(stereo_sequence, tmp_path / "o")[2:]]
    _assert_one_line_error(_run(*seq16, "--bit-depth", "10"), "above the 10-bit white level 1023")
    result = _run(*seq16, "--bit-depth", "14", "--no-video")
    assert result.exit_code == 0, result.output
    assert "warning" not in result.output  # given, not guessed
    assert json.loads((tmp_path / "o" / "run.json").read_text())["settings"]["inputs"]["bit_depth"] == 14


def test_videos_that_ask_to_be_turned_are_matched_as_stored_with_a_warning(stereo_sequence, tmp_path):
    """Both views ask for a 180-degree display turn: ffmpeg used to apply it, which flips the
    pair's geometry (each view's x runs the other way); the stored pixels match as they are."""
    import subprocess

    import cv2
    import imageio_ffmpeg

    from tcstereo_cli.io.video import VideoWriter

    seq = stereo_sequence
    for view in ("left", "right"):
        plain = tmp_path / f"{view}-plain.mp4"
        with VideoWriter(plain, fps=10, quality=10) as vw:
            for f in sorted(getattr(seq, view).glob("*.png")):
                vw.write(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB))
        subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-display_rotation", "180", "-i",
                        str(plain), "-c", "copy", str(tmp_path / f"{view}.mp4")], check=True)
    out = tmp_path / "o"
    result = _run(tmp_path / "left.mp4", tmp_path / "right.mp4", *_base(seq, out, "--format", "npy", "--no-video")[2:])
    assert result.exit_code == 0, result.output
    assert result.output.count("warning: ") == 2 and "shown turned by 180 degrees" in result.output
    doc = json.loads((out / "run.json").read_text())
    assert [w.split(": ", 1)[1][:40] for w in doc["warnings"]] == ["the file asks to be shown turned by 180 "] * 2
    d = np.load(out / "disp" / "000001.npy")
    assert abs(float(np.median(d[d > 0])) - seq.disparity) <= 1.0


@pytest.fixture
def ffmpeg_version(monkeypatch):
    """``ffmpeg_version(text)`` makes imageio-ffmpeg report that version (the check's cache is
    cleared around the test)."""
    import imageio_ffmpeg

    from tcstereo_cli.io import video

    video.ffmpeg_exe.cache_clear()
    yield lambda text: monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_version", lambda: text)
    video.ffmpeg_exe.cache_clear()


def test_an_ffmpeg_too_old_for_video_is_named_before_any_frame_runs(stereo_sequence, tmp_path, ffmpeg_version):
    """ffmpeg 4.x lacks -fps_mode: every video read said 'Could not load meta information', and a
    run of image folders failed only when its video was written, after every frame."""
    seq = stereo_sequence
    ffmpeg_version("4.2.2-static")
    result = _run(*_base(seq, tmp_path / "out"))
    assert result.exit_code == 1
    assert result.output.startswith("Error: ") and result.output.count("\n") == 1
    assert "is ffmpeg 4.2.2-static; video needs ffmpeg 5.1 or newer (pip install -U imageio-ffmpeg" in result.output
    assert not (tmp_path / "out").exists()
    # without a video to write, image folders need no ffmpeg; a git build's version is taken as new enough
    assert _run(*_base(seq, tmp_path / "novideo", "--no-video")).exit_code == 0
    from tcstereo_cli.io import video

    video.ffmpeg_exe.cache_clear()
    ffmpeg_version("N-112345-gabcdef")
    assert video.ffmpeg_exe()


def test_a_resume_of_nothing_makes_no_folder(stereo_sequence, tmp_path):
    """--resume -o of a mistyped folder was refused but left the folder it had made."""
    out = tmp_path / "typo"
    result = _run(*_base(stereo_sequence, out, "--resume", "--no-video"))
    _assert_one_line_error(result, f"--resume: {out / 'run.json'} not found (nothing to resume)")
    assert not out.exists()


@pytest.mark.parametrize("kind", ["json", "opencv"])
def test_run_opens_and_parses_its_calibration_file_once(stereo_sequence, tmp_path, monkeypatch, kind):
    """The --calib file was opened four times (the calibration, its doffs, its rig notes, the size it
    states) and an OpenCV one parsed three times; now once, and what it says still counts: the OpenCV
    file made for 128x96 frames is scaled to the 64x48 ones."""
    seq = stereo_sequence
    calib = seq.calib
    if kind == "opencv":
        calib = tmp_path / "stereo.yml"
        P1 = np.array([[100.0, 0, 63.5, 0], [0, 100.0, 47.5, 0], [0, 0, 1, 0]])
        P2 = P1.copy()
        P2[0, 3] = -100.0 * seq.baseline_m
        storage = cv2.FileStorage(str(calib), cv2.FILE_STORAGE_WRITE)
        for name, value in (("P1", P1), ("P2", P2), ("image_width", 128), ("image_height", 96)):
            storage.write(name, value)
        storage.release()
    opens: list[Path] = []
    parses: list[object] = []
    real_open, real_storage = Path.open, cv2.FileStorage

    def counting_open(self, *args, **kwargs):
        if self.resolve() == calib.resolve():
            opens.append(self)
        return real_open(self, *args, **kwargs)

    def counting_storage(*args):
        parses.append(args[0])
        return real_storage(*args)

    monkeypatch.setattr(Path, "open", counting_open)
    monkeypatch.setattr(cv2, "FileStorage", counting_storage)
    out = tmp_path / "out"
    result = _run(seq.left, seq.right, "-o", out, "--calib", calib, "--method", "sgbm", "--max-disp", "16", "-q",
                  "--no-video")
    assert result.exit_code == 0, result.output
    assert (len(opens), len(parses)) == ((1, 1) if kind == "opencv" else (1, 0))
    fitted = json.loads((out / "run.json").read_text())["settings"]["calibration"]
    assert (fitted["fx"], fitted["cx"], fitted["cy"]) == (50.0, 31.5, 23.5)
    if kind == "opencv":
        assert f"{calib.resolve()}: the calibration is for 128x96 frames; it is scaled to these 64x48 ones" in result.output


def test_a_run_of_one_frame_says_frame(stereo_sequence, tmp_path):
    """The summary said "1 frames with sgbm", the report "1 of 1 frames"."""
    out = tmp_path / "one"
    result = _run(*_base(stereo_sequence, out, "--end", "1", "--no-video"))
    assert result.exit_code == 0, result.output
    assert "1 frame with sgbm: median " in result.output
    assert (out / "report.md").read_text().startswith("# tcstereo run, 1 of 1 frame\n")


def test_the_summary_says_how_many_frames_fell_back_and_why(stereo_sequence, tmp_path, monkeypatch):
    """A temporal method whose warped state covers nothing after the first frame (as with a pose
    file in millimetres): the terminal summary says so in one line, as run.json holds it."""
    from tcstereo_cli.methods import registry
    from tcstereo_cli.methods.registry import MethodOutput, register_method

    class Uncovered:
        name, temporal = "uncovered", True

        def init_state(self) -> int:
            return 0

        def step(self, left, right, state, calib, T_world_cam):
            info = {"temporal": False, "fallback": state > 0, "coverage": 0.0 if state else None}
            return MethodOutput(np.full(left.shape[:2], 5.0, np.float32), info), state + 1

        def describe(self) -> dict:
            return {"name": self.name}

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    register_method("uncovered", lambda max_disp=None: Uncovered(), "test method", options=("max_disp",))
    seq = stereo_sequence
    args = [a if a != "sgbm" else "uncovered" for a in _base(seq, tmp_path / "out", "--no-video")]
    result = _run(*args)
    assert result.exit_code == 0, result.output
    assert ("fallbacks: 3 of 4 frames ran single-frame (3 as the warped previous frame covered too little of the "
            "view, median coverage 0.00)") in result.output.splitlines()
    plain = _run(*_base(seq, tmp_path / "sgbm", "--no-video"))
    assert plain.exit_code == 0 and "fallbacks:" not in plain.output


def test_resolve_calibration_gives_the_facts_read_with_the_file(tmp_path, monkeypatch):
    """``tcstereo run`` read its --calib file through a near-copy of resolve_calibration to get the
    facts with it; resolve_calibration now gives them, reading the file once, rig or not."""
    from tcstereo_cli.cli.options import resolve_calibration
    from tcstereo_cli.geometry.camera import StereoCalibration
    from tcstereo_cli.io.calib import CalibrationFacts
    from test_evaluation import count_calibration_reads, write_opencv_calibration

    path = write_opencv_calibration(tmp_path / "stereo.yml", 100.0, 63.5, 47.5, 0.1, (128, 96))
    opens, parses = count_calibration_reads(monkeypatch, path)
    for allow_rig in (True, False):
        calib, source, facts = resolve_calibration(path, allow_rig=allow_rig)
        assert isinstance(calib, StereoCalibration) and calib.fx == 100.0 and source == str(path.resolve())
        assert facts == CalibrationFacts(0.0, (96, 128), ())
    assert (len(opens), len(parses)) == (2, 2)  # once for each
    assert resolve_calibration(None, 1.0, 1.0, 0.0, 0.0, 1.0)[1:] == ("flags", None)
    assert resolve_calibration(None) == (None, None, None)
