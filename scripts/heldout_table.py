"""Accuracy and temporal consistency of the shipped weights on held-out generated sequences.

Generates (once) an ``easy`` and a ``hard`` sequence with seeds that training never
uses, runs ``tcstereo run`` in several modes and scores each with ``tcstereo eval``,
then prints one markdown table. Every figure comes from the CLI as a user runs it.

    python scripts/heldout_table.py --out runs/heldout --frames 20 --size 320x240
    python scripts/heldout_table.py --out runs/heldout --weights runs/ft3/model_fp16.pt \
        --modes "tcstereo (true poses),tcstereo (single frame)"    # a candidate checkpoint

Modes: the network with the true poses (temporal), with ``--poses auto``, in
single-frame mode, with the true poses in fp32 (the cost of bf16) and compiled with
``torch.compile`` (the cost of compiling), with the frames at their own size
(``--net-scale 1``; the default upscales 320 px frames 2x for the network), and OpenCV SGBM
with holes filled.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

SEEDS = {"easy": 9101, "hard": 9102}  # below the training seed range, never rendered for training

MODES: dict[str, list[str]] = {
    "tcstereo (true poses)": ["--method", "tcstereo", "--poses", "{seq}/poses_tum.txt"],
    "tcstereo (--poses auto)": ["--method", "tcstereo", "--poses", "auto"],
    "tcstereo (single frame)": ["--method", "tcstereo", "--single-frame"],
    "tcstereo (true poses; fp32)": ["--method", "tcstereo", "--poses", "{seq}/poses_tum.txt", "--precision", "fp32"],
    "tcstereo (true poses; compiled)": ["--method", "tcstereo", "--poses", "{seq}/poses_tum.txt", "--compile"],
    "tcstereo (true poses; net scale 1)": [
        "--method", "tcstereo", "--poses", "{seq}/poses_tum.txt", "--net-scale", "1"
    ],
    "tcstereo (single frame; net scale 1)": ["--method", "tcstereo", "--single-frame", "--net-scale", "1"],
    "sgbm (filled)": ["--method", "sgbm", "--fill", "--max-disp", "{max_disp}"],
}


def tcstereo(*args: str) -> None:
    """Run one CLI command; its own output goes to stderr so stdout holds only the table."""
    subprocess.run([sys.executable, "-m", "tcstereo_cli", *args], check=True, stdout=sys.stderr)


def max_gt_disparity(seq: Path) -> float:
    import numpy as np

    return max(float(np.load(p).max()) for p in sorted((seq / "disp").glob("*.npy")))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/heldout"))
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--modes", default=",".join(MODES), help="comma-separated subset of the mode names")
    parser.add_argument("--weights", type=Path, help="TC-Stereo checkpoint (default: the shipped weights)")
    args = parser.parse_args()
    rows = []
    # runs of another checkpoint go to their own folder: a run folder belongs to one set of weights
    runs = args.out / ("runs" if args.weights is None else f"runs-{args.weights.parent.name}-{args.weights.stem}")
    for preset, seed in SEEDS.items():
        seq = args.out / preset
        if not (seq / "calib.json").exists():
            tcstereo("synth", str(seq), "--frames", str(args.frames), "--size", args.size,
                     "--seed", str(seed), "--preset", preset, "--no-video", "-q")
        max_disp = f"{1.1 * max_gt_disparity(seq):.0f}"
        for mode in args.modes.split(","):
            out = runs / preset / mode.replace(" ", "_").replace("(", "").replace(")", "").replace(";", "")
            extra = [a.format(seq=seq, max_disp=max_disp) for a in MODES[mode]]
            if args.weights is not None and "tcstereo" in extra:
                extra += ["--weights", str(args.weights)]
            again = ["--overwrite"] if (out / "run.json").exists() else []  # a rerun measures afresh
            tcstereo("run", str(seq / "left"), str(seq / "right"), "--calib", str(seq / "calib.json"),
                     "--format", "npy", "--no-video", "-q", "-o", str(out), *again, *extra)
            report = out / "eval"
            tcstereo("eval", str(out), "--gt", str(seq), "-o", str(report), "--json")
            m = json.loads((report / "metrics.json").read_text())["summary"]
            run = json.loads((out / "run.json").read_text())
            ms = statistics.median(f["ms"] for f in run["per_frame"][1:])
            acc, tmp = m["accuracy"]["all"], m["temporal"]["all"]
            rows.append((preset, mode, acc["epe"], acc["bad3"], acc["d1"], tmp["abs_dd"], tmp["relu_de"], ms))
    print("| sequence | mode | EPE px | >3px % | D1 % | abs(Δd) px | ReLU(Δe) px | ms/frame |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.2f} | {r[4]:.2f} | {r[5]:.3f} | {r[6]:.3f} | {r[7]:.0f} |")


if __name__ == "__main__":
    main()
