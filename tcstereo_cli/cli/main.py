"""The ``tcstereo`` command group.

Commands are imported only when invoked, so ``tcstereo --help`` and light
commands start quickly without importing torch.
"""

from __future__ import annotations

import importlib

import click

from tcstereo_cli import __version__
from tcstereo_cli.allocator import keep_freed_memory
from tcstereo_cli.cli.errors import interrupted, one_line, program_signals

# command name -> "module:attribute" of a click.Command
COMMANDS: dict[str, str] = {
    "run": "tcstereo_cli.cli.run:command",
    "eval": "tcstereo_cli.cli.eval:command",
    "export-video": "tcstereo_cli.cli.export_video:command",
    "fuse": "tcstereo_cli.cli.fuse:command",
    "info": "tcstereo_cli.cli.info:command",
    "synth": "tcstereo_cli.cli.synth:command",
    "train": "tcstereo_cli.cli.train:command",
    "bench": "tcstereo_cli.cli.bench:command",
}


class _UsageLine(click.ClickException):
    """A usage error shown as one ``Error:`` line (click prints the usage and a hint above it)."""

    exit_code = 2


class LazyGroup(click.Group):
    """A click group whose sub-commands live in their own modules, loaded on use; their
    usage errors (a bad option value, a missing argument) are one line naming ``--help``.
    Ctrl-C while a command is loaded or its options are read (before its own
    :func:`~tcstereo_cli.cli.errors.handle_errors` is in place; importing torch takes a
    while) ends as it does later: ``interrupted`` and exit 130 (``terminated`` and 143 for a
    SIGTERM to the program), not click's ``Aborted!`` and 1."""

    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except click.UsageError as err:
            where = f" (see '{err.ctx.command_path} --help')" if err.ctx is not None else ""
            raise _UsageLine(one_line(err.format_message()) + where) from None
        except KeyboardInterrupt:
            raise interrupted() from None

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = COMMANDS.get(cmd_name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        try:  # also reached outside invoke: the command list of --help imports every command
            return getattr(importlib.import_module(module_name), attr)
        except KeyboardInterrupt:
            raise interrupted() from None


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="tcstereo")
def cli() -> None:
    """Temporally consistent disparity and depth from rectified stereo video."""
    keep_freed_memory()  # every frame reuses the memory the last one freed (glibc; TCSTEREO_MALLOC=system: off)


def main(args: list[str] | None = None, prog_name: str | None = None) -> None:
    """The ``tcstereo`` program (the console script and ``python -m tcstereo_cli``): :func:`cli` run
    as the process itself, whose SIGINT and SIGTERM it handles up to its exit
    (:func:`~tcstereo_cli.cli.errors.program_signals`); a caller of :func:`cli` in its own process
    keeps its signal handlers. ``args`` and ``prog_name``: as :meth:`click.Command.main` takes them (a
    launcher that patches the library first calls ``main(sys.argv[1:], "tcstereo")``)."""
    with program_signals():
        cli(args=args, prog_name=prog_name)
