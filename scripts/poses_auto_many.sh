#!/usr/bin/env bash
# --poses auto against the true poses on generated sequences: docs/poses_auto.md, "Eight more sequences".
# usage: bash scripts/poses_auto_many.sh OUT [SEED:PRESET ...]   (default: 9701-9704 easy, 9705-9708 hard)
# then:  python scripts/poses_auto_table.py OUT
set -euo pipefail
out=${1:?usage: bash scripts/poses_auto_many.sh OUT [SEED:PRESET ...]}
shift
specs=("$@")
[ ${#specs[@]} -gt 0 ] || specs=(9701:easy 9702:easy 9703:easy 9704:easy 9705:hard 9706:hard 9707:hard 9708:hard)
mkdir -p "$out"
for s in "${specs[@]}"; do
  seed=${s%%:*}; preset=${s##*:}; d=$out/$preset-$seed
  [ -f "$d/calib.json" ] || tcstereo synth "$d" --preset "$preset" --seed "$seed" --frames 20 --size 640x480 --no-video -q
  tcstereo run "$d/left" "$d/right" --calib "$d/calib.json" --poses auto --format npy --no-video -q \
      -o "$out/run-$preset-$seed-auto" > /dev/null
  tcstereo run "$d/left" "$d/right" --calib "$d/calib.json" --poses "$d/poses_tum.txt" --format npy --no-video -q \
      -o "$out/run-$preset-$seed-true" > /dev/null
  tcstereo eval "$out/run-$preset-$seed-auto" --gt "$d" --ref-poses "$d/poses_tum.txt" --json \
      > "$out/eval-$preset-$seed-auto.json"
  tcstereo eval "$out/run-$preset-$seed-true" --gt "$d" --json > "$out/eval-$preset-$seed-true.json"
  echo "$(date +%T) $preset-$seed"
done
