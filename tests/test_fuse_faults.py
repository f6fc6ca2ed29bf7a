"""``tcstereo fuse`` and ``read_ply`` on what they must refuse or word exactly: colours that are
not uchar, doubles beyond float32, a tiny voxel, empty clouds, links to a camera run's clouds,
runs in different worlds, and one input frame from two runs."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tcstereo_cli.cli.main import cli
from tcstereo_cli.errors import InputError
from tcstereo_cli.io.disparity import read_ply, write_ply


def _run(*args: object):
    """The CLI's result, and the Python warnings it raised (none may leak past the one-line errors)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = CliRunner().invoke(cli, [str(a) for a in args])
    return result, [str(w.message) for w in caught]


def _error_line(result) -> str:
    """The whole output of a refused command, which must be one ``Error:`` line (exit 1)."""
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1, result.output
    return result.output.strip()


def _ply(path: Path, fields: list[tuple[str, str, str]], values: list[tuple]) -> Path:
    """A binary little-endian PLY of ``values`` with ``fields`` ``(name, PLY type, numpy type)``."""
    rec = np.array(values, dtype=[(name, dt) for name, _, dt in fields])
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(rec)}\n"
              + "".join(f"property {ply_type} {name}\n" for name, ply_type, _ in fields) + "end_header\n")
    path.write_bytes(header.encode() + rec.tobytes())
    return path


_XYZ_F4 = [(a, "float", "<f4") for a in "xyz"]
_XYZ_F8 = [(a, "double", "<f8") for a in "xyz"]


@pytest.mark.parametrize("ply_type, dt, value", [("float", "<f4", 0.5), ("double", "<f8", 300.0)])
def test_read_ply_refuses_colours_that_are_not_uchar(tmp_path: Path, ply_type: str, dt: str, value: float) -> None:
    """Float colours were cast to uint8: 0..1 colours became black (0.5 -> 0), 300 wrapped to 44."""
    colour = [(c, ply_type, dt) for c in ("red", "green", "blue")]
    path = _ply(tmp_path / "c.ply", _XYZ_F4 + colour, [(0.0, 0.0, 1.0, value, value, value)])
    with pytest.raises(InputError) as err:
        read_ply(path)
    assert str(err.value) == f"{path} line 7: the colour 'red' is {ply_type}; only uchar colours (0 to 255) are read"
    result, caught = _run("fuse", path, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert _error_line(result) == f"Error: {err.value}" and caught == []
    assert not (tmp_path / "x.ply").exists()


def test_read_ply_refuses_a_double_beyond_float32_and_keeps_nan_and_inf(tmp_path: Path) -> None:
    """A finite double 1e39 became inf with a RuntimeWarning, and fuse then called it "not a
    finite number". NaN and inf in the file stay NaN and inf (fuse leaves them out, with a note)."""
    path = _ply(tmp_path / "far.ply", _XYZ_F8, [(0.1, 0.0, 1.0), (0.2, 0.0, 1e39), (0.3, -1e40, 1.0)])
    with pytest.raises(InputError) as err:
        read_ply(path)
    assert str(err.value) == (f"{path}: vertex 2 of 3 has z = 1e+39, beyond the range of float32 (+-3.4e+38) "
                              "the clouds are read in")
    result, caught = _run("fuse", path, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert _error_line(result) == f"Error: {err.value}" and caught == []
    odd = _ply(tmp_path / "odd.ply", _XYZ_F8, [(0.1, 0.0, 1.0), (np.inf, 0.0, 1.0), (0.0, np.nan, 1.0)])
    points, _ = read_ply(odd)
    assert points.dtype == np.float32 and np.isinf(points[1, 0]) and np.isnan(points[2, 1])
    result, caught = _run("fuse", odd, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert result.exit_code == 0 and caught == [], result.output
    assert "warning: 2 points left out: they have a coordinate that is not a finite number" in result.output


def test_fuse_with_a_tiny_voxel_warns_nothing_and_says_how_far_its_grid_reaches(tmp_path: Path) -> None:
    """--voxel 1e-310 raised "RuntimeWarning: overflow encountered in divide", and the grid's
    reach, 2^20 * 1e-310 m, was printed "farther than 0.0 m"."""
    cloud = write_ply(tmp_path / "a.ply", np.array([[0.0, 0.0, 1.0]], dtype=np.float32))
    result, caught = _run("fuse", cloud, "-o", tmp_path / "x.ply", "--min-frames", 1, "--voxel", "1e-310", "-q")
    assert caught == []
    assert _error_line(result) == ("Error: every point of the 1 cloud lies farther than 1.04858e-304 m from the origin "
                                   "along an axis, beyond the voxel grid (2^20 voxels of 1e-310 m); a larger --voxel "
                                   "reaches farther")


def test_fuse_says_a_cloud_holds_no_points_in_words_that_agree(tmp_path: Path) -> None:
    """"the 1 cloud hold no point with finite coordinates", also for a cloud of no vertex at all."""
    empty = write_ply(tmp_path / "empty.ply", np.zeros((0, 3), dtype=np.float32))
    result, _ = _run("fuse", empty, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert _error_line(result) == "Error: the 1 cloud holds no points"
    also = write_ply(tmp_path / "also.ply", np.zeros((0, 3), dtype=np.float32))
    result, _ = _run("fuse", empty, also, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert _error_line(result) == "Error: the 2 clouds hold no points"
    nan = write_ply(tmp_path / "nan.ply", np.full((2, 3), np.nan, dtype=np.float32))
    result, _ = _run("fuse", nan, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert _error_line(result) == "Error: the 1 cloud holds no point with finite coordinates"


def _sgbm_run(seq, out: Path, *options: object) -> Path:
    """``out``: a sgbm run of the generated 4-frame sequence with point clouds (``options`` added)."""
    result, _ = _run("run", seq.left, seq.right, "-o", out, "--calib", seq.calib, "--method", "sgbm", "--max-disp",
                     "16", "--no-video", "-q", "--ply", *options)
    assert result.exit_code == 0, result.output
    return out


def _world_run(seq, out: Path, *options: object) -> Path:
    return _sgbm_run(seq, out, "--poses", seq.poses_tum, "--ply-frame", "world", *options)


def test_fuse_refuses_links_to_the_clouds_of_a_camera_run(stereo_sequence, tmp_path: Path) -> None:
    """A link to a cloud file of a camera-coordinate run was taken as a cloud of no run (the run
    was looked for in the link's folder), and so was a folder of such links."""
    run = _sgbm_run(stereo_sequence, tmp_path / "camera")
    links = tmp_path / "links"
    links.mkdir()
    for k in range(2):
        (links / f"c{k}.ply").symlink_to(run / "ply" / f"{k:06d}.ply")
    for inputs in [(links / "c0.ply", links / "c1.ply"), (links,)]:
        result, _ = _run("fuse", *inputs, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
        assert _error_line(result) == (f"Error: {links / 'c0.ply'}: the point clouds of the run {run} are in camera "
                                       "coordinates, one frame each; run it with --ply --ply-frame world to fuse them")
    assert not (tmp_path / "x.ply").exists()
    # a copy is a cloud of no run, like any other's
    shutil.copy(run / "ply" / "000000.ply", tmp_path / "copy.ply")
    result, _ = _run("fuse", tmp_path / "copy.ply", "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert result.exit_code == 0, result.output


def _with_poses(run: Path, to: Path, poses: dict, start: int | None = None) -> Path:
    """A copy of ``run`` at ``to`` whose run.json records ``poses`` (and ``start``) instead."""
    shutil.copytree(run, to, symlinks=True)
    doc = json.loads((to / "run.json").read_text())
    doc["settings"]["poses"] = poses
    if start is not None:
        doc["settings"]["frames"]["start"] = start
    (to / "run.json").write_text(json.dumps(doc))
    return to


_WORLDS = "clouds of two worlds cannot be fused (runs of one pose file share its world; a --poses auto run's is " \
          "its own first frame)"
_NO_SHARED_FRAME = ("clouds of two worlds cannot be fused, and no input frame that both runs ran places one in the other "
                    "(--poses auto runs of one input fuse when their frames overlap)")


def test_fuse_refuses_runs_whose_clouds_are_in_different_worlds(stereo_sequence, tmp_path: Path) -> None:
    """Runs whose worlds differ were fused as one: --poses auto runs from other first frames, an
    auto run with a pose-file run, runs of two pose files. Runs of disjoint frames with one pose
    file (at two paths) still fuse."""
    seq = stereo_sequence
    head = _world_run(seq, tmp_path / "head", "--end", 2)
    tail = _world_run(seq, tmp_path / "tail", "--start", 2)
    poses_file = json.loads((head / "run.json").read_text())["settings"]["poses"]
    auto = {"source": "auto", "estimator": {}}
    auto_head = _with_poses(head, tmp_path / "auto_head", auto)
    auto_tail = _with_poses(tail, tmp_path / "auto_tail", auto, start=2)
    other = tmp_path / "other_poses.txt"
    other.write_text(Path(seq.poses_tum).read_text().replace(" 0.04", " 0.05"))
    sha = poses_file["sha256"]
    other_tail = _with_poses(tail, tmp_path / "other_tail",
                             {**poses_file, "path": str(other), "sha256": "0" * 64})
    left = Path(seq.left).resolve()
    said_file = f"that of the pose file {Path(seq.poses_tum).resolve()} (sha256 {sha[:12]}...)"
    refusals = {
        (auto_head, auto_tail): f"{auto_tail}: the world of its clouds is its own first frame (--poses auto), frame 2 "
                                f"of {left}, and the world of {auto_head} is its own first frame (--poses auto), "
                                f"frame 0 of {left}",
        (head, auto_tail): f"{auto_tail}: the world of its clouds is its own first frame (--poses auto), frame 2 of "
                           f"{left}, and the world of {head} is {said_file}",
        (auto_head, tail): f"{tail}: the world of its clouds is {said_file}, and the world of {auto_head} is its own "
                           f"first frame (--poses auto), frame 0 of {left}",
        (head, other_tail): f"{other_tail}: the world of its clouds is that of the pose file {other} (sha256 "
                            f"000000000000...), and the world of {head} is {said_file}",
    }
    for inputs, message in refusals.items():
        # two --poses auto runs of one input that share no frame (test_fuse_auto_runs: those that do fuse)
        worlds = _NO_SHARED_FRAME if inputs == (auto_head, auto_tail) else _WORLDS
        result, _ = _run("fuse", *inputs, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
        assert _error_line(result) == f"Error: {message}; {worlds}", inputs
        # a file of a run is held to it as the run is, and named by it
        result, _ = _run("fuse", inputs[0], inputs[1] / "ply" / "000003.ply", "-o", tmp_path / "x.ply",
                         "--min-frames", 1, "-q")
        assert _error_line(result) == f"Error: {message}; {worlds}", inputs
    assert not (tmp_path / "x.ply").exists()
    moved = tmp_path / "moved_poses.txt"
    shutil.copy(seq.poses_tum, moved)  # the same poses at another path: the same world
    moved_tail = _with_poses(tail, tmp_path / "moved_tail", {**poses_file, "path": str(moved)})
    result, _ = _run("fuse", head, moved_tail, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert result.exit_code == 0 and result.output.startswith("4 clouds,"), result.output


def test_fuse_refuses_one_input_frame_from_two_runs(stereo_sequence, tmp_path: Path) -> None:
    """`fuse R R2` with R2 the same input from --start 2 fused frames 2 and 3 twice: each counted as
    two clouds for --min-frames (a voxel one frame saw passed --min-frames 2) and weighed twice."""
    seq = stereo_sequence
    full = _world_run(seq, tmp_path / "full")
    tail = _world_run(seq, tmp_path / "tail", "--start", 2)
    result, _ = _run("fuse", full, tail, "-o", tmp_path / "x.ply", "-q")
    assert _error_line(result) == (f"Error: {tail / 'ply' / '000002.ply'}: input frame 2 (000002.png) is in both "
                                   f"{full} (000002.ply) and {tail}; each input frame can be fused only once: leave "
                                   "one run out, or fuse runs of other frames (--start, --end, --stride)")
    # through a link to one of its clouds, and a folder of links
    (tmp_path / "f3.ply").symlink_to(tail / "ply" / "000003.ply")
    result, _ = _run("fuse", full, tmp_path / "f3.ply", "-o", tmp_path / "x.ply", "-q")
    assert _error_line(result).startswith(f"Error: {tmp_path / 'f3.ply'}: input frame 3 (000003.png) is in both {full} "
                                          f"(000003.ply) and {tail.resolve()}; ")
    assert not (tmp_path / "x.ply").exists()
    head = _world_run(seq, tmp_path / "head", "--end", 2)
    result, _ = _run("fuse", head, tail, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert result.exit_code == 0 and result.output.startswith("4 clouds,"), result.output
