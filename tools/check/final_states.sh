#!/usr/bin/env bash
# The final states of the reference scenes, for proving that a refactoring changes no bit.
# Runs each scene headless to its own end_time (scene key `end_time`, or UNTIL if given) at 1 and
# 2 solver threads and writes OUT/<scene>.t<threads>.csv (the `--final-csv` of every MP: position,
# volume, mass, density, F). With REF, compares every file byte for byte against REF's and exits
# non-zero on the first difference.
#
#   tools/check/final_states.sh BIN OUT [REF] [UNTIL]     (from the repository root)
#   e.g. tools/check/final_states.sh target/release/otm_sim /tmp/golden
#        tools/check/final_states.sh target/release/otm_sim /tmp/after /tmp/golden
set -euo pipefail
BIN=$1 OUT=$2 REF=${3:-} UNTIL=${4:-}
SCENES=(bucket hollow_cylinder disc_2d annulus_2d swirl expanding_sphere_medium)
mkdir -p "$OUT"
until_args=()
[[ -n $UNTIL ]] && until_args=(--until "$UNTIL")
for sc in "${SCENES[@]}"; do
  for th in 1 2; do
    f="$OUT/$sc.t$th.csv"
    "$BIN" headless --scene "config/scenes/$sc.yaml" "${until_args[@]}" --snapshot-every 1e10 \
      --quiet --final-csv "$f" --ros-args -p "solver.threads:=$th" >/dev/null
    if [[ -n $REF ]]; then
      if cmp -s "$f" "$REF/$sc.t$th.csv"; then
        echo "same: $sc at $th thread(s) ($(wc -l <"$f") lines)"
      else
        echo "DIFFERENT: $sc at $th thread(s): $f vs $REF/$sc.t$th.csv" >&2
        exit 1
      fi
    else
      echo "wrote $f ($(wc -l <"$f") lines)"
    fi
  done
done
