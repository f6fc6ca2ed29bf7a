"""One training burst sized to a time budget: for a GPU lent for minutes, in one call.

The project trains on 2-core CPUs, and a GPU, when one is lent at all, comes for about
fifteen minutes in all, start-up and transfers included. This script turns such a lease
into one prepared command that cannot overrun:

1. it writes what it runs on (torch, CUDA, the GPU) to ``OUT/burst.json``;
2. it times ``--probe-steps`` training steps with the burst's own settings (batch drawing
   included, ``scripts/train_speed.py: step_seconds``) and sets the step count so that
   training ends inside ``--budget-s`` counted from the script's start (so the one-cycle
   schedule runs to its end);
3. it trains as ``tcstereo train`` does (``tcstereo_cli.train.loop.train``), from
   ``--init`` with a moving average of the weights (``--ema``), into ``--work``. Should
   the steps run slower than the probe, the run is stopped at the budget and exported as it
   stands, with its state saved;
4. it copies what is small enough to come back to ``OUT``: ``model_fp16.pt`` /
   ``.json`` (the trained weights), ``ema_model_fp16.pt`` / ``.json`` (their moving average),
   ``train.csv``, ``val.csv`` (one validation at the end), ``curves.png`` and ``burst.json``
   (eight files, about 16 MB: within what a device call returns).

On a GPU machine that has PyTorch but not this package installed::

    PYTHONPATH=. python scripts/gpu_burst.py --out "$OUT" --budget-s 420

Score the weights that come back on the CPU here, against the shipped ones, with
``scripts/net_scale.py ... --weights ema_model_fp16.pt`` (docs/training.md). A dry run on a
CPU with a tiny model checks the whole path in about a minute::

    python scripts/gpu_burst.py --device cpu --budget-s 60 --batch 1 --frames 2 --crop 64x96 \\
        --probe-steps 2 --init none --val-presets none --out /tmp/burst_out --work /tmp/burst_work
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

from train_speed import step_seconds

from tcstereo_cli.allocator import keep_freed_memory
from tcstereo_cli.methods.tcstereo import DEFAULT_WEIGHTS
from tcstereo_cli.model.predictor import resolve_device
from tcstereo_cli.train.loop import StopFlag, TrainConfig, train

#: files of a finished run that come back, and the names they get in OUT
RETURNED = {
    "model_fp16.pt": "model_fp16.pt",
    "model_fp16.json": "model_fp16.json",
    "ema/model_fp16.pt": "ema_model_fp16.pt",
    "ema/model_fp16.json": "ema_model_fp16.json",
    "train.csv": "train.csv",
    "val.csv": "val.csv",
    "curves.png": "curves.png",
}


def machine(device: torch.device) -> dict[str, object]:
    """What the burst runs on."""
    facts: dict[str, object] = {"python": platform.python_version(), "torch": torch.__version__,
                                "device": str(device), "cpu_threads": torch.get_num_threads()}
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        facts.update(gpu=props.name, gpu_memory_gib=round(props.total_memory / 2**30, 1),
                     cuda=torch.version.cuda, bf16=torch.cuda.is_bf16_supported())
    return facts


def plan_steps(budget_s: float, elapsed_s: float, step_s: float, reserve_s: float) -> int:
    """Steps that fit in what is left of the budget after ``reserve_s`` for start-up and export.

    >>> plan_steps(420, 40, 0.5, 30)
    700
    """
    return max(1, int((budget_s - elapsed_s - reserve_s) / step_s))


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="where the small files go (the device's $OUT)")
    parser.add_argument("--work", type=Path, default=Path("/tmp/gpu_burst"), help="the training run's folder")
    parser.add_argument("--budget-s", type=float, default=420.0, help="wall time of the whole script")
    parser.add_argument("--reserve-s", type=float, default=30.0,
                        help="part of the budget kept for starting the run, validating and exporting")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--data", default="synth", help="--data of tcstereo train (synth renders on the device)")
    parser.add_argument("--init", default="shipped", help="checkpoint to start from: shipped, none or a file")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--crop", default="256x320", help="HxW")
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--ema", type=float, default=0.999)
    parser.add_argument("--seed", type=int, default=21)
    parser.add_argument("--probe-steps", type=int, default=6, help="timed steps; the first two are not counted")
    parser.add_argument("--val-presets", default="easy,hard", help="validation at the end; none: no validation")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    keep_freed_memory()
    dev = resolve_device(args.device)
    crop = tuple(int(v) for v in args.crop.lower().split("x"))
    init = {"shipped": str(DEFAULT_WEIGHTS), "none": None}.get(args.init, args.init)
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict[str, object] = {"machine": machine(dev), "argv": sys.argv[1:] if argv is None else argv}

    def save_report() -> None:
        (args.out / "burst.json").write_text(json.dumps(report, indent=2, default=str) + "\n")

    save_report()
    seconds, precision, _ = step_seconds(args.data, args.probe_steps, args.preset, str(dev), args.batch,
                                         args.frames, crop)
    step_s = statistics.median(seconds[2:] or seconds)
    steps = plan_steps(args.budget_s, time.perf_counter() - t0, step_s, args.reserve_s)
    report["probe"] = {"seconds": seconds, "median_s": step_s, "precision": precision}
    report["planned_steps"] = steps
    save_report()
    print(f"probe: {step_s:.3f} s/step ({precision}); training {steps} steps", flush=True)

    config = TrainConfig(
        preset=args.preset, data=args.data, steps=steps, batch=args.batch, frames=args.frames, crop=crop,
        lr=args.lr, seed=args.seed, ema=args.ema, init_weights=init, val_every=0, ckpt_every=0,
        val_presets=() if args.val_presets == "none" else tuple(args.val_presets.split(",")),
    )
    deadline = t0 + args.budget_s - args.reserve_s / 2
    flag = StopFlag()

    def on_step(step: int, record: dict[str, float]) -> None:
        if time.perf_counter() > deadline:
            flag.request()

    command = "python scripts/gpu_burst.py " + " ".join(report["argv"])  # type: ignore[arg-type]
    result = train(config, args.work, device=dev, quiet=True, command=command, stop=flag, on_step=on_step)
    if result.interrupted:  # slower than the probe: end the schedule where it stands and export
        result = train(replace(config, steps=result.step), args.work, resume=True,
                       device=dev, quiet=True, command=command)
    for src, dst in RETURNED.items():
        if (args.work / src).exists():
            shutil.copyfile(args.work / src, args.out / dst)
    report.update(steps_done=result.step, steps_per_s=result.steps_per_s, stopped_at_budget=steps != result.step,
                  last_train=result.last_train, last_val=result.last_val, wall_s=time.perf_counter() - t0)
    save_report()
    print(f"done: {result.step} steps at {result.steps_per_s:.2f} steps/s in {report['wall_s']:.0f} s; "
          f"files in {args.out}", flush=True)
    return report


if __name__ == "__main__":
    main()
