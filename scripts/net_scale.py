"""Accuracy of the TC-Stereo method at several network scales (``--net-scale``), side by side.

For each sequence written by ``tcstereo synth`` and each scale, runs the method the way
``tcstereo run`` does (``create_method``, temporal mode with the true poses, or
``--single-frame``) and prints the EPE and >3px of the disparity at the frame size.

    python scripts/net_scale.py runs/val320/easy-9501 runs/val320/hard-9502 --scales 1,1.5,2,auto
    python scripts/net_scale.py SEQ --scales 1,auto --weights runs/ft12/model_fp16.pt --single-frame
    python scripts/net_scale.py SEQ --scales 1,2 --sgbm-max-disp 60   # SGBM on resized frames
    python scripts/net_scale.py SEQ... --scales auto --out-of-view    # where the error sits
    python scripts/net_scale.py SEQ... --scales auto --regions        # ... and how much near depth edges

``--out-of-view`` adds two figures to each cell: the EPE on the pixels whose match lies
outside the right image (the generator's ``oov`` rule,
:func:`tcstereo_cli.synth.stereo.match_outside_right`, on the true disparity: the left
border; their share of the valid pixels in brackets) and the EPE on the others.
``--regions`` splits the others once more: the pixels near a depth edge of the true
disparity (:func:`tcstereo_cli.metrics.depth_edges`: within 3 px of a step of more than
1 px) and the rest, each with its EPE, share and >3px %.

With ``--sgbm-max-disp D`` the method is OpenCV SGBM (holes filled, search range ``D``
pixels of the frame, times the factor), and this script resizes the frames and brings
the disparity back itself, the way the TC-Stereo method does it for ``--net-scale``
(``auto``: as for the ``fast`` preset).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from tcstereo_cli.io.calib import read_calibration
from tcstereo_cli.io.disparity import read_disparity
from tcstereo_cli.io.frames import read_rgb
from tcstereo_cli.io.poses import read_poses
from tcstereo_cli.methods.registry import MethodOutput, create_method
from tcstereo_cli.methods.tcstereo import network_scale
from tcstereo_cli.metrics import depth_edges
from tcstereo_cli.model.registry import get_preset
from tcstereo_cli.resize import resize_disparity, resize_image, scaled_size
from tcstereo_cli.synth.stereo import match_outside_right


class ResizedSGBM:
    """SGBM on frames resized by ``scale``, its disparity brought back to the frame size."""

    def __init__(self, scale: float, max_disp: float) -> None:
        self.scale = scale
        self.sgbm = create_method("sgbm", fill=True, max_disp=max_disp * scale)

    def init_state(self) -> None:
        return None

    def step(
        self, left: np.ndarray, right: np.ndarray, state: None, calib: object, T: object
    ) -> tuple[MethodOutput, None]:
        size = left.shape[:2]
        net = scaled_size(size, self.scale)
        out, _ = self.sgbm.step(resize_image(left, net), resize_image(right, net), None, None, None)
        return MethodOutput(disparity=resize_disparity(out.disparity, size), info={}), None


def score(seq: Path, frames: int, method: object) -> dict[str, float]:
    """EPE and >3px % over all valid pixels of the first ``frames`` frames of ``seq``, and the
    EPE split by whether the pixel's match lies outside the right image (see the module docstring)."""
    calib = read_calibration(seq / "calib.json")
    T_world = read_poses(seq / "poses_tum.txt").T_world_cam
    state = method.init_state()
    abs_err, outside, edges = [], [], []
    for t in range(frames):
        left, right = (read_rgb(seq / side / f"{t:06d}.png") for side in ("left", "right"))
        out, state = method.step(left, right, state, calib, T_world[t])
        npy = seq / "disp" / f"{t:06d}.npy"
        gt = np.load(npy) if npy.exists() else read_disparity(npy.with_suffix(".png"))  # sample_data keeps PNGs only
        valid = np.isfinite(gt) & (gt > 0)
        abs_err.append(np.abs(out.disparity[valid].astype(np.float64) - gt[valid]))
        outside.append(match_outside_right(torch.from_numpy(gt)).numpy()[valid])
        edges.append(depth_edges(gt)[valid])
    err, out_of_view = np.concatenate(abs_err), np.concatenate(outside)
    near_edge = np.concatenate(edges) & ~out_of_view
    rest = ~out_of_view & ~near_edge
    r = {"epe": float(err.mean()), "bad3": float(100.0 * (err > 3.0).mean())}
    for name, region in (("oov", out_of_view), ("inview", ~out_of_view), ("edge", near_edge), ("rest", rest)):
        r[f"{name}_share"] = float(100.0 * region.mean())
        r[f"{name}_epe"] = float(err[region].mean()) if region.any() else float("nan")
        r[f"{name}_bad3"] = float(100.0 * (err[region] > 3.0).mean()) if region.any() else float("nan")
    return r


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seqs", nargs="+", type=Path)
    parser.add_argument("--scales", default="1,auto", help="comma-separated factors and/or 'auto'")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--weights", type=Path, help="checkpoint (default: the shipped weights)")
    parser.add_argument("--single-frame", action="store_true")
    parser.add_argument("--iters", type=int, help="refinement iterations (default 5)")
    parser.add_argument("--precision", help="auto (default), fp32, bf16 or fp16")
    parser.add_argument("--sgbm-max-disp", type=float, help="score SGBM with this search range instead")
    parser.add_argument("--out-of-view", action="store_true",
                        help="also the EPE where the match leaves the right image, and elsewhere")
    parser.add_argument("--regions", action="store_true",
                        help="the EPE, share and >3px %% out of view, near depth edges and in the rest")
    args = parser.parse_args()
    scales = args.scales.split(",")
    what = "EPE / >3px %"
    if args.regions:
        what += " / out-of-view, near edges, rest: EPE (share %, >3px %)"
    elif args.out_of_view:
        what += " / out-of-view EPE (share %) / in-view EPE"
    print("| sequence | size | " + " | ".join(f"net scale {s}: {what}" for s in scales) + " |")
    print("|---|---|" + "---|" * len(scales))
    for seq in args.seqs:
        frames = min(args.frames, len(list((seq / "left").glob("*.png"))))
        h, w = read_rgb(seq / "left" / "000000.png").shape[:2]
        cells = []
        for s in scales:
            if args.sgbm_max_disp is not None:
                method = ResizedSGBM(network_scale(s, w, get_preset("fast").net_width), args.sgbm_max_disp)
            else:
                method = create_method("tcstereo", weights=args.weights, single_frame=args.single_frame,
                                       iters=args.iters, precision=args.precision, net_scale=s)
            r = score(seq, frames, method)
            cell = f"{r['epe']:.3f} / {r['bad3']:.2f}"
            if args.regions:
                cell += " / " + ", ".join(f"{r[k + '_epe']:.2f} ({r[k + '_share']:.1f}, {r[k + '_bad3']:.2f})"
                                          for k in ("oov", "edge", "rest"))
            elif args.out_of_view:
                cell += f" / {r['oov_epe']:.2f} ({r['oov_share']:.1f}) / {r['inview_epe']:.3f}"
            cells.append(cell)
        print(f"| {seq.name} | {w}x{h} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
