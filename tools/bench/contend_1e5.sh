#!/usr/bin/env bash
# Two otm_sim nodes on benches/ros_1e5.yaml sharing the 2 cores (the condition under which
# the node used to stall in one solver step), each recording MCAP, for SECONDS; then SIGINT,
# and each node's exit code and wall time (start to exit) in OUTDIR/{a,b}.exit. Runs inside a
# loopback-only network namespace (domains 93 and 94); `timeout` ends the nodes by PID (SIGKILL
# 120 s after the SIGINT if one does not exit).
#
#   tools/bench/contend_1e5.sh BIN_A BIN_B SECONDS OUTDIR     (from the repository root)
#   target/pyenv/bin/python tools/bench/status_stats.py OUTDIR/a OUTDIR/b
#
# Each recording is about 2 MB per tick (the 1e5-point clouds): 1.3 GB for 600 s.
set -uo pipefail
A=$1 B=$2 SECS=$3 OUT=$4
mkdir -p "$OUT"
exec unshare -rn bash -c '
set -uo pipefail
ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo
A=$1 B=$2 SECS=$3 OUT=$4
one() { # bin domain name
  local s=$(date +%s.%N)
  ROS_DOMAIN_ID=$2 timeout -s INT -k 120 "$SECS" "$1" --ros-args -p scene:=benches/ros_1e5.yaml \
    -p rate_hz:=30.0 -p recording.enabled:=true -p "recording.directory:=$OUT/$3" \
    >/dev/null 2>"$OUT/$3.log"
  local rc=$?
  echo "rc=$rc wall=$(echo "$(date +%s.%N) - $s" | bc)" >"$OUT/$3.exit"
}
one "$A" 93 a & pa=$!
one "$B" 94 b & pb=$!
wait $pa $pb
' contend "$A" "$B" "$SECS" "$OUT"
