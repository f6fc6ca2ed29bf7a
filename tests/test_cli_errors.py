"""cli/errors.py: what each fault a command meets becomes at the command line."""

from __future__ import annotations

import sys

import click
from click.testing import CliRunner

from tcstereo_cli.cli.errors import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, handle_errors
from tcstereo_cli.errors import InputError


def _command(fault: BaseException) -> click.Command:
    @click.command()
    @handle_errors
    def command() -> None:
        click.echo("first line")
        raise fault

    return command


def test_a_closed_stdout_pipe_exits_quietly_with_sigpipe_status() -> None:
    """A real pipe whose reader stops after one line, as in ``tcstereo ... | head -1``."""
    import subprocess

    script = (
        "import click, sys\n"
        "from tcstereo_cli.cli.errors import handle_errors\n"
        "@click.command()\n@handle_errors\ndef c():\n"
        "    for i in range(200000):\n        click.echo(f'line {i}')\n"
        "c()\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline() == b"line 0\n"
    proc.stdout.close()
    assert proc.wait(timeout=60) == EXIT_BROKEN_PIPE == 141
    assert proc.stderr.read() == b""  # no "Error: Broken pipe", no traceback


def test_faults_become_one_line_or_a_quiet_exit() -> None:
    runner = CliRunner()
    res = runner.invoke(_command(InputError("left.mp4 frame 3: cannot decode\n(details)")))
    assert res.exit_code == 1 and res.output.splitlines()[-1] == "Error: left.mp4 frame 3: cannot decode (details)"
    res = runner.invoke(_command(OSError(28, "No space left on device", "out/disp/000001.png")))
    assert res.exit_code == 1 and "Error: out/disp/000001.png: No space left on device" in res.output
    # a pipe other than stdout broke (a subprocess's): an error like any other
    # (stdout's own case needs a real pipe: the test above)
    res = runner.invoke(_command(BrokenPipeError(32, "Broken pipe")))
    assert res.exit_code == 1 and res.output.splitlines()[-1] == "Error: Broken pipe"
    res = runner.invoke(_command(KeyboardInterrupt()))
    assert res.exit_code == EXIT_INTERRUPTED and "interrupted" in res.output and "Aborted" not in res.output


def test_usage_errors_of_a_command_are_one_line_naming_its_help(tmp_path) -> None:
    from tcstereo_cli.cli.main import cli

    res = CliRunner().invoke(cli, ["run", "a", "b", "--stride", "0", "-o", str(tmp_path / "x")], prog_name="tcstereo")
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        "Error: Invalid value for '--stride': 0 is not in the range x>=1. (see 'tcstereo run --help')"
    ]
    res = CliRunner().invoke(cli, ["frobnicate"], prog_name="tcstereo")
    assert res.exit_code == 2 and res.output.strip() == "Error: No such command 'frobnicate'. (see 'tcstereo --help')"


def test_device_cuda_without_a_gpu_is_a_usage_error_not_a_traceback(tmp_path) -> None:
    import pytest
    import torch

    from tcstereo_cli.cli.main import cli

    if torch.cuda.is_available():
        pytest.skip("a GPU is visible here: --device cuda is valid")
    for command in (["run", "a", "b", "-o", str(tmp_path / "x")], ["train", "--out", str(tmp_path / "t")]):
        res = CliRunner().invoke(cli, [*command, "--device", "cuda"])
        assert res.exit_code == 2, res.output
        assert "Invalid value for '--device': CUDA is not available" in res.output
        assert "Traceback" not in res.output and not (tmp_path / "x").exists()


def test_float_options_refuse_inf_and_nan_in_one_line(tmp_path) -> None:
    """click's FloatRange lets inf (above any lower bound) and nan (never out of range) through;
    `run --max-disp inf` then failed writing run.json with a traceback."""
    from tcstereo_cli.cli.main import cli

    cases = [
        (["run", "a", "b", "-o", str(tmp_path / "x"), "--max-disp", "inf"], "--max-disp", "inf"),
        (["run", "a", "b", "-o", str(tmp_path / "x"), "--scale", "nan"], "--scale", "nan"),
        (["synth", str(tmp_path / "s"), "--fps", "nan"], "--fps", "nan"),
        (["train", "--out", str(tmp_path / "t"), "--lr", "1e400"], "--lr", "1e400"),
        (["eval", str(tmp_path), "--max-disp", "-inf"], "--max-disp", "-inf"),
    ]
    for args, option, value in cases:
        res = CliRunner().invoke(cli, args, prog_name="tcstereo")
        assert res.exit_code == 2, (args, res.output)
        (line,) = res.output.strip().splitlines()
        assert line.startswith(f"Error: Invalid value for '{option}': {value} "), line
    assert not any(tmp_path.iterdir())


def test_sigterm_stops_a_command_as_ctrl_c_does_and_the_handler_is_put_back() -> None:
    """kill, timeout or a job scheduler send SIGTERM: the command unwinds as on Ctrl-C (a run
    records where it stopped, temporary files go), says so, and exits 128 + 15."""
    import os
    import signal
    import time

    from tcstereo_cli.cli.errors import EXIT_TERMINATED

    cleaned: list[str] = []

    @click.command()
    @handle_errors
    def command() -> None:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        finally:
            cleaned.append("yes")

    before = signal.getsignal(signal.SIGTERM)
    res = CliRunner().invoke(command, [])
    assert res.exit_code == EXIT_TERMINATED == 143 and res.output.strip() == "terminated" and cleaned == ["yes"]
    assert signal.getsignal(signal.SIGTERM) is before


def test_an_error_before_the_first_progress_update_prints_one_line_and_no_blank_one(tmp_path) -> None:
    """A failure after the progress display was set up but before it drew anything printed
    ``"\\nError: ..."``: rich's bar, started with no task, left an empty line on stderr."""
    import subprocess

    corrupt = tmp_path / "d"
    corrupt.mkdir()
    (corrupt / "000000.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    done = subprocess.run([sys.executable, "-m", "tcstereo_cli", "export-video", str(corrupt), "-o",
                           str(tmp_path / "v.mp4")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and done.stderr.startswith(f"Error: {corrupt / '000000.png'}: "), done.stderr
    assert done.stderr.count("\n") == 1
