# The two commands: `make demo` and `make test`. Both do their own set-up (scripts/setup.sh).
CARGO ?= cargo

.PHONY: setup demo test ci-baseline bench fmt lint

setup:
	@./scripts/setup.sh

demo: setup
	$(CARGO) run --release -- demo

# The tests, the fuzz targets replayed over their committed corpus and regressions (on stable
# Rust, in the workspace's target folder so only the Trellis crates build again; scripts/fuzz.sh
# fuzzes them), then the accuracy regression checks against the committed
# baselines: the short paper sweep, and the CI suite (at most 3 minutes on 2 cores), which
# fails when a cell's mean detection accuracy drops by more than the tolerance or its worst run
# falls below its floor.
BENCH_CHECK = --cameras 2,4 --fps 25 --seeds 1..2 --duration 4 --out out/bench-check
CI_SUITE ?= scenes/suites/ci.toml
CI_BASELINE ?= tests/data/ci-baseline.json
CI_TOLERANCE ?= 0.01

test: setup
	$(CARGO) test --workspace --release
	cd fuzz && CARGO_TARGET_DIR=../target $(CARGO) test --release -q
	$(CARGO) run --release -q -- bench $(BENCH_CHECK) --check tests/data/bench-baseline.json
	$(CARGO) run --release -q -- bench --suite $(CI_SUITE) --out out/ci --check $(CI_BASELINE) --tolerance $(CI_TOLERANCE)

# Rewrite the CI suite's baseline (floors at each cell's worst run − 0.02) when an accuracy
# change is intended; commit the new file.
ci-baseline: setup
	$(CARGO) run --release -q -- bench --suite $(CI_SUITE) --out out/ci --write-baseline $(CI_BASELINE)

bench: setup
	$(CARGO) bench --workspace

fmt:
	$(CARGO) fmt --all

lint:
	$(CARGO) clippy --workspace --all-targets -- -D warnings
