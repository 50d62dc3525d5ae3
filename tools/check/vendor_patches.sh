#!/usr/bin/env bash
# The vendor patch budget: the files of vendor/rustdds and vendor/ros2-client that differ from
# their crates.io sources (rustdds 0.15.1, ros2-client 0.12.1) must be exactly the list between
# the `vendor-patches` markers of docs/upstream_patches.md.
#
#   tools/check/vendor_patches.sh        (from anywhere; needs cargo and the crates.io index once)
#
# The pristine sources come from cargo itself: a throw-away package under target/ that depends
# on the two exact versions (no [patch]) is fetched with this repository's Cargo.lock, which
# unpacks them into cargo's registry (~/.cargo/registry/src/*/). Files the .crate holds but the
# vendored copies leave out on purpose (.cargo-ok, .github/, .gitignore: not part of the build)
# are not counted.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
crates=("rustdds 0.15.1 vendor/rustdds" "ros2-client 0.12.1 vendor/ros2-client")

tmp="${CARGO_TARGET_DIR:-$root/target}/vendor_upstream"
mkdir -p "$tmp"
{
  printf '[package]\nname = "vendor-upstream-sources"\nversion = "0.0.0"\nedition = "2021"\npublish = false\n'
  printf '[lib]\npath = "lib.rs"\n[dependencies]\n'
  for c in "${crates[@]}"; do set -- $c; printf '%s = "=%s"\n' "$1" "$2"; done
  printf '[workspace]\n'
} >"$tmp/Cargo.toml"
: >"$tmp/lib.rs"
cp Cargo.lock "$tmp/Cargo.lock"
cargo fetch --quiet --manifest-path "$tmp/Cargo.toml" --target "$(rustc -vV | sed -n 's/^host: //p')"

home=${CARGO_HOME:-$HOME/.cargo}
found=()
for c in "${crates[@]}"; do
  set -- $c
  up=$(ls -d "$home"/registry/src/*/"$1-$2" 2>/dev/null | head -1)
  [[ -n $up ]] || { echo "vendor_patches: $1 $2 not in $home/registry/src after cargo fetch" >&2; exit 1; }
  while IFS= read -r line; do
    case $line in
      "Files $up/"*" and $3/"*" differ") f=${line#"Files $up/"}; found+=("$3/${f%% and *}") ;;
      "Only in $up: .cargo-ok" | "Only in $up: .github" | "Only in $up: .gitignore") ;;
      "Only in $up"*) d=${line#"Only in $up"}; d=${d#/}; d=${d/: //}; found+=("$3/${d#/} (only in the crates.io source)") ;;
      "Only in $3"*) d=${line#"Only in "}; found+=("${d/: //} (only in the vendored copy)") ;;
      *) echo "vendor_patches: unexpected diff output: $line" >&2; exit 1 ;;
    esac
  done < <(diff -rq "$up" "$3" || true)
done

listed=$(sed -n '/<!-- vendor-patches: begin -->/,/<!-- vendor-patches: end -->/p' docs/upstream_patches.md \
  | sed -n 's/^- `\(.*\)`$/\1/p' | sort)
actual=$(printf '%s\n' "${found[@]}" | sed '/^$/d' | sort)
if [[ $listed != "$actual" ]]; then
  echo "vendor patch budget: docs/upstream_patches.md lists (<) vs files that differ from crates.io (>):" >&2
  diff <(echo "$listed") <(echo "$actual") >&2 || true
  exit 1
fi
echo "vendor patches: $(echo "$actual" | wc -l) files differ from crates.io, as docs/upstream_patches.md lists"
