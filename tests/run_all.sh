#!/usr/bin/env bash
# The one test command (README "Quick start"). Installs what it needs, builds once, then runs every test
# inside a network namespace that holds only loopback, so that no DDS packet reaches a real
# interface.
#
#   tests/run_all.sh            every test, including the #[ignore]d long ones
#   tests/run_all.sh --quick    skip the #[ignore]d long ones
#   tests/run_all.sh -- FILTER  pass a filter to the test harness
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

long=1
extra=()
while (($#)); do
  case "$1" in
    --quick) long=0 ;;
    --) shift; extra=("$@"); break ;;
    *) echo "run_all.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
  shift
done

# 1. System tools: iproute2 (ip) and util-linux (unshare) from Debian's packages.
if ! command -v ip >/dev/null || ! command -v unshare >/dev/null; then
  apt-get update -qq && apt-get install -y -qq iproute2 util-linux
fi

# 2. Python peers in a venv under target/, reinstalled only when the pins change.
venv="$root/target/pyenv"
stamp="$venv/.requirements.sha256"
want=$(sha256sum tests/python/requirements.txt | cut -d' ' -f1)
if [[ ! -x "$venv/bin/python" || "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check -r tests/python/requirements.txt
  echo "$want" >"$stamp"
fi
export OTM_PYTHON="$venv/bin/python"

# 2b. The genuine ROS 2 peer: Jazzy rclpy on rmw_fastrtps_cpp from PyPI in target/rosenv, and the
#     interface packages built by its rosidl toolchain (tests/ros2/setup.sh; redone only when its
#     pins or the interface files change). Its environment goes to the peer processes only.
OTM_ROS_ENV=$(tests/ros2/setup.sh)
export OTM_ROS_ENV

# 3. One build of everything the tests run (release: the numerical tests need optimised code).
cargo build --release --locked --bin otm_sim
cargo test --release --locked --no-run

# 4. The tests, inside a loopback-only network namespace: first everything but the #[ignore]d
#    long tests, in parallel; then the long ones alone, one at a time, so that the load test's
#    tick rate is not measured against the rest of the suite running on the same 2 cores.
export OTM_NETNS_ISOLATED=1
exec unshare -rn bash -c '
  set -euo pipefail
  ip link set lo up
  ip link set lo multicast on
  ip route add 224.0.0.0/4 dev lo
  long=$1; shift
  cargo test --release --locked --offline -- "$@"
  if [[ $long == 1 ]]; then
    cargo test --release --locked --offline --lib --test integration -- --ignored --test-threads=1 "$@"
  fi
' run_all "$long" "${extra[@]}"
