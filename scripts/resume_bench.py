"""What a ``--resume`` of a temporal run costs to start, replaying against going on from the resume point,
and what saving the resume point costs a run.

1. A run of ``--frames`` generated frames (``--size``, a textured plane the rig moves past, with its
   poses, so the network runs temporally) with a tiny randomly initialised network is stopped by
   Ctrl-C after frame ``--stop - 1``; its folder is copied, and the copy's resume point removed (a run
   of an earlier tcstereo leaves none). ``--resume`` of each is timed until its first new frame is
   written (the method built, the record and frames checked, the state replayed or restored, one
   frame run), ``--repeats`` times; the medians are printed.
2. The shipped weights (``fast``) run two ``--save-size`` frames; the resume point of the state
   after the second is saved ``--save-repeats`` times (``save_state`` and the atomic ``torch.save``,
   what each save costs the run), alone and with the state of ``--poses auto`` (the previous frame's
   images and disparity, a trajectory of 10,000 poses); the median is printed beside the time of
   the frame.

    python scripts/resume_bench.py
    python scripts/resume_bench.py --frames 40 --stop 30 --size 96x72 --save-size 640x480
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.geometry.visual_odometry import PoseEstimate
from tcstereo_cli.io.poses import Trajectory
from tcstereo_cli.methods.tcstereo import create
from tcstereo_cli.model.config import ModelConfig
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.model.weights import save_checkpoint
from tcstereo_cli.pipeline import RunConfig, run_sequence
from tcstereo_cli.resume_point import ResumePoint, save_resume_point
from tcstereo_cli.run_folder import RESUME_POINT
from tcstereo_cli.run_poses import OnlinePoses

#: a network small enough to run many frames on a CPU (the channels of the tests' tiny network)
TINY = dict(hidden_dims=(16, 16, 16), encoder_dims=(16, 16, 16), feature_dim=32, motion_dim=16, grad_context_dim=8,
            completion_dim=8)
SHIFT_PX, DISPARITY_PX, FX, BASELINE_M = 2, 5, 50.0, 0.1


def _size(text: str) -> tuple[int, int]:
    """``"WxH"`` as ``(H, W)``."""
    w, h = (int(v) for v in text.lower().split("x"))
    return h, w


def _views(texture: np.ndarray, k: int, size_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Frame ``k``'s ``[H, W, 3]`` uint8 views of a plane at :data:`DISPARITY_PX` the rig moves past."""
    h, w = size_hw
    o = SHIFT_PX * k
    return (np.ascontiguousarray(texture[:h, o:o + w]),
            np.ascontiguousarray(texture[:h, o + DISPARITY_PX:o + DISPARITY_PX + w]))


def _sequence(root: Path, n: int, size_hw: tuple[int, int]) -> tuple[StereoCalibration, Trajectory]:
    """Write ``n`` frames to ``root/left``, ``root/right``; their calibration and poses."""
    h, w = size_hw
    texture = np.random.default_rng(0).integers(0, 256, (h, w + DISPARITY_PX + SHIFT_PX * n, 3), dtype=np.uint8)
    for side in ("left", "right"):
        (root / side).mkdir(parents=True)
    for k in range(n):
        for side, view in zip(("left", "right"), _views(texture, k, size_hw)):
            cv2.imwrite(str(root / side / f"{k:06d}.png"), cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n) * SHIFT_PX * BASELINE_M / DISPARITY_PX  # the depth's worth of 2 px a frame
    calib = StereoCalibration(FX, FX, (w - 1) / 2, (h - 1) / 2, BASELINE_M)
    return calib, Trajectory(T, np.arange(n) * 0.1)


class _Stop(Exception):
    """Raised from the progress callback at the first new frame of a timed resume."""


def _first_frame_s(config: RunConfig) -> float:
    """Seconds from the start of ``run_sequence(config)`` until its first frame is written (then stopped)."""
    start = time.perf_counter()
    seen: list[float] = []

    def progress(phase: str, done: int, total: int) -> None:
        if phase == "frames":
            seen.append(time.perf_counter() - start)
            raise _Stop

    try:
        run_sequence(config, progress=progress)
    except _Stop:
        pass
    return seen[0]


def resume_start(n: int, stop: int, size_hw: tuple[int, int], repeats: int, root: Path) -> tuple[float, float]:
    """Median seconds until the first new frame of ``--resume``: ``(replaying, from the resume point)``."""
    calib, traj = _sequence(root / "seq", n, size_hw)
    torch.manual_seed(0)
    weights = root / "tiny.pt"
    save_checkpoint(weights, TCStereo(ModelConfig(**TINY)), preset="tiny-test")

    def config(out: Path, resume: bool) -> RunConfig:
        return RunConfig(left=root / "seq" / "left", right=root / "seq" / "right", out_dir=out, calib=calib,
                         trajectory=traj, method="tcstereo", video=False, resume=resume,
                         method_options={"weights": weights, "iters": 1, "precision": "fp32", "device": "cpu",
                                         "net_scale": 1})

    def stop_at(phase: str, done: int, total: int) -> None:
        if phase == "frames" and done == stop:
            raise KeyboardInterrupt

    replay, point = [], []
    for r in range(repeats):
        out, bare = root / f"out{r}", root / f"bare{r}"
        try:
            run_sequence(config(out, False), progress=stop_at)
        except KeyboardInterrupt:
            pass
        shutil.copytree(out, bare)
        (bare / RESUME_POINT).unlink()
        replay.append(_first_frame_s(config(bare, True)))
        point.append(_first_frame_s(config(out, True)))
    return statistics.median(replay), statistics.median(point)


def _online_state(left: np.ndarray, right: np.ndarray, disp: np.ndarray, calib: StereoCalibration,
                  n_poses: int) -> dict[str, Any]:
    """``OnlinePoses.to_dict()`` after ``n_poses`` frames, the last ``(left, right, disp)``."""
    online = OnlinePoses(calib)
    step = np.eye(4)
    step[0, 3] = -0.01
    online.trajectory.update(None, 0)
    for k in range(1, n_poses):
        online.trajectory.update(PoseEstimate(step, 100, 90, 80, 0.3, True), k)
    online.observe(left, right, disp)
    return online.to_dict()


def save_cost(size_hw: tuple[int, int], repeats: int, root: Path) -> dict[str, Any]:
    """The shipped network's frame time at ``size_hw`` and the median time and size of saving its resume
    point, alone and with a ``--poses auto`` state."""
    method = create()
    h, w = size_hw
    texture = np.random.default_rng(1).integers(0, 256, (h, w + DISPARITY_PX + SHIFT_PX * 2, 3), dtype=np.uint8)
    calib = StereoCalibration(500.0, 500.0, (w - 1) / 2, (h - 1) / 2, BASELINE_M)
    state, frame_ms, disp = method.init_state(), 0.0, None
    for k in range(2):
        left, right = _views(texture, k, size_hw)
        T = np.eye(4)
        T[0, 3] = 0.01 * k
        start = time.perf_counter()
        out, state = method.step(left, right, state, calib, T)
        frame_ms, disp = 1000.0 * (time.perf_counter() - start), out.disparity
    online = _online_state(left, right, disp, calib, 10_000)
    path = root / RESUME_POINT
    figures: dict[str, Any] = {"frame_ms": frame_ms, "device": method.describe()["device"],
                               "precision": method.describe()["precision"]}
    for name, poses in (("alone", None), ("auto", online)):
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            point = ResumePoint(frame=1, position=1, settings_sha256="", record_sha256="",
                                method=method.save_state(state), online=poses, pose_check=None, dropped=None,
                                png_peak=(0.0, -1))
            save_resume_point(path, point)
            times.append(1000.0 * (time.perf_counter() - start))
        figures[name] = (statistics.median(times), path.stat().st_size / 1e6)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="frames of the run resumed")
    parser.add_argument("--stop", type=int, default=30, help="frames it finished before Ctrl-C")
    parser.add_argument("--size", default="96x72", help="WxH of its frames")
    parser.add_argument("--repeats", type=int, default=3, help="resumes timed, each way")
    parser.add_argument("--save-size", default="640x480", help="WxH of the frames of the shipped network's state")
    parser.add_argument("--save-repeats", type=int, default=10, help="saves timed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        replay, point = resume_start(args.frames, args.stop, _size(args.size), args.repeats, Path(tmp) / "resume")
        saves = save_cost(_size(args.save_size), args.save_repeats, Path(tmp))
    print(f"--resume of a {args.frames}-frame run stopped after {args.stop} frames (tiny network, {args.size}, cpu, "
          f"fp32): seconds until the first new frame, median of {args.repeats}")
    print(f"  replaying from frame 0: {replay:.2f} s    from the resume point: {point:.2f} s")
    (alone_ms, alone_mb), (auto_ms, auto_mb) = saves["alone"], saves["auto"]
    print(f"saving the resume point, shipped fast network at {args.save_size} ({saves['device']}, "
          f"{saves['precision']}), median of {args.save_repeats}")
    print(f"  {alone_ms:.1f} ms ({alone_mb:.1f} MB); with --poses auto (10,000 poses) {auto_ms:.1f} ms "
          f"({auto_mb:.1f} MB)    a frame: {saves['frame_ms']:.0f} ms")


if __name__ == "__main__":
    main()
