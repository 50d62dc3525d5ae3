#!/usr/bin/env bash
# One otm_sim node on a scene at its default rate (30 Hz, real-time factor 1) for SECONDS,
# recording MCAP into OUTDIR/bag, inside a loopback-only network namespace (domain 95); then
# SIGINT (`timeout` ends the node by its PID) and the tick statistics of docs/performance.md, "The node at 30 Hz"
# from the recorded ~/status (tools/bench/tick_stats.py).
#
#   tools/bench/node_clock.sh BIN SCENE SECONDS OUTDIR [-p NAME:=VALUE ...]   (from the repository root)
#   e.g. tools/bench/node_clock.sh target/release/otm_sim config/scenes/bucket.yaml 60 /tmp/clock
set -euo pipefail
BIN=$1 SCENE=$2 SECS=$3 OUT=$4
shift 4
rm -rf "$OUT"; mkdir -p "$OUT"
unshare -rn bash -c '
set -uo pipefail
ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo
BIN=$1 SCENE=$2 SECS=$3 OUT=$4
shift 4
ROS_DOMAIN_ID=95 timeout -s INT -k 60 "$SECS" "$BIN" --ros-args -p "scene:=$SCENE" \
  -p recording.enabled:=true -p "recording.directory:=$OUT/bag" "$@" >/dev/null 2>"$OUT/node.log"
echo "rc=$?" >"$OUT/node.exit"
' clock "$BIN" "$SCENE" "$SECS" "$OUT" "$@"
"${OTM_PYTHON:-target/pyenv/bin/python}" tools/bench/tick_stats.py "$OUT/bag"
