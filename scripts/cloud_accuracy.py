"""How close a fused point cloud lies to the true surface: `tcstereo fuse` of a run against ground truth.

    python scripts/cloud_accuracy.py RUN [RUN ...] --gt SEQ [--voxel 0.02] [--min-frames 2] [--within 0.05]

Each RUN is a `tcstereo run` folder made with `--ply --ply-frame world` and the sequence's own
pose file (`--poses SEQ/poses_tum.txt`), so that its world is the ground truth's. Its clouds are
fused as `tcstereo fuse` does; the reference is the ground-truth disparity of the same frames
(SEQ/disp, SEQ/calib.json, SEQ/poses_tum.txt), lifted to world points and fused on a grid a
quarter of the voxel. Printed per run, side by side:

* accuracy: distance from each fused point to the nearest reference point (median, 90th
  percentile) and the share within `--within` metres;
* completeness: the share of reference points with a fused point within `--within`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from tcstereo_cli.cloud_fusion import VoxelFusion
from tcstereo_cli.geometry.camera import depth_from_disparity, unproject
from tcstereo_cli.geometry.pose import transform_points
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.disparity import list_frame_files, read_disparity, read_ply
from tcstereo_cli.io.poses import read_poses


def reference_cloud(seq: Path, frames: list[int], voxel_m: float) -> np.ndarray:
    """``[M, 3]`` world points of the ground-truth disparity of ``frames``, fused at ``voxel_m``."""
    calib = read_calibration(seq / "calib.json")
    poses = read_poses(seq / "poses_tum.txt").T_world_cam
    disp_files = list_frame_files(seq / "disp")
    fusion = VoxelFusion(voxel_m)
    for i in frames:
        depth = depth_from_disparity(read_disparity(disp_files[i]), calib)
        pts = unproject(depth, calib.K)[depth > 0]
        fusion.add(transform_points(poses[i], pts))
    return fusion.result(1).points


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--gt", type=Path, required=True, help="the sequence folder (tcstereo synth)")
    ap.add_argument("--voxel", type=float, default=0.02)
    ap.add_argument("--min-frames", type=int, default=2)
    ap.add_argument("--within", type=float, default=0.05)
    args = ap.parse_args()

    clouds = {run: sorted((run / "ply").glob("*.ply")) for run in args.runs}
    frames = sorted({int(p.stem) for files in clouds.values() for p in files})
    ref = reference_cloud(args.gt, frames, args.voxel / 4)
    ref_tree = cKDTree(ref)
    print(f"reference: {len(ref)} points from the ground truth of {len(frames)} frames; "
          f"fused at {args.voxel:g} m, kept where {args.min_frames} clouds reached")
    print(f"{'run':40s} {'points':>8s} {'median cm':>10s} {'p90 cm':>8s} {'within':>7s} {'complete':>9s}")
    for run, files in clouds.items():
        fusion = VoxelFusion(args.voxel)
        for path in files:
            fusion.add(*read_ply(path))
        pts = fusion.result(args.min_frames).points.astype(np.float64)
        dist, _ = ref_tree.query(pts)
        back, _ = cKDTree(pts).query(ref)
        print(f"{str(run):40s} {len(pts):8d} {100 * np.median(dist):10.2f} {100 * np.percentile(dist, 90):8.2f} "
              f"{np.mean(dist <= args.within):7.1%} {np.mean(back <= args.within):9.1%}")


if __name__ == "__main__":
    main()
