#!/usr/bin/env python
"""Does a streamed ``tcstereo run`` hold memory flat? Peak memory at 300 frames vs 30 frames.

Runs ``tcstereo run`` twice on the same input, each in a fresh process: once on
the first ``--short`` frames and once on the first ``--long`` frames, and
measures each process's peak resident set size (its ``VmHWM``, sampled while it
runs, :func:`tcstereo_cli.perf.run_measured`). Prints both peaks and their
ratio; exits 1 when the ratio exceeds ``1 + --tolerance`` (default 10 %).

Input: ``--source DIR`` (a sequence folder: left/ right/ calib.json
poses_tum.txt), else a generated one in the work folder: a textured
fronto-parallel plane at 1 m seen by a rig sliding 2 px per frame
(calibration fx = fy = 0.8 W, baseline 0.1 m, exact poses), written once and reused.

Work folder (the generated sequence and both runs' outputs): ``--work DIR``, kept
(a sequence generated there before is reused); by default a new temporary folder
(``tcstereo_memory_flat_*``), removed when the script ends, also on an error or
Ctrl-C; ``--keep`` keeps it instead and prints where it is.

Examples::

    python scripts/memory_flat.py                          # sgbm (or tcstereo when weights are shipped), 640x480
    python scripts/memory_flat.py --method tcstereo --size 320x240 -- --iters 5 --no-video
    python scripts/memory_flat.py --source /data/seq --json flat.json

Arguments after ``--`` are passed to ``tcstereo run`` unchanged. The preview
video is encoded by an ffmpeg child of the run, whose memory is not counted
(pass ``-- --no-video`` to leave it out entirely).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.io.calib import write_calibration_json
from tcstereo_cli.io.disparity import write_png
from tcstereo_cli.io.poses import Trajectory, write_tum
from tcstereo_cli.perf import run_measured

SHIFT_PX = 2
BASELINE_M = 0.1
DEPTH_M = 1.0


def write_plane_sequence(root: Path, frames: int, width: int, height: int, seed: int = 0) -> Path:
    """A sliding textured plane (see the module docstring) with ``frames`` frames in ``root``; reused when complete."""
    if (root / "poses_tum.txt").is_file() and len(list((root / "right").glob("*.png"))) == frames:
        return root
    fx = 0.8 * width
    disparity = fx * BASELINE_M / DEPTH_M
    rng = np.random.default_rng(seed)
    pad = int(np.ceil(disparity)) + SHIFT_PX * frames + 2
    noise = rng.integers(0, 256, (height, width + pad, 3), dtype=np.uint8)
    texture = cv2.GaussianBlur(noise, (0, 0), 1.2)  # smooth enough for sub-pixel matching
    for t in range(frames):
        o = SHIFT_PX * t
        left = texture[:, o : o + width]
        # right view: the left pixel x matches right x - d, i.e. right(x) = texture(x + o + d)
        xs = np.arange(width, dtype=np.float32) + o + disparity
        map_x = np.tile(xs, (height, 1))
        map_y = np.repeat(np.arange(height, dtype=np.float32)[:, None], width, axis=1)
        right = cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR)
        write_png(root / "left" / f"{t:06d}.png", np.ascontiguousarray(left))
        write_png(root / "right" / f"{t:06d}.png", right)
    write_calibration_json(root / "calib.json", StereoCalibration(fx, fx, (width - 1) / 2, (height - 1) / 2, BASELINE_M))
    T = np.tile(np.eye(4), (frames, 1, 1))
    T[:, 0, 3] = np.arange(frames) * SHIFT_PX * DEPTH_M / fx
    write_tum(root / "poses_tum.txt", Trajectory(T, np.arange(frames) * 0.1))
    return root


def _default_method() -> str:
    from tcstereo_cli.methods.registry import default_method

    return default_method()


def measure(source: Path, out_root: Path, frames: int, method: str, extra: list[str]) -> dict[str, object]:
    """Peak memory of ``tcstereo run`` on the first ``frames`` frames of ``source``, in a fresh process."""
    out = out_root / f"run-{frames}"
    cmd = [sys.executable, "-m", "tcstereo_cli", "run", str(source / "left"), str(source / "right"),
           "-o", str(out), "--method", method, "--end", str(frames), "-q"]
    if (source / "calib.json").is_file():
        cmd += ["--calib", str(source / "calib.json")]
    if (source / "poses_tum.txt").is_file():
        cmd += ["--poses", str(source / "poses_tum.txt")]
    child = run_measured(cmd + extra)
    if child.returncode != 0:
        tail = "\n".join(child.stderr.strip().splitlines()[-5:])
        raise SystemExit(f"tcstereo run on {frames} frames failed (exit {child.returncode}):\n{tail}")
    run = json.loads((out / "run.json").read_text())
    return {"frames": frames, "peak_rss_bytes": child.peak_rss_bytes, "wall_s": round(child.wall_s, 2),
            "frames_written": len(run["per_frame"]), "complete": run["complete"]}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra: list[str] = []
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1 :]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--source", type=Path, default=None, help="sequence folder (default: a generated sliding plane)")
    p.add_argument("--method", default=None, help="tcstereo run --method (default: tcstereo with shipped weights, else sgbm)")
    p.add_argument("--size", default="640x480", help="size of the generated sequence, WIDTHxHEIGHT")
    p.add_argument("--short", type=int, default=30, help="frames of the short run")
    p.add_argument("--long", type=int, default=300, help="frames of the long run")
    p.add_argument("--tolerance", type=float, default=0.10, help="allowed relative growth of the peak")
    p.add_argument("--work", type=Path, default=None,
                   help="work folder, kept (default: a new temporary folder, removed at the end)")
    p.add_argument("--keep", action="store_true", help="keep the default temporary work folder and print where it is")
    p.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    if not 1 <= args.short < args.long:
        p.error(f"need 1 <= --short < --long, got {args.short} and {args.long}")
    if args.keep and args.work is not None:
        p.error("--keep does nothing with --work (a --work folder is always kept)")
    with contextlib.ExitStack() as stack:
        if args.work is not None:
            work = args.work
        elif args.keep:
            work = Path(tempfile.mkdtemp(prefix="tcstereo_memory_flat_"))
            print(f"work folder (kept): {work}")
        else:  # removed however the script ends: done, an error, Ctrl-C
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="tcstereo_memory_flat_")))
        return _compare(args, work, extra)


def _compare(args: argparse.Namespace, work: Path, extra: list[str]) -> int:
    """The two runs in ``work`` and their figures; the exit status (1: the peak grows)."""
    if args.source is not None:
        source = args.source
    else:
        w, h = (int(v) for v in args.size.lower().split("x"))
        source = write_plane_sequence(work / f"plane-{w}x{h}-{args.long}", args.long, w, h)
    method = args.method or _default_method()
    short = measure(source, work, args.short, method, extra)
    long_ = measure(source, work, args.long, method, extra)
    ratio = long_["peak_rss_bytes"] / short["peak_rss_bytes"]  # type: ignore[operator]
    ok = ratio <= 1.0 + args.tolerance
    mib = lambda n: n / 2**20  # noqa: E731
    print(f"method {method}, source {source}, extra run args {extra or 'none'}")
    print(f"peak RSS, {args.short:4d} frames: {mib(short['peak_rss_bytes']):8.1f} MiB  ({short['wall_s']} s)")
    print(f"peak RSS, {args.long:4d} frames: {mib(long_['peak_rss_bytes']):8.1f} MiB  ({long_['wall_s']} s)")
    print(f"ratio {ratio:.3f} ({'flat' if ok else 'GROWS'}: limit {1 + args.tolerance:.2f})")
    if args.json is not None:
        args.json.write_text(json.dumps({"method": method, "source": str(source), "extra": extra, "short": short,
                                         "long": long_, "ratio": ratio, "ok": ok}, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
