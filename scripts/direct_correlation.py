"""The direct alignment's figures on every consecutive pair of generated sequences.

    python scripts/direct_correlation.py runs/vo_many/easy-9701 runs/vo_new/hard-9714 ...

For each pair (k-1, k) of each sequence (a ``tcstereo synth`` folder: left/ right/ disp/*.npy
calib.json), :func:`~tcstereo_cli.geometry.direct_alignment.align_direct` from frame k-1 (its
ground-truth disparity) to frame k, both views; prints the correlation, the residual ratio, the
image motion and the verdict per pair, then the range of the correlations of the accepted pairs.
What ``DirectConfig.min_correlation`` was set from (docs/poses_auto.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from tcstereo_cli.geometry.direct_alignment import DirectConfig, align_direct
from tcstereo_cli.io.calib import read_calibration


def _grey(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sequences", nargs="+", type=Path)
    args = parser.parse_args()
    # the correlation check off, so that every pair shows what it would measure
    config = DirectConfig(min_correlation=-1.0)
    accepted: list[float] = []
    for seq in args.sequences:
        calib = read_calibration(seq / "calib.json")
        left, right = sorted((seq / "left").glob("*.png")), sorted((seq / "right").glob("*.png"))
        for k in range(1, min(len(left), len(right))):
            disp = np.load(seq / "disp" / f"{k - 1:06d}.npy")
            r = align_direct(_grey(left[k - 1]), disp, _grey(left[k]), calib, _grey(right[k]), _grey(right[k - 1]),
                             config=config)
            print(f"{seq.name} {k - 1}-{k}: correlation {r.correlation:.3f}  residual {r.residual:.2f} / "
                  f"{r.residual_static:.2f}  motion {r.motion_px:.1f} px  {'ok' if r.ok else r.reason}")
            if r.ok:
                accepted.append(r.correlation)
    if accepted:
        print(f"accepted pairs: {len(accepted)}, correlation {min(accepted):.3f} to {max(accepted):.3f}")


if __name__ == "__main__":
    main()
