"""``tcstereo synth`` end to end and the training-clip API (tiny sizes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.synth.clips import make_clip_batch


def test_synth_command_writes_the_layout(tmp_path: Path) -> None:
    out = tmp_path / "seq"
    res = CliRunner().invoke(cli, ["synth", str(out), "--frames", "2", "--size", "40x32", "--seed", "3",
                                   "--preset", "hard", "--static", "--no-video", "--quiet"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (out / "left").iterdir()) == ["000000.png", "000001.png"]
    assert (out / "flow" / "000000.npy").exists() and not (out / "flow" / "000001.npy").exists()
    assert not (out / "left.mp4").exists()
    dyn = [np.load(out / "disp" / "000000.npy")]
    assert dyn[0].shape == (32, 40) and dyn[0].min() > 0
    # a second sequence is not written over (or mixed into) the first
    before = (out / "left" / "000000.png").read_bytes()
    res = CliRunner().invoke(cli, ["synth", str(out), "--frames", "1", "--size", "24x16", "--no-video", "--quiet"])
    assert res.exit_code == 2 and "is not empty; a sequence needs a new or empty folder" in res.output
    assert (out / "left" / "000000.png").read_bytes() == before


def test_a_disparity_beyond_what_a_kitti_png_holds_is_warned_about(tmp_path: Path) -> None:
    """A 10 m baseline at 40x32: near objects pass 256 px; the PNG holds 255.996 there, the .npy
    the true value, and the command says so (it said nothing)."""
    from tcstereo_cli.io.disparity import KITTI_PNG_MAX, read_disparity

    out = tmp_path / "seq"
    res = CliRunner().invoke(cli, ["synth", str(out), "--frames", "1", "--size", "40x32", "--seed", "3",
                                   "--baseline", "10", "--no-video", "--quiet"])
    assert res.exit_code == 0, res.output
    d = np.load(out / "disp" / "000000.npy")
    assert d.max() > 256
    assert read_disparity(out / "disp" / "000000.png").max() == np.float32(KITTI_PNG_MAX)
    assert f"warning: the disparity reaches {d.max():.1f} px (frame 0), beyond the 255.996 px a KITTI PNG holds: " \
           f"the .png files in {out / 'disp'} hold 255.996 there (.npy and .pfm keep every value)" in res.output


def test_synth_command_rejects_bad_options(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "x"), "--size", "64by48"])
    assert res.exit_code == 2 and "WIDTHxHEIGHT" in res.output
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "x"), "--preset", "medium"])
    assert res.exit_code == 2 and "medium" in res.output
    res = CliRunner().invoke(cli, ["synth", "--help"])
    assert res.exit_code == 0 and "--baseline" in res.output
    # a negative seed: one line and exit 2 (numpy's SeedSequence raised a traceback)
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "x"), "--size", "32x24", "--seed", "-1"])
    assert res.exit_code == 2 and "--seed" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "x").exists()


def test_an_interrupt_and_a_warning_mid_render_start_lines_of_their_own(tmp_path: Path, monkeypatch) -> None:
    """The counter '\rrendered 1/3 frames' is left open between frames; what comes next (a warning, an
    error, 'interrupted') must not be written onto it ('interrupted' overwrote the counter)."""
    from tcstereo_cli.cli.errors import EXIT_INTERRUPTED

    def stopped(out, config, video, progress, warn):
        progress(1, 3)
        warn("a note")
        progress(2, 3)
        raise KeyboardInterrupt

    monkeypatch.setattr("tcstereo_cli.synth.sequence.write_sequence", stopped)
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "seq"), "--frames", "3", "--size", "24x16"])
    assert res.exit_code == EXIT_INTERRUPTED
    assert "\rrendered 1/3 frames\nwarning: a note\n" in res.output
    assert "\rrendered 2/3 frames\ninterrupted" in res.output


def test_synth_faults_and_ctrl_c_end_in_one_line(tmp_path: Path, monkeypatch) -> None:
    """An OUT under a file, and Ctrl-C: one line and tcstereo's exit codes (a traceback and
    click's 'Aborted!' before)."""
    from tcstereo_cli.cli.errors import EXIT_INTERRUPTED

    (tmp_path / "file").write_text("x")
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "file" / "seq"), "--frames", "1", "--size", "24x16",
                                   "--no-video", "--quiet"])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit), res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error")]
    assert len(errors) == 1 and "file" in errors[0] and "Traceback" not in res.output

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("tcstereo_cli.synth.sequence.write_sequence", interrupted)
    res = CliRunner().invoke(cli, ["synth", str(tmp_path / "seq2"), "--frames", "1", "--size", "24x16", "--quiet"])
    assert res.exit_code == EXIT_INTERRUPTED and "interrupted" in res.output and "Aborted" not in res.output


def test_clip_batch_shapes_and_determinism() -> None:
    a = make_clip_batch(batch=2, frames=2, size=(24, 32), seed=5, preset="hard")
    assert a["left"].shape == (2, 2, 3, 24, 32) and a["disp"].shape == (2, 2, 1, 24, 32)
    assert a["T_world_cam"].shape == (2, 2, 4, 4) and a["K"].shape == (2, 3, 3) and a["baseline"].shape == (2,)
    assert a["valid"].dtype == torch.bool and float(a["valid"].float().mean()) > 0.5
    assert 0.0 <= float(a["left"].min()) and float(a["left"].max()) <= 255.0
    # disparity = fx * baseline / depth with the clip's own K and baseline
    assert float(a["disp"][a["valid"]].min()) > 0
    # every pixel with ground truth is supervised, also where its match leaves the right image
    assert torch.equal(a["valid"], torch.isfinite(a["disp"]) & (a["disp"] > 0))
    outside = (torch.arange(32.0) - a["disp"] < -0.5) & (a["disp"] > 0)
    assert outside.any() and bool(a["valid"][outside].all())
    b = make_clip_batch(batch=2, frames=2, size=(24, 32), seed=5, preset="hard")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    c = make_clip_batch(batch=2, frames=2, size=(24, 32), seed=6, preset="hard")
    assert not torch.equal(a["disp"], c["disp"])


def test_synth_videos_at_an_odd_size_read_back_at_the_frames_size(tmp_path: Path) -> None:
    """At 33x17 the videos were padded to 34x18, so `run` on them gave disparity the sequence's
    own 33x17 ground truth refused."""
    from tcstereo_cli.io.frames import read_rgb
    from tcstereo_cli.io.video import probe_video, read_video_frames

    out = tmp_path / "seq"
    res = CliRunner().invoke(cli, ["synth", str(out), "--frames", "2", "--size", "33x17", "--seed", "4", "--quiet"])
    assert res.exit_code == 0, res.output
    for view in ("left", "right"):
        assert probe_video(out / f"{view}.mp4").size == (17, 33)
        frames = list(read_video_frames(out / f"{view}.mp4"))
        assert [f.shape for f in frames] == [(17, 33, 3)] * 2
        png = read_rgb(out / view / "000001.png")
        assert np.abs(frames[1].astype(int) - png).mean() < 4.0
