"""Options shared by several commands, and their resolution into library objects.

The decorators only declare click options; the ``resolve_*`` functions turn the
parsed values into library objects inside the command body (where
:func:`tcstereo_cli.cli.errors.handle_errors` reports faults as one line).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from tcstereo_cli.errors import InputError

if TYPE_CHECKING:
    from tcstereo_cli.io.calib import CalibrationFacts


class FiniteFloatRange(click.FloatRange):
    """A :class:`click.FloatRange` that also refuses ``inf`` and ``nan``, which its bounds let
    through (``nan`` compares false with any bound, ``inf`` lies above any lower one)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value} is not a finite number.", param, ctx)
        return number


class NonEmptyPath(click.Path):
    """A :class:`click.Path` that refuses an empty value (``-o ''``): it names no file, and the
    functions that take it read it as the current folder (``Path('')`` is ``.``), where a run, a
    sequence or a bench would be written, or a calibration looked for. The current folder is
    given as ``.``."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, (str, bytes)) and not value:
            hint = "; the current folder is ." if not self.file_okay else ""
            self.fail(f"empty path{hint}", param, ctx)
        return super().convert(value, param, ctx)


#: the largest seed of ``tcstereo synth`` and ``tcstereo train``: what ``torch.manual_seed`` takes
#: (an unsigned 64-bit number; training seeds torch with it, numpy's SeedSequence takes any size)
MAX_SEED = 2**64 - 1
#: frames of a generated or benchmarked sequence at the most: frame files are numbered with six
#: digits (``000000.png`` to ``999999.png``); a sequence's poses for all its frames are made up front
MAX_FRAMES = 1_000_000
#: refinement iterations at the most (``--iters``): the paper runs 5, the RAFT-Stereo baseline 32;
#: each costs a network step, so a number far above those is a typo, not a setting
MAX_ITERS = 100


def seed_type() -> click.IntRange:
    """The type of a ``--seed``: a whole number from 0 to :data:`MAX_SEED`."""
    return click.IntRange(0, MAX_SEED)


def check_preset(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """``--preset``: a registered model preset (:func:`~tcstereo_cli.model.registry.available_presets`),
    or None when not given."""
    if value is None:
        return None
    from tcstereo_cli.model.registry import available_presets

    names = list(available_presets())
    if value not in names:
        raise click.BadParameter(f"unknown preset {value!r}; choose from {', '.join(names)}")
    return value


def _expanded_patterns(args: Iterable[str]) -> tuple[list[str], list[str]]:
    """``(patterns, files)``: the patterns the shell seems to have expanded into ``args`` (two or more
    existing files of one folder, suffix and name prefix before the first digit: ``seq/left/000000.png
    seq/left/000001.png`` -> ``seq/left/*.png``), in the order they come, and those files."""
    groups: dict[tuple[Path, str, str], list[str]] = {}
    for arg in args:
        path = Path(arg)
        if arg.startswith("-") or not path.is_file():
            continue
        stem = path.name[: len(path.name) - len(path.suffix)]
        prefix = stem[: next((i for i, c in enumerate(stem) if c.isdigit()), len(stem))]
        groups.setdefault((path.parent, prefix, path.suffix), []).append(arg)
    expanded = {key: files for key, files in groups.items() if len(files) >= 2}
    return ([str(parent / f"{prefix}*{suffix}") for parent, prefix, suffix in expanded],
            [f for files in expanded.values() for f in files])


class QuotedGlobCommand(click.Command):
    """A command taking frame inputs whose error for extra arguments says, when they are the files of
    an unquoted glob the shell expanded (``tcstereo run seq/left/*.png seq/right/*.png``), to quote
    the pattern: click's own ``Got unexpected extra arguments (...)`` lists every file, and no more."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        given = list(args)
        try:
            return super().parse_args(ctx, args)
        except click.UsageError as err:
            patterns, files = _expanded_patterns(given)
            if not patterns or not err.message.startswith("Got unexpected extra argument"):
                raise
            shown = ", ".join(files[:2]) + (", ..." if len(files) > 2 else "")
            quoted = " ".join(f'"{p}"' for p in patterns)
            raise click.UsageError(f"Got unexpected extra arguments: the shell expanded an unquoted pattern into "
                                   f"its files ({shown}); quote the pattern, as in {quoted}", ctx) from None


F = TypeVar("F", bound=Callable[..., Any])

__all__ = [
    "MAX_FRAMES",
    "MAX_ITERS",
    "MAX_SEED",
    "POSES_AUTO",
    "FiniteFloatRange",
    "NonEmptyPath",
    "QuotedGlobCommand",
    "check_preset",
    "seed_type",
    "calibration_options",
    "check_one_calibration",
    "device_option",
    "pose_options",
    "progress_reporter",
    "quiet_option",
    "rate_text",
    "refuse_an_input_as_output",
    "resolve_calibration",
    "resolve_poses",
]

_CALIB_FLAGS = ("fx", "fy", "cx", "cy", "baseline")

POSES_AUTO = "auto"
"""The ``--poses`` value that asks for poses estimated from the stream (commands declared with ``auto=True``)."""


def _available_device(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value == "cuda":
        from tcstereo_cli.model.predictor import resolve_device

        try:
            resolve_device(value)
        except ValueError as err:
            raise click.BadParameter(str(err).removeprefix("device cuda: ")) from None
    return value


def device_option(f: F) -> F:
    """``--device auto|cpu|cuda`` (``None`` when not given, meaning auto); ``cuda`` is refused
    at once where torch sees no GPU."""
    return click.option(
        "--device",
        type=click.Choice(["auto", "cpu", "cuda"]),
        default=None,
        callback=_available_device,
        help="Where the network runs (default: auto = cuda when available).",
    )(f)


def quiet_option(f: F) -> F:
    """``--quiet / -q``: no progress bar, only errors and the summary."""
    return click.option("--quiet", "-q", is_flag=True, help="No progress bar.")(f)


#: the calibration files every command's --calib reads: the rectified pair's
CALIB_FILE_HELP = (
    "Calibration file: JSON/YAML {fx, fy, cx, cy, baseline}, KITTI calib.txt / calib_cam_to_cam.txt, Middlebury "
    "calib.txt, OpenCV YAML/XML with P1 and P2 (or Q) of cv2.stereoRectify, or the right camera's ROS camera_info YAML."
)
#: what tcstereo run's --calib takes beside them
_RUN_RIG_HELP = (
    "tcstereo run also takes the unrectified K1 D1 K2 D2 R T of cv2.stereoCalibrate, a Kalibr camchain or an "
    "ASL/EuRoC mav0 folder (cam0/, cam1/ sensor.yaml), pinhole or fisheye (equidistant) lenses, and rectifies the "
    "frames; and a ROS bag, from the camera_info topics beside its image topics."
)


def calibration_options(f: F | None = None, *, rig_help: str = _RUN_RIG_HELP) -> Any:
    """``--calib FILE`` or all five of ``--fx --fy --cx --cy --baseline``.

    Use as ``@calibration_options``, or ``@calibration_options(rig_help=...)`` for a command that
    says in its own words what it does with an unrectified rig: the text after :data:`CALIB_FILE_HELP`
    in the help of ``--calib``.
    """

    def decorate(f: F) -> F:
        f = click.option("--baseline", type=float, default=None, help="Stereo baseline, metres (with --fx ...).")(f)
        f = click.option("--cy", type=float, default=None, help="Principal point y, pixels (with --fx ...).")(f)
        f = click.option("--cx", type=float, default=None, help="Principal point x, pixels (with --fx ...).")(f)
        f = click.option("--fy", type=float, default=None, help="Focal length y, pixels (with --fx ...).")(f)
        f = click.option("--fx", type=float, default=None, help="Focal length x, pixels; needs --fy --cx --cy --baseline.")(f)
        return click.option("--calib", "calib_path", type=NonEmptyPath(path_type=Path), default=None,
                            help=f"{CALIB_FILE_HELP} {rig_help}")(f)

    return decorate if f is None else decorate(f)


def check_one_calibration(calib_path: Path | None, *flags: float | None) -> None:
    """Refuse ``--calib`` together with any of the flags ``--fx --fy --cx --cy --baseline``."""
    if calib_path is not None and any(v is not None for v in flags):
        raise click.UsageError(f"give either --calib or --{' --'.join(_CALIB_FLAGS)}, not both")


def resolve_calibration(
    calib_path: Path | None,
    fx: float | None = None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    baseline: float | None = None,
    allow_rig: bool = False,
    topics: tuple[str, ...] | None = None,
    frames: str | Path | None = None,
) -> tuple[Any, str | None, CalibrationFacts | None]:
    """``(StereoCalibration or None, source, facts)`` from ``--calib`` or the five flags.

    With ``allow_rig`` a file may also hold an unrectified ``StereoRig`` (returned as it is).
    ``facts``: what the file says beside the calibration
    (:class:`~tcstereo_cli.io.calib.CalibrationFacts`), read with it, the file opened and parsed
    once (:func:`~tcstereo_cli.io.calib.read_calibration_file`), so that the command need not
    read it again; None for the flags and without calibration.
    ``topics``: the image topics of the views when ``--calib`` is a ROS bag. ``frames``: the
    left view's input, whose KITTI folder (``image_2``, ``colored_0``, ...) picks the camera
    pair of a KITTI file.

    ``source`` is the absolute file path or ``"flags"`` (``None`` without calibration).

    Raises:
        click.UsageError: both ``--calib`` and flags, or only some of the flags.
        click.BadParameter: a non-positive focal length or baseline given as a flag.
        InputError: the calibration file is missing or malformed.
    """
    from tcstereo_cli.geometry.camera import StereoCalibration

    values = dict(zip(_CALIB_FLAGS, (fx, fy, cx, cy, baseline)))
    given = [k for k, v in values.items() if v is not None]
    if calib_path is not None:
        check_one_calibration(calib_path, fx, fy, cx, cy, baseline)
        from tcstereo_cli.calibration_fit import read_rectified_calibration
        from tcstereo_cli.io.calib import read_calibration_file

        calib, facts = (read_calibration_file(calib_path, topics, frames) if allow_rig
                        else read_rectified_calibration(calib_path, frames))
        return calib, str(calib_path.resolve()), facts
    if not given:
        return None, None, None
    missing = [k for k in _CALIB_FLAGS if values[k] is None]
    if missing:
        raise click.UsageError(f"calibration flags need all of --{' --'.join(_CALIB_FLAGS)}; missing --{' --'.join(missing)}")
    try:
        calib = StereoCalibration(fx=fx, fy=fy, cx=cx, cy=cy, baseline_m=baseline)  # type: ignore[arg-type]
    except InputError as err:
        hint = "--baseline" if "baseline" in str(err) else "--fx/--fy"
        raise click.BadParameter(str(err), param_hint=hint) from None
    return calib, "flags", None


def _pose_path_or_auto(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | str | None:
    """``--poses`` of a command that can estimate poses: the literal ``auto`` stays the
    string :data:`POSES_AUTO`, anything else is a file path (a file named ``auto``: ``./auto``)."""
    if value is None or value == POSES_AUTO:
        return value
    return Path(value)


def pose_options(f: F | None = None, *, auto: bool = False, file_help: str | None = None) -> Any:
    """``--poses FILE`` and ``--pose-format tum|kitti|euroc|tartanair`` (auto-detected when not given).

    Use as ``@pose_options``, or ``@pose_options(auto=True)`` for a command that
    also takes ``--poses auto`` (poses estimated from the stream); the parameter
    ``poses_path`` is then a ``Path``, the string :data:`POSES_AUTO` or ``None``.
    ``file_help`` replaces the help of ``--poses FILE`` (a command that pairs poses with
    frames its own way says how).
    """

    def decorate(g: F) -> F:
        g = click.option(
            "--pose-format",
            type=click.Choice(["tum", "kitti", "euroc", "tartanair"]),
            default=None,
            help="Format of --poses (default: detected; a .csv is EuRoC ground truth, a pose_left.txt of 7 "
            "numbers a line TartanAir's).",
        )(g)
        if auto:
            return click.option(
                "--poses",
                "poses_path",
                metavar="FILE|auto",
                type=NonEmptyPath(readable=False),
                default=None,
                callback=_pose_path_or_auto,
                help="Camera-to-world poses of the left camera (TUM, KITTI, EuRoC .csv or TartanAir "
                "pose_left.txt; one per frame, or TUM / EuRoC at another rate, matched by time), or 'auto' to "
                "estimate them from the stream (visual odometry; needs a calibration; writes "
                "OUT/poses_tum.txt and OUT/poses_kitti.txt).",
            )(g)
        return click.option(
            "--poses",
            "poses_path",
            type=NonEmptyPath(dir_okay=False, path_type=Path),
            default=None,
            help=file_help or "Camera-to-world poses of the left camera (TUM, KITTI, EuRoC .csv or TartanAir "
            "pose_left.txt; one per frame, or TUM / EuRoC at another rate, matched by time).",
        )(g)

    return decorate(f) if f is not None else decorate


def resolve_poses(poses_path: Path | str | None, pose_format: str | None) -> tuple[Any, str | None]:
    """``(Trajectory or None, format)``; the format is detected when not given.

    ``poses_path`` may be :data:`POSES_AUTO` (no file to read: ``(None, None)``).

    Raises:
        click.UsageError: ``--pose-format`` without a pose file.
        InputError: missing file, malformed line (with its number), NaN, bad rotation.
    """
    if poses_path == POSES_AUTO:
        if pose_format is not None:
            raise click.UsageError("--pose-format is for a pose file, not --poses auto")
        return None, None
    if poses_path is None:
        if pose_format is not None:
            raise click.UsageError("--pose-format needs --poses")
        return None, None
    poses_path = Path(poses_path)
    from tcstereo_cli.io.poses import detect_pose_format, read_poses

    traj = read_poses(poses_path, pose_format)  # type: ignore[arg-type]  # None: detected, a failed guess said so
    return traj, pose_format or detect_pose_format(poses_path)


_PHASES = {"frames": "frames", "replay": "replaying", "video": "video"}
#: what a phase counts, for its rate (frames unless named here)
_UNITS = {"clouds": "clouds"}


def rate_text(per_s: float | None, unit: str = "frames") -> str:
    """A progress rate: ``"2.5 frames/s"``, or below one a second ``"13.9 s/frame"`` (which would
    otherwise read "0.1 frames/s"); empty before there is one. ``unit`` is plural."""
    if not per_s or per_s <= 0:
        return ""
    return f"{per_s:.1f} {unit}/s" if per_s >= 1 else f"{1 / per_s:.1f} s/{unit.removesuffix('s')}"


def refuse_an_input_as_output(out_path: Path, inputs: Iterable[Path]) -> None:
    """Raise a usage error when ``-o out_path`` is one of ``inputs``: writing it would destroy
    what is being read."""
    target = out_path.resolve()
    for item in inputs:
        if Path(item).resolve() == target:
            raise click.BadParameter(f"{out_path} is one of the inputs; write the result elsewhere", param_hint="-o")


@contextmanager
def progress_reporter(quiet: bool) -> Iterator[Callable[[str, int, int], None] | None]:
    """A ``progress(phase, done, total)`` callback drawing a rich bar on stderr
    (frames/s, or the phase's own unit, and ETA), one task per phase; ``None`` when ``quiet``."""
    if quiet:
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(
        TextColumn("{task.description:>9}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=False,
    )
    tasks: dict[str, Any] = {}

    def update(phase: str, done: int, total: int) -> None:
        if not tasks:  # drawn from the first update: a bar started with no task left a blank line before an error
            bar.start()
        if phase not in tasks:
            tasks[phase] = bar.add_task(_PHASES.get(phase, phase), total=total, rate="")
        task_id = tasks[phase]
        bar.update(task_id, completed=done, total=total)
        speed = next(t.speed for t in bar.tasks if t.id == task_id)
        bar.update(task_id, rate=rate_text(speed, _UNITS.get(phase, "frames")))

    try:
        yield update
    finally:
        if tasks:
            bar.stop()
