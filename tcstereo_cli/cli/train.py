"""``tcstereo train``: train or fine-tune a TC-Stereo model; see docs/training.md.

Parses options into a :class:`tcstereo_cli.train.loop.TrainConfig`, calls
:func:`tcstereo_cli.train.loop.train` and prints a summary. With ``--resume`` the run's
saved settings are used (read by ``train`` once it holds the folder's lock); only ``--steps``,
``--val-every``, ``--ckpt-every``, ``--device`` and ``--quiet`` may be given anew; a finished
run resumed at its own ``--steps`` writes nothing and exits 0, saying so in one line.
"""

from __future__ import annotations

import math
import os
import shlex
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from tcstereo_cli.cli.errors import EXIT_INTERRUPTED, EXIT_TERMINATED, handle_errors
from tcstereo_cli.cli.options import (
    MAX_ITERS, FiniteFloatRange, NonEmptyPath, check_preset, device_option, quiet_option, rate_text, seed_type,
)
from tcstereo_cli.cli.outputs import warn

# click parameter name -> TrainConfig field
_FIELDS = {
    "preset": "preset", "data": "data", "steps": "steps", "batch": "batch", "frames": "frames",
    "crop": "crop", "lr": "lr", "iters": "iters", "val_every": "val_every", "ckpt_every": "ckpt_every",
    "seed": "seed", "synth_preset": "synth_preset", "precision": "precision", "init_weights": "init_weights",
    "ema": "ema",
    "val_clips": "val_clips", "val_frames": "val_frames", "val_size": "val_size", "val_presets": "val_presets",
}


def _usage_error(err: ValueError) -> click.UsageError:
    """A :class:`~tcstereo_cli.train.loop.TrainConfig` refusal as a usage error naming the
    option: ``TrainConfig: crop 32x32 leaves ...`` -> ``--crop 32x32 leaves ...``."""
    from tcstereo_cli.train.loop import option_name

    text = str(err).removeprefix("TrainConfig: ")
    name, _, rest = text.partition(" ")
    return click.UsageError(f"{option_name(name)} {rest}" if name in _FIELDS.values() else text)


def _size(ctx: click.Context, param: click.Parameter, value: str) -> tuple[int, int]:
    """``--crop`` / ``--val-size``: ``HxW`` (height first, unlike ``tcstereo synth --size``) as
    ``(H, W)``, multiples of 32 (:func:`~tcstereo_cli.train.data.size_refusal`; what the preset's
    network takes is checked with the preset, by :class:`~tcstereo_cli.train.loop.TrainConfig`)."""
    from tcstereo_cli.train.data import size_refusal

    try:
        h, w = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected HxW (height x width), e.g. 256x320, got {value!r}") from None
    reason = size_refusal((h, w))
    if reason is not None:
        raise click.BadParameter(reason)
    return h, w


def _val_presets(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if items == ["none"]:
        return ()
    bad = [v for v in items if v not in ("easy", "hard")]
    if bad or not items:
        raise click.BadParameter(f"expected 'none' or a comma-separated subset of easy,hard, got {value!r}")
    return tuple(dict.fromkeys(items))


#: the longest validation clip ``--val-frames`` takes
MAX_VAL_FRAMES = 64


def _val_frames(ctx: click.Context, param: click.Parameter, value: int) -> int:
    """``--val-frames``: 2 (:func:`~tcstereo_cli.train.loop.val_frames_refusal`) to
    :data:`MAX_VAL_FRAMES`, a usage error before anything is made. Checked here rather than by a
    ``click.IntRange``, whose help would show ``x<=64`` without the lower bound's reason."""
    if value < 2:
        from tcstereo_cli.train.loop import val_frames_refusal

        raise click.BadParameter(val_frames_refusal(value))
    if value > MAX_VAL_FRAMES:
        raise click.BadParameter(f"a validation clip has at most {MAX_VAL_FRAMES} frames, got {value}")
    return value


def _metric(name: str, value: float) -> str:
    """A validation figure as the summary prints it: ``easy/epe 6.474``, ``-`` for one that is
    not a number (no pixel scored)."""
    return f"{name} {value:.3f}" if math.isfinite(value) else f"{name} -"


def _data(ctx: click.Context, param: click.Parameter, value: str) -> str:
    from tcstereo_cli.train.data import parse_data_spec

    try:
        parse_data_spec(value)
    except ValueError as err:
        raise click.BadParameter(str(err)) from None
    return value


@click.command("train")
@click.option("--preset", default="fast", show_default=True, callback=check_preset,
              help="Model preset (fast, official, raft_baseline, ablations).")
@click.option("--data", default="synth", show_default=True, callback=_data,
              help="Comma-separated sources with optional weights: synth[:W], pool:DIR[:W] (pre-rendered clips, see tcstereo_cli.train.pool), DIR[:W] (our sequence "
                   "folders), tartanair:DIR[:W].")
@click.option("--steps", type=click.IntRange(min=1), default=None,
              help="Optimiser steps in total (required for a new run).")
@click.option("--out", "out_dir", type=NonEmptyPath(file_okay=False, path_type=Path), required=True,
              help="Run folder: checkpoints, logs, curves, final weights.")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last checkpoint.")
@device_option
@click.option("--batch", type=click.IntRange(min=1), default=4, show_default=True, help="Clips per step (per process).")
@click.option("--frames", type=click.IntRange(min=1, max=8), default=2, show_default=True, help="Frames per clip.")
@click.option("--crop", default="256x320", show_default=True, callback=_size,
              help="Training size HxW, height x width (256x320: 256 high, 320 wide; multiples of 32; fast needs "
                   "more than 32x32); stored frames must be at least this large.")
@click.option("--lr", type=FiniteFloatRange(min=0, min_open=True), default=2e-4, show_default=True,
              help="Peak learning rate of the one-cycle schedule.")
@click.option("--iters", type=click.IntRange(1, MAX_ITERS), default=None,
              help="Refinement iterations (default: the preset's).")
@click.option("--val-every", type=click.IntRange(min=0), default=500, show_default=True,
              help="Validate every K steps (0: only at the end).")
@click.option("--ckpt-every", type=click.IntRange(min=0), default=250, show_default=True,
              help="Checkpoint every K steps (0: only on stop and at the end).")
@click.option("--seed", type=seed_type(), default=0, show_default=True,
              help="Seed of the initialisation and the data stream (the range of tcstereo synth's).")
@click.option("--synth-preset", type=click.Choice(["easy", "hard", "mix"]), default="mix", show_default=True,
              help="Generator preset of synthetic clips.")
@click.option("--precision", type=click.Choice(["auto", "fp32", "bf16", "fp16"]), default="auto", show_default=True,
              help="auto: bf16 on CPUs with fast bf16 and on CUDA where supported, else fp16 (CUDA) / fp32.")
@click.option("--init", "init_weights", type=NonEmptyPath(exists=True, dir_okay=False), default=None,
              help="Start from these weights (fine-tuning).")
@click.option("--ema", type=FiniteFloatRange(min=0, max=1, max_open=True), default=0.0, show_default=True,
              help="Also keep a moving average of the weights with this decay (e.g. 0.999), exported to OUT/ema/.")
@click.option("--val-clips", type=click.IntRange(min=1), default=2, show_default=True,
              help="Held-out generated clips per validation preset.")
@click.option("--val-frames", type=int, default=4, show_default=True, callback=_val_frames,
              help="Frames per validation clip (2 to 64: |Δd| compares each frame with the next).")
@click.option("--val-size", default="256x320", show_default=True, callback=_size,
              help="Validation size HxW, height x width, as --crop.")
@click.option("--val-presets", default="easy,hard", show_default=True, callback=_val_presets,
              help="Generator presets of the held-out validation clips, or 'none' (no validation).")
@quiet_option
@click.pass_context
@handle_errors
def command(ctx: click.Context, out_dir: Path, resume: bool, device: str | None, quiet: bool, **options: Any) -> None:
    """Train a TC-Stereo model on generated clips, sequence folders or TartanAir.

    Writes OUT/checkpoints/last.pt (every --ckpt-every steps and on Ctrl-C), train.csv,
    val.csv, log.jsonl, curves.png, and at the end model.pt and model_fp16.pt (the fp16
    copy, with its preset, recipe, step count and sha256, is the one to ship); with --ema
    the moving average's own three files in OUT/ema/; and when each session ends,
    summary.json (its step, speed, last losses and validation, the weights).
    """
    from dataclasses import replace

    from tcstereo_cli.train.distributed import ReportedByRankZero, shutdown_distributed
    from tcstereo_cli.train.loop import StopFlag, TrainConfig, train

    values = {_FIELDS[k]: v for k, v in options.items()}
    if values["init_weights"] is not None:
        values["init_weights"] = str(Path(values["init_weights"]).resolve())
    wanted: TrainConfig | Callable[[TrainConfig], TrainConfig]
    if resume:
        given = {_FIELDS[k]: values[_FIELDS[k]] for k in options
                 if ctx.get_parameter_source(k) == click.core.ParameterSource.COMMANDLINE}

        def resumed(saved: TrainConfig) -> TrainConfig:
            """The saved run's settings with the options given anew: train reads them once it holds
            --out's lock, so that a run still writing the folder is refused before its state is read."""
            try:
                return replace(saved, **given)
            except ValueError as err:
                raise _usage_error(err) from None
        wanted = resumed
    elif values["steps"] is None:
        raise click.UsageError("--steps is required for a new run")
    else:
        try:
            wanted = TrainConfig(**values)
        except ValueError as err:
            raise _usage_error(err) from None
    command_line = "tcstereo " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    stop = StopFlag()
    try:
        result = train(wanted, out_dir, resume=resume, device=device or "auto", quiet=quiet, command=command_line,
                       stop=stop, warn=warn)
    except ReportedByRankZero:
        raise click.exceptions.Exit(1) from None  # under torchrun rank 0 prints the line for every rank
    finally:
        shutdown_distributed()  # under torchrun: leave the process group, however training ended
    config = result.config
    # exit as the rest of the CLI does: 143 (128 + SIGTERM) for kill / timeout, 130 for Ctrl-C
    stopped_code = EXIT_TERMINATED if stop.signum == signal.SIGTERM else EXIT_INTERRUPTED
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and int(os.environ.get("RANK", "0")) != 0:
        # under torchrun rank 0 reports for all ranks
        if result.interrupted:
            raise click.exceptions.Exit(stopped_code)
        return
    if result.unchanged:  # as tcstereo run --resume of a complete run: nothing written, exit 0
        click.echo(f"{out_dir}: the training run is complete (step {result.step} of {config.steps}); nothing was "
                   "done (--resume --steps N continues it to step N)")
        return
    # no pace when no step ran (a stopped run resumed at its own step, which exports): the loss is its last step's
    pace = rate_text(result.steps_per_s, "steps") or "no step trained now"
    loss = result.last_train.get("loss")  # none when its log holds no step
    click.echo(f"step {result.step}/{config.steps}  ({pace})  loss {'-' if loss is None else f'{loss:.4f}'}")
    if result.last_val:
        click.echo("validation: " + "  ".join(_metric(k, v) for k, v in result.last_val.items()))
    if result.interrupted:
        click.echo(f"stopped; checkpoint {out_dir / 'checkpoints' / 'last.pt'}; continue with --resume", err=True)
        raise click.exceptions.Exit(stopped_code)
    for name, path in result.weights.items():
        click.echo(f"{name}: {path}")
