"""The table of ``scripts/poses_auto_many.sh``: trajectory errors, and accuracy with auto against true poses.

    python scripts/poses_auto_table.py OUT

``OUT`` is the folder ``scripts/poses_auto_many.sh OUT`` filled: one row per
``eval-NAME-auto.json`` in it (with ``eval-NAME-true.json`` and ``run-NAME-auto/run.json``
beside it), as a Markdown table (docs/poses_auto.md). A missing ``OUT`` is refused in one
line (exit 2), and so is one holding no ``eval-*-auto.json`` (exit 1).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Print the Markdown table of scripts/poses_auto_many.sh OUT: the "
                                            "trajectory errors of --poses auto, and the accuracy with auto against "
                                            "true poses, one row per sequence (docs/poses_auto.md).",
                                epilog="e.g. python scripts/poses_auto_table.py runs/vo_many")
    p.add_argument("out", metavar="OUT", type=Path, help="the folder of scripts/poses_auto_many.sh OUT")
    out = p.parse_args(argv).out
    if not out.is_dir():
        p.exit(2, f"{p.prog}: error: {out}: {'not a folder' if out.exists() else 'no such folder'}\n")
    evals = sorted(out.glob("eval-*-auto.json"))
    if not evals:
        p.exit(1, f"{p.prog}: error: {out}: no eval-*-auto.json in it (made by bash scripts/poses_auto_many.sh "
                  f"{out})\n")
    print("| sequence (path) | fallbacks (direct) | RPE trans | RPE rot | EPE auto / true | |Δd| auto / true "
          "| pose ms/frame | all targets |")
    print("|---|---|---|---|---|---|---|---|")
    for path in evals:
        name = path.name[len("eval-"):-len("-auto.json")]
        auto, true = json.loads(path.read_text()), json.loads((out / f"eval-{name}-true.json").read_text())
        run = json.loads((out / f"run-{name}-auto" / "run.json").read_text())
        rpe = auto["trajectory"]["rpe"]
        epe = [e["summary"]["accuracy"]["all"]["epe"] for e in (auto, true)]
        dd = [e["summary"]["temporal"]["all"]["abs_dd"] for e in (auto, true)]
        pose_ms = statistics.median(r["pose_ms"] for r in run["per_frame"][1:])
        ok = rpe["trans_pct"] < 2 and rpe["rot_deg_per_m"] < 0.5 and epe[0] <= 1.1 * epe[1] and dd[0] <= 1.1 * dd[1]
        poses = run.get("poses", {})
        print(f"| {name} ({rpe['distance_m']:.2f} m) | {len(poses.get('fallbacks', []))} ({len(poses.get('direct', []))}) "
              f"| {rpe['trans_pct']:.2f} % | {rpe['rot_deg_per_m']:.3f} deg/m | {epe[0]:.3f} / {epe[1]:.3f} "
              f"| {dd[0]:.3f} / {dd[1]:.3f} | {pose_ms:.1f} | {'yes' if ok else 'no'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
