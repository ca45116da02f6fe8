#!/usr/bin/env bash
# Regenerates the README's results table: scenes/paper.toml, MHT (default I, J) against the
# fair single-hypothesis tracker (`--tracker sht`: I = J = 1, every other mechanism on), one
# row per seed, then the MHT's pooled detection accuracy over all of them (`trellis dev
# quick-eval`). Prints Markdown.
#
#   scripts/results.sh [SEED...]        (default: seeds 1 2 3 4 5)
#
# The sequences and results stay in out/results/ (seq<SEED>, mht<SEED>, sht<SEED>) for the
# experiments of docs/experiments.md; OUT=DIR puts them elsewhere.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(1 2 3 4 5)
cargo build --release -q
B=target/release/trellis
OUT=${OUT:-out/results}
mkdir -p "$OUT"
echo "| seed | MHT detection accuracy | SHT detection accuracy | MHT frame accuracy | SHT frame accuracy | MHT marker RMSE (mm) | MHT ms/frame |"
echo "| --- | --- | --- | --- | --- | --- | --- |"
seqs=()
for seed in "${seeds[@]}"; do
  "$B" simulate --scene scenes/paper.toml --out "$OUT/seq$seed" --seed "$seed" >/dev/null
  "$B" track "$OUT/seq$seed" --out "$OUT/mht$seed" >/dev/null
  "$B" track "$OUT/seq$seed" --out "$OUT/sht$seed" --tracker sht >/dev/null
  m=$("$B" score "$OUT/mht$seed" --truth "$OUT/seq$seed" --json)
  s=$("$B" score "$OUT/sht$seed" --truth "$OUT/seq$seed" --json)
  python3 - "$seed" "$m" "$s" <<'PY'
import json, sys
seed, m, s = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
print(f"| {seed} | {m['detection_accuracy']:.4f} | {s['detection_accuracy']:.4f} | {m['frame_accuracy']:.3f} | {s['frame_accuracy']:.3f} | {m['marker_rmse_mm']:.0f} | {m['ms_per_frame']:.2f} |")
PY
  seqs+=("$OUT/seq$seed")
done
# The pooled figure: right detections over all detections of every seed, MHT.
echo
"$B" dev quick-eval "${seqs[@]}" | tail -n 1 | sed 's/^all: /MHT over all seeds: /'
