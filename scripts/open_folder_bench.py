"""What opening two image folders of many frames costs (``open_stereo``, before any frame is read),
and what its listing of one folder costs done per file with natsort's order, the way it was done
before ``frames._folder_files``, side by side in one run.

``--frames`` tiny PNGs (one file written again and again: only the names matter) are written to a
temporary ``left/`` and ``right/``; each measurement is repeated ``--repeats`` times and the
medians printed, with their ratio.

    python scripts/open_folder_bench.py
    python scripts/open_folder_bench.py --frames 100000 --repeats 3
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import natsort
import numpy as np

from tcstereo_cli.io import frames


def _median_s(call: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _per_file_listing(folder: Path) -> tuple[list[Path], list[Path]]:
    """The listing as it was: a look-up by name of each file, and natsort's order."""
    children = list(folder.iterdir())
    images = [p for p in children if frames._is_image(p)]
    for p in images:
        frames.check_regular(p, "image file")
    others = [p for p in children if p.is_file() and not p.name.startswith(".") and not frames._is_image(p)]
    order = lambda paths: natsort.natsorted(paths, key=str, alg=natsort.ns.PATH)  # noqa: E731
    return order(images), order(others)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=20000, help="frames per folder (default 20000)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of each measurement (default 3)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="open_folder_bench_"))
    try:
        png = cv2.imencode(".png", np.zeros((24, 32, 3), np.uint8))[1].tobytes()
        for view in ("left", "right"):
            (work / view).mkdir()
            for k in range(args.frames):
                (work / view / f"{k:06d}.png").write_bytes(png)
        assert _per_file_listing(work / "left") == frames._folder_files(work / "left")
        old = _median_s(lambda: _per_file_listing(work / "left"), args.repeats)
        new = _median_s(lambda: frames._folder_files(work / "left"), args.repeats)
        both = _median_s(lambda: frames.open_stereo(work / "left", work / "right"), args.repeats)
        print(f"{args.frames} frames a folder, medians of {args.repeats}:")
        print(f"  listing one folder, per file + natsort (before): {old:.2f} s")
        print(f"  listing one folder, scandir + numbered order:    {new:.2f} s  ({old / new:.1f}x faster)")
        print(f"  open_stereo of both folders:                     {both:.2f} s")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
