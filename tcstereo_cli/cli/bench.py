"""``tcstereo bench``: every method side by side on held-out sequences.

Parses options, calls :func:`tcstereo_cli.bench.run_bench`, prints the tables.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import click

from tcstereo_cli.bench import METHOD_HELP, PENDING_RECORD, RAFT_METHODS, TC_METHODS  # no torch at import time
from tcstereo_cli.bench import METHOD_KEYS as _METHOD_KEYS
from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import MAX_FRAMES, FiniteFloatRange, NonEmptyPath, device_option, quiet_option
from tcstereo_cli.wording import inflect, plural


def _parse_methods(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[str, ...] | None:
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in _METHOD_KEYS]
    if bad or not items:
        raise click.BadParameter(f"expected a comma-separated subset of {','.join(_METHOD_KEYS)}, got {value!r}")
    return tuple(dict.fromkeys(items))


def _parse_size(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    from tcstereo_cli.resize import FRAME_SIDE_PX  # the frames every method takes

    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value)
    (lo_w, lo_h), hi = FRAME_SIDE_PX
    if m is None or int(m.group(1)) < lo_w or int(m.group(2)) < lo_h or max(int(m.group(1)), int(m.group(2))) > hi:
        raise click.BadParameter(f"expected WIDTHxHEIGHT from {lo_w}x{lo_h} to {hi} px a side, e.g. 640x480, "
                                 f"got {value!r}")
    return int(m.group(1)), int(m.group(2))


#: methods the network options act on (an option given without any of them does nothing)
_NETWORK_METHODS = TC_METHODS | RAFT_METHODS
#: where an option the user gave comes from
_GIVEN = (click.core.ParameterSource.COMMANDLINE, click.core.ParameterSource.ENVIRONMENT)


def _unused_reason(flag: str, methods: frozenset[str], no_synth: bool) -> str | None:
    """Why option ``flag`` does nothing for this bench of ``methods``, or ``None`` when it applies."""
    listed = ",".join(m for m in _METHOD_KEYS if m in methods)
    if flag == "--size" and no_synth:
        return "--size sets the synthetic sequences, and --no-synth runs none (--data sequences keep their size)"
    if flag == "--weights" and not methods & TC_METHODS:
        return f"--weights is TC-Stereo's checkpoint; --methods {listed} runs no TC-Stereo method"
    if flag == "--raft-weights" and not methods & RAFT_METHODS:
        return f"--raft-weights is the baseline's checkpoint; --methods {listed} runs no raft method"
    if flag in ("--device", "--precision", "--compile") and not methods & _NETWORK_METHODS:
        return f"{flag} applies to the networks; --methods {listed} runs none"
    return None


def _refuse_unused_options(ctx: click.Context, methods: tuple[str, ...] | None, no_synth: bool) -> None:
    """Refuse an option given on the command line that would change nothing in this bench.

    Raises:
        click.UsageError: the first such option, with the reason.
    """
    chosen = frozenset(methods or _METHOD_KEYS)
    for param in ctx.command.params:
        if ctx.get_parameter_source(param.name or "") not in _GIVEN:
            continue
        reason = _unused_reason(max(param.opts, key=len), chosen, no_synth)
        if reason is not None:
            raise click.UsageError(reason)


#: the command's --help: what it measures, the methods (:data:`~tcstereo_cli.bench.METHOD_HELP`) and how they run
_HELP = f"""Measure accuracy, temporal consistency, speed, memory and compute efficiency
    of every method on the same held-out sequences.

    Methods: {", ".join(f"{key} ({what})" for key, what in METHOD_HELP.items())}. Each runs in its own
    process; methods without weights are reported as skipped, and a --weights or
    --raft-weights file that cannot be loaded, or that holds the other network
    (or a partial ablation), is refused before anything runs.
    """


@click.command("bench", help=_HELP)
@click.option("-o", "--out", "out_dir", type=NonEmptyPath(file_okay=False, path_type=Path), required=True,
              help="Output folder: results.json, results.md, plots/, runs/, data/ (cached sequences). New, empty, "
                   "or one a bench wrote (its results.json): a folder of other files is refused.")
@click.option("--quick", is_flag=True, help="Small run for checks: 160x120, 6 frames, small GEMMs (minutes on 2 cores).")
@click.option("--methods", default=None, callback=_parse_methods,
              help=f"Comma-separated subset of {','.join(_METHOD_KEYS)} (default: all).")
@click.option("--data", "data", multiple=True, type=NonEmptyPath(file_okay=False, path_type=Path),
              help="Extra sequence folder (left/ right/, calib.json, poses_tum.txt, disp/ occ/ ground truth); repeatable.")
@click.option("--no-synth", is_flag=True, help="Skip the synthetic easy/hard sequences (only --data).")
@click.option("--frames", type=click.IntRange(1, MAX_FRAMES), default=None,
              help="Frames per sequence (default 20, quick 6; --data sequences use their first N).")
@click.option("--size", default=None, callback=_parse_size,
              help="Size of the synthetic sequences, WIDTHxHEIGHT (default 640x480, quick 160x120).")
@device_option
@click.option("--precision", type=click.Choice(["auto", "fp32", "bf16", "fp16"]), default="auto", show_default=True,
              help="Arithmetic precision of the networks.")
@click.option("--compile", "compile_", is_flag=True,
              help="torch.compile the networks (the compilation falls in the warm-up frame).")
@click.option("--weights", type=NonEmptyPath(exists=True, dir_okay=False, path_type=Path), default=None,
              help="TC-Stereo checkpoint, every component on: official, fast, ablation_G/H (default: the shipped "
                   "weights).")
@click.option("--raft-weights", type=NonEmptyPath(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Baseline checkpoint, every component off: raft_baseline, ablation_A/B (default: shipped, else "
                   "an untrained initialisation, speed only).")
@click.option("--timeout", "timeout_s", type=FiniteFloatRange(min=1), default=None,
              help="Limit per method and sequence, seconds.")
@quiet_option
@click.pass_context
@handle_errors
def command(
    ctx: click.Context,
    out_dir: Path,
    quick: bool,
    methods: tuple[str, ...] | None,
    data: tuple[Path, ...],
    no_synth: bool,
    frames: int | None,
    size: tuple[int, int] | None,
    device: str | None,
    precision: str,
    compile_: bool,
    weights: Path | None,
    raft_weights: Path | None,
    timeout_s: float | None,
    quiet: bool,
) -> None:
    """``tcstereo bench`` (its help: :data:`_HELP`): run :func:`~tcstereo_cli.bench.run_bench`, print the tables."""
    from rich.console import Console

    from tcstereo_cli.bench import BenchConfig, run_bench

    _refuse_unused_options(ctx, methods, no_synth)
    if no_synth and not data:  # a usage error like the other option combinations (exit 2)
        raise click.UsageError("--no-synth leaves no sequences: give --data folders or keep the synthetic ones")
    settings = {
        "methods": methods, "data": tuple(data), "synth": () if no_synth else None, "frames": frames, "size": size,
        "device": device or "auto", "precision": precision, "compile": compile_ or None, "weights": weights,
        "raft_weights": raft_weights, "timeout_s": timeout_s,
    }
    given = {k: v for k, v in settings.items() if v is not None}
    config = BenchConfig.quick_defaults(out_dir, **given) if quick else BenchConfig(out_dir=out_dir, **given)
    err = Console(stderr=True)
    progress = None if quiet else (lambda line: err.print(f"[dim]bench:[/dim] {line}", highlight=False))
    try:
        result = run_bench(config, progress=progress, command=["tcstereo", *sys.argv[1:]])
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: say what the folder holds, then handle_errors says which
        if (out_dir / PENDING_RECORD).is_file() and not (out_dir / "results.json").is_file():
            click.echo(f"{out_dir} holds no results of this bench (results.json is written once every method "
                       "has run); the same command runs it again and redoes or removes the run folders it left",
                       err=True)
        raise
    _print_tables(result)
    click.echo(f"wrote {out_dir / 'results.json'} and {out_dir / 'results.md'}")
    statuses = [row.get("status") for row in result.to_dict()["results"]]
    if statuses and "ok" not in statuses:  # the tables say why each row failed or was skipped
        raise click.ClickException(f"no method was run and scored on any sequence ({plural(len(statuses), 'row')} "
                                   f"failed or {inflect(len(statuses), 'was', 'were')} skipped)")


def _print_tables(result: object) -> None:
    from rich.console import Console
    from rich.table import Table

    from tcstereo_cli.bench import result_notes, summary_tables

    console = Console()
    if not console.is_terminal:  # a log or a pipe: do not squeeze the columns into 80
        console = Console(width=200)
    for title, header, rows in summary_tables(result):  # type: ignore[arg-type]
        table = Table(title=title)
        for i, h in enumerate(header):
            table.add_column(h, justify="left" if i < 2 or h == "status" else "right")
        for r in rows:
            table.add_row(*r)
        console.print(table)
    for line in result_notes(result):  # type: ignore[arg-type]
        console.print(f"- {line}", highlight=False)
