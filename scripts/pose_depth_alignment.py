"""How far frame-to-frame motion estimates are off, per frame: the photometric alignment
of ``--poses auto`` against a 3-D alignment of two depth maps.

For each frame ``k`` of a generated sequence it prints the error, against the true
relative motion, of

* ``direct``: :func:`~tcstereo_cli.geometry.direct_alignment.align_direct` (frame
  ``k - 1``'s pixels of high gradient, lifted with frame ``k - 1``'s disparity);
* ``depth ICP``: point-to-plane ICP of frame ``k - 1``'s depth map onto frame ``k``'s
  (projective association, Huber weights on ``residual / z^2``), started from the
  ``direct`` estimate. Unlike the photometric alignment it uses the depth of the
  texture-less surfaces, but it needs frame ``k``'s depth too.

The disparities are the ground truth (``--disp gt``) or a prediction folder of ``.npy``
files (``tcstereo run ... --format npy``):

    python scripts/pose_depth_alignment.py SEQ --disp gt --frames 14-19
    python scripts/pose_depth_alignment.py SEQ --disp OUT/disp --frames 14-19

A study script: the pipeline does not run the ICP (see docs/poses_auto.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np

from tcstereo_cli.geometry.camera import StereoCalibration, depth_from_disparity, unproject
from tcstereo_cli.geometry.direct_alignment import MIN_DISPARITY_PX, _se3_exp, align_direct
from tcstereo_cli.geometry.pose import invert_pose, relative_pose, rotation_angle_deg
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.poses import read_poses


def _normals(P: np.ndarray) -> np.ndarray:
    """``[H, W, 3]`` unit normals of an organised point map (central differences)."""
    dx, dy = np.zeros_like(P), np.zeros_like(P)
    dx[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dy[1:-1] = P[2:] - P[:-2]
    n = np.cross(dx, dy)
    return n / (np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12)


def depth_icp(
    disp_prev: np.ndarray, disp_cur: np.ndarray, calib: StereoCalibration, T: np.ndarray,
    iterations: int = 20, stride: int = 4,
) -> np.ndarray:
    """``T_cur_prev`` ``[4, 4]`` refined from ``T`` by point-to-plane ICP of two ``[H, W]``
    disparity maps (pixels, 0 = invalid)."""
    K = calib.K
    ok_prev, ok_cur = disp_prev > MIN_DISPARITY_PX, disp_cur > MIN_DISPARITY_PX
    P_prev = unproject(depth_from_disparity(np.where(ok_prev, disp_prev, 0.0), calib), K)
    P_cur = unproject(depth_from_disparity(np.where(ok_cur, disp_cur, 0.0), calib), K)
    N_cur = _normals(P_cur)
    src = P_prev[::stride, ::stride][ok_prev[::stride, ::stride]]
    h, w = disp_cur.shape
    for _ in range(iterations):
        q = src @ T[:3, :3].T + T[:3, 3]
        z = np.maximum(q[:, 2], 1e-6)
        u = np.round(q[:, 0] / z * K[0, 0] + K[0, 2]).astype(int)
        v = np.round(q[:, 1] / z * K[1, 1] + K[1, 2]).astype(int)
        ok = (q[:, 2] > 0.1) & (u >= 1) & (u < w - 1) & (v >= 1) & (v < h - 1)
        ok[ok] &= ok_cur[v[ok], u[ok]]
        q, u, v = q[ok], u[ok], v[ok]
        target, n = P_cur[v, u], N_cur[v, u]
        r = np.sum((q - target) * n, axis=1)
        rz = r / target[:, 2] ** 2  # depth noise grows with z^2
        s = 1.4826 * np.median(np.abs(rz)) + 1e-9
        keep = np.abs(rz) < 5 * s
        weight = (np.minimum(1.0, 2 * s / np.maximum(np.abs(rz), 1e-12)) / target[:, 2] ** 4)[keep]
        J = np.concatenate([np.cross(q, n), n], axis=1)[keep]
        step = -np.linalg.solve((J * weight[:, None]).T @ J + 1e-9 * np.eye(6), (J * weight[:, None]).T @ r[keep])
        T = _se3_exp(step) @ T
        if np.linalg.norm(step) < 1e-7:
            break
    return T


def motion_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """``(mm, deg)`` between two ``[4, 4]`` relative motions."""
    E = invert_pose(T_true) @ T_est
    return 1000.0 * float(np.linalg.norm(E[:3, 3])), rotation_angle_deg(E[:3, :3])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequence", type=Path, help="a generated sequence folder (tcstereo synth / bench data)")
    parser.add_argument("--disp", default="gt", help="'gt' or a folder of predicted NNNNNN.npy disparities")
    parser.add_argument("--frames", default="1-19", help="first-last current frame, inclusive")
    args = parser.parse_args()
    seq = args.sequence
    calib = read_calibration(seq / "calib.json")
    poses = read_poses(seq / "poses_tum.txt").T_world_cam
    disp_dir = seq / "disp" if args.disp == "gt" else Path(args.disp)
    gray = lambda view, i: cv2.cvtColor(iio.imread(seq / view / f"{i:06d}.png"), cv2.COLOR_RGB2GRAY)
    disp = lambda i: np.load(disp_dir / f"{i:06d}.npy").astype(np.float32)
    first, last = (int(v) for v in args.frames.split("-"))
    print(f"disparity: {args.disp}")
    print("| frame | direct mm | direct deg | depth ICP mm | depth ICP deg |")
    print("|---|---|---|---|---|")
    for k in range(max(first, 1), last + 1):
        T_true = relative_pose(poses[k - 1], poses[k])
        direct = align_direct(gray("left", k - 1), disp(k - 1), gray("left", k), calib,
                              gray("right", k), gray("right", k - 1)).T_cur_prev
        icp = depth_icp(disp(k - 1), disp(k), calib, direct)
        (dm, dd), (im, idg) = motion_error(direct, T_true), motion_error(icp, T_true)
        print(f"| {k} | {dm:.1f} | {dd:.3f} | {im:.1f} | {idg:.3f} |")


if __name__ == "__main__":
    main()
