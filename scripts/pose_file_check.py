"""How the pose file check of `tcstereo run --poses FILE` does on generated sequences.

For each sequence (a folder written by `tcstereo synth`) and a stored disparity of it (a true-pose
run's `disp/*.npy`), feeds `PoseFileCheck` the first frames with the true camera-to-world poses and
with the same poses inverted (written world-to-camera by mistake), and prints whether each warned:

    python scripts/pose_file_check.py runs/vo_many/easy-9701:runs/vo_many/run-easy-9701-true/disp ...

The true file should pass, the inverted one warn.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tcstereo_cli.geometry.pose import invert_pose
from tcstereo_cli.geometry.pose_check import PoseFileCheck
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.frames import read_rgb
from tcstereo_cli.io.poses import read_poses


def check(seq: Path, disp_dir: Path, poses: np.ndarray) -> tuple[str | None, int]:
    """``(warning or None, pairs looked at)`` of the check over ``seq``'s first frames."""
    chk = PoseFileCheck(read_calibration(seq / "calib.json"))
    lefts, rights = sorted((seq / "left").glob("*.png")), sorted((seq / "right").glob("*.png"))
    pairs, warning = 0, None
    for i, (lp, rp) in enumerate(zip(lefts, rights)):
        left, right = read_rgb(lp), read_rgb(rp)
        warning = chk.check(i, left, right, poses[i]) or warning  # as tcstereo run: before the frame runs
        chk.remember(i, left, right, np.load(disp_dir / f"{i:06d}.npy"), poses[i])
        pairs = i
        if chk.done:
            break
    return warning, pairs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("items", nargs="+", metavar="SEQ:DISP_DIR")
    args = ap.parse_args()
    for item in args.items:
        seq, disp = (Path(p) for p in item.split(":", 1))
        T = read_poses(seq / "poses_tum.txt").T_world_cam
        verdicts = []
        for name, poses in (("true", T), ("inverted", np.stack([invert_pose(t) for t in T]))):
            warning, pairs = check(seq, disp, poses)
            verdicts.append(f"{name}: {'warns' if warning else 'passes'} after {pairs} pair(s)")
        print(f"{seq.name}: " + ", ".join(verdicts), flush=True)


if __name__ == "__main__":
    main()
