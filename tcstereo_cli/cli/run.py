"""``tcstereo run``: disparity (and depth, point clouds, a preview video) for a stereo sequence.

Parses options, calls :func:`tcstereo_cli.pipeline.run_sequence`, prints a summary.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.outputs import warn
from tcstereo_cli.cli.options import (
    MAX_ITERS,
    POSES_AUTO,
    FiniteFloatRange,
    NonEmptyPath,
    QuotedGlobCommand,
    calibration_options,
    check_preset,
    device_option,
    pose_options,
    progress_reporter,
    quiet_option,
    resolve_calibration,
    resolve_poses,
)
from tcstereo_cli.io.disparity import DISPARITY_FORMATS
from tcstereo_cli.io.frames import BIT_DEPTHS, STEREO_LAYOUTS
from tcstereo_cli.methods.sgbm import MAX_BLOCK_SIZE, check_block_size
from tcstereo_cli.wording import plural
from tcstereo_cli.viz import COLORMAPS, format_range


def _parse_topics(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[str, ...] | None:
    if value is None:
        return None
    topics = tuple(t.strip() for t in value.split(","))
    if not all(topics):
        raise click.BadParameter(f"expected LEFT_TOPIC,RIGHT_TOPIC or one TOPIC, got {value!r}")
    return topics


def _parse_formats(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    items = [v.strip().lower() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in DISPARITY_FORMATS]
    if bad or not items:
        raise click.BadParameter(f"expected a comma-separated subset of {','.join(DISPARITY_FORMATS)}, got {value!r}")
    return tuple(dict.fromkeys(items))


def _parse_ply_step(ctx: click.Context, param: click.Parameter, value: str) -> int | None:
    if value == "auto":
        return None
    try:
        step = int(value)
    except ValueError:
        step = 0
    if step < 1:
        raise click.BadParameter(f"expected auto or a whole number of at least 1, got {value!r}")
    return step


def _check_block_size(ctx: click.Context, param: click.Parameter, value: int | None) -> int | None:
    """``--block-size``: checked as the method checks it (:func:`~tcstereo_cli.methods.sgbm.check_block_size`;
    its range, 1 to :data:`MAX_BLOCK_SIZE`, is the option's type too, for --help)."""
    if value is None:
        return None
    from tcstereo_cli.errors import InputError

    try:
        check_block_size(value, "--block-size")
    except InputError as err:
        raise click.BadParameter(str(err).removeprefix("--block-size ")) from None
    return value


def _check_net_scale(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """``--net-scale``: ``auto`` or a factor above 0, checked as the method checks it, and passed on as
    given."""
    if value is None:
        return None
    from tcstereo_cli.errors import InputError
    from tcstereo_cli.methods.tcstereo import _check_net_scale as method_check

    try:
        method_check(value)
    except InputError as err:
        raise click.BadParameter(str(err).removeprefix("--net-scale: ")) from None
    return value


def _check_method(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value is None:
        return None
    from tcstereo_cli.methods.registry import available_methods

    names = available_methods()
    if value not in names:
        raise click.BadParameter(f"unknown method {value!r}; choose from {', '.join(names)}")
    return value


def _refuse_options_that_do_nothing_together(
    no_video: bool, colormap: str | None, resume: bool, overwrite: bool, ply: bool, ply_frame: str,
    ply_step: int | None, poses_path: Path | str | None,
) -> None:
    """Refuse, as a usage error (exit 2) before any input is read, options that contradict each
    other or would do nothing together: ``--colormap`` with ``--no-video``, and those
    :func:`~tcstereo_cli.pipeline.conflicting_options` names (which the pipeline refuses for
    callers of the library).

    Raises:
        click.UsageError: the first such combination.
    """
    from tcstereo_cli.pipeline import conflicting_options

    if no_video and colormap is not None:
        raise click.UsageError(f"--colormap {colormap} is for the preview video; --no-video writes none")
    conflict = conflicting_options(resume, overwrite, ply, ply_frame, ply_step, poses_path is not None)
    if conflict is not None:
        raise click.UsageError(conflict)


@click.command("run", cls=QuotedGlobCommand)
@click.argument("left", type=NonEmptyPath(readable=False))
@click.argument("right", type=NonEmptyPath(readable=False), required=False)
@click.option("-o", "--out", "out_dir", type=NonEmptyPath(file_okay=False, path_type=Path), default=Path("out"),
              show_default=True, help="Output folder.")
@click.option("--stereo-layout", type=click.Choice(STEREO_LAYOUTS), default="pair", show_default=True,
              help="pair: LEFT and RIGHT are the two views; sbs: each frame of LEFT holds both, side by side "
                   "(left view on the left); tb: both, one above the other (left view on top). The "
                   "calibration is that of one view.")
@click.option("--topics", default=None, callback=_parse_topics,
              help="LEFT is a ROS bag (.bag, .db3, .mcap or a ROS 2 bag folder): its image topics of the left "
                   "and right view, LEFT_TOPIC,RIGHT_TOPIC (default: the bag's two image topics, in sorted "
                   "order); with --stereo-layout sbs or tb the one topic holding both views.")
@click.option("--bit-depth", type=click.Choice([str(b) for b in BIT_DEPTHS] + ["auto"]), default="auto",
              show_default=True,
              help="Significant bits of 16-bit images (10- and 12-bit cameras store their samples in 16-bit "
                   "files): 2^bits - 1 is white. auto: 8, 10, 12 or 16, the smallest that holds the "
                   "largest sample of the first frame used (--start), or, when that one is black, of "
                   "the first of the next 60 that shows the scene.")
@calibration_options
@pose_options(auto=True)
@click.option("--method", default=None, callback=_check_method,
              help="Stereo method: sgbm or tcstereo (default: tcstereo when its weights are installed, else sgbm).")
@click.option("--start", type=click.IntRange(min=0), default=0, show_default=True, help="First frame index.")
@click.option("--end", type=click.IntRange(min=1), default=None, help="Stop before this frame index (default: all).")
@click.option("--stride", type=click.IntRange(min=1), default=1, show_default=True, help="Use every N-th frame.")
@click.option("--scale", type=FiniteFloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="Resize frames (and intrinsics) by this factor; outputs are at the resized size.")
@click.option("--max-disp", type=FiniteFloatRange(min=0, min_open=True), default=None,
              help="Largest disparity searched, pixels of the input frames (sgbm; default 128, scaled with --scale).")
@click.option("--format", "formats", default="png", show_default=True, callback=_parse_formats,
              help="Disparity files: comma-separated png (KITTI uint16), npy (float32), pfm.")
@click.option("--depth", is_flag=True, help="Also write depth (float32 .npy metres, uint16 .png millimetres).")
@click.option("--ply", is_flag=True, help="Also write coloured point clouds (.ply).")
@click.option("--ply-frame", type=click.Choice(["camera", "world"]), default="camera", show_default=True,
              help="Coordinates of the point clouds: each frame's left camera, or the world of the poses "
              "(--poses FILE or auto), so that the clouds of all frames overlay.")
@click.option("--ply-step", default="auto", show_default=True, callback=_parse_ply_step,
              help="Point clouds hold every N-th row and column's pixels: 1 for all; auto: 1 up to "
                   "100,000 pixels a frame, 2 at 640x480 (76,800 pixels), 4 at 1280x720 (57,600).")
@click.option("--rgb", is_flag=True, help="Also write the left frame of each output as processed (rectified, "
              "resized) to rgb/NNNNNN.png: with --depth, colour and depth images that pair up pixel for pixel.")
@click.option("--no-video", is_flag=True, help="Skip the preview video disparity.mp4.")
@click.option("--colormap", default=None, type=click.Choice(COLORMAPS),
              help="Colour map of the preview video (default: turbo; a --resume that writes no frame keeps "
                   "the video there, of any colour map, unless this names another).")
@click.option("--fill", is_flag=True, help="sgbm: fill invalid pixels from the background side of each row.")
@click.option("--block-size", type=click.IntRange(1, MAX_BLOCK_SIZE), default=None, callback=_check_block_size,
              help=f"sgbm: side of the matched window, odd pixels (default 5; OpenCV's 16-bit costs overflow "
                   f"above {MAX_BLOCK_SIZE}).")
@device_option
@click.option("--weights", type=NonEmptyPath(dir_okay=False, path_type=Path), default=None,
              help="tcstereo: checkpoint file (default: the shipped weights).")
@click.option("--preset", default=None, callback=check_preset,
              help="tcstereo: model preset name (default: the weights' own; "
              "official for the authors' checkpoints, which record none).")
@click.option("--iters", type=click.IntRange(1, MAX_ITERS), default=None,
              help="tcstereo: refinement iterations (default 5).")
@click.option("--single-frame", is_flag=True, help="tcstereo: no temporal state (each frame on its own).")
@click.option("--precision", type=click.Choice(["auto", "fp32", "bf16", "fp16"]), default=None,
              help="tcstereo: arithmetic precision (default auto).")
@click.option("--compile", "compile_", is_flag=True,
              help="tcstereo: torch.compile the network (needs a C++ compiler; the first frame "
                   "compiles for about a minute, later frames run faster).")
@click.option("--net-scale", default=None, metavar="auto|FACTOR", callback=_check_net_scale,
              help="tcstereo: resize factor of the frames the network sees; the disparity comes back at "
                   "the frame size (default auto: towards the width the preset works best at, 640 px "
                   "for fast, by 0.5x to 2x and to at most 960 px; presets without one run at the frames' size).")
@click.option("--resume", is_flag=True, help="Continue an interrupted run in OUT (same inputs and options).")
@click.option("--overwrite", is_flag=True, help="Replace the earlier run in OUT (its outputs are removed first). "
              "Without it OUT must hold no run's outputs.")
@quiet_option
@handle_errors
def command(
    left: str,
    right: str | None,
    out_dir: Path,
    stereo_layout: str,
    topics: tuple[str, ...] | None,
    bit_depth: str,
    calib_path: Path | None,
    fx: float | None,
    fy: float | None,
    cx: float | None,
    cy: float | None,
    baseline: float | None,
    poses_path: Path | str | None,
    pose_format: str | None,
    method: str | None,
    start: int,
    end: int | None,
    stride: int,
    scale: float,
    max_disp: float | None,
    formats: tuple[str, ...],
    depth: bool,
    ply: bool,
    ply_frame: str,
    ply_step: int | None,
    rgb: bool,
    no_video: bool,
    colormap: str | None,
    fill: bool,
    block_size: int | None,
    device: str | None,
    weights: Path | None,
    preset: str | None,
    iters: int | None,
    single_frame: bool,
    precision: str | None,
    compile_: bool,
    net_scale: str | None,
    resume: bool,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Compute disparity for the stereo sequence LEFT / RIGHT.

    LEFT and RIGHT are each a video file (mp4, m4v, mov, mkv, avi, webm, ts), a folder of
    images (png, jpg, bmp, tif, webp, ppm/pgm/pnm/pbm; natural sort) or a quoted glob such as "left/*.png".
    A single LEFT whose frames hold both views takes --stereo-layout sbs or tb.
    A ROS bag LEFT (.bag, .db3, .mcap, a ROS 2 bag folder) gives both views from
    its two image topics (--topics picks them).
    With an unrectified --calib (K1 D1 K2 D2 R T) the frames are rectified first
    and the outputs are in the rectified left view.
    Outputs go to OUT: disp/%06d.png (KITTI uint16, disparity x 256, 0 =
    invalid), optional depth/, ply/ and rgb/, disparity.mp4, run.json and
    report.md. With
    --poses auto the camera motion is estimated from the stream and written to
    OUT/poses_tum.txt and OUT/poses_kitti.txt.
    """
    from tcstereo_cli.methods.registry import default_method
    from tcstereo_cli.pipeline import RunConfig, ply_grid_step, run_sequence
    from tcstereo_cli.run_folder import read_run_json
    from tcstereo_cli.run_report import fallback_summary

    _refuse_options_that_do_nothing_together(no_video, colormap, resume, overwrite, ply, ply_frame, ply_step,
                                             poses_path)
    calib, calib_source, calib_facts = resolve_calibration(
        calib_path, fx, fy, cx, cy, baseline, allow_rig=True, topics=topics, frames=left
    )
    trajectory, fmt = resolve_poses(poses_path, pose_format)
    auto_poses = poses_path == POSES_AUTO
    method_name = method or default_method()
    candidates: dict[str, Any] = {
        "fill": fill or None,
        "block_size": block_size,
        "device": device,
        "weights": weights.resolve() if weights is not None else None,
        "preset": preset,
        "iters": iters,
        "single_frame": single_frame or None,
        "precision": precision,
        "compile": compile_ or None,
        "net_scale": net_scale,
    }
    config = RunConfig(
        left=Path(left),
        right=None if right is None else Path(right),
        out_dir=out_dir,
        stereo_layout=stereo_layout,
        topics=topics,
        bit_depth=None if bit_depth == "auto" else int(bit_depth),
        calib=calib,
        calib_source=calib_source,
        calib_facts=calib_facts,
        trajectory=trajectory,
        poses_path=poses_path if isinstance(poses_path, Path) else None,
        pose_format=fmt,
        auto_poses=auto_poses,
        method=method_name,
        method_options={k: v for k, v in candidates.items() if v is not None},
        start=start,
        end=end,
        stride=stride,
        scale=scale,
        max_disp=max_disp,
        formats=formats,
        depth=depth,
        ply=ply,
        ply_frame=ply_frame,
        ply_step=ply_step,
        rgb=rgb,
        video=not no_video,
        colormap=colormap,
        resume=resume,
        overwrite=overwrite,
    )
    try:
        with progress_reporter(quiet) as progress:
            result = run_sequence(config, progress=progress, warn=warn)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: say how to go on, then handle_errors says which
        if (out_dir / "run.json").is_file():
            click.echo(f"{out_dir / 'run.json'} records the frames done; the same command with --resume goes on "
                       "from there", err=True)
        raise
    n = len(result.indices)
    resumed = f", {len(result.written)} written now" if resume else ""
    click.echo(f"{plural(n, 'frame')}{resumed} with {method_name}: median {result.median_ms:.1f} ms/frame")
    if result.network_size is not None and result.network_size != result.size:
        (h, w), (fh, fw) = result.network_size, result.size
        click.echo(f"network:   {w}x{h} (frames {fw}x{fh} resized by --net-scale; outputs at the frame size)")
    if result.bag is not None:
        (t_left, t_right), (n_left, n_right) = result.bag["topics"], result.bag["messages"]
        views = t_left if t_left == t_right else f"{t_left} | {t_right}"
        click.echo(f"views:     {views} ({plural(n, 'frame')}; {n_left} and {n_right} messages)")
    if result.rectified is not None:
        c = result.rectified
        click.echo(f"rectified: the views, before matching (fx {c.fx:.2f}, cx {c.cx:.2f}, cy {c.cy:.2f}, "
                   f"baseline {c.baseline_m:.4f}; outputs in the rectified left view)")
    click.echo(f"disparity: {out_dir / 'disp'} ({','.join(formats)})")
    if depth:
        click.echo(f"depth:     {out_dir / 'depth'}")
    if ply:
        step = ply_grid_step(result.size, ply_step)
        every = "every pixel" if step == 1 else f"one pixel of each {step}x{step} block, --ply-step"
        click.echo(f"ply:       {out_dir / 'ply'} ({ply_frame} coordinates, {every})")
    if rgb:
        click.echo(f"rgb:       {out_dir / 'rgb'}")
    if result.pose_files is not None:
        estimated = result.pose_ms_per_frame[1:]  # the first frame has nothing to estimate
        cost = f", {statistics.median(estimated):.1f} ms/frame" if estimated else ""
        click.echo(
            f"poses:     {result.pose_files[0]}, {result.pose_files[1].name} "
            f"(auto, {plural(len(result.pose_fallbacks), 'single-frame fallback')}, {len(result.pose_direct)} by "
            f"direct alignment{cost})"
        )
    fell = fallback_summary(read_run_json(result.run_json))
    if fell is not None:
        click.echo(f"fallbacks: {fell}")
    if result.video is not None:
        kept = ", kept: it shows every frame" if result.video_kept else ""
        click.echo(f"video:     {result.video.path} (range {format_range(result.video.vmin, result.video.vmax)} px{kept})")
    unchanged = " (unchanged: the run was complete)" if result.unchanged else ""
    click.echo(f"run.json:  {result.run_json}{unchanged}")
    click.echo(f"report:    {result.report}{unchanged}")
