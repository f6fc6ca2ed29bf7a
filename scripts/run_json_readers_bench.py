"""Time the run-folder readers of ``run_report`` on the record of a 10,000-frame run: the six a
``tcstereo eval`` of a run folder calls, against six parses of the file (what they cost before
they shared one parse). Prints medians of 5 repeats.

    python scripts/run_json_readers_bench.py
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

from tcstereo_cli import run_report


def main() -> None:
    folder = Path(tempfile.mkdtemp())
    n = 10_000
    doc = {"complete": True, "settings": {"frames": {"start": 0, "end": n, "stride": 1, "count": n}},
           "frames_done": list(range(n)),
           "per_frame": [{"index": i, "input": [f"{i:06d}.png"] * 2, "ms": 12.3, "t": i * 0.1,
                          "info": {"temporal": True, "fallback": False, "coverage": 0.97},
                          "disparity": {"valid_pct": 99.0, "median": 20.1, "p1": 3.2, "p99": 60.1}} for i in range(n)]}
    (folder / "run.json").write_text(json.dumps(doc, indent=2))
    shared, separate = [], []
    for _ in range(5):
        run_report._parsed.cache_clear()
        t = time.perf_counter()
        run_report.read_run_settings(folder)
        run_report.read_run_frames_done(folder)
        run_report.read_run_input_indices(folder)
        run_report.read_run_frame_times(folder)
        run_report.read_run_left_inputs(folder)
        run_report.unfinished_run_note(folder, "")
        shared.append(time.perf_counter() - t)
        t = time.perf_counter()
        for _ in range(6):
            json.loads((folder / "run.json").read_text(encoding="utf-8"))
        separate.append(time.perf_counter() - t)
    a, b = statistics.median(shared), statistics.median(separate)
    print(f"{n}-frame run.json ({(folder / 'run.json').stat().st_size / 2**20:.1f} MiB): six readers {1000 * a:.1f} ms, "
          f"six parses {1000 * b:.1f} ms, ratio {b / a:.1f}x")


if __name__ == "__main__":
    main()
