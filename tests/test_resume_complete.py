"""``tcstereo run --resume`` of a run that is already complete: nothing that is right is written again
(a video ``tcstereo export-video`` wrote as the run's stays, with its record), a resume that writes
frames still renders the whole run's video, and a rewritten ``run.json`` keeps its mode."""

from __future__ import annotations

import json
import os
from pathlib import Path

from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.pipeline import RunConfig, run_sequence


def _run(seq, out: Path, *options: str):
    """``tcstereo run LEFT RIGHT -o OUT --method sgbm --max-disp 16 OPTIONS``; asserts it succeeded."""
    result = CliRunner().invoke(cli, ["run", str(seq.left), str(seq.right), "-o", str(out), "--method", "sgbm",
                                      "--max-disp", "16", *options])
    assert result.exit_code == 0, result.output
    return result


def _export(run: Path, *options: str) -> None:
    """``tcstereo export-video RUN -o RUN/disparity.mp4 OPTIONS``: the run's own video, recorded as its."""
    result = CliRunner().invoke(cli, ["export-video", str(run), "-o", str(run / "disparity.mp4"), "--overwrite", "-q",
                                      *options])
    assert result.exit_code == 0, result.output


def _state(folder: Path) -> dict[str, tuple[bytes, int, int]]:
    """Every file of ``folder``: its bytes, modification time (ns) and mode."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns, p.stat().st_mode)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _video_record(out: Path):
    return json.loads((out / "run.json").read_text())["video"]


def test_resuming_a_complete_run_writes_nothing(stereo_sequence, tmp_path):
    """The video was rendered again (byte-identical, but a new file), report.md and run.json
    rewritten with a new finishing time, though no frame, setting or file was different."""
    seq, out = stereo_sequence, tmp_path / "out"
    _run(seq, out, "-q")
    before = _state(out)
    result = _run(seq, out, "--resume")
    assert _state(out) == before
    assert "0 written now" in result.output and "kept: it shows every frame" in result.output
    assert f"run.json:  {out / 'run.json'} (unchanged: the run was complete)" in result.output
    # --no-video: the video of every frame stays, and so does everything else
    _run(seq, out, "--resume", "--no-video", "-q")
    assert _state(out) == before
    # the library says so
    result = run_sequence(RunConfig(left=seq.left, right=seq.right, out_dir=out, method="sgbm", max_disp=16,
                                    resume=True))
    assert (result.written, result.unchanged, result.video_kept, result.video.n_frames) == ([], True, True, 4)
    assert _state(out) == before


def test_resuming_a_complete_run_keeps_the_video_export_video_wrote_and_its_record(stereo_sequence, tmp_path):
    """``export-video RUN -o RUN/disparity.mp4 --colormap jet``, then ``run --resume``: the jet video was
    rendered over in turbo and its record (``"by": "export-video"``) replaced by the run's own."""
    seq, out = stereo_sequence, tmp_path / "out"
    _run(seq, out, "-q")
    _export(out, "--colormap", "jet", "--layout", "disp")
    exported = _video_record(out)
    assert exported["by"] == "export-video" and exported["colormap"] == "jet"
    before = _state(out)
    for options in ([], ["--no-video"], ["--colormap", "jet"]):  # the video's own colour map named: the same
        _run(seq, out, "--resume", "-q", *options)
        assert _state(out) == before, options
    # another colour map named: rendered again in it, as the run's own video
    _run(seq, out, "--resume", "--colormap", "viridis", "-q")
    record = _video_record(out)
    assert record["colormap"] == "viridis" and "by" not in record and record["frames"] == 4
    assert (out / "disparity.mp4").read_bytes() != before["disparity.mp4"][0]


def test_a_resume_that_writes_frames_renders_the_whole_run_s_video_over_an_exported_one(stereo_sequence,
                                                                                         tmp_path):
    """Unchanged behaviour: a frame written anew makes the exported video stale, and the run renders
    its own video of every frame again (the same bytes as the first run's: SGBM is deterministic)."""
    seq, out = stereo_sequence, tmp_path / "out"
    _run(seq, out, "-q")
    own = (out / "disparity.mp4").read_bytes()
    _export(out, "--colormap", "jet")
    (out / "disp" / "000002.png").unlink()
    result = run_sequence(RunConfig(left=seq.left, right=seq.right, out_dir=out, method="sgbm", max_disp=16,
                                    resume=True))
    assert result.written == [2]
    record = _video_record(out)
    assert record["frames"] == 4 and record["colormap"] == "turbo" and "by" not in record
    assert (out / "disparity.mp4").read_bytes() == own  # the video of the run as it first was


def test_a_rewritten_run_json_and_report_keep_their_modes(stereo_sequence, tmp_path):
    """``chmod 600 run.json``: a resume that wrote a frame gave it back as 644, the temporary's mode."""
    seq, out = stereo_sequence, tmp_path / "out"
    _run(seq, out, "--no-video", "-q")
    os.chmod(out / "run.json", 0o600)
    os.chmod(out / "report.md", 0o664)
    before = (out / "run.json").read_bytes()
    (out / "disp" / "000003.png").unlink()
    _run(seq, out, "--no-video", "--resume", "-q")
    assert (out / "run.json").read_bytes() != before and (out / "disp" / "000003.png").is_file()
    assert (out / "run.json").stat().st_mode & 0o7777 == 0o600
    assert (out / "report.md").stat().st_mode & 0o7777 == 0o664
