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
