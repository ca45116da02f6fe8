#!/usr/bin/env bash
# Shows that two builds give bit-identical results: simulates seeds 1-5 of scenes/paper.toml
# and one scenes/studio8.toml sequence with each, tracks each sequence with each, and compares
# the sequence folders, labels.csv, pose.csv and the scores (all but the timings) byte for byte.
#
#   scripts/same_results.sh [BASE_REV]     # default BASE_REV: HEAD~1 (needs a clean build of it)
#   BASE_BIN=path/to/trellis scripts/same_results.sh   # compare with an already built binary
#
# The base revision is built in a git worktree under out/same-results/ (its own target dir).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
work=out/same-results
mkdir -p "$work"
if [ -z "${BASE_BIN:-}" ]; then
  rev=${1:-HEAD~1}
  wt="$work/base-src"
  rm -rf "$wt"; git worktree prune
  git worktree add --detach "$wt" "$rev" >/dev/null
  mkdir -p "$wt/third_party" && ln -sfn "$root/third_party/mujoco" "$wt/third_party/mujoco"
  (cd "$wt" && cargo build --release -q --bin trellis)
  BASE_BIN="$wt/target/release/trellis"
fi
cargo build --release -q --bin trellis
NEW_BIN=target/release/trellis
STUDIO_S=${STUDIO_S:-5}
fail=0
run() { # bin tag
  local bin=$1 tag=$2
  local d="$work/$tag"
  rm -rf "$d"; mkdir -p "$d"
  for s in 1 2 3 4 5; do
    "$bin" simulate --scene scenes/paper.toml --seed "$s" --out "$d/paper$s" >/dev/null
  done
  "$bin" simulate --scene scenes/studio8.toml --seed 1 --duration "$STUDIO_S" --out "$d/studio8" >/dev/null
  for q in paper1 paper2 paper3 paper4 paper5 studio8; do
    "$bin" track "$d/$q" --out "$d/$q-res" >/dev/null
    "$bin" score "$d/$q-res" --truth "$d/$q" --json |
      python3 -c 'import json,sys; s=json.load(sys.stdin); [s.pop(k) for k in ("ms_per_frame","realtime_factor")]; print(json.dumps(s, sort_keys=True))' \
      > "$d/$q-res/score.json"
  done
}
run "$BASE_BIN" base
run "$NEW_BIN" new
for q in paper1 paper2 paper3 paper4 paper5 studio8; do
  if ! diff -r -q "$work/base/$q" "$work/new/$q" >/dev/null; then
    echo "DIFFERENT sequence: $q"; fail=1
  fi
  for f in labels.csv labels_online.csv pose.csv score.json; do
    if ! cmp -s "$work/base/$q-res/$f" "$work/new/$q-res/$f"; then
      echo "DIFFERENT $q-res/$f"; fail=1
    fi
  done
  echo "$q: $(cat "$work/new/$q-res/score.json")"
done
if [ $fail = 0 ]; then echo "bit-identical: sequences, labels, poses and scores"; else exit 1; fi
