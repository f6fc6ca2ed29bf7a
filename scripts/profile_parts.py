"""Where a frame's time goes: median ms per frame of each part of the network, side by side.

Runs the online predictor on the synthetic-noise stream of ``scripts/model_speed.py``
(a pose per frame; weights are random, speed does not depend on them) and
times every top-level module of :class:`~tcstereo_cli.model.tcstereo.TCStereo` (forward
hooks) and the free functions ``forward`` calls (correlation, lookup, warps, convex
upsampling). Parts do not nest, except that ``semi_dense_from_previous`` contains the
forward warp. ``rest`` is the frame time no part accounts for (padding, the update loop's
arithmetic, autocast casts between parts).

With ``--compile`` the modules run through ``torch.compile`` (as ``tcstereo run --compile``)
and are not timed one by one (a hook inside a compiled module would break its graph):
``rest`` is then the compiled modules together with what no part accounts for, and the
free functions, which run eagerly, keep their own rows.

    python scripts/profile_parts.py --preset fast --precision bf16 --size 640x480 --frames 6
    python scripts/profile_parts.py --preset official --frames 4 --compile
    python scripts/profile_parts.py --preset fast --frames 6 --compile --convolutions

With ``--convolutions`` two more frames run under ``torch.profiler`` and the script prints
the time per frame of the convolution operators (eager ATen or inductor's oneDNN calls),
the convolution work per frame (``tcstereo_cli.perf.count_flops`` on an uncompiled copy
of the network) and the rate they run at, next to the matrix-multiply rate of
``tcstereo_cli.perf.matmul_rate`` in the precision the network ran in.
"""

from __future__ import annotations

import argparse
import collections
import functools
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch
from torch import nn

import tcstereo_cli.model.tcstereo as network
from tcstereo_cli.allocator import keep_freed_memory
from tcstereo_cli.model.predictor import Predictor
from tcstereo_cli.model.registry import get_config

from model_speed import forward_pose, noise_frame  # scripts/model_speed.py: the same stream

FUNCTIONS = ("cosine_correlation", "masked_cost_volume", "wta_disparity", "convex_upsample", "backward_grids",
             "warp_hidden_states", "normalize_images")

seconds: dict[str, float] = collections.defaultdict(float)


def timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def run(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            seconds[name] += time.perf_counter() - start
    return run


def hook_module(name: str, module: nn.Module) -> None:
    starts: list[float] = []
    module.register_forward_pre_hook(lambda m, a: starts.append(time.perf_counter()))
    module.register_forward_hook(lambda m, a, o: seconds.__setitem__(name, seconds[name] + time.perf_counter()
                                                                     - starts.pop()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--precision", default="bf16")
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--frames", type=int, default=6, help="timed frames, after 2 untimed ones")
    parser.add_argument("--allocator", choices=("tuned", "system"), default="tuned")
    parser.add_argument("--compile", action="store_true", help="compile the modules (the first frames compile)")
    parser.add_argument("--convolutions", action="store_true",
                        help="also measure the convolutions' share and rate (torch.profiler, two more frames)")
    args = parser.parse_args()
    if args.allocator == "tuned":
        keep_freed_memory()
    for name in FUNCTIONS:
        setattr(network, name, timed(name, getattr(network, name)))
    network.CorrPyramid1D.__init__ = timed("pyramid_build", network.CorrPyramid1D.__init__)
    network.CorrPyramid1D.__call__ = timed("pyramid_lookup", network.CorrPyramid1D.__call__)
    network.TCStereo._semi_dense_from_previous = timed("semi_dense_from_previous",
                                                       network.TCStereo._semi_dense_from_previous)

    width, height = (int(v) for v in args.size.lower().split("x"))
    torch.manual_seed(0)
    config = get_config(args.preset)
    model = network.TCStereo(config).eval()
    if not args.compile:
        for name, child in model.named_children():
            for part in child if isinstance(child, nn.ModuleList) else [child]:
                hook_module(name, part)
    predictor = Predictor(model, iters=config.iters, precision=args.precision, device="cpu", compile=args.compile)
    left, right, K, baseline = noise_frame(width, height)
    state = predictor.init_state()
    per_frame: dict[str, list[float]] = collections.defaultdict(list)
    for i in range(2 + args.frames):
        seconds.clear()
        start = time.perf_counter()
        _, state = predictor.step(left, right, state, K, baseline, forward_pose(i))
        total = time.perf_counter() - start
        if i >= 2:
            per_frame["frame"].append(total)
            for name, s in seconds.items():
                per_frame[name].append(s)
            per_frame["compiled modules + rest" if args.compile else "rest"].append(total - sum(seconds.values()))
    frame_ms = 1000 * statistics.median(per_frame.pop("frame"))
    mode = " compiled" if args.compile else ""
    print(f"{args.preset} {args.precision} {args.size}{mode}, {torch.get_num_threads()} threads, "
          f"allocator {args.allocator}: "
          f"median {frame_ms:.1f} ms/frame over {args.frames} temporal frames")
    rows = sorted(((1000 * statistics.median(v), k) for k, v in per_frame.items()), reverse=True)
    for ms, name in rows:
        print(f"  {name:26s} {ms:8.1f} ms {100 * ms / frame_ms:6.1f} %")
    if args.convolutions:
        convolution_rate(predictor, state, config, args.precision, (left, right, K, baseline), 2 + args.frames)


def convolution_rate(
    predictor: Predictor, state: Any, config: Any, precision: str, frame: tuple[torch.Tensor, ...], first: int
) -> None:
    """Print the convolutions' ms per frame, GFLOP per frame and rate (see the module docstring)."""
    from torch.profiler import ProfilerActivity, profile

    from tcstereo_cli.perf import count_flops, matmul_rate

    left, right, K, baseline = frame
    frames = 2
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for i in range(first, first + frames):
            _, state = predictor.step(left, right, state, K, baseline, forward_pose(i))
    conv_us = sum(e.self_cpu_time_total for e in prof.key_averages() if "convolution" in e.key)
    conv_ms = conv_us / 1000 / frames
    eager = Predictor(network.TCStereo(config).eval(), iters=config.iters, precision=precision, device="cpu")
    eager_state = eager.init_state()
    _, eager_state = eager.step(left, right, eager_state, K, baseline, forward_pose(0))
    _, flops = count_flops(eager.step, left, right, eager_state, K, baseline, forward_pose(1))
    conv_flop = sum(v for k, v in flops.by_operator.items() if "convolution" in k)
    # as `tcstereo bench` measures it, in the precision the frames ran in
    rate = matmul_rate("cpu", precision, max_n=4096, sample_s=0.3).flop_per_s
    achieved = conv_flop / (conv_ms / 1000)
    print(f"  convolutions: {conv_ms:.1f} ms/frame, {conv_flop / 1e9:.1f} GFLOP/frame "
          f"({100 * conv_flop / max(flops.total, 1):.1f} % of the network's), {achieved / 1e9:.0f} GFLOP/s = "
          f"{100 * achieved / rate:.0f} % of the {precision} matrix-multiply rate ({rate / 1e9:.0f} GFLOP/s)")


if __name__ == "__main__":
    main()
