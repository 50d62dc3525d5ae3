#!/usr/bin/env bash
# Cost per MP-step from 1e4 to 1e6 MPs (docs/performance.md, "Flatness"): the expanding ball of
# benches/ros_1e5.yaml with its mesh spacing 0.1426 / 0.0662 / 0.0307 (10,034 / 106,424 /
# 1,098,834 MPs), STEPS solver steps each on THREADS threads (`scene_profile`, OTM_STEP_TIMES).
# Prints the first two steps apart (they touch the run's memory for the first time: at 1e6
# 1.4 GB of shape arrays, two buffers) and the steady state of steps 3..STEPS: ms per step, us
# per MP-step, and ns per neighbour slot (us per MP-step over the mean neighbourhood size K, the
# cost at equal work per MP: the three runs reach different K in their first steps). Run alone.
#
#   tools/bench/flatness.sh [STEPS] [THREADS]        (from the repository root; default 21 2)
set -euo pipefail
STEPS=${1:-21} THREADS=${2:-2}
cargo build --release --locked --example scene_profile >&2
dir=target/flatness
mkdir -p "$dir"
echo "| MPs | nodes | steps 1-2 [ms] | steps 3-$STEPS: ms per step | K mean | rebuilds | us per MP-step | ns per slot |"
echo "|---|---|---|---|---|---|---|---|"
for spacing in 0.1426 0.0662 0.0307; do
  scene=$dir/ball_$spacing.yaml
  sed "s/spacing: 0.0662/spacing: $spacing/" benches/ros_1e5.yaml >"$scene"
  OTM_STEP_TIMES=1 OTM_MAX_STEPS=$STEPS target/release/examples/scene_profile "$scene" 1e9 \
    "$THREADS" >"$dir/out_$spacing.txt" 2>"$dir/steps_$spacing.txt"
  python3 - "$dir/out_$spacing.txt" "$dir/steps_$spacing.txt" <<'PY'
import re, sys
out = open(sys.argv[1]).read()
mps, nodes = map(int, re.search(r"\((\d+) MPs, (\d+) nodes\)", out).groups())
rows = [tuple(map(float, re.search(r"step (\d+): t = \S+, ([\d.]+) ms, K mean ([\d.]+), rebuilds (\d+)", l).groups()))
        for l in open(sys.argv[2]) if l.startswith("step ")]
first = " / ".join(f"{r[1]:.0f}" for r in rows[:2])
rest = rows[2:]
ms = sum(r[1] for r in rest) / len(rest)
k = sum(r[2] for r in rest) / len(rest)
us = 1e3 * ms / mps
print(f"| {mps:,} | {nodes:,} | {first} | {ms:.1f} | {k:.1f} | {int(rest[-1][3] - rows[1][3])} | {us:.3f} | {1e3 * us / k:.1f} |")
PY
done
