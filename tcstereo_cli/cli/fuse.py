"""``tcstereo fuse``: one point cloud from the per-frame clouds of a run (``--ply --ply-frame world``).

Parses options, reads the clouds with :func:`tcstereo_cli.io.disparity.read_ply`, fuses them
with :class:`tcstereo_cli.cloud_fusion.VoxelFusion`, writes the result, reports.
"""

from __future__ import annotations

from pathlib import Path

import click

from tcstereo_cli.cli.errors import handle_errors
from tcstereo_cli.cli.options import progress_reporter, quiet_option, refuse_an_input_as_output
from tcstereo_cli.errors import InputError
from tcstereo_cli.run_report import read_run_settings


def _cloud_files(inputs: tuple[Path, ...]) -> list[Path]:
    """The ``.ply`` files named by ``inputs``: files, folders of them, or ``tcstereo run`` folders
    (their ``ply/``, which must be in world coordinates)."""
    files: list[Path] = []
    for item in inputs:
        if item.is_file():
            files.append(item)
            continue
        if not item.is_dir():
            raise InputError(f"{item}: no such file or folder")
        folder = item
        if (item / "run.json").is_file():
            outputs = (read_run_settings(item) or {}).get("outputs")
            if not isinstance(outputs, dict):
                raise InputError(f"{item / 'run.json'}: unreadable run record")
            if not outputs.get("ply"):
                raise InputError(f"{item}: the run wrote no point clouds; run it with --ply --ply-frame world")
            if outputs.get("ply_frame", "camera") != "world":
                raise InputError(f"{item}: its point clouds are in camera coordinates, one frame each; "
                                 "run it with --ply --ply-frame world to fuse them")
            folder = item / "ply"
        found = sorted(p for p in folder.glob("*.ply") if not p.name.startswith("."))
        if not found:
            raise InputError(f"{folder}: no .ply files")
        files += found
    return files


@click.command("fuse")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--out", "out_path", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Output .ply file.")
@click.option("--voxel", type=click.FloatRange(min=0, min_open=True), default=0.02, show_default=True,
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
