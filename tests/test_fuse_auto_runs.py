"""``tcstereo fuse`` of two ``--poses auto`` runs of one input from other first frames: each run's
world is the camera of its own first frame, so they were refused as clouds of two worlds, though
an input frame both ran places one world in the other (``T_a @ inv(T_b)`` of the poses both
estimated for it). Such runs are fused now: the later run's clouds moved into the first run's world,
its clouds of the frames the first holds left out (each input frame is fused once), each said in
a warning. Runs that share no frame are refused as before, in one line saying so.

The runs are sgbm runs of conftest's 4-frame sequence whose records say ``--poses auto``, with
clouds and estimated poses written here: rotations of 0 or 180 degrees and translations of
quarter metres, so that every transform is exact and the fused clouds compare exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from test_fuse_faults import _error_line, _run, _with_poses, _world_run

from tcstereo_cli.geometry.pose import invert_pose, transform_points
from tcstereo_cli.io.disparity import read_ply, write_ply

AUTO = {"source": "auto", "estimator": {}}


def _pose(k: int) -> np.ndarray:
    """Frame ``k``'s camera in the true world: turned 180 degrees about y at each frame, and moved."""
    T = np.diag([(-1.0) ** k, 1.0, (-1.0) ** k, 1.0])
    T[:3, 3] = [0.25 * k, -0.5 * k, 0.75 * k]
    return T


def _camera_points(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame ``k``'s cloud in its camera: a grid of points 2 m ahead, and their colours."""
    u, v = np.meshgrid(np.arange(8) * 0.125, np.arange(6) * 0.125 + 0.0625 * k)
    points = np.stack([u.ravel(), v.ravel(), np.full(u.size, 2.0)], axis=1)
    colors = np.full((len(points), 3), 40 * k + 10, np.uint8)
    return points, colors


def _tum_row(T: np.ndarray) -> str:
    """A TUM line of a pose turned 0 or 180 degrees about y (quaternion 0 0 0 1 or 0 1 0 0)."""
    quaternion = "0 0 0 1" if T[0, 0] > 0 else "0 1 0 0"
    return f"0 {float(T[0, 3])!r} {float(T[1, 3])!r} {float(T[2, 3])!r} {quaternion}\n"


def _auto_run(world_run: Path, to: Path, frames: range) -> Path:
    """A copy of ``world_run`` (a run of ``frames``) as the --poses auto run it could be: its clouds and
    poses_tum.txt in the world of its first frame's camera."""
    run = _with_poses(world_run, to, AUTO, start=frames.start)
    origin = invert_pose(_pose(frames.start))
    rows = "# timestamp tx ty tz qx qy qz qw  (T_world_cam)\n"
    for k in frames:
        points, colors = _camera_points(k)
        write_ply(run / "ply" / f"{k:06d}.ply", transform_points(origin @ _pose(k), points), colors)
        rows += _tum_row(origin @ _pose(k))
    (run / "poses_tum.txt").write_text(rows)
    return run


def test_auto_runs_that_share_frames_are_fused_in_one_world(stereo_sequence, tmp_path: Path) -> None:
    seq = stereo_sequence
    head = _auto_run(_world_run(seq, tmp_path / "w_head", "--end", 3), tmp_path / "head", range(0, 3))
    tail = _auto_run(_world_run(seq, tmp_path / "w_tail", "--start", 1), tmp_path / "tail", range(1, 4))
    # what they make: the four frames' clouds in the world of frame 0's camera, each frame once
    plain = tmp_path / "plain"
    plain.mkdir()
    for k in range(4):
        points, colors = _camera_points(k)
        write_ply(plain / f"{k}.ply", transform_points(_pose(k), points), colors)
    expected = tmp_path / "expected.ply"
    result, _ = _run("fuse", plain, "-o", expected, "--min-frames", 1, "-q")
    assert result.exit_code == 0, result.output
    out = tmp_path / "fused.ply"
    result, caught = _run("fuse", head, tail, "-o", out, "--min-frames", 1, "-q")
    assert result.exit_code == 0 and caught == [], result.output
    assert result.output.splitlines() == [
        f"warning: {tail}: its clouds, in the world of its own first frame (--poses auto), are moved into that of "
        f"{head} by the poses it and {head} estimated for input frame 1",
        f"warning: {tail}: its clouds of input frames 1, 2 are left out: {head} holds them too, and each input frame "
        "is fused once",
        f"4 clouds, 192 points -> 192 points (voxels of 0.02 m reached by at least 1 cloud): {out}",
    ]
    fused, want = read_ply(out), read_ply(expected)
    assert np.array_equal(fused[0], want[0]) and np.array_equal(fused[1], want[1])
    # the other way round: the head moved into the world of the tail's first frame
    result, _ = _run("fuse", tail, head, "-o", tmp_path / "other.ply", "--min-frames", 1, "-q")
    assert result.exit_code == 0 and result.output.startswith(f"warning: {head}: its clouds, in the world of"), \
        result.output
    points = read_ply(tmp_path / "other.ply")[0]
    assert np.array_equal(np.unique(points, axis=0),
                          np.unique(transform_points(invert_pose(_pose(1)), want[0]).astype(np.float32), axis=0))


def test_auto_runs_that_share_no_frame_or_lack_their_poses_are_refused(stereo_sequence, tmp_path: Path) -> None:
    seq = stereo_sequence
    head = _auto_run(_world_run(seq, tmp_path / "w_head", "--end", 2), tmp_path / "head", range(0, 2))
    tail = _auto_run(_world_run(seq, tmp_path / "w_tail", "--start", 2), tmp_path / "tail", range(2, 4))
    left = Path(seq.left).resolve()
    result, _ = _run("fuse", head, tail, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert _error_line(result) == (
        f"Error: {tail}: the world of its clouds is its own first frame (--poses auto), frame 2 of {left}, and the "
        f"world of {head} is its own first frame (--poses auto), frame 0 of {left}; clouds of two worlds cannot be "
        "fused, and no input frame that both runs ran places one in the other (--poses auto runs of one input fuse "
        "when their frames overlap)")
    over = _auto_run(_world_run(seq, tmp_path / "w_over", "--start", 1), tmp_path / "over", range(1, 4))
    (over / "poses_tum.txt").unlink()  # as a run stopped before it wrote them
    result, _ = _run("fuse", head, over, "-o", tmp_path / "x.ply", "--min-frames", 1, "-q")
    assert _error_line(result) == (
        f"Error: {over}: no poses_tum.txt, the poses it estimated, which place its clouds beside another run's (a "
        "--poses auto run writes them when it finishes: the same command with --resume finishes it)")
    assert not (tmp_path / "x.ply").exists()
