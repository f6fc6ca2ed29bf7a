"""``tcstereo run`` options that do nothing together are usage errors (exit 2, docs/architecture.md),
refused in one line before anything is read or written: ``--resume --overwrite``, ``--ply-frame world``
or ``--ply-step N`` without ``--ply`` and ``--ply --ply-frame world`` without poses exited 1 (the
pipeline found them), while ``--colormap`` with ``--no-video`` exited 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli


@pytest.mark.parametrize(("options", "message"), [
    (["--resume", "--overwrite"], "--resume continues the run in -o and --overwrite replaces it; pass one of them"),
    (["--ply-frame", "world"], "--ply-frame world is for point clouds; pass --ply as well"),
    (["--ply-step", "2"], "--ply-step 2 is for point clouds; pass --ply as well"),
    (["--ply", "--ply-frame", "world"], "--ply-frame world needs poses; pass --poses FILE or --poses auto"),
    (["--colormap", "kitti", "--no-video"], "--colormap kitti is for the preview video; --no-video writes none"),
])
def test_options_that_do_nothing_together_exit_2_before_anything_is_written(
        options: list[str], message: str, tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    s = stereo_sequence
    out = tmp_path / "o"
    res = CliRunner().invoke(cli, ["run", str(s.left), str(s.right), "--calib", str(s.calib), "--method", "sgbm",
                                   "-o", str(out), "-q", *options], prog_name="tcstereo")
    assert res.exit_code == 2, res.output
    assert res.output.splitlines()[-1] == f"Error: {message} (see 'tcstereo run --help')"
    assert "Traceback" not in res.output and not out.exists()


def test_the_refusal_comes_before_the_inputs_are_read(tmp_path: Path) -> None:
    """A conflict of options is said whatever the inputs: here they do not exist."""
    missing = tmp_path / "nope"
    res = CliRunner().invoke(cli, ["run", str(missing / "l"), str(missing / "r"), "-o", str(tmp_path / "o"),
                                   "--resume", "--overwrite"], prog_name="tcstereo")
    assert res.exit_code == 2 and "pass one of them (see 'tcstereo run --help')" in res.output


def test_the_default_ply_frame_given_without_ply_is_taken(tmp_path: Path, stereo_sequence) -> None:  # noqa: ANN001
    """--ply-frame camera is the default, which changes nothing: taken as before."""
    s = stereo_sequence
    out = tmp_path / "o"
    res = CliRunner().invoke(cli, ["run", str(s.left), str(s.right), "--calib", str(s.calib), "--method", "sgbm",
                                   "-o", str(out), "-q", "--no-video", "--ply-frame", "camera"])
    assert res.exit_code == 0, res.output
    assert (out / "run.json").is_file() and not (out / "ply").exists()
