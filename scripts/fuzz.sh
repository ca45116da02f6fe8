#!/usr/bin/env bash
# Runs every fuzz target of fuzz/ on its committed corpus: briefly by default (about 20 s
# each, what CI can afford), longer with FUZZ_SECONDS / FUZZ_RUNS. Needs cargo-fuzz
# (`cargo install cargo-fuzz`); on a stable toolchain RUSTC_BOOTSTRAP=1 lets it use the
# nightly flags it needs. Without cargo-fuzz it says so and replays the corpus as plain tests.
# New inputs go to fuzz/work/TARGET (git-ignored); crashes to fuzz/artifacts/TARGET, each of
# which belongs in fuzz/regressions/TARGET once fixed. Usage:
#   scripts/fuzz.sh [TARGET...]            # every target, or the ones named
#   FUZZ_SECONDS=3600 FUZZ_RUNS=1000000 scripts/fuzz.sh c3d
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${FUZZ_SECONDS:-20}
runs=${FUZZ_RUNS:--1}
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(scene_toml rig_toml qca calibration_toml bvh c3d detections_csv meta_toml suite tracker_frames)
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "cargo-fuzz is not installed (cargo install cargo-fuzz); replaying the corpus instead" >&2
    (cd fuzz && cargo test --release)
    exit
fi
export RUSTC_BOOTSTRAP=1
# No sanitizer (the code is safe Rust; a panic is what is looked for), debug assertions on
# (so an overflow is a crash too).
flags=(-s none -a --features libfuzzer)
cargo fuzz build "${flags[@]}"
failed=()
for t in "${targets[@]}"; do
    mkdir -p "fuzz/work/$t" "fuzz/regressions/$t"
    echo "== $t: ${seconds}s" >&2
    cargo fuzz run "${flags[@]}" "$t" "fuzz/work/$t" "fuzz/corpus/$t" "fuzz/regressions/$t" -- \
        -max_total_time="$seconds" -runs="$runs" -timeout=20 -rss_limit_mb=2048 -print_final_stats=1 ||
        failed+=("$t")
done
if [ ${#failed[@]} -gt 0 ]; then
    echo "crashes in: ${failed[*]} (see fuzz/artifacts/)" >&2
    exit 1
fi
