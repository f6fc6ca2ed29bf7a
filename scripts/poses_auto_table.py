"""The table of ``scripts/poses_auto_many.sh``: trajectory errors, and accuracy with auto against true poses.

    python scripts/poses_auto_table.py OUT
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path


def main() -> None:
    out = Path(sys.argv[1])
    print("| sequence (path) | fallbacks (direct) | RPE trans | RPE rot | EPE auto / true | |Δd| auto / true "
          "| pose ms/frame | all targets |")
    print("|---|---|---|---|---|---|---|---|")
    for path in sorted(out.glob("eval-*-auto.json")):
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


if __name__ == "__main__":
    main()
