"""Seconds per training step of a preset on a clip pool, eager or with its parts compiled.

Runs ``train_step`` (the step of ``tcstereo train``: autocast as ``--precision`` picks it,
AdamW, gradient clipping) on batches of a pool rendered by ``python -m tcstereo_cli.train.pool`` and
prints every step and the median over the steps after the third (the first compiles).
``compiled`` runs each top-level part of the network through ``torch.compile``, as
``tcstereo run --compile`` does for inference, here with autograd (no weight freezing).

    python scripts/train_speed.py runs/pool4 --mode eager --steps 8
    python scripts/train_speed.py runs/pool4 --mode compiled --steps 10
    python scripts/train_speed.py runs/pool4 --steps 4 --profile    # + the operators of two more steps
    python scripts/train_speed.py runs/pool4 --precision fp32       # default auto, as tcstereo train
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from tcstereo_cli.allocator import keep_freed_memory
from tcstereo_cli.model.predictor import Predictor, compile_parts, resolve_precision
from tcstereo_cli.model.registry import get_config
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.train.data import ClipStream, build_sources, parse_data_spec
from tcstereo_cli.train.loop import train_step
from tcstereo_cli.train.losses import LossConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pool", type=Path)
    parser.add_argument("--mode", choices=("eager", "compiled"), default="eager")
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--frames", type=int, default=3, help="frames per clip")
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--crop", default="256x320", help="HxW")
    parser.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                        help="auto: bf16 on a CPU with fast bf16 units, else fp32 (as tcstereo train)")
    parser.add_argument("--profile", action="store_true", help="then profile two more steps (torch.profiler)")
    args = parser.parse_args()
    keep_freed_memory()
    torch.manual_seed(0)
    crop = tuple(int(v) for v in args.crop.lower().split("x"))
    model = TCStereo(get_config(args.preset)).to(memory_format=torch.channels_last).train()
    if args.mode == "compiled":
        compile_parts(model)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-5)
    scaler = torch.amp.GradScaler("cpu", enabled=False)
    precision = resolve_precision(args.precision, torch.device("cpu"))
    predictor = Predictor(model, iters=model.config.iters, precision=precision, device="cpu")
    sources = build_sources(parse_data_spec(f"pool:{args.pool}"), args.frames, crop, "easy", torch.device("cpu"))
    stream = ClipStream(sources, [1.0], args.batch, seed=0)
    seconds = []
    for step in range(args.steps):
        batch = stream.batch_at(step)
        start = time.perf_counter()
        record = train_step(model, predictor, batch, optimizer, scaler, LossConfig(), 1.0)
        seconds.append(time.perf_counter() - start)
        print(f"step {step}: {seconds[-1]:.2f} s, batch EPE {record['epe']:.3f}, grad norm {record['grad_norm']:.1f}",
              flush=True)
    if len(seconds) > 3:
        print(f"{args.preset} {args.mode} {precision}, batch {args.batch} x {args.frames} frames at {args.crop}, "
              f"{torch.get_num_threads()} threads: median {statistics.median(seconds[3:]):.3f} s/step "
              f"(steps 3-{args.steps - 1}), first step {seconds[0]:.1f} s")
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for step in range(args.steps, args.steps + 2):
                train_step(model, predictor, stream.batch_at(step), optimizer, scaler, LossConfig(), 1.0)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12, max_name_column_width=50))


if __name__ == "__main__":
    main()
