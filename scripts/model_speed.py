"""Inference speed of the network presets through the online predictor, side by side.

Runs each (preset, precision, mode, size) on a short synthetic-noise stream with a
pose per frame (so frames after the first take the temporal path) and prints the
median ms/frame over the frames after the first (for ``compiled``, the first one
compiles), the ratio to the first row of the same size, the seconds the first
frame took, the parameter count, the peak RSS and the median minor page faults per
frame (memory the kernel had to map afresh). Every row runs in a fresh process
with the allocator setting of ``--allocators``: ``tuned`` is what the commands use
(:func:`tcstereo_cli.allocator.keep_freed_memory`), ``system`` glibc's defaults.

    python scripts/model_speed.py --presets official,fast,ablation_B --precisions fp32,bf16 \
        --sizes 640x480,1242x375 --frames 4
    python scripts/model_speed.py --presets fast,official --precisions bf16 --allocators system,tuned,system,tuned
    python scripts/model_speed.py --presets official,fast --precisions bf16 --modes eager,compiled --frames 5

Weights are random: speed does not depend on them.
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import statistics
import time

import torch

from tcstereo_cli.allocator import keep_freed_memory
from tcstereo_cli.model.predictor import Predictor
from tcstereo_cli.model.registry import get_config
from tcstereo_cli.model.tcstereo import TCStereo

THREADS = torch.get_num_threads()  # of this process; the spawned children use the same


def noise_frame(width: int, height: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(left, right [1, 3, H, W] in [0, 255], K [1, 3, 3], baseline [1])``: uniform noise, the
    right image the left one shifted 8 px; speed does not depend on the content."""
    left = torch.rand(1, 3, height, width) * 255
    right = torch.roll(left, shifts=-8, dims=-1)
    K = torch.tensor([[[0.8 * width, 0.0, width / 2], [0.0, 0.8 * width, height / 2], [0.0, 0.0, 1.0]]])
    return left, right, K, torch.tensor([0.2])


def forward_pose(i: int) -> torch.Tensor:
    """``T_world_cam [1, 4, 4]`` of frame ``i``: 2 cm forward per frame, so every frame after the
    first takes the temporal path."""
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 2, 3] = 0.02 * i
    return T


def measure(
    preset: str, precision: str, mode: str, width: int, height: int, frames: int, allocator: str
) -> dict[str, float]:
    if allocator == "tuned" and not keep_freed_memory():
        raise RuntimeError("--allocators tuned: glibc malloc could not be tuned here (see tcstereo_cli/allocator.py)")
    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    model = TCStereo(get_config(preset)).eval()
    predictor = Predictor(model, iters=get_config(preset).iters, precision=precision, device="cpu",
                          compile=mode == "compiled")
    left, right, K, baseline = noise_frame(width, height)
    state = predictor.init_state()
    times, faults = [], []
    for i in range(frames):
        T = forward_pose(i)
        faults_before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        start = time.perf_counter()
        _, state = predictor.step(left, right, state, K, baseline, T)
        times.append(time.perf_counter() - start)
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults_before)
    return {
        "ms": 1000 * statistics.median(times[1:]),
        "faults": statistics.median(faults[1:]),
        "first_s": times[0],
        "params": sum(p.numel() for p in model.parameters()),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="official,fast,ablation_B")
    parser.add_argument("--precisions", default="fp32,bf16")
    parser.add_argument("--modes", default="eager", help="eager and/or compiled (torch.compile)")
    parser.add_argument("--sizes", default="640x480")
    parser.add_argument("--frames", type=int, default=4, help="frames per stream (the first is not timed)")
    parser.add_argument("--allocators", default="tuned",
                        help="comma-separated: tuned (as the commands run) and/or system (glibc defaults); repeat "
                             "them to interleave")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {THREADS} threads")
    print(f"{'size':>9} {'preset':>12} {'precision':>9} {'mode':>8} {'allocator':>9} {'ms/frame':>9} {'ratio':>7} "
          f"{'first s':>7} {'params':>11} {'peak RSS MB':>11} {'page faults/frame':>17}")
    spawn = multiprocessing.get_context("spawn")
    for size in args.sizes.split(","):
        width, height = (int(v) for v in size.lower().split("x"))
        first = None
        for preset in args.presets.split(","):
            for precision in args.precisions.split(","):
                for mode in args.modes.split(","):
                    for allocator in args.allocators.split(","):
                        with spawn.Pool(1) as pool:  # a fresh process: the allocator setting is process-wide
                            r = pool.apply(measure, (preset, precision, mode, width, height, args.frames, allocator))
                        first = first or r["ms"]
                        print(f"{size:>9} {preset:>12} {precision:>9} {mode:>8} {allocator:>9} {r['ms']:9.0f} "
                              f"{r['ms'] / first:7.3f} {r['first_s']:7.1f} {r['params']:11,d} "
                              f"{r['peak_rss_mb']:11.0f} {r['faults']:17.0f}", flush=True)


if __name__ == "__main__":
    main()
