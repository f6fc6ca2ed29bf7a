"""``tcstereo export-video``: a colourised disparity video from a folder of disparity files.

Parses options, calls :func:`tcstereo_cli.preview_video.render_disparity_video`, reports.
"""

from __future__ import annotations

from pathlib import Path

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import FiniteFloatRange, progress_reporter, quiet_option, refuse_an_input_as_output


def _parse_range(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"expected MIN,MAX (two numbers), got {value!r}") from None
    if not hi > lo:
        raise click.BadParameter(f"MAX must be greater than MIN, got {value!r}")
    return lo, hi


@click.command("export-video")
@click.argument("disp_dir", type=click.Path(path_type=Path))
@click.option("--left", "left_path", default=None,
              help="Left frames (video, folder or glob) shown beside the disparity "
              "(default for a `tcstereo run` folder: its left input).")
@click.option("-o", "--out", "out_path", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Output .mp4 file.")
@click.option("--colormap", default="turbo", show_default=True,
              type=click.Choice(["turbo", "inferno", "magma", "viridis", "plasma", "jet", "kitti"]))
@click.option("--range", "value_range", default=None, callback=_parse_range,
              help="Fixed colour range MIN,MAX in pixels (default: 1st-99th percentile of the whole sequence).")
@click.option("--fps", type=FiniteFloatRange(min=0, min_open=True), default=None,
              help="Frame rate (default: that of the left frames shown, as the run's own video has it, over "
                   "the run's --stride; without them, that of the frame times a run recorded; else 10).")
@click.option("--layout", type=click.Choice(["side", "stack", "disp"]), default=None,
              help="side: left | disparity; stack: left above disparity; disp: disparity only "
              "(default: side with --left, else disp).")
@click.option("--gt", "gt_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Ground-truth disparity folder: adds an error panel (|pred - gt|, log colour scale).")
@quiet_option
@handle_errors
def command(
    disp_dir: Path,
    left_path: str | None,
    out_path: Path,
    colormap: str,
    value_range: tuple[float, float] | None,
    fps: float | None,
    layout: str | None,
    gt_dir: Path | None,
    quiet: bool,
) -> None:
    """Render DISP_DIR (disparity .png/.npy/.pfm files, or a `tcstereo run` output
    folder or its disp/) as a video with one colour range for all frames and a colour bar."""
    from tcstereo_cli.io.disparity import list_frame_files
    from tcstereo_cli.io.frames import (
        HalfFrameSource,
        holds_both_views,
        open_frames,
        open_stereo,
        rectified_source,
        share_sample_range,
    )
    from tcstereo_cli.preview_video import index_stride, rate_of_times, render_disparity_video, source_fps
    from tcstereo_cli.run_folder import run_folder_of
    from tcstereo_cli.run_report import read_run_frame_times, read_run_settings

    run = run_folder_of(disp_dir)  # a run's disp/ too: its record pairs the maps with the frames they were made from
    folder = disp_dir if run is None else run / "disp"
    settings = read_run_settings(run) if run is not None else None
    files = list_frame_files(folder)
    if not files:
        raise click.ClickException(f"{folder}: no disparity files (.png, .npy, .pfm)")
    stereo_layout = "pair"  # of the frames at left_path: combined frames show their left view
    topics = None  # of a ROS bag
    right_path = None  # the run's right view: the two are re-opened together, paired as the run paired them
    rig = None  # the run rectified its frames: its left input is shown rectified too
    bit_depth = None  # of 16-bit frames: the run's, or read off the first frame shown
    recorded_left = ((settings or {}).get("inputs", {}).get("left") or {}).get("path")
    if left_path is not None and recorded_left and Path(left_path).resolve() == Path(recorded_left).resolve():
        left_path = None  # the run's own left input: shown as the run paired (and rectified) its frames
    if left_path is None and settings is not None:
        inputs = settings.get("inputs", {})
        # views paired from one bag or mav0 folder are re-opened from it, so the frames stay the pairs
        recorded = inputs.get("both_views_from") or inputs.get("left", {}).get("path")
        if recorded and Path(recorded).exists():
            left_path, stereo_layout = recorded, inputs.get("stereo_layout", "pair")
            right_rec = None if inputs.get("both_views_from") else (inputs.get("right") or {}).get("path")
            if stereo_layout == "pair" and right_rec and Path(right_rec).exists():
                right_path = right_rec
            bag = inputs.get("bag")
            topics = tuple(dict.fromkeys(bag["topics"])) if bag else None  # one topic for combined frames
            bit_depth = inputs.get("bit_depth")
            if settings.get("rectification") is not None:
                from tcstereo_cli.geometry.rectify import StereoRig

                rig = StereoRig.from_dict(settings["calibration_input"])
    if layout is None:
        layout = "side" if left_path is not None else "disp"
    if layout != "disp" and left_path is None:
        raise click.UsageError(f"--layout {layout} needs --left")
    left = None
    first = min(files)  # the first frame shown stands for all, as the run's --start did
    if left_path is not None and layout != "disp":
        if right_path is not None or holds_both_views(left_path):  # the left view exactly as the run paired it
            end = (settings or {}).get("frames", {}).get("end") if right_path is not None else None
            left = open_stereo(left_path, right_path, stereo_layout, end=end, topics=topics, bit_depth=bit_depth,
                               start=first)[0]
        else:
            left = open_frames(left_path, first)
            if bit_depth is not None:
                share_sample_range([left], bit_depth)
            if stereo_layout != "pair":
                left = HalfFrameSource(left, stereo_layout, "left")
        if rig is not None:
            from tcstereo_cli.geometry.rectify import rectify_rig

            left = rectified_source(left, rectify_rig(rig, left.size), "left")
    gt_files = list_frame_files(gt_dir) if gt_dir is not None else None
    if out_path.suffix.lower() != ".mp4":
        raise click.BadParameter(f"{out_path}: the video is an MP4 file; name it .mp4", param_hint="-o")
    inputs = [*files.values(), *(gt_files or {}).values(), *([Path(left_path)] if left_path is not None else [])]
    refuse_an_input_as_output(out_path, inputs)
    if fps is None and left is not None:  # the frames shown are every stride-th: the run's, or the files' step
        stride = int(settings.get("frames", {}).get("stride", 1)) if settings is not None else index_stride(list(files))
        fps = source_fps(left, stride)
    elif fps is None:  # a run's frames without its inputs: the times it recorded, else DEFAULT_FPS
        fps = rate_of_times(sorted(read_run_frame_times(run).values()) if run is not None else None)
    with progress_reporter(quiet) as progress:
        video = render_disparity_video(
            files,
            out_path,
            fps=fps,
            left=left,
            colormap=colormap,
            value_range=value_range,
            layout=layout,
            gt_files=gt_files,
            progress=progress,
        )
    click.echo(f"{video.path}: {video.n_frames} frames, range {video.vmin:.2f}..{video.vmax:.2f} px, {colormap}")
