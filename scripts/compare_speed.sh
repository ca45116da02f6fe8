#!/usr/bin/env bash
# Times two `trellis` binaries against each other, alternately, sequence by sequence: this
# machine's speed drifts within hours by more than most changes, so only figures taken in
# turn compare. Prints each binary's mean ms/frame (the tracker's own clock, as in
# summary.json) and the ratio.
#
#   scripts/compare_speed.sh OLD_BINARY NEW_BINARY [ROUNDS] [SEQDIR...]
#
# Defaults: 3 rounds over out/results/seq{1,2,3} (make them with scripts/results.sh). Build
# the old binary from another checkout, e.g.
#   git worktree add /tmp/old HEAD~1 && ln -s "$PWD/third_party" /tmp/old/third_party
#   (cd /tmp/old && CARGO_TARGET_DIR=/tmp/old-target cargo build --release -p trellis)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 2 ]; then
  sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
old=$1 new=$2 rounds=${3:-3}
shift $(($# < 3 ? $# : 3))
seqs=("$@")
[ ${#seqs[@]} -gt 0 ] || seqs=(out/results/seq1 out/results/seq2 out/results/seq3)
for b in "$old" "$new"; do
  [ -x "$b" ] || { echo "error: $b is not an executable" >&2; exit 1; }
done
for s in "${seqs[@]}"; do
  [ -d "$s/observations" ] || { echo "error: $s is not a sequence folder (no observations/)" >&2; exit 1; }
done
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
ms() { python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["ms_per_frame"])' "$1/summary.json"; }
sum_old=0 sum_new=0 n=0
for r in $(seq "$rounds"); do
  for s in "${seqs[@]}"; do
    "$old" track "$s" --out "$out/old" >/dev/null
    "$new" track "$s" --out "$out/new" >/dev/null
    a=$(ms "$out/old") b=$(ms "$out/new")
    sum_old=$(python3 -c "print($sum_old + $a)") sum_new=$(python3 -c "print($sum_new + $b)")
    n=$((n + 1))
    printf 'round %d %s: old %.2f, new %.2f ms/frame\n' "$r" "$s" "$a" "$b"
  done
done
python3 -c "
o, n = $sum_old / $n, $sum_new / $n
print(f'old {o:.2f} ms/frame, new {n:.2f} ms/frame: new takes {n / o:.3f}x the time ({o / n:.2f}x as fast)')
"
