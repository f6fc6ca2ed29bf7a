"""``tcstereo synth``: render a synthetic stereo sequence with exact ground truth."""

from __future__ import annotations

import re
import time
from pathlib import Path

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.outputs import warn
from tcstereo_cli.cli.options import MAX_FRAMES, FiniteFloatRange, NonEmptyPath, seed_type
from tcstereo_cli.wording import plural

_SIZE = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def _parse_size(ctx: click.Context, param: click.Parameter, value: str) -> tuple[int, int]:
    m = _SIZE.match(value)
    if not m:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 640x480, got {value!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if w < 8 or h < 8 or w > 8192 or h > 8192:
        raise click.BadParameter(f"width and height must be in 8..8192, got {w}x{h}")
    return w, h


@click.command("synth")
@click.argument("out", type=NonEmptyPath(file_okay=False, path_type=Path))
@click.option("--frames", type=click.IntRange(1, MAX_FRAMES), default=60, show_default=True,
              help="Number of frames (files are numbered with six digits).")
@click.option("--size", "size", default="640x480", show_default=True, callback=_parse_size, help="Image size WIDTHxHEIGHT.")
@click.option("--seed", type=seed_type(), default=0, show_default=True,
              help="Random seed (same seed, same files).")
@click.option("--preset", type=click.Choice(["easy", "hard"]), default="easy", show_default=True,
              help="easy: slow, static scene, no sensor effects; hard: fast, moving objects, sensor effects.")
@click.option("--baseline", type=FiniteFloatRange(min=0.001, max=10.0), default=0.2, show_default=True,
              help="Stereo baseline, metres.")
@click.option("--fov", type=FiniteFloatRange(min=10.0, max=150.0), default=70.0, show_default=True,
              help="Horizontal field of view, degrees.")
@click.option("--fps", type=FiniteFloatRange(min=0.1, max=1000.0), default=10.0, show_default=True, help="Frame rate.")
@click.option("--dynamic/--static", default=None, help="Force independently moving objects on/off (default: the preset's).")
@click.option("--no-video", is_flag=True, help="Do not write left.mp4 / right.mp4.")
@click.option("--device", default="cpu", show_default=True, help="Torch device of the renderer (cpu, cuda, cuda:1, ...).")
@click.option("--quiet", "-q", is_flag=True, help="No progress output (the summary line stays).")
@handle_errors
def command(
    out: Path, frames: int, size: tuple[int, int], seed: int, preset: str, baseline: float, fov: float, fps: float,
    dynamic: bool | None, no_video: bool, device: str, quiet: bool,
) -> None:
    """Render a synthetic stereo sequence with exact ground truth into OUT.

    Writes left/ right/ (PNG), disp/ (KITTI PNG + float .npy), depth/, occ/,
    oov/, dynamic/, flow/, flow_valid/, calib.json, poses_tum.txt,
    poses_kitti.txt and left.mp4 / right.mp4 (see docs/architecture.md).

    OUT is new or empty. The sequence is written into a hidden folder
    beside OUT (.OUT.tmp-XXXXXXXX) and moved onto OUT when complete, so an
    interrupted or failed run leaves no part of one in OUT; a hidden
    .OUT.tmp-XXXXXXXX folder that a killed run left (kill -9) is removed by
    the next synth into OUT.
    """
    from tcstereo_cli.io.atomic import refuse_a_file_in_the_way
    from tcstereo_cli.synth.sequence import SequenceConfig, check_render_device, holds_files, write_sequence

    try:
        check_render_device(device)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--device") from None
    if out.exists() and not out.is_dir():
        raise click.BadParameter(f"{out} exists and is not a folder", param_hint="OUT")
    refuse_a_file_in_the_way(out)  # said before any frame is rendered, as every write says it
    if out.is_dir() and holds_files(out):  # frames of two sequences must not mix (a killed run's temporaries may)
        raise click.BadParameter(f"{out} is not empty; a sequence needs a new or empty folder", param_hint="OUT")
    width, height = size
    config = SequenceConfig(
        frames=frames, width=width, height=height, seed=seed, preset=preset, baseline_m=baseline, hfov_deg=fov,
        dynamic=dynamic, fps=fps, device=device,
    )
    start = time.perf_counter()

    counter_open = False  # the progress counter's line is not ended yet

    def end_counter() -> None:
        nonlocal counter_open
        if counter_open:
            click.echo("", err=True)
            counter_open = False

    def progress(done: int, total: int) -> None:
        nonlocal counter_open
        if not quiet:
            click.echo(f"\rrendered {done}/{total} frames", nl=done == total, err=True)
            counter_open = done != total

    def say(text: str) -> None:
        end_counter()
        warn(text)

    try:
        seq = write_sequence(out, config, video=not no_video, progress=progress, warn=say)
    finally:
        end_counter()  # an error or an interrupt is said on a line of its own
    c = seq.calibration  # the summary, as every command prints its own under -q
    click.echo(
        f"wrote {plural(frames, 'frame')} {width}x{height} to {out} in {time.perf_counter() - start:.1f} s "
        f"(fx={c.fx:.2f} px, baseline={c.baseline_m:g} m, {seq.scene.num_objects} objects, preset {preset})"
    )
