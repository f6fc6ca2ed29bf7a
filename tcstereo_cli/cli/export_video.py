"""``tcstereo export-video``: a colourised disparity video from a folder of disparity files.

Parses options, finds what to show (of a run: the frames it finished, its left input, paired
and rectified as the run did, and its colour map), pairs the ground truth with the frames,
checks that ``-o`` destroys nothing read or recorded, calls
:func:`tcstereo_cli.preview_video.render_disparity_video`, reports.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import (
    FiniteFloatRange, NonEmptyPath, QuotedGlobCommand, progress_reporter, quiet_option, refuse_an_input_as_output,
)
from tcstereo_cli.cli.outputs import (
    finished_frame_files, frame_list, refuse_a_run_path_as_output, refuse_an_existing_output, warn,
)
from tcstereo_cli.errors import InputError
from tcstereo_cli.io.video import MAX_FPS, MIN_FPS
from tcstereo_cli.viz import COLORMAPS, format_range
from tcstereo_cli.wording import inflect, plural

if TYPE_CHECKING:
    from tcstereo_cli.io.frames import FrameSource
    from tcstereo_cli.preview_video import VideoResult

#: the colour map without ``--colormap`` and without one a run recorded
_DEFAULT_COLORMAP = "turbo"


def _parse_range(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[float, float] | None:
    """``--range MIN,MAX``: two finite numbers, ``MAX > MIN``."""
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"expected MIN,MAX (two numbers), got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise click.BadParameter(f"expected MIN,MAX (two finite numbers), got {value!r}")
    if not hi > lo:
        raise click.BadParameter(f"MAX must be greater than MIN, got {value!r}")
    return lo, hi


def _finished_files(run: Path, folder: Path, files: dict[int, Path]) -> dict[int, Path]:
    """Of the disparity ``files`` in the ``disp/`` ``folder`` of the run at ``run``, those of the
    frames its run.json lists as finished (:func:`~tcstereo_cli.cli.outputs.finished_frame_files`),
    with a warning when the run did not finish; all ``files`` when the record cannot be read.

    Raises:
        InputError: a finished frame's file is gone (the video would jump over it), or no finished
            frame has its file.
    """
    from tcstereo_cli.run_report import read_run_frames_done, unfinished_run_note

    if (note := unfinished_run_note(run, "the video shows those")) is not None:
        warn(note)
    done = read_run_frames_done(run) or set()
    missing = sorted(done - set(files))
    if missing and done & set(files):  # with none left, finished_frame_files says so
        n = len(missing)
        raise InputError(f"{folder}: {plural(n, 'frame')} the run finished {inflect(n, 'has', 'have')} no disparity "
                         f"file here ({inflect(n, 'frame')} {frame_list(missing)}), so the video would jump over "
                         f"{inflect(n, 'it', 'them')}; put {inflect(n, 'it', 'them')} back, or copy the maps to "
                         "show into a folder outside the run and export that")
    # no finished frame without its file is left to warn of: the callback saying what then is never asked
    shown = finished_frame_files(run, folder, files, "disparity file", lambda _missing, _kept: "")
    return files if shown is None else shown


def _warn_of_gaps(folder: Path, files: Mapping[int, Path]) -> None:
    """Warn when the frame numbers of a folder's disparity files skip some of their step (0, 1, 3:
    no 2; the step is that of every ``--stride``-th frame), naming the missing numbers: the video
    jumps over them."""
    from tcstereo_cli.preview_video import index_stride

    indices = sorted(files)
    missing = sorted(set(range(indices[0], indices[-1] + 1, index_stride(indices))) - set(indices))
    if missing:
        n = len(missing)
        warn(f"{folder}: no disparity file numbered {frame_list(missing)} between frames {indices[0]} and "
             f"{indices[-1]}: the video jumps over {inflect(n, 'that frame', 'those frames')}")


def _recorded_colormap(run: Path) -> str | None:
    """The colour map of the run's own preview video (run.json ``video``), None without one."""
    from tcstereo_cli.run_report import read_run_video_colormap

    cmap = read_run_video_colormap(run)
    return cmap if cmap in COLORMAPS else None


class _RunLeft(NamedTuple):
    """A run's left input, to be opened as the run paired (and rectified) its frames."""

    path: str
    right: str | None  # the right view, re-opened with it so that the frames are the run's pairs
    stereo_layout: str  # of combined frames: which half is the left view
    topics: tuple[str, ...] | None  # of a ROS bag
    bit_depth: int | None  # of 16-bit frames
    end: int | None  # the run's last frame + 1, when the two views are re-paired
    rig: Any  # the unrectified StereoRig the run rectified its frames with, or None
    scale: float  # --scale: image files larger than the methods take are read when it shrinks them


def _recorded_left_path(settings: dict[str, Any]) -> str | None:
    """What a run's settings record as its left input: the bag or mav0 folder both views came
    from, else its left view's path; None when none is recorded."""
    inputs = settings.get("inputs") or {}
    return inputs.get("both_views_from") or (inputs.get("left") or {}).get("path")


def _run_left(settings: dict[str, Any]) -> _RunLeft:
    """The :class:`_RunLeft` of a run whose recorded left input (:func:`_recorded_left_path`) exists."""
    inputs = settings.get("inputs") or {}
    layout = inputs.get("stereo_layout", "pair")
    right = None if inputs.get("both_views_from") else (inputs.get("right") or {}).get("path")
    right = right if layout == "pair" and right and Path(right).exists() else None
    bag = inputs.get("bag")
    rig = None
    if settings.get("rectification") is not None:
        from tcstereo_cli.geometry.rectify import StereoRig

        rig = StereoRig.from_dict(settings["calibration_input"])
    return _RunLeft(
        path=str(_recorded_left_path(settings)),
        right=right,
        stereo_layout=layout,
        topics=tuple(dict.fromkeys(bag["topics"])) if bag else None,  # one topic for combined frames
        bit_depth=inputs.get("bit_depth"),
        end=(settings.get("frames") or {}).get("end") if right is not None else None,
        rig=rig,
        scale=float(settings.get("scale", 1.0)),
    )


def _open_run_left(rec: _RunLeft, first: int) -> FrameSource:
    """The left view of a run's input as the run read it: paired with its right view (or both from
    one bag or mav0 folder), its half of combined frames, its 16-bit range, rectified."""
    from tcstereo_cli.io.frames import HalfFrameSource, holds_both_views, open_frames, open_stereo, rectified_source
    from tcstereo_cli.io.frames import share_sample_range

    if rec.right is not None or holds_both_views(rec.path):
        left = open_stereo(rec.path, rec.right, rec.stereo_layout, end=rec.end, topics=rec.topics,
                           bit_depth=rec.bit_depth, start=first, scale=rec.scale)[0]
    else:
        left = open_frames(rec.path, first, rec.scale)
        if rec.bit_depth is not None:
            share_sample_range([left], rec.bit_depth)
        if rec.stereo_layout != "pair":
            left = HalfFrameSource(left, rec.stereo_layout, "left")
    if rec.rig is not None:
        from tcstereo_cli.geometry.rectify import rectify_rig

        left = rectified_source(left, rectify_rig(rec.rig, left.size), "left")
    return left


def _open_given_left(path: str, first: int) -> FrameSource:
    """The frames of ``--left``: a video, folder or glob, or the left view of a bag or mav0 folder."""
    from tcstereo_cli.io.frames import holds_both_views, open_frames, open_stereo

    if holds_both_views(path):
        return open_stereo(path, start=first)[0]
    return open_frames(path, first)


def _input_numbers(run: Path | None, indices: Collection[int]) -> dict[int, int]:
    """``{frame: the input index of its left input}`` of the frames ``indices`` of a run (run.json
    per_frame ``left_input_index``: the :meth:`~tcstereo_cli.io.frames.FrameSource.input_index` of
    the left source the run read, its frame's position in a video or bag, the number a numbered
    image's name carries; recorded where it is not the frame's own index: views paired leaving
    frames out, a right view starting late, files numbered from 6); the frame itself where none is
    recorded, and for another folder than a run's."""
    from tcstereo_cli.run_report import read_run_input_indices

    numbers = read_run_input_indices(run) if run is not None else {}
    return {i: numbers.get(i, i) for i in indices}


def _left_frames_of_numbers(left: FrameSource, numbers: dict[int, int]) -> dict[int, int] | None:
    """``{frame: index in left}`` pairing the maps of a run whose left inputs are not its own
    frames' indices (run.json per_frame ``left_input_index``: frames left out, or the right view
    starting late) with the frames of another left input than its own: frame ``i`` is shown beside
    the frame of ``left`` whose :meth:`~tcstereo_cli.io.frames.FrameSource.input_index` is
    ``numbers[i]`` (that of the run's left input: :func:`_input_numbers`), not the frame at
    position ``numbers[i]``. None when every frame's left input index is the frame's own (the
    frames pair in order).

    Raises:
        InputError: ``left`` has no frame of one of the numbers.
    """
    indices = sorted(numbers)
    if all(numbers[i] == i for i in indices):
        return None
    position = {left.input_index(j): j for j in range(len(left))}
    for i in indices:
        if numbers[i] not in position:
            raise InputError(f"{left.path}: no frame {numbers[i]}, the left input of the run's frame {i} "
                             "(run.json per_frame left_input_index)")
    return {i: position[numbers[i]] for i in indices}


def _open_left_of_run_frames(
    path: str, numbers: dict[int, int] | None, first: int
) -> tuple[FrameSource, dict[int, int] | None]:
    """``--left`` (:func:`_open_given_left`) and, for the frames of a run (``numbers``:
    :func:`_input_numbers`; None for another folder's), the pairing of its frames with them
    (:func:`_left_frames_of_numbers`); ``first``, the first frame shown, stands for all (the frame
    whose 16-bit range and orientation are read) as its paired frame of ``left``."""
    left = _open_given_left(path, first)
    left_frames = _left_frames_of_numbers(left, numbers) if numbers is not None else None
    if left_frames is not None and left_frames[first] != first:
        left = _open_given_left(path, left_frames[first])
    return left, left_frames


def _ground_truth_folder(gt_dir: Path) -> Path:
    """The folder of ground-truth maps ``--gt`` names: a sequence's ``disp/`` (a `tcstereo synth`
    folder, as eval takes it: :func:`~tcstereo_cli.io.disparity.sequence_disparity_folder`), else
    ``gt_dir`` itself."""
    from tcstereo_cli.io.disparity import sequence_disparity_folder

    return sequence_disparity_folder(gt_dir) or gt_dir


def _paired_ground_truth(folder: Path, numbers: Mapping[int, int]) -> dict[int, Path]:
    """``{frame: ground-truth file}`` of the frames shown, ``numbers`` being ``{frame: the number of
    its ground truth}`` (:func:`_input_numbers`), with a warning naming the frames without one.

    Raises:
        InputError: ``folder`` holds no ground-truth file, or none of a frame shown.
    """
    from tcstereo_cli.evaluation import frame_files

    gt = frame_files(folder)
    if not gt:
        raise InputError(f"{folder}: no ground-truth disparity files (.png, .npy, .pfm, numbered by frame)")
    paired = {i: gt[n] for i, n in numbers.items() if n in gt}
    if not paired:
        raise InputError(f"{folder}: no ground truth for any of the {plural(len(numbers), 'frame')} shown "
                         f"(it holds {inflect(len(gt), 'frame')} {frame_list(sorted(gt))}; the disparity is of "
                         f"{inflect(len(numbers), 'frame')} {frame_list(sorted(numbers.values()))})")
    missing = sorted(set(numbers) - set(paired))
    if missing:
        warn(f"{folder}: no ground truth for {plural(len(missing), 'frame')} of {len(numbers)} "
              f"({inflect(len(missing), 'frame')} {frame_list(missing)}); {inflect(len(missing), 'its', 'their')} "
              "error panel is left blank")
    return paired


def _refuse_a_file(disp_dir: Path) -> None:
    """Refuse a ``DISP_DIR`` that is a file (a video, one map) in one line, naming the folder it lies
    in as the one to give only when that folder holds disparity files (a video's folder may hold none).

    Raises:
        InputError: ``f/video.mp4: a file, where a folder of disparity files is needed``, with ``(such as
            f)`` when ``f`` holds some or is a run folder (``RUN/disparity.mp4``).
    """
    from tcstereo_cli.evaluation import frame_files

    if not disp_dir.is_file():
        return
    from tcstereo_cli.run_folder import run_folder_of

    try:
        beside = bool(frame_files(disp_dir.parent)) or run_folder_of(disp_dir.parent) is not None  # a run's file
    except InputError:  # the folder's files do not make frames either (two of one number, ...)
        beside = run_folder_of(disp_dir.parent) is not None
    such_as = f" (such as {disp_dir.parent})" if beside else ""
    raise InputError(f"{disp_dir}: a file, where a folder of disparity files (.png, .npy, .pfm, numbered by "
                     f"frame) or a tcstereo run folder is needed{such_as}")


def _check_output(out_path: Path, run: Path | None, inputs: list[Path], overwrite: bool) -> None:
    """Refuse an ``-o`` that is not ``.mp4``, is one of ``inputs``, is or lies in what the run
    recorded (:func:`~tcstereo_cli.cli.outputs.refuse_a_run_path_as_output`; its own preview video
    ``disparity.mp4`` may be replaced), or exists without ``--overwrite``; then make
    sure it can be written, before any frame is rendered."""
    from tcstereo_cli.io.atomic import check_writable

    if out_path.suffix.lower() != ".mp4":
        raise click.BadParameter(f"{out_path}: the video is an MP4 file; name it .mp4", param_hint="-o")
    refuse_an_input_as_output(out_path, inputs)
    refuse_a_run_path_as_output(out_path, [] if run is None else [run], "export.mp4", may_replace=("disparity.mp4",))
    refuse_an_existing_output(out_path, overwrite)
    check_writable(out_path)


def _warn_of_empty_maps(video: VideoResult, folder: Path, files: Mapping[int, Path], ranged: bool) -> None:
    """Warn when disparity maps of the video hold no valid pixel, naming them (by frame, and the
    first file); ``ranged``: the colour range was given (else it was read off the maps)."""
    empty = video.empty_frames
    if len(empty) == len(files):
        warn(f"{folder}: no valid pixel (> 0 and finite) in any of the {plural(len(files), 'disparity map')}: the "
              "video shows only invalid pixels" + ("" if ranged else ", and its colour range is a stand-in"))
    elif empty:
        warn(f"{folder}: no valid pixel (> 0 and finite) in {plural(len(empty), 'disparity map')} of {len(files)} "
              f"({inflect(len(empty), 'frame')} {frame_list(empty)}, the first {files[empty[0]]})")


@click.command("export-video", cls=QuotedGlobCommand)
@click.argument("disp_dir", type=NonEmptyPath(path_type=Path))
@click.option("--left", "left_path", type=NonEmptyPath(readable=False), default=None,
              help="Left frames (video, folder or glob) shown beside the disparity "
              "(default for a `tcstereo run` folder: its left input).")
@click.option("-o", "--out", "out_path", type=NonEmptyPath(dir_okay=False, path_type=Path), required=True,
              help="Output .mp4 file. It may not be an input, nor a file, frame folder or input of the run shown "
                   "(its own disparity.mp4 may be replaced, with --overwrite).")
@click.option("--overwrite", is_flag=True, help="Replace OUT when it exists.")
@click.option("--colormap", default=None, type=click.Choice(COLORMAPS),
              help=f"Colour map (default: that of a run's own disparity.mp4, else {_DEFAULT_COLORMAP}).")
@click.option("--range", "value_range", default=None, callback=_parse_range,
              help="Fixed colour range MIN,MAX in pixels (default: 1st-99th percentile of the whole sequence).")
@click.option("--fps", type=FiniteFloatRange(min=MIN_FPS, max=MAX_FPS, max_open=True), default=None,
              help="Frame rate (default: that of the left frames shown, from their own times (a video's, "
                   "time-named images') over the run's --stride, as the run's own video has it; without such "
                   "times, that of the frame times a run recorded; else 10).")
@click.option("--layout", type=click.Choice(["side", "stack", "disp"]), default=None,
              help="side: left | disparity; stack: left above disparity; disp: disparity only, which takes "
              "no --left (default: side with --left, or for a `tcstereo run` folder whose left input still "
              "exists, beside that input; else disp).")
@click.option("--gt", "gt_dir", type=NonEmptyPath(file_okay=False, path_type=Path), default=None,
              help="Ground-truth disparity folder, or a `tcstereo synth` sequence (its disp/): adds an error "
                   "panel (|pred - gt|, log colour scale) with its legend.")
@quiet_option
@handle_errors
def command(
    disp_dir: Path,
    left_path: str | None,
    out_path: Path,
    overwrite: bool,
    colormap: str | None,
    value_range: tuple[float, float] | None,
    fps: float | None,
    layout: str | None,
    gt_dir: Path | None,
    quiet: bool,
) -> None:
    """Render DISP_DIR (disparity .png/.npy/.pfm files, or a `tcstereo run` output
    folder or its disp/) as a video with one colour range for all frames and a colour bar."""
    from tcstereo_cli.evaluation import frame_files
    from tcstereo_cli.io.disparity import no_frame_files
    from tcstereo_cli.preview_video import index_stride, preview_fps, render_disparity_video
    from tcstereo_cli.run_folder import VIDEO_FILE, FolderLock, record_run_video, run_folder_of
    from tcstereo_cli.run_report import read_run_frame_times, read_run_settings

    if left_path is not None and layout == "disp":  # an option that would do nothing, as --layout side without --left
        raise click.UsageError(f"--left {left_path} shows frames beside the disparity, and --layout disp shows the "
                               "disparity only: give one of them")
    _refuse_a_file(disp_dir)
    run = run_folder_of(disp_dir)  # a run's disp/ too: its record pairs the maps with the frames they were made from
    folder = disp_dir if run is None else run / "disp"
    settings = read_run_settings(run) if run is not None else None
    files = frame_files(folder)
    if not files:
        raise click.ClickException(no_frame_files(folder))
    if run is not None:
        files = _finished_files(run, folder, files)
    else:  # a run's record says which frames it made; another folder's numbers are all there is
        _warn_of_gaps(folder, files)
    colormap = colormap or (_recorded_colormap(run) if run is not None else None) or _DEFAULT_COLORMAP
    recorded = _recorded_left_path(settings) if settings is not None else None
    recorded_exists = recorded is not None and Path(recorded).exists()
    own_left = ((settings or {}).get("inputs", {}).get("left") or {}).get("path")
    if left_path is not None and recorded_exists and own_left and Path(left_path).resolve() == Path(own_left).resolve():
        left_path = None  # the run's own left input: shown as the run paired (and rectified) its frames
    run_left = _run_left(settings) if left_path is None and recorded_exists and settings is not None else None
    gone = recorded if left_path is None and recorded is not None and not recorded_exists else None
    if layout is None:
        layout = "side" if left_path is not None or run_left is not None else "disp"
        if gone is not None:
            warn(f"{gone}: the run's left input no longer exists; the video shows the disparity only "
                  "(give --left to show the frames beside it)")
    if layout != "disp" and left_path is None and run_left is None:
        if gone is not None:
            raise click.UsageError(f"--layout {layout} needs the left frames, and the run's left input {gone} no "
                                   "longer exists; give --left")
        raise click.UsageError(f"--layout {layout} needs --left")
    numbers = _input_numbers(run, files)  # the frame number of each map's left input, and of its ground truth
    left = left_frames = None
    first = min(files)  # the first frame shown stands for all, as the run's --start did
    if layout != "disp" and run_left is not None:
        left = _open_run_left(run_left, first)
    elif layout != "disp" and left_path is not None:
        # another left input than the run's: paired by the numbers of the run's inputs
        left, left_frames = _open_left_of_run_frames(left_path, numbers if run is not None else None, first)
    gt_files = _paired_ground_truth(_ground_truth_folder(gt_dir), numbers) if gt_dir is not None else None
    inputs = [*files.values(), *(gt_files or {}).values(), *([Path(left_path)] if left_path is not None else [])]
    _check_output(out_path, run, inputs, overwrite)
    if fps is None:  # the left frames' own times, else those a run recorded, else DEFAULT_FPS
        # the frames shown are every stride-th: the run's, or the files' step
        stride = int(settings.get("frames", {}).get("stride", 1)) if settings is not None else index_stride(list(files))
        fps = preview_fps(left, stride, sorted(read_run_frame_times(run).values()) if run is not None else None)
    own = run is not None and out_path.resolve() == (run / VIDEO_FILE).resolve()  # the run's preview video
    lock = FolderLock(run, command="tcstereo export-video") if own else contextlib.nullcontext()
    with lock, progress_reporter(quiet) as progress:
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
            left_frames=left_frames,
        )
        if own:  # recorded as the run's, so that --overwrite and --resume deal with it as with the run's own
            record_run_video(run, {"path": VIDEO_FILE, "frames": video.n_frames, "range": [video.vmin, video.vmax],
                                   "colormap": colormap, "layout": layout, "by": "export-video"})
    _warn_of_empty_maps(video, folder, files, value_range is not None)
    click.echo(f"{video.path}: {plural(video.n_frames, 'frame')}, range {format_range(video.vmin, video.vmax)} px, "
               f"{colormap}")
