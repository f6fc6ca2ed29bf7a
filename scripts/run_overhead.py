"""What ``tcstereo run`` costs beyond the stereo method itself, on long runs of tiny frames.

Writes two folders of ``N`` copies of a small textured pair, runs ``tcstereo run --method
sgbm --no-video`` over the first ``n`` frames for each ``n`` given (each in a fresh
process, as a user runs it), and prints the wall time against the method's own time: what
is left is reading, writing and bookkeeping, and it should grow linearly with ``n``.

    python scripts/run_overhead.py --frames 500,2000
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", default="500,2000", help="comma-separated run lengths")
    parser.add_argument("--size", default="64x48", help="WxH of the frames")
    args = parser.parse_args()
    lengths = [int(v) for v in args.frames.split(",")]
    w, h = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        texture = np.random.default_rng(0).integers(0, 256, size=(h, w + 8), dtype=np.uint8)
        for side, shift in (("left", 0), ("right", 4)):  # a plane at 4 px of disparity
            (root / side).mkdir()
            image = cv2.cvtColor(np.ascontiguousarray(texture[:, shift:shift + w]), cv2.COLOR_GRAY2BGR)
            for i in range(max(lengths)):
                cv2.imwrite(str(root / side / f"{i:06d}.png"), image)
        for n in lengths:
            out = root / f"out{n}"
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "tcstereo_cli", "run", str(root / "left"), str(root / "right"),
                            "--method", "sgbm", "--max-disp", "16", "--end", str(n), "--no-video", "-q",
                            "-o", str(out)], check=True, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - start
            method_s = sum(r["ms"] for r in json.loads((out / "run.json").read_text())["per_frame"]) / 1000.0
            print(f"{n} frames of {w}x{h}: wall {wall:.1f} s, sgbm {method_s:.1f} s, "
                  f"the rest {1000.0 * (wall - method_s) / n:.2f} ms per frame", flush=True)


if __name__ == "__main__":
    main()
