"""``tcstereo fuse``: one point cloud from the per-frame clouds of a run (``--ply --ply-frame world``).

Parses options, finds the clouds (:func:`_cloud_files`), checks that ``-o`` can be written and
destroys nothing the fusion reads or a run recorded, reads the clouds with
:func:`tcstereo_cli.io.disparity.read_ply`, fuses them with
:class:`tcstereo_cli.cloud_fusion.VoxelFusion`, writes the result, reports.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import click
import numpy as np

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import (
    FiniteFloatRange, NonEmptyPath, progress_reporter, quiet_option, refuse_an_input_as_output,
)
from tcstereo_cli.cli.outputs import (
    finished_frame_files, refuse_a_run_path_as_output, refuse_an_existing_output, warn,
)
from tcstereo_cli.errors import InputError
from tcstereo_cli.io.disparity import file_kind
from tcstereo_cli.run_folder import POSE_FILES, frame_stem, run_folder_of
from tcstereo_cli.run_report import (
    read_run_input_indices, read_run_left_inputs, read_run_settings, run_frame_indices, unfinished_run_note,
)
from tcstereo_cli.wording import inflect, plural

if TYPE_CHECKING:
    from tcstereo_cli.cloud_fusion import VoxelFusion


class _Clouds(NamedTuple):
    """The clouds to fuse, the ``tcstereo run`` folders they belong to (each once), and the rigid
    transforms ``[4, 4]`` that move the clouds of another world into the first run's (those of a
    ``--poses auto`` run placed beside another: :func:`_placement`), by cloud."""

    files: list[Path]
    runs: list[Path]
    moves: dict[Path, np.ndarray]


def _refuse_camera_run(run_dir: Path, named: Path) -> None:
    """Raise an :class:`InputError` naming ``named`` (``run_dir`` itself, or its ``ply/`` folder or a
    file in it) unless the ``tcstereo run`` at ``run_dir`` wrote its point clouds in world coordinates."""
    if named.resolve() == run_dir.resolve():
        the_run, its_clouds = "the run", "its point clouds"
    else:
        the_run, its_clouds = f"the run {run_dir}", f"the point clouds of the run {run_dir}"
    outputs = (read_run_settings(run_dir) or {}).get("outputs")
    if not isinstance(outputs, dict):
        raise InputError(f"{run_dir / 'run.json'}: unreadable run record")
    if not outputs.get("ply"):
        raise InputError(f"{named}: {the_run} wrote no point clouds; run it with --ply --ply-frame world")
    if outputs.get("ply_frame", "camera") != "world":
        raise InputError(f"{named}: {its_clouds} are in camera coordinates, one frame each; "
                         "run it with --ply --ply-frame world to fuse them")


def _frame_of(run_dir: Path, name: str) -> int | None:
    """The frame whose cloud the run at ``run_dir`` names ``name`` (``000012.ply`` -> 12, as
    :func:`~tcstereo_cli.run_folder.frame_stem` names it); None for another name (``fused.ply``)."""
    stem = Path(name).stem
    if not (stem.isascii() and stem.isdigit()):
        return None
    return int(stem) if name == frame_stem(run_dir, "ply", int(stem)).with_suffix(".ply").name else None


def _run_clouds(run_dir: Path, folder: Path) -> dict[int, Path]:
    """``{frame: cloud}`` of the frames the run at ``run_dir`` finished, in its ``ply/`` (given as
    ``folder``): ``NNNNNN.ply`` by the frames its run.json lists, not any other ``.ply`` put there,
    with a warning naming the frames whose cloud is gone (deleted since)
    (:func:`~tcstereo_cli.cli.outputs.finished_frame_files`).

    Raises:
        InputError: the run record cannot be read, or no finished frame has its cloud.
    """
    written = {k: p for p in folder.glob("*.ply") if (k := _frame_of(run_dir, p.name)) is not None and p.is_file()}
    found = finished_frame_files(run_dir, folder, written, "cloud", lambda _missing, kept: (
        f"the other {plural(kept, 'cloud')} {inflect(kept, 'is', 'are')} fused"))
    if found is None:
        raise InputError(f"{run_dir / 'run.json'}: unreadable run record")
    return dict(found)


def _run_of_cloud(path: Path) -> tuple[Path, int | None] | None:
    """``(the tcstereo run, frame)`` whose ``ply/`` folder holds the cloud file ``path`` once
    symbolic links are followed (a link named ``c0.ply`` to ``RUN/ply/000000.ply`` is frame 0 of
    RUN), the frame None for a file the run did not name (:func:`_frame_of`); None for a cloud of
    no run. A link's run is given resolved, another file's as the user wrote its folder
    (:func:`~tcstereo_cli.run_folder.run_folder_of`)."""
    real = path.resolve() if path.is_symlink() else path
    run_dir = run_folder_of(real.parent, ("ply",), itself=False)
    return None if run_dir is None else (run_dir, _frame_of(run_dir, real.name))


def _input_identity(settings: dict[str, Any]) -> str:
    """What tells the inputs of two runs apart (their ``settings.inputs``): each view's fingerprint
    (the path where a run recorded none), the stereo layout and the bag's topics, as one string."""
    inputs = settings.get("inputs") if isinstance(settings.get("inputs"), dict) else {}
    views = [inputs.get(v) if isinstance(inputs.get(v), dict) else {} for v in ("left", "right")]
    return json.dumps([[v.get("fingerprint") or v.get("path") for v in views], inputs.get("stereo_layout"),
                       inputs.get("bag")], sort_keys=True, default=str)


class _World(NamedTuple):
    """The world frame the clouds of a run are in: ``key`` equal for runs in one world, and what it is, in words."""

    key: tuple[Any, ...]
    said: str

    @property
    def auto(self) -> bool:
        """Whether it is a ``--poses auto`` run's: the camera of its own first frame."""
        return self.key[0] == "auto"


def _world_of(run_dir: Path) -> _World:
    """The world of the clouds of the run at ``run_dir`` (its ``settings.poses``): with ``--poses
    auto``, the camera of its first frame (``settings.frames.start``) of its input
    (:func:`_input_identity`); with a pose file, that file's world, known by its contents' sha256
    (its path where the run recorded none)."""
    settings = read_run_settings(run_dir) or {}
    poses = settings.get("poses") if isinstance(settings.get("poses"), dict) else {}
    if poses.get("source") == "auto":
        start = (settings.get("frames") or {}).get("start")
        left = ((settings.get("inputs") or {}).get("left") or {}).get("path")
        return _World(("auto", _input_identity(settings), start),
                      f"its own first frame (--poses auto), frame {start} of {left}")
    sha = poses.get("sha256")
    return _World(("file", sha or poses.get("path")),
                  f"that of the pose file {poses.get('path')}" + (f" (sha256 {sha[:12]}...)" if sha else ""))


def _input_frames(run_dir: Path) -> list[int]:
    """The left input frames of the frames of the run at ``run_dir`` (``settings.frames``), in order.

    Raises:
        InputError: a run record without them.
    """
    try:
        indices = run_frame_indices(read_run_settings(run_dir) or {})
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{run_dir / 'run.json'}: unreadable run record") from None
    left_of = read_run_input_indices(run_dir)
    return [left_of.get(i, i) for i in indices]


def _estimated_pose(run_dir: Path, frame: int) -> np.ndarray:
    """``T_world_cam [4, 4]`` of input frame ``frame`` as the ``--poses auto`` run at ``run_dir``
    estimated it: a row of its ``poses_tum.txt`` (one a frame of ``settings.frames``, in order, the
    physical left camera's in the world its clouds are in).

    Raises:
        InputError: no such file (the run stopped before it wrote its poses), or one that does not
            hold a pose for each of the run's frames.
    """
    from tcstereo_cli.io.poses import read_poses

    path = run_dir / POSE_FILES[0]
    frames = _input_frames(run_dir)
    if not path.is_file():
        raise InputError(f"{run_dir}: no {path.name}, the poses it estimated, which place its clouds beside another "
                         "run's (a --poses auto run writes them when it finishes: the same command with --resume "
                         "finishes it)")
    poses = read_poses(path, "tum").T_world_cam
    if len(poses) != len(frames):
        raise InputError(f"{path}: {plural(len(poses), 'pose')} for the run's {plural(len(frames), 'frame')}: not "
                         "the poses the run estimated")
    return poses[frames.index(frame)]


class _Placed(NamedTuple):
    """How the clouds of a run come into the first run's world (:func:`_placement`)."""

    move: np.ndarray  #: ``[4, 4]``: the rigid transform from the run's world into the first's
    frame: int  #: the input frame whose estimated poses placed it
    beside: Path  #: the run that estimated that frame's pose too


def _placement(run_dir: Path, placed: dict[Path, tuple[Path, _Placed | None]]) -> _Placed | None:
    """Where the clouds of the run at ``run_dir`` go among those of the runs ``placed`` (``{resolved:
    (as named, how it was placed or None)}``, the first run first): None where its world is the first
    run's (:func:`_world_of`), else how they are moved into it. So is a ``--poses auto`` run beside
    another of one input, whose worlds are each its own first frame: both estimated the pose of an
    input frame both ran (the first such, with the first of the placed runs that ran one), ``T_a`` and
    ``T_b``, so ``T_a @ inv(T_b)`` moves its world into the other's.

    Raises:
        InputError: naming both runs, when its world is not the first's and no such frame places it:
            fused, the same surface would lie in two places.
    """
    from tcstereo_cli.geometry.pose import invert_pose

    first = next(iter(placed.values()))[0]
    world, first_world = _world_of(run_dir), _world_of(first)
    if world.key == first_world.key:
        return None
    if world.auto and first_world.auto and world.key[1] == first_world.key[1]:  # one input, other first frames
        own = set(_input_frames(run_dir))
        for other, how in placed.values():
            shared = sorted(own.intersection(_input_frames(other))) if _world_of(other).auto else []
            if shared:
                into = _estimated_pose(other, shared[0]) @ invert_pose(_estimated_pose(run_dir, shared[0]))
                return _Placed(into if how is None else how.move @ into, shared[0], other)
        raise InputError(f"{run_dir}: the world of its clouds is {world.said}, and the world of {first} is "
                         f"{first_world.said}; clouds of two worlds cannot be fused, and no input frame that both "
                         "runs ran places one in the other (--poses auto runs of one input fuse when their frames "
                         "overlap)")
    if world.said == first_world.said:  # one input, one first frame, but its files changed between the runs
        why = f"{world.said}, as is that of {first}, but their inputs' files differ (settings.inputs fingerprint)"
    else:
        why = f"{world.said}, and the world of {first} is {first_world.said}"
    raise InputError(f"{run_dir}: the world of its clouds is {why}; clouds of two worlds cannot be fused (runs of "
                     "one pose file share its world; a --poses auto run's is its own first frame)")


def _not_a_regular_file(path: Path) -> str | None:
    """What ``path`` is when it is no regular file once links are followed
    (:func:`~tcstereo_cli.io.disparity.file_kind`: ``a FIFO``, ``a character device``, ``a broken
    symbolic link (to x)``), or None for a regular file. Reading a FIFO waits for a writer for ever,
    and a device such as ``/dev/zero`` never ends."""
    kind = file_kind(path)
    return None if kind == "file" else kind


def _folder_clouds(folder: Path) -> list[Path]:
    """The ``.ply`` files of a folder of clouds (the suffix in any case, hidden files left out), sorted.

    Raises:
        InputError: naming the entries that are no regular files (:func:`_not_a_regular_file`).
    """
    found = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".ply" and not p.name.startswith("."))
    odd = [f"{p.name} ({what})" for p in found if (what := _not_a_regular_file(p)) is not None]
    if odd:
        are = inflect(len(odd), "is not a regular file", "are not regular files")
        raise InputError(f"{folder}: {', '.join(odd)} {are}; remove {inflect(len(odd), 'it', 'them')}, or name the "
                         "clouds to fuse one by one")
    return found


def _identity(path: Path) -> tuple[int, int]:
    """What tells files apart whatever names them (links, hard links): device and inode."""
    found = path.stat()
    return found.st_dev, found.st_ino


def _cloud_files(inputs: tuple[Path, ...]) -> _Clouds:
    """The ``.ply`` files named by ``inputs``: files, folders of them, or ``tcstereo run`` folders
    (their ``ply/``, which must be in world coordinates, and there the clouds of the frames the run
    finished, :func:`_run_clouds`, with a warning naming the frames whose cloud is gone). A run's
    ``ply/`` folder, or a file in it, also through a symbolic link to the file
    (:func:`_run_of_cloud`), is held to the same rule as the run. Refused, naming both:

    * a cloud reached twice (the same file given twice, or a folder and a file in it; compared as
      files, so a link or a hard link is the file it names);
    * one input frame from two runs (:func:`_input_identity` and the frame's left input index:
      runs of one input whose frames overlap, ``--start 0`` and ``--start 3``), but for two
      ``--poses auto`` runs, whose shared frames are what places one world in the other: the later
      run's clouds of those are left out, with a warning;
    * runs whose clouds are in two worlds (:func:`_placement`; a ``--poses auto`` run beside another
      of one input is moved into its world, with a warning).

    Each of the first two would count as two clouds for ``--min-frames`` and weigh twice in the
    averages; the third would put one surface in two places."""
    files: list[Path] = []
    given_by: dict[tuple[int, int], tuple[int, Path]] = {}  # cloud identity -> (the input that named it first, as)
    frame_of: dict[tuple[str, int], tuple[Path, Path]] = {}  # (input, left input frame) -> (run, cloud)
    placed: dict[Path, tuple[Path, _Placed | None]] = {}  # resolved run -> (as named, how it was placed)
    #: resolved run -> (its input, {frame: left input frame}, whether it estimated its poses)
    inputs_of: dict[Path, tuple[str, dict[int, int], bool]] = {}
    left_out: dict[Path, tuple[list[int], dict[Path, None]]] = {}  # run -> (its input frames left out, held by)
    run_of: dict[Path, Path] = {}  # a cloud to fuse -> its run, for those of a run

    def check_run(run_dir: Path, named: Path) -> None:
        if run_dir.resolve() not in placed:
            _refuse_camera_run(run_dir, named)
            how = _placement(run_dir, placed) if placed else None
            placed[run_dir.resolve()] = (run_dir, how)
            if how is not None:
                first = next(iter(placed.values()))[0]
                warn(f"{run_dir}: its clouds, in the world of its own first frame (--poses auto), are moved into that "
                     f"of {first} by the poses it and {how.beside} estimated for input frame {how.frame}")
            if (note := unfinished_run_note(run_dir, "the clouds of those are fused")) is not None:
                warn(note)

    def check_frame(run_dir: Path, frame: int, path: Path) -> bool:
        """Whether the cloud ``path`` of ``frame`` of the run is fused (not when an earlier --poses
        auto run holds its input frame); raises for one input frame from two other runs."""
        if run_dir.resolve() not in inputs_of:  # read once a run: a long run's record is large
            inputs_of[run_dir.resolve()] = (_input_identity(read_run_settings(run_dir) or {}),
                                            read_run_input_indices(run_dir), _world_of(run_dir).auto)
        identity, left_of, auto = inputs_of[run_dir.resolve()]
        left = left_of.get(frame, frame)
        key = (identity, left)
        if key in frame_of and frame_of[key][0].resolve() != run_dir.resolve():
            other, other_path = frame_of[key]
            if auto and inputs_of[other.resolve()][2]:  # the frames that place the one in the other's world
                frames, holders = left_out.setdefault(run_dir, ([], {}))
                frames.append(left)
                holders[other] = None
                return False
            name = read_run_left_inputs(run_dir).get(frame)
            raise InputError(f"{path}: input frame {left}{f' ({name})' if name else ''} is in both {other} "
                             f"({other_path.name}) and {run_dir}; each input frame can be fused only once: leave "
                             "one run out, or fuse runs of other frames (--start, --end, --stride)")
        frame_of[key] = (run_dir, path)
        return True

    for k, item in enumerate(inputs):
        found: dict[Path, tuple[Path, int | None] | None] = {}  # cloud -> (its run, frame) or None
        if item.is_file():
            found = {item: _run_of_cloud(item)}
        elif not item.is_dir() and os.path.lexists(item):
            raise InputError(f"{item}: {_not_a_regular_file(item)}, not a regular file; a cloud is a .ply file")
        elif not item.is_dir():
            raise InputError(f"{item}: no such file or folder")
        else:
            folder, run_dir = item, None
            if (item / "run.json").is_file():
                run_dir, folder = item, item / "ply"
            else:
                run_dir = run_folder_of(item, ("ply",), itself=False)
            if run_dir is not None:
                check_run(run_dir, item)
                found = {path: (run_dir, frame) for frame, path in _run_clouds(run_dir, folder).items()}
            else:
                found = {path: _run_of_cloud(path) for path in _folder_clouds(folder)}
            if not found:
                raise InputError(f"{folder}: no .ply files")
        for path, of_run in found.items():
            key = _identity(path)
            if key in given_by:
                first_k, first_path = given_by[key]
                if first_k == k:  # two names in one folder: a link, a hard link
                    raise InputError(f"{path}: the same file as {first_path} (both in {item}); each cloud can be "
                                     "fused only once")
                first = inputs[first_k]
                if first == item:
                    raise InputError(f"{item}: given twice; each cloud can be fused only once")
                raise InputError(f"{path}: given twice (by {first} and by {item}); each cloud can be fused only once")
            given_by[key] = (k, path)
            if of_run is not None:
                check_run(of_run[0], path)
                if of_run[1] is not None and not check_frame(of_run[0], of_run[1], path):
                    continue
                run_of[path] = of_run[0]
            files.append(path)
    for run_dir, (frames, holders) in left_out.items():
        n = len(frames)
        said = (f"{inflect(n, 'input frame')} {', '.join(map(str, frames))}" if n <= 4
                else f"{n} input frames from {min(frames)} to {max(frames)}")
        warn(f"{run_dir}: its {inflect(n, 'cloud')} of {said} {inflect(n, 'is', 'are')} left out: "
             f"{', '.join(map(str, holders))} {inflect(len(holders), 'holds', 'hold')} {inflect(n, 'it', 'them')} "
             "too, and each input frame is fused once")
    moves = {path: how.move for path, run_dir in run_of.items() if (how := placed[run_dir.resolve()][1]) is not None}
    return _Clouds(files, [named for named, _ in placed.values()], moves)


def _refuse_an_output_name(out_path: Path) -> None:
    """Raise a usage error when ``-o`` does not name a ``.ply`` file."""
    if out_path.suffix.lower() != ".ply":
        raise click.BadParameter(f"{out_path}: the fused cloud is a PLY file; name it .ply", param_hint="-o")


def _refuse_what_is_no_cloud(files: list[Path]) -> None:
    """Read each of ``files`` as a cloud (:func:`~tcstereo_cli.io.disparity.read_ply`), so that the
    first that is none is refused for what it is (``f/video.mp4: not a PLY file ...``); called where
    fewer clouds are given than ``--min-frames`` asks, whose refusal would otherwise come first.

    Raises:
        InputError: as ``read_ply``.
    """
    from tcstereo_cli.io.disparity import read_ply

    for path in files:
        read_ply(path)


def _fuse(files: list[Path], moves: dict[Path, np.ndarray], voxel: float, quiet: bool) -> tuple[VoxelFusion, int]:
    """``(the fusion of the clouds in files, how many points they hold)``, with a progress bar; the
    clouds in ``moves`` moved by its rigid transform first (:attr:`_Clouds.moves`)."""
    from tcstereo_cli.cloud_fusion import VoxelFusion
    from tcstereo_cli.geometry.pose import transform_points
    from tcstereo_cli.io.disparity import read_ply

    fusion = VoxelFusion(voxel)
    n_in = 0
    with progress_reporter(quiet) as progress:
        for k, path in enumerate(files, start=1):
            points, colors = read_ply(path)
            if path in moves:
                points = transform_points(moves[path], points)
            try:
                fusion.add(points, colors)
            except ValueError as err:
                raise InputError(f"{path}: {str(err).removeprefix('VoxelFusion.add: ')}") from None
            n_in += len(points)
            if progress is not None:
                progress("clouds", k, len(files))
    return fusion, n_in


def _beyond_the_grid(fusion: VoxelFusion) -> str:
    """Where the grid of ``fusion`` ends (to 6 significant digits, so that a tiny or huge ``--voxel``
    keeps them: ``20,971.5``, ``1.04858e-304``), and what reaches farther."""
    return (f"farther than {fusion.reach_m:,.6g} m from the origin along an axis, beyond the voxel grid "
            f"(2^20 voxels of {fusion.voxel_m:g} m); a larger --voxel reaches farther")


def _check_points_left(fusion: VoxelFusion, n_files: int) -> None:
    """Say how many points ``fusion`` left out, for a coordinate that is not finite and beyond its
    grid; raise an :class:`InputError` when no point of the ``n_files`` clouds was kept: all beyond
    the grid, none finite, or none at all (clouds of 0 vertices)."""
    clouds = f"the {plural(n_files, 'cloud')} {inflect(n_files, 'holds', 'hold')}"
    if fusion.n_kept == 0 and fusion.n_beyond:
        finite = " with finite coordinates" if fusion.n_not_finite else ""
        raise InputError(f"every point{finite} of the {plural(n_files, 'cloud')} lies {_beyond_the_grid(fusion)}")
    if fusion.n_kept == 0 and fusion.n_not_finite:
        raise InputError(f"{clouds} no point with finite coordinates")
    if fusion.n_kept == 0:
        raise InputError(f"{clouds} no points")
    if fusion.n_not_finite:
        warn(f"{plural(fusion.n_not_finite, 'point')} left out: {inflect(fusion.n_not_finite, 'it has', 'they have')} "
             "a coordinate that is not a finite number (NaN or inf)")
    if fusion.n_beyond:
        warn(f"{plural(fusion.n_beyond, 'point')} left out: {inflect(fusion.n_beyond, 'it lies', 'they lie')} "
              f"{_beyond_the_grid(fusion)}")


@click.command("fuse")
@click.argument("inputs", nargs=-1, required=True, type=NonEmptyPath(path_type=Path))
@click.option("-o", "--out", "out_path", type=NonEmptyPath(dir_okay=False, path_type=Path), required=True,
              help="Output .ply file (its folder is created when missing). It may not be one of the clouds, nor a "
                   "file, a frame folder or an input of a run being fused.")
@click.option("--voxel", type=FiniteFloatRange(min=0, min_open=True), default=0.02, show_default=True,
              help="Side of a voxel, metres: the points in each are averaged into one. The grid holds 2^20 voxels "
                   "each side of the origin along each axis (20,971.5 m at 0.02 m); points beyond are left out, "
                   "with a note.")
@click.option("--min-frames", type=click.IntRange(min=1), default=2, show_default=True,
              help="Keep a voxel only when this many clouds (frames) put a point in it.")
@click.option("--overwrite", is_flag=True, help="Replace OUT when it exists.")
@quiet_option
@handle_errors
def command(inputs: tuple[Path, ...], out_path: Path, voxel: float, min_frames: int, overwrite: bool,
            quiet: bool) -> None:
    """Fuse point clouds in one world frame into OUT: the per-frame clouds of a `tcstereo run`
    folder made with --ply --ply-frame world, folders of .ply files, or .ply files, each a binary
    little-endian PLY (as tcstereo run --ply writes them; ASCII and big-endian PLY are refused).
    Each voxel reached by --min-frames clouds becomes one point, at the mean position with the
    mean colour.

    The clouds hold no camera positions, so fuse has no depth limit: the far points of tiny
    disparities (kilometres away in KITTI-like SGBM clouds) shift with each camera position
    and rarely meet in one voxel, so --min-frames 2 or more leaves most of them out."""
    from tcstereo_cli.io.atomic import check_writable
    from tcstereo_cli.io.disparity import write_ply

    _refuse_an_output_name(out_path)
    clouds = _cloud_files(inputs)
    refuse_an_input_as_output(out_path, clouds.files)
    refuse_a_run_path_as_output(out_path, clouds.runs, "fused.ply")
    refuse_an_existing_output(out_path, overwrite)
    if min_frames > len(clouds.files):
        _refuse_what_is_no_cloud(clouds.files)  # a file that is no cloud is what is wrong, not how many there are
        raise InputError(f"--min-frames {min_frames} but only {plural(len(clouds.files), 'point cloud')} given")
    check_writable(out_path)
    fusion, n_in = _fuse(clouds.files, clouds.moves, voxel, quiet)
    _check_points_left(fusion, len(clouds.files))
    fused = fusion.result(min_frames)
    if len(fused.points) == 0:
        raise InputError(f"no voxel of {voxel:g} m was reached by {plural(min_frames, 'cloud')}; lower --min-frames "
                         "or raise --voxel (are the clouds in one world frame?)")
    write_ply(out_path, fused.points, fused.colors)
    click.echo(f"{plural(len(clouds.files), 'cloud')}, {plural(n_in, 'point')} -> {plural(len(fused.points), 'point')} "
               f"(voxels of {voxel:g} m reached by at least {plural(min_frames, 'cloud')})"
               f"{'' if fused.colors is not None else ', without colour'}: {out_path}")
