"""How far each frame's true motion departs from the motion of the frame before (a
constant-velocity prediction), per frame, in millimetres: what a motion prior in --poses auto
could at best be right to.

    python scripts/constant_velocity_gap.py runs/vo_many/hard-9707 [more sequence folders]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tcstereo_cli.geometry.pose import invert_pose
from tcstereo_cli.io.poses import read_poses


def main(folders: list[str]) -> None:
    for folder in folders:
        T = read_poses(Path(folder) / "poses_tum.txt").T_world_cam
        step = [invert_pose(T[k]) @ T[k - 1] for k in range(1, len(T))]  # T_cur_prev of frames 1..N-1
        gap = [1000 * np.linalg.norm((invert_pose(step[k]) @ step[k - 1])[:3, 3]) for k in range(1, len(step))]
        size = [1000 * np.linalg.norm(s[:3, 3]) for s in step[1:]]
        print(f"{Path(folder).name}: frames 2-{len(T) - 1}, departure from constant velocity {min(gap):.1f}-{max(gap):.1f} mm "
              f"(median {np.median(gap):.1f}) on steps of {min(size):.0f}-{max(size):.0f} mm")


if __name__ == "__main__":
    main(sys.argv[1:])
