#!/usr/bin/env python
"""How ``tcstereo eval`` scales with the number of frames: wall time and peak memory at N frames.

For each N of ``--frames`` (default 1000 5000 20000) it writes, once, a synthetic sequence of N
tiny frames (``--size``, default 32x24) in the layouts eval reads, with the project's writers:

* ``seq-N/``: ground truth as ``tcstereo synth`` lays it out: ``disp/*.npy`` (a fronto-parallel
  plane 5 m ahead, 10 px), ``occ/*.png`` (the left quarter occluded), ``calib.json`` and
  ``poses_tum.txt`` (the rig sways sideways, so every pair is aligned by projection);
* ``pred-N/``: a folder of predictions ``*.npy``: the ground truth plus noise whose size changes
  from frame to frame (a few frames much worse), so that every metric varies.

It then runs ``tcstereo eval pred-N --gt seq-N -o report-N`` twice, each in a fresh process
(:func:`tcstereo_cli.perf.run_measured`: the child's own peak RSS, sampled from ``VmHWM``): into a
new folder, and again into the same one, replacing the first report (which eval reads to know it
as an evaluation's). It prints per N the wall time and peak RSS of both, and the size of
``metrics.json`` and ``report.md``.

Examples::

    python scripts/eval_scale.py                                  # N = 1000, 5000, 20000
    python scripts/eval_scale.py --frames 200 1000 --work /tmp/es # sequences kept and reused there
    python scripts/eval_scale.py --json scale.json

The sequences are reused from ``--work`` when complete (writing 20,000 frames takes minutes).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.calib import write_calibration_json
from tcstereo_cli.io.disparity import write_npy, write_png
from tcstereo_cli.io.poses import Trajectory, write_tum
from tcstereo_cli.perf import run_measured

FX = 100.0
BASELINE_M = 0.5
DEPTH_M = 5.0
SWAY_M = 0.02  # sideways amplitude of the rig, metres
MIB = 2**20


def parse_size(text: str) -> tuple[int, int]:
    """``"32x24"`` as ``(32, 24)`` (width, height)."""
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def write_scale_sequence(root: Path, frames: int, width: int, height: int, seed: int = 0) -> tuple[Path, Path]:
    """Write the ground truth ``root/seq`` and predictions ``root/pred`` of ``frames`` frames (see
    the module docstring); reused when both are complete. Returns ``(seq, pred)``."""
    seq, pred = root / "seq", root / "pred"
    done = root / "complete"
    if done.is_file():
        return seq, pred
    rng = np.random.default_rng(seed)
    gt = np.full((height, width), FX * BASELINE_M / DEPTH_M, dtype=np.float32)
    occ = np.zeros((height, width), np.uint8)
    occ[:, : width // 4] = 255
    scale = 0.1 + rng.gamma(1.0, 0.3, frames)  # px: most frames good, a long tail of bad ones
    for k in range(frames):
        name = f"{k:06d}"
        write_npy(seq / "disp" / f"{name}.npy", gt)
        write_png(seq / "occ" / f"{name}.png", occ)
        noise = rng.normal(0.0, scale[k], gt.shape).astype(np.float32)
        write_npy(pred / f"{name}.npy", np.maximum(gt + noise, 0.0))
    calib = StereoCalibration(FX, FX, (width - 1) / 2, (height - 1) / 2, BASELINE_M)
    write_calibration_json(seq / "calib.json", calib)
    T = np.tile(np.eye(4), (frames, 1, 1))
    T[:, 0, 3] = SWAY_M * np.sin(np.arange(frames) / 10.0)
    write_tum(seq / "poses_tum.txt", Trajectory(T, np.arange(frames) * 0.1))
    done.write_text(f"{frames} frames {width}x{height}\n")
    return seq, pred


def measure_eval(seq: Path, pred: Path, report: Path) -> dict[str, object]:
    """Run ``tcstereo eval pred --gt seq -o report`` in a fresh process: its wall time, peak RSS and
    the size of what it wrote."""
    cmd = [sys.executable, "-m", "tcstereo_cli", "eval", str(pred), "--gt", str(seq), "-o", str(report)]
    child = run_measured(cmd)
    if child.returncode != 0:
        tail = "\n".join(child.stderr.strip().splitlines()[-5:])
        raise SystemExit(f"tcstereo eval failed (exit {child.returncode}):\n{tail}")
    metrics = report / "metrics.json"
    lines = (report / "report.md").read_text(encoding="utf-8").count("\n") + 1
    return {"wall_s": round(child.wall_s, 2), "peak_rss_mib": round(child.peak_rss_bytes / MIB, 1),
            "metrics_json_mib": round(metrics.stat().st_size / MIB, 2), "report_md_lines": lines}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, nargs="+", default=[1000, 5000, 20000], help="the N to measure")
    p.add_argument("--size", type=parse_size, default=(32, 24), help="frame size, WIDTHxHEIGHT")
    p.add_argument("--work", type=Path, default=None, help="work folder, kept and reused (default: a temporary folder, removed at the end)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    if any(n < 2 for n in args.frames):
        p.error("--frames: every N must be at least 2 (temporal metrics need a pair)")
    if args.work is not None:
        return _measure(args, args.work)
    with tempfile.TemporaryDirectory(prefix="tcstereo_eval_scale_") as tmp:  # removed on Ctrl-C and errors too
        return _measure(args, Path(tmp))


def _measure(args: argparse.Namespace, work: Path) -> int:
    """Measure every N of ``args.frames`` with the sequences in ``work``, print the rows (and write them
    to ``args.json``)."""
    w, h = args.size
    rows = []
    print(f"{'':8} {'new -o':>22} {'same -o again':>22}")
    print(f"{'frames':>8} {'wall s':>8} {'peak RSS MiB':>13} {'wall s':>8} {'peak RSS MiB':>13} {'metrics.json MiB':>17} "
          f"{'report.md lines':>16}")
    for n in args.frames:
        seq, pred = write_scale_sequence(work / f"{w}x{h}-{n}", n, w, h)
        report = work / f"report-{w}x{h}-{n}"
        shutil.rmtree(report, ignore_errors=True)  # this script's own, from an earlier measurement
        new, again = measure_eval(seq, pred, report), measure_eval(seq, pred, report)
        row = {"frames": n, "new": new, "again": again}
        rows.append(row)
        print(f"{n:8d} {new['wall_s']:8.2f} {new['peak_rss_mib']:13.1f} {again['wall_s']:8.2f} "
              f"{again['peak_rss_mib']:13.1f} {again['metrics_json_mib']:17.2f} {again['report_md_lines']:16d}", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps({"size": f"{w}x{h}", "work": str(work), "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
