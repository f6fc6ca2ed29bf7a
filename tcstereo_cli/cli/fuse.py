"""``tcstereo fuse``: one point cloud from the per-frame clouds of a run (``--ply --ply-frame world``).

Parses options, reads the clouds with :func:`tcstereo_cli.io.disparity.read_ply`, fuses them
with :class:`tcstereo_cli.cloud_fusion.VoxelFusion`, writes the result, reports.
"""

from __future__ import annotations

from pathlib import Path

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import FiniteFloatRange, progress_reporter, quiet_option, refuse_an_input_as_output
from tcstereo_cli.errors import InputError
from tcstereo_cli.run_report import read_run_frames_done, read_run_settings, unfinished_run_note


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


def _run_of_ply_folder(folder: Path) -> Path | None:
    """The ``tcstereo run`` folder whose ``ply/`` is ``folder`` (after resolving links and ``.``),
    or None when ``folder`` is no run's ``ply/``. It is given as ``folder.parent`` where that is
    the run (the path the user wrote), else resolved."""
    real = folder.resolve()
    if real.name != "ply" or not (real.parent / "run.json").is_file():
        return None
    return folder.parent if folder.parent.resolve() == real.parent else real.parent


def _run_clouds(run_dir: Path, folder: Path) -> list[Path]:
    """The clouds of the frames the run at ``run_dir`` finished, in its ``ply/`` (given as ``folder``):
    ``NNNNNN.ply`` by the frames its run.json lists, not any other ``.ply`` put there."""
    from tcstereo_cli.io.disparity import frame_number

    done = read_run_frames_done(run_dir)
    if done is None:
        raise InputError(f"{run_dir / 'run.json'}: unreadable run record")
    return sorted(p for p in folder.glob("*.ply") if p.stem.isdigit() and frame_number(p) in done)


def _cloud_files(inputs: tuple[Path, ...]) -> list[Path]:
    """The ``.ply`` files named by ``inputs``: files, folders of them, or ``tcstereo run`` folders
    (their ``ply/``, which must be in world coordinates, and there the clouds of the frames the run
    finished, :func:`_run_clouds`). A run's ``ply/`` folder, or a file in it, is held to the same
    rule as the run. A cloud reached twice (the same file given twice, or a
    folder and a file in it; compared after resolving links) is refused: it would count as two
    clouds for ``--min-frames`` and weigh twice in the averages."""
    files: list[Path] = []
    given_by: dict[Path, int] = {}  # resolved cloud -> the index of the input that named it first
    checked_runs: set[Path] = set()  # resolved

    def check_run(run_dir: Path, named: Path) -> None:
        if run_dir.resolve() not in checked_runs:
            _refuse_camera_run(run_dir, named)
            checked_runs.add(run_dir.resolve())
            if (note := unfinished_run_note(run_dir, "the clouds of those are fused")) is not None:
                click.echo(f"warning: {note}", err=True)

    for k, item in enumerate(inputs):
        if item.is_file():
            run_dir = _run_of_ply_folder(item.parent)
            if run_dir is not None:
                check_run(run_dir, item)
            found = [item]
        elif not item.is_dir():
            raise InputError(f"{item}: no such file or folder")
        else:
            folder, run_dir = item, None
            if (item / "run.json").is_file():
                run_dir, folder = item, item / "ply"
            else:
                run_dir = _run_of_ply_folder(item)
            if run_dir is not None:
                check_run(run_dir, item)
                found = _run_clouds(run_dir, folder)
            else:
                found = sorted(p for p in folder.glob("*.ply") if not p.name.startswith("."))
            if not found:
                raise InputError(f"{folder}: no .ply files")
        for path in found:
            real = path.resolve()
            if real in given_by:
                first = inputs[given_by[real]]
                if first == item:
                    raise InputError(f"{item}: given twice; each cloud can be fused only once")
                raise InputError(f"{path}: given twice (by {first} and by {item}); each cloud can be fused only once")
            given_by[real] = k
        files += found
    return files


@click.command("fuse")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--out", "out_path", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Output .ply file.")
@click.option("--voxel", type=FiniteFloatRange(min=0, min_open=True), default=0.02, show_default=True,
              help="Side of a voxel, metres: the points in each are averaged into one.")
@click.option("--min-frames", type=click.IntRange(min=1), default=2, show_default=True,
              help="Keep a voxel only when this many clouds (frames) put a point in it.")
@quiet_option
@handle_errors
def command(inputs: tuple[Path, ...], out_path: Path, voxel: float, min_frames: int, quiet: bool) -> None:
    """Fuse point clouds in one world frame into OUT: the per-frame clouds of a `tcstereo run`
    folder made with --ply --ply-frame world, folders of .ply files, or .ply files. Each voxel
    reached by --min-frames clouds becomes one point, at the mean position with the mean colour."""
    from tcstereo_cli.cloud_fusion import VoxelFusion
    from tcstereo_cli.io.disparity import read_ply, write_ply

    files = _cloud_files(inputs)
    refuse_an_input_as_output(out_path, files)
    run_dir = next((r for folder in out_path.parents if (r := _run_of_ply_folder(folder)) is not None), None)
    if run_dir is not None:
        raise click.BadParameter(f"{out_path} is in the ply/ folder of the run {run_dir}, which holds its frames' "
                                 f"clouds; write it beside them (such as {run_dir / 'fused.ply'})", param_hint="-o")
    if min_frames > len(files):
        raise InputError(f"--min-frames {min_frames} but only {len(files)} point cloud(s) given")
    fusion = VoxelFusion(voxel)
    n_in = 0
    with progress_reporter(quiet) as progress:
        for k, path in enumerate(files, start=1):
            points, colors = read_ply(path)
            try:
                fusion.add(points, colors)
            except ValueError as err:
                raise InputError(f"{path}: {str(err).removeprefix('VoxelFusion.add: ')}") from None
            n_in += len(points)
            if progress is not None:
                progress("clouds", k, len(files))
    fused = fusion.result(min_frames)
    if len(fused.points) == 0:
        raise InputError(f"no voxel of {voxel:g} m was reached by {min_frames} clouds; lower --min-frames "
                         "or raise --voxel (are the clouds in one world frame?)")
    write_ply(out_path, fused.points, fused.colors)
    click.echo(f"{len(files)} clouds, {n_in} points -> {len(fused.points)} points (voxels of {voxel:g} m reached by "
               f"at least {min_frames} clouds){'' if fused.colors is not None else ', without colour'}: {out_path}")
