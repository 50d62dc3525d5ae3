#!/usr/bin/env bash
# Soak bench (docs/soak.md): the node (release binary, default bucket scene, recording MCAP) for
# SECONDS with 8 Cyclone DDS clients calling at random (parameter sets, pause/play, steps,
# resets, scene loads, gets: tests/python/hostile_peer.py soak) and 1 client sending malformed
# requests nonstop. Measures the node's RSS once a second (/proc/PID/status VmRSS), its tick rate
# (/diagnostics, last minute), that every valid call was answered (each client exits non-zero on
# a missing reply) and that the bag reads back (tests/python/bag_mcap.py). Writes the figures to
# OUT/soak.json and prints them.
#
#   tools/bench/soak.sh --short            60 s, to check that the bench works
#   tools/bench/soak.sh [SECONDS] [OUT]    default 600 s into target/soak (the figures for docs/soak.md)
#
# Runs inside a loopback-only network namespace (domain 97); every process it starts is ended by
# its PID (the node gets SIGINT once the clients are done, SIGKILL 60 s later if it has not exited). A timing benchmark: run it on
# a quiet machine.
set -euo pipefail
cd "$(dirname "$0")/../.."
SECS=600
if [[ ${1:-} == --short ]]; then SECS=60; shift; elif [[ -n ${1:-} ]]; then SECS=$1; shift; fi
OUT=${1:-target/soak}
rm -rf "$OUT"; mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
cargo build --release --locked --bin otm_sim
PY=${OTM_PYTHON:-target/pyenv/bin/python}
[[ -x $PY ]] || { echo "soak.sh: no Python venv at $PY (run tests/run_all.sh once)" >&2; exit 2; }
exec unshare -rn bash -c '
set -euo pipefail
ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo
SECS=$1 OUT=$2 PY=$3
export ROS_DOMAIN_ID=97
target/release/otm_sim --ros-args \
  -p recording.enabled:=true -p "recording.directory:=$OUT/bags" >"$OUT/node.log" 2>&1 &
node=$!
# RSS once a second until the node exits.
( while kill -0 $node 2>/dev/null; do
    awk "/VmRSS/ {print \$2}" /proc/$node/status 2>/dev/null || true; sleep 1
  done ) >"$OUT/rss_kib.txt" &
rss=$!
scenes="config/scenes/bucket.yaml config/scenes/disc_2d.yaml config/scenes/expanding_sphere_coarse.yaml"
pids=()
for i in 1 2 3 4 5 6 7 8; do
  timeout -k 10 $((SECS + 60)) "$PY" tests/python/hostile_peer.py soak --seconds "$SECS" --seed $i \
    --scenes $scenes >"$OUT/client$i.json" 2>"$OUT/client$i.log" & pids+=($!)
done
timeout -k 10 $((SECS + 60)) "$PY" tests/python/hostile_peer.py soak --seconds "$SECS" --malformed \
  >"$OUT/malformed.json" 2>"$OUT/malformed.log" & pids+=($!)
# The tick rate over the last minute of the run.
sleep $((SECS > 70 ? SECS - 70 : 5))
timeout -k 10 120 "$PY" tests/python/ros_peer.py diagnostics --require "otm_sim: timing" \
  --collect 60 --timeout 100 >"$OUT/diagnostics.json" 2>"$OUT/diagnostics.log" || true
failed=0
for p in "${pids[@]}"; do wait $p || failed=$((failed + 1)); done
# SIGINT (the bag is finished), SIGKILL if it has not exited 60 s later.
kill -INT $node
for _ in $(seq 600); do kill -0 $node 2>/dev/null || break; sleep 0.1; done
kill -0 $node 2>/dev/null && kill -KILL $node
wait $node || true
wait $rss || true
bag=$(ls -d "$OUT"/bags/*/ | head -1)
"$PY" tests/python/bag_mcap.py "$bag"*.mcap >"$OUT/bag.json" 2>"$OUT/bag.log" && bag_ok=1 || bag_ok=0
"$PY" - "$OUT" "$failed" "$bag_ok" "$SECS" <<EOF
import json, sys, statistics
out, failed, bag_ok, secs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
rss = [int(x) / 1024 for x in open(f"{out}/rss_kib.txt").read().split()]
calls = sum(json.load(open(f"{out}/client{i}.json"))["calls"] for i in range(1, 9) if failed == 0)
mal = json.load(open(f"{out}/malformed.json")) if failed == 0 else {}
rates = []
try:
    d = json.load(open(f"{out}/diagnostics.json"))
    for s in d["samples"]:
        # Only while playing: the clients pause at random, and a paused node ticks at 0 Hz.
        if s["status"].get("otm_sim: solver", {}).get("state") != "playing":
            continue
        x = s["status"].get("otm_sim: timing", {}).get("tick rate achieved [Hz]")
        if x is not None:
            rates.append(float(x))
except Exception as e:
    print("no diagnostics:", e, file=sys.stderr)
n = len(rss)
first, last = rss[: max(1, n // 10)], rss[-max(1, n // 10):]
res = {
    "seconds": secs,
    "clients_failed": failed,
    "valid_calls_answered": calls,
    "malformed_sent": mal.get("malformed_sent"),
    "rss_mib": {"min": min(rss), "max": max(rss), "first_tenth_mean": statistics.mean(first),
                "last_tenth_mean": statistics.mean(last)},
    "tick_rate_hz_last_minute_playing": {"samples": len(rates), "min": min(rates), "mean": statistics.mean(rates)} if rates else None,
    "bag_readable": bool(bag_ok),
}
json.dump(res, open(f"{out}/soak.json", "w"), indent=1)
print(json.dumps(res, indent=1))
EOF
' soak "$SECS" "$OUT" "$PY"
