"""What the commands that write one file from a run (``fuse``, ``export-video``) check of their
``-o``, which of a run's frame files they take (:func:`finished_frame_files`), and how they warn.

``-o`` may not be, or lie in, anything a run recorded (:func:`run_paths`: its frame folders, its
files, its inputs), and an existing file is replaced only with ``--overwrite``
(:func:`refuse_an_existing_output`); :func:`~tcstereo_cli.cli.options.refuse_an_input_as_output`
keeps the files a command reads safe.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import click

from tcstereo_cli.errors import InputError, OutputError
from tcstereo_cli.run_folder import RUN_FILES, RUN_SUBFOLDERS, runs_holding
from tcstereo_cli.run_report import read_run_frames_done, read_run_settings
from tcstereo_cli.wording import inflect, plural

__all__ = ["finished_frame_files", "frame_list", "refuse_a_run_path_as_output", "refuse_an_existing_output",
           "run_paths", "warn"]

#: at most this many frame numbers are listed in a note
MOST_LISTED = 6


def warn(text: str) -> None:
    """A ``warning: ...`` line on stderr."""
    click.echo(f"warning: {text}", err=True)


def frame_list(frames: list[int]) -> str:
    """``"3, 5, 8"``; past :data:`MOST_LISTED` frames the rest is ``...``."""
    shown = [str(i) for i in frames[:MOST_LISTED]]
    return ", ".join(shown + (["..."] if len(frames) > MOST_LISTED else []))


def finished_frame_files(run: Path, folder: Path, files: Mapping[int, Path], noun: str,
                         going_on: Callable[[int, int], str]) -> dict[int, Path] | None:
    """Of the frame ``files`` (``{frame: file}``) in the frame ``folder`` of the run at ``run``,
    those of the frames its run.json lists as finished (``frames_done``; a file written after its
    last record may be partial), with a warning naming the finished frames whose file is gone.

    Args:
        noun: what a frame's file is, in the messages (``"disparity file"``, ``"cloud"``).
        going_on: ``(frames without their file, frames kept)`` -> what the warning says the command
            does without them (``"the video goes on without them"``).
    Returns:
        ``{frame: file}`` of the finished frames that have their file; None when the record cannot be read.
    Raises:
        InputError: the run finished no frame, or no finished frame has its file.
    """
    done = read_run_frames_done(run)
    if done is None:
        return None
    kept = {i: p for i, p in sorted(files.items()) if i in done}
    missing = sorted(done - set(files))
    if not kept:
        raise InputError(f"{folder}: none of the {plural(len(done), 'frame')} the run finished has its {noun} here"
                         if done else f"{run}: the run finished no frame (run.json frames_done is empty)")
    if missing:
        warn(f"{folder}: {plural(len(missing), 'frame')} the run finished {inflect(len(missing), 'has', 'have')} "
             f"no {noun} here ({inflect(len(missing), 'frame')} {frame_list(missing)}); "
             f"{going_on(len(missing), len(kept))}")
    return kept


def _recorded_inputs(settings: dict[str, Any]) -> list[Path]:
    """The input files and folders a run's ``settings`` record (its views, the file holding both,
    calibration and pose files): the absolute paths among them."""
    inputs = settings.get("inputs") if isinstance(settings.get("inputs"), dict) else {}
    views = [view.get("path") for view in (inputs.get("left"), inputs.get("right")) if isinstance(view, dict)]
    poses = settings.get("poses") if isinstance(settings.get("poses"), dict) else {}
    named = [*views, inputs.get("both_views_from"), settings.get("calibration_source"), poses.get("path")]
    return [Path(p) for p in named if isinstance(p, str) and Path(p).is_absolute()]


def run_paths(run_dir: Path) -> list[tuple[Path, str]]:
    """``(path, what it is)`` of what ``-o`` may neither be nor lie in, for the run at ``run_dir``:
    its frame folders (:data:`RUN_SUBFOLDERS`), its files (:data:`RUN_FILES`) and its inputs."""
    paths = [(run_dir / sub, f"the {sub}/ folder of the run {run_dir}") for sub in RUN_SUBFOLDERS]
    paths += [(run_dir / name, f"the {name} of the run {run_dir}") for name in RUN_FILES]
    paths += [(p, f"{p}, an input of the run {run_dir}") for p in _recorded_inputs(read_run_settings(run_dir) or {})]
    return paths


def refuse_a_run_path_as_output(out_path: Path, runs: Iterable[Path], elsewhere: str,
                                may_replace: Iterable[str] = ()) -> None:
    """Raise a usage error when ``-o`` is, or lies in, what a run recorded (:func:`run_paths`): of
    ``runs`` (those the command reads), and of each run whose folder would hold it
    (:func:`~tcstereo_cli.run_folder.runs_holding`: its own files, its frame folders).

    Args:
        out_path: the ``-o`` given.
        runs: the runs the command reads.
        elsewhere: a file name the message suggests in the run's folder instead (``fused.ply``).
        may_replace: names of a run's files that ``-o`` may be, of the runs the command reads only
            (export-video's ``disparity.mp4`` of the run it renders, not another run's).
    """
    read = list(runs)
    shown = {r.resolve() for r in read}
    target = out_path.resolve()
    for run_dir in dict.fromkeys([*read, *runs_holding(out_path)]):
        allowed = {(run_dir / name).resolve() for name in may_replace} if run_dir.resolve() in shown else set()
        for path, what in run_paths(run_dir):
            real = path.resolve()
            if real not in allowed and (target == real or real in target.parents):
                raise click.BadParameter(f"{out_path} is {'' if target == real else 'in '}{what}; write the result "
                                         f"elsewhere (such as {run_dir / elsewhere})", param_hint="-o")


def refuse_an_existing_output(out_path: Path, overwrite: bool) -> None:
    """Raise an :class:`OutputError` when ``-o`` exists (a link included) and ``--overwrite`` was not given."""
    if not overwrite and os.path.lexists(out_path):
        raise OutputError(f"{out_path} exists; pass --overwrite to replace it")
