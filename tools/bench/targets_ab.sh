#!/usr/bin/env bash
# The six speed figures of docs/performance.md in one sitting, before (A) against after (B), each measurement A then B
# (A B A B where repeated). A and B are checkouts with their release builds in place:
#   cargo build --release --locked && cargo build --release --locked --example accuracy_table \
#     && cargo bench --bench solver --no-run
# (B also `--example scene_profile`). Writes raw output into OUT and the tables to stdout.
# About 20 minutes; run it alone on the machine (a build or another job on the second core
# makes the figures worthless). Needs the venv of tests/run_all.sh (target/pyenv) for the node's
# tick statistics; the node runs inside a loopback-only network namespace (tools/bench/node_clock.sh).
#
#   tools/bench/targets_ab.sh A_DIR B_DIR OUT [NODE_SECONDS]     (from the repository root)
#   e.g. tools/bench/targets_ab.sh /tmp/wt90 . target/targets_ab 60
# ONLY="1 2 3 flat 5 6" (the default: all) runs only the sections named.
set -euo pipefail
A=$(cd "$1" && pwd) B=$(cd "$2" && pwd) OUT=$3 SECS=${4:-60}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
here=$(pwd)
ONLY=" ${ONLY:-1 2 3 flat 5 6} "
want() { [[ $ONLY == *" $1 "* ]]; }
# The hollow cylinder at the speed tables' kappa 0.0075 (its scene file says 0.01).
sed 's/^kappa: .*/kappa: 0.0075/' config/scenes/hollow_cylinder.yaml >"$OUT/hollow_cylinder_k0075.yaml"
scene_file() { [[ $1 == hollow_cylinder ]] && echo "$OUT/hollow_cylinder_k0075.yaml" || echo "$here/config/scenes/$1.yaml"; }
wall() { # command... -> wall seconds
  local s e
  s=$(date +%s.%N)
  "$@" >/dev/null
  e=$(date +%s.%N)
  echo "$e - $s" | bc -l
}
median() { printf '%s\n' "$@" | sort -g | awk '{v[NR]=$1} END {print (NR%2 ? v[(NR+1)/2] : (v[NR/2]+v[NR/2+1])/2)}'; }
headless() { # checkout scene until threads
  "$1/target/release/otm_sim" headless --scene "$2" --until "$3" --snapshot-every 1e10 --quiet \
    --ros-args -p "solver.threads:=$4"
}
echo "# Speed targets 1-6: A = $(git -C "$A" rev-parse --short HEAD), B = $(git -C "$B" rev-parse --short HEAD), $(date -u '+%d %b %Y %H:%M UTC'), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo

if want 1; then
echo "## Target 1: the node at 30 Hz, real-time factor 1, ${SECS} s a run (tools/bench/node_clock.sh)"
echo
echo "| scene | binary | tick rate [Hz] | real-time factor | late ticks | tick work median / p95 / p99 / max [ms] | p95 / period |"
echo "|---|---|---|---|---|---|---|"
for sc in bucket hollow_cylinder disc_2d annulus_2d; do
  for side in A B; do
    dir=${!side}
    tools/bench/node_clock.sh "$dir/target/release/otm_sim" "$(scene_file "$sc")" "$SECS" "$OUT/clock_${sc}_$side" >"$OUT/clock_${sc}_$side.txt"
    python3 - "$sc" "$side" "$OUT/clock_${sc}_$side.txt" <<'PY'
import re, sys
t = open(sys.argv[3]).read()
pats = [r"tick rate ([\d.]+)", r"real-time factor ([\d.]+)", r"late ticks (\d+)", r"median ([\d.]+)",
        r"p95 ([\d.]+)", r"p99 ([\d.]+)", r"max ([\d.]+)", r"p95 = (\d+) %"]
rate, rtf, late, med, p95, p99, mx, share = (re.search(p, t).group(1) for p in pats)
print(f"| {sys.argv[1]} | {sys.argv[2]} | {rate} | {rtf} | {late} | {med} / {p95} / {p99} / {mx} | {share} % |")
PY
  done
done
echo

fi

if want 2; then
ROUNDS=5
echo "## Target 2: headless to t = 10 s, 2 threads, wall time, $ROUNDS rounds A B A B"
echo
echo "| scene | A wall [s] | B wall [s] | A median | B median | A/B per pair (median) |"
echo "|---|---|---|---|---|---|"
for sc in bucket hollow_cylinder disc_2d annulus_2d; do
  as=() bs=() rs=()
  for ((i = 0; i < ROUNDS; i++)); do
    a=$(wall headless "$A" "$(scene_file "$sc")" 10 2)
    b=$(wall headless "$B" "$(scene_file "$sc")" 10 2)
    as+=("$a") bs+=("$b") rs+=("$(echo "$a / $b" | bc -l)")
  done
  printf '| %s | %s | %s | %.3f | %.3f | **%.2fx** |\n' "$sc" "$(printf '%.3f ' "${as[@]}")" \
    "$(printf '%.3f ' "${bs[@]}")" "$(median "${as[@]}")" "$(median "${bs[@]}")" "$(median "${rs[@]}")"
done
echo

fi

if want 3; then
echo "## Targets 3 and 4: one thread against two (headless, 3 rounds A1 A2 B1 B2), the 1e5 ball's MP-steps/s"
echo
echo "| scene | binary | 1 thread [s] | 2 threads [s] | median 1 / 2 | steps | MPs | MP-steps/s (2 threads) |"
echo "|---|---|---|---|---|---|---|---|"
for spec in "bucket:config/scenes/bucket.yaml:10" "ball 1e5:benches/ros_1e5.yaml:8"; do
  IFS=: read -r name file until <<<"$spec"
  declare -A one=() two=()
  for ((i = 0; i < 3; i++)); do
    for side in A B; do
      dir=${!side}
      one[$side]+="$(printf '%.2f' "$(wall headless "$dir" "$file" "$until" 1)") "
      two[$side]+="$(printf '%.2f' "$(wall headless "$dir" "$file" "$until" 2)") "
    done
  done
  for side in A B; do
    dir=${!side}
    # The step count and MP count of the same run (one CSV line a step, one an MP).
    "$dir/target/release/otm_sim" headless --scene "$file" --until "$until" --snapshot-every 1e10 \
      --quiet --diagnostics-csv "$OUT/steps_${name// /_}_$side.csv" \
      --final-csv "$OUT/final_${name// /_}_$side.csv" >/dev/null
    steps=$(($(wc -l <"$OUT/steps_${name// /_}_$side.csv") - 1))
    mps=$(($(wc -l <"$OUT/final_${name// /_}_$side.csv") - 1))
    # shellcheck disable=SC2086
    m1=$(median ${one[$side]}) m2=$(median ${two[$side]})
    printf '| %s | %s | %s | %s | %.2fx | %d | %d | %.3g |\n' "$name" "$side" "${one[$side]}" \
      "${two[$side]}" "$(echo "$m1 / $m2" | bc -l)" "$steps" "$mps" "$(echo "$steps * $mps / $m2" | bc -l)"
  done
  unset one two
done
echo

fi

if want flat; then
echo "## Target 4, flatness (B): tools/bench/flatness.sh 21 2"
echo
(cd "$B" && tools/bench/flatness.sh 21 2 2>/dev/null)
echo

fi

if want 5; then
echo "## Target 5: the kernel, one core (cargo bench --bench solver -- shape: criterion's estimate for warm_step)"
echo
gcc -O1 -o "$OUT/clock_ghz" tools/bench/clock_ghz.c
echo "| binary | MPs, K mean, Newton iterations (warm step) | ns per MP (warm step) | kflop per MP | GFLOP/s | clock [GHz] (tools/bench/clock_ghz.c) | share of one core's FMA peak (16 flop/cycle) |"
echo "|---|---|---|---|---|---|---|"
for side in A B; do
  dir=${!side}
  (cd "$dir" && cargo bench --locked --bench solver -- shape --noplot 2>/dev/null) >"$OUT/shape_$side.txt"
  ghz=$("$OUT/clock_ghz")
  python3 - "$side" "$OUT/shape_$side.txt" "$ghz" <<'PY'
import re, sys
t = open(sys.argv[2]).read()
ghz = float(sys.argv[3])
mps, k, it = re.search(r"shape: (\d+) MPs, ([\d.]+) neighbours mean, Newton iterations mean: cold [\d.]+, warm-step ([\d.]+)", t).groups()
# criterion's point estimate of one pass over the MPs (the middle of its interval), in ms.
ns = float(re.search(r"shape/warm_step\s+time:\s+\[\S+ \S+ (\S+) ms", t).group(1)) * 1e6 / int(mps)
k, it = float(k), float(it)
# docs/performance.md "FLOP count of the kernel": 64 flop per neighbour and evaluation of
# log Z (1 + the Newton iterations, line-search trials not counted), 32 once per neighbour.
kflop = k * (64 * (1 + it) + 32) / 1e3
gf = kflop * 1e3 / ns
print(f"| {sys.argv[1]} | {mps}, {k:.1f}, {it:.2f} | {ns:.0f} | {kflop:.1f} | {gf:.1f} | {ghz:.2f} | {100 * gf / (16 * ghz):.0f} % |")
PY
done
echo

fi

if want 6; then
echo "## Target 6: the accuracy table (cargo run --release --example accuracy_table), A then B"
echo
for side in A B; do
  dir=${!side}
  "$dir/target/release/examples/accuracy_table" >"$OUT/accuracy_$side.txt" 2>&1
done
echo '```text'
echo "A:"; sed 's/ wall=[^ ]*//' "$OUT/accuracy_A.txt"
echo "B:"; sed 's/ wall=[^ ]*//' "$OUT/accuracy_B.txt"
echo '```'
fi
