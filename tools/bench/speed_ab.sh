#!/usr/bin/env bash
# Side-by-side headless timings of two otm_sim binaries (docs/performance.md, "Headless"): each scene run to
# t = UNTIL by A then B, alternating (A B A B ...), ROUNDS times; prints every wall time, the
# medians and the median of the per-pair ratios A/B. Run it alone on the machine.
#
#   tools/bench/speed_ab.sh BIN_A BIN_B [ROUNDS] [UNTIL] [SCENE ...]    (from the repository root)
#   e.g. tools/bench/speed_ab.sh /tmp/otm_sim_before target/release/otm_sim 3 10
set -euo pipefail
A=$1 B=$2 ROUNDS=${3:-3} UNTIL=${4:-10}
shift $(( $# < 4 ? $# : 4 ))
SCENES=("$@")
((${#SCENES[@]})) || SCENES=(bucket hollow_cylinder disc_2d annulus_2d)
run() { # bin scene [extra -p args...] -> wall seconds
  local bin=$1 scene=$2; shift 2
  local s e
  s=$(date +%s.%N)
  # No snapshots: older binaries ended a step on every snapshot time (before snapshots became step-independent), which
  # would time a different step sequence.
  "$bin" headless --scene "config/scenes/$scene.yaml" --until "$UNTIL" --snapshot-every 1e10 \
    --quiet "$@" >/dev/null
  e=$(date +%s.%N)
  echo "$e - $s" | bc -l
}
median() { printf '%s\n' "$@" | sort -g | awk '{v[NR]=$1} END {print (NR%2 ? v[(NR+1)/2] : (v[NR/2]+v[NR/2+1])/2)}'; }
echo "| scene | A wall [s] | B wall [s] | A median | B median | A/B per pair (median) |"
echo "|---|---|---|---|---|---|"
for sc in "${SCENES[@]}"; do
  extra=()
  [[ $sc == hollow_cylinder ]] && extra=(--ros-args -p kappa:=0.0075)
  as=() bs=() rs=()
  for ((i = 0; i < ROUNDS; i++)); do
    a=$(run "$A" "$sc" "${extra[@]}"); b=$(run "$B" "$sc" "${extra[@]}")
    as+=("$a"); bs+=("$b"); rs+=("$(echo "$a / $b" | bc -l)")
  done
  printf '| %s | %s | %s | %.2f | %.2f | %.2f |\n' "$sc" "$(printf '%.2f ' "${as[@]}")" \
    "$(printf '%.2f ' "${bs[@]}")" "$(median "${as[@]}")" "$(median "${bs[@]}")" "$(median "${rs[@]}")"
done
