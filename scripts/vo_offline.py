"""`--poses auto`'s estimator alone, on a generated sequence and a stored disparity: docs/poses_auto.md.

Runs `VisualOdometry` frame to frame as the pipeline does (previous left and right image, the
previous frame's disparity, current left and right image), chains the motions with
`OnlineTrajectory` and scores them against the sequence's true poses. No network runs, so
estimator options can be compared in seconds:

    python scripts/vo_offline.py SEQ                       # ground-truth disparity, SEQ/disp
    python scripts/vo_offline.py SEQ --disp RUN/disp       # a run's disparity (tcstereo run --format npy)
    python scripts/vo_offline.py SEQ --disp RUN/disp --mask-dynamic --per-frame
    python scripts/vo_offline.py SEQ --set corner_quality=0.001 --set min_corner_distance_px=5

`--mask-dynamic` invalidates the previous disparity on the pixels of independently moving
objects (SEQ/dynamic, written by `tcstereo synth`), so no track there is lifted: an oracle
that shows what the moving objects cost.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import cv2
import numpy as np

from tcstereo_cli.geometry.pose import invert_pose, rotation_angle_deg
from tcstereo_cli.geometry.visual_odometry import OnlineTrajectory, VisualOdometry, VOConfig
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.frames import read_rgb
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.trajectory_metrics import relative_pose_error


def vo_config(settings: list[str]) -> VOConfig:
    """`VOConfig` with `field=value` overrides, each value parsed as the field's default type."""
    cfg = VOConfig()
    types = {f.name: type(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    changes: dict[str, object] = {}
    for item in settings:
        name, _, value = item.partition("=")
        if name not in types or types[name] not in (bool, int, float, str):
            raise SystemExit(f"--set {item}: not a VOConfig field of type bool/int/float/str")
        kind = types[name]
        changes[name] = value.lower() in ("1", "true", "yes") if kind is bool else kind(value)
    return dataclasses.replace(cfg, **changes)


def main(argv: list[str] | None = None) -> dict[str, object]:
    """Run the estimator over the sequence and print the trajectory error; returns the RPE
    (`trajectory_metrics.relative_pose_error`) with the fallback count under `"fallbacks"`."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seq", type=Path, help="a folder written by tcstereo synth")
    ap.add_argument("--disp", type=Path, help="folder of NNNNNN.npy disparities (default: SEQ/disp)")
    ap.add_argument("--mask-dynamic", action="store_true", help="no tracks on moving objects (oracle)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a VOConfig override")
    ap.add_argument("--per-frame", action="store_true", help="print each frame's motion error")
    args = ap.parse_args(argv)

    seq, disp_dir = args.seq, args.disp or args.seq / "disp"
    calib = read_calibration(seq / "calib.json")
    ref = read_poses(seq / "poses_tum.txt").T_world_cam
    lefts, rights = sorted((seq / "left").glob("*.png")), sorted((seq / "right").glob("*.png"))
    vo, traj = VisualOdometry(vo_config(args.set)), OnlineTrajectory()
    cv2.setNumThreads(1)  # as the pipeline runs it
    prev: tuple[np.ndarray, np.ndarray] | None = None
    for i, (lp, rp) in enumerate(zip(lefts, rights)):
        cur = (read_rgb(lp), read_rgb(rp))
        if prev is None:
            traj.update(None, i)
        else:
            disp = np.load(disp_dir / f"{i - 1:06d}.npy")
            if args.mask_dynamic:
                disp = np.where(cv2.imread(str(seq / "dynamic" / f"{i - 1:06d}.png"), 0) > 0, 0.0, disp)
            est = vo.estimate(prev[0], disp, cur[0], calib, prev[1], cur[1])
            traj.update(est, i)
            if args.per_frame:
                T_true = invert_pose(ref[i]) @ ref[i - 1]  # T_cur_prev
                err = invert_pose(T_true) @ est.T_cur_prev
                print(f"frame {i:3d}: step {1000 * np.linalg.norm(T_true[:3, 3]):6.1f} mm, error "
                      f"{1000 * np.linalg.norm(err[:3, 3]):5.1f} mm {rotation_angle_deg(err[:3, :3]):.3f} deg, "
                      f"{est.n_inliers}/{est.n_lifted} inliers, {est.method if est.ok else 'failed: ' + est.reason}")
        prev = cur
    rpe = relative_pose_error(traj.as_array(), ref[: len(traj.poses)], 1)
    print(f"{seq.name}: RPE {rpe['trans_pct']:.2f} % {rpe['rot_deg_per_m']:.3f} deg/m over {rpe['distance_m']:.2f} m, "
          f"{len(traj.failures)} fallbacks, {len(traj.direct_frames)} by direct alignment")
    return {**rpe, "fallbacks": len(traj.failures)}


if __name__ == "__main__":
    main()
