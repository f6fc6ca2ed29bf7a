"""Seconds per training step of a preset, eager or with its parts compiled.

Runs ``train_step`` (the step of ``tcstereo train``: autocast as ``--precision`` picks it,
AdamW, gradient clipping) on batches of a pool rendered by ``python -m tcstereo_cli.train.pool``
(or any ``--data`` spec of ``tcstereo train``, such as ``synth``) and prints the time of every
step, drawing its batch included, and the median over the steps after the third (the first
compiles). ``compiled`` runs each top-level part of the network through ``torch.compile``, as
``tcstereo run --compile`` does for inference, here with autograd (no weight freezing).

    python scripts/train_speed.py runs/pool4 --mode eager --steps 8
    python scripts/train_speed.py runs/pool4 --mode compiled --steps 10
    python scripts/train_speed.py runs/pool4 --steps 4 --profile    # + the operators of two more steps
    python scripts/train_speed.py runs/pool4 --precision fp32       # default auto, as tcstereo train
    python scripts/train_speed.py synth --device cuda --batch 8     # clips rendered on the GPU
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from tcstereo_cli.allocator import keep_freed_memory
from tcstereo_cli.model.predictor import Predictor, compile_parts, resolve_device, resolve_precision
from tcstereo_cli.model.registry import get_config
from tcstereo_cli.model.tcstereo import TCStereo
from tcstereo_cli.train.data import ClipStream, build_sources, parse_data_spec
from tcstereo_cli.train.loop import train_step
from tcstereo_cli.train.losses import LossConfig


def data_spec(data: str) -> str:
    """A folder is a pool (``pool:DIR``); anything else is a ``--data`` spec as it stands."""
    return f"pool:{data}" if Path(data).is_dir() else data


def step_seconds(
    data: str,
    steps: int,
    preset: str = "fast",
    device: str = "cpu",
    batch: int = 2,
    frames: int = 3,
    crop: tuple[int, int] = (256, 320),
    precision: str = "auto",
    mode: str = "eager",
    report: bool = False,
    profile_steps: int = 0,
) -> tuple[list[float], str, str | None]:
    """Time ``steps`` training steps from a seeded initialisation.

    Args:
        data: a pool folder or a ``--data`` spec. crop: ``(H, W)``.
        report: print each step.
        profile_steps: then run this many more steps under ``torch.profiler``.
    Returns:
        ``(seconds of each step, the precision used, the profiler's operator table or None)``.
    """
    torch.manual_seed(0)
    dev = resolve_device(device)
    model = TCStereo(get_config(preset)).to(dev).to(memory_format=torch.channels_last).train()
    if mode == "compiled":
        compile_parts(model)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-5)
    used = resolve_precision(precision, dev)
    scaler = torch.amp.GradScaler(dev.type, enabled=used == "fp16")
    predictor = Predictor(model, iters=model.config.iters, precision=used, device=dev)
    sources = build_sources(parse_data_spec(data_spec(data)), frames, crop, "mix", dev)
    stream = ClipStream(sources, [1.0], batch, seed=0, device=dev)
    seconds = []
    for step in range(steps):
        start = time.perf_counter()
        record = train_step(model, predictor, stream.batch_at(step), optimizer, scaler, LossConfig(), 1.0)
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        seconds.append(time.perf_counter() - start)
        if report:
            print(f"step {step}: {seconds[-1]:.2f} s, batch EPE {record['epe']:.3f}, "
                  f"grad norm {record['grad_norm']:.1f}", flush=True)
    table = None
    if profile_steps:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for step in range(steps, steps + profile_steps):
                train_step(model, predictor, stream.batch_at(step), optimizer, scaler, LossConfig(), 1.0)
        table = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12, max_name_column_width=50)
    return seconds, used, table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", help="a pool folder, or a --data spec of tcstereo train (e.g. synth)")
    parser.add_argument("--mode", choices=("eager", "compiled"), default="eager")
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--frames", type=int, default=3, help="frames per clip")
    parser.add_argument("--batch", type=int, default=2)
    parser.add_argument("--crop", default="256x320", help="HxW")
    parser.add_argument("--precision", choices=("auto", "fp32", "bf16", "fp16"), default="auto",
                        help="auto: as tcstereo train (bf16 on a CPU with fast bf16 units, else fp32; "
                             "bf16 or fp16 on CUDA)")
    parser.add_argument("--profile", action="store_true", help="then profile two more steps (torch.profiler)")
    args = parser.parse_args()
    keep_freed_memory()
    crop = tuple(int(v) for v in args.crop.lower().split("x"))
    seconds, precision, table = step_seconds(
        args.data, args.steps, args.preset, args.device, args.batch, args.frames, crop, args.precision,
        args.mode, report=True, profile_steps=2 if args.profile else 0,
    )
    if len(seconds) > 3:
        print(f"{args.preset} {args.mode} {precision}, batch {args.batch} x {args.frames} frames at {args.crop}, "
              f"{torch.get_num_threads()} threads: median {statistics.median(seconds[3:]):.3f} s/step "
              f"(steps 3-{args.steps - 1}), first step {seconds[0]:.1f} s")
    if table is not None:
        print(table)


if __name__ == "__main__":
    main()
