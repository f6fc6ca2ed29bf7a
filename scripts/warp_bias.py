"""How much the forward warp of the temporal mode biases disparity, on a generated sequence.

Two measurements, both against the sequence's ground truth:

* default: the warp alone. Frame ``t-1``'s true disparity, averaged over each
  ``f x f`` block (``f`` = the shipped model's feature factor), is forward-warped with the
  true motion into frame ``t`` and compared with frame ``t``'s block-averaged truth, over
  the pixels the warp covers: signed mean and mean absolute error in full-resolution
  pixels, split into depth-edge cells (the true disparity spans more than half a feature
  pixel within 3x3 cells) and the rest.
* ``--network``: the shipped weights (or ``--weights``) in temporal mode with the true
  poses; per-frame EPE and signed error over all valid pixels, with the warp's metric
  scaled as given (the network was trained with 1).

    python scripts/warp_bias.py SEQ --frames 8 --scales 1,0.5,0.25,0
    python scripts/warp_bias.py SEQ --frames 40 --scales 1,0.5 --network

``SEQ`` is a folder written by ``tcstereo synth``.
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

import tcstereo_cli.model.tcstereo as network_module
from tcstereo_cli.geometry.warp import forward_warp, invert_rigid, scale_intrinsics
from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.frames import read_rgb
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.methods.registry import create_method
from tcstereo_cli.methods.tcstereo import DEFAULT_WEIGHTS
from tcstereo_cli.model.weights import load_checkpoint


def block_mean(disp: np.ndarray, f: int) -> np.ndarray:
    """``[H, W]`` full-resolution disparity -> ``[H/f, W/f]`` feature-resolution disparity."""
    h, w = disp.shape
    return disp.reshape(h // f, f, w // f, f).mean(axis=(1, 3)) / f


def warp_alone(seq: Path, frames: int, scale: float, f: int) -> dict[str, float]:
    """Mean over frames 1..frames-1 of the bias / error of warping the truth (full-res px)."""
    calib = read_calibration(seq / "calib.json")
    T_world = torch.from_numpy(read_poses(seq / "poses_tum.txt").T_world_cam)
    K_s = scale_intrinsics(torch.from_numpy(calib.K)[None].double(), 1.0 / f)
    baseline = torch.tensor([calib.baseline_m], dtype=torch.float64)
    sums: dict[str, list[float]] = {"bias": [], "mae": [], "edge_share": [], "edge_bias": [], "rest_bias": []}
    cur = block_mean(np.load(seq / "disp" / "000000.npy").astype(np.float64), f)
    for t in range(1, frames):
        prev, cur = cur, block_mean(np.load(seq / "disp" / f"{t:06d}.npy").astype(np.float64), f)
        T_cur_prev = invert_rigid(T_world[t : t + 1]) @ T_world[t - 1 : t]
        warped, _, mask = forward_warp(
            torch.from_numpy(prev)[None, None], torch.zeros(1, 1, *prev.shape, dtype=torch.float64),
            T_cur_prev, K_s, baseline, metric_scale=scale,
        )
        warped, covered = warped[0, 0].numpy(), mask[0, 0].numpy() > 0
        kernel = np.ones((3, 3), np.uint8)
        edge = (cv2.dilate(cur, kernel) - cv2.erode(cur, kernel)) > 0.5
        err = (warped - cur) * f
        sums["bias"].append(err[covered].mean())
        sums["mae"].append(np.abs(err[covered]).mean())
        sums["edge_share"].append((covered & edge).mean())
        sums["edge_bias"].append(err[covered & edge].mean())
        sums["rest_bias"].append(err[covered & ~edge].mean())
    return {k: float(np.mean(v)) for k, v in sums.items()}


def network_run(seq: Path, frames: int, scale: float, method: Any) -> tuple[list[float], list[float]]:
    """Per-frame EPE and signed error of ``method`` (``create_method("tcstereo", ...)``, the
    object ``tcstereo run`` uses) in temporal mode with the true poses."""
    network_module.forward_warp = functools.partial(forward_warp, metric_scale=scale)  # looked up per call
    calib = read_calibration(seq / "calib.json")
    T_world = read_poses(seq / "poses_tum.txt").T_world_cam
    state = method.init_state()
    epe, bias = [], []
    for t in range(frames):
        left, right = (read_rgb(seq / side / f"{t:06d}.png") for side in ("left", "right"))
        out, state = method.step(left, right, state, calib, T_world[t])
        gt = np.load(seq / "disp" / f"{t:06d}.npy")
        valid = np.isfinite(gt) & (gt > 0)
        err = out.disparity - gt
        epe.append(float(np.abs(err[valid]).mean()))
        bias.append(float(err[valid].mean()))
    return epe, bias


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seq", type=Path)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--scales", default="1,0.5,0.25,0", help="comma-separated metric scales")
    parser.add_argument("--network", action="store_true", help="run the network instead of warping the truth")
    parser.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS)
    args = parser.parse_args()
    if args.network:
        method = create_method("tcstereo", weights=args.weights)
    else:
        factor = load_checkpoint(args.weights)[0].config.factor
    for scale in (float(s) for s in args.scales.split(",")):
        if args.network:
            epe, bias = network_run(args.seq, args.frames, scale, method)
            print(f"metric scale {scale:g}: EPE {np.mean(epe):.3f} px, signed {np.mean(bias):+.3f} px")
            print("  per-frame EPE    " + " ".join(f"{e:5.2f}" for e in epe))
            print("  per-frame signed " + " ".join(f"{b:+5.2f}" for b in bias))
        else:
            r = warp_alone(args.seq, args.frames, scale, factor)
            print(f"metric scale {scale:g}: signed {r['bias']:+.3f} px, |error| {r['mae']:.3f} px; depth-edge cells "
                  f"({100 * r['edge_share']:.1f} %) {r['edge_bias']:+.3f} px, others {r['rest_bias']:+.3f} px")


if __name__ == "__main__":
    main()
