# covsim's set-up and the two commands of the README. `make demo` and `make test` each run
# `make setup` first, so a fresh clone needs nothing else.

CARGO ?= cargo

.PHONY: setup demo test bench paper-tables

## setup: fetch MuJoCo 3.17.0 from the pinned, sha256-verified PyPI wheel into vendor/ (idempotent)
setup:
	@tools/fetch-mujoco.sh

## demo: the main job: covsim eval of the expert path on the shipped cuboid scene (results/demo).
## The build is not quiet: on a fresh clone it is most of the wait, and Cargo shows its progress.
demo: setup
	@test -x target/release/covsim || echo "make demo: building covsim in release mode first (about 8 to 11 min on a fresh clone on 2 cores; later runs start at once) ..."
	$(CARGO) build --release
	./target/release/covsim eval --scene scenes/cuboids.toml --out results/demo

## test: the whole test suite (what CI runs); examples are built, they have no tests. Every test
## binary runs even after one fails (--no-fail-fast), so one run reports every failure.
test: setup
	$(CARGO) build --examples
	$(CARGO) test --no-fail-fast --lib --bins --tests --benches

## bench: the coverage benchmark at 400k faces × 5k poses against brute force
bench: setup
	$(CARGO) run --release --quiet -- bench coverage

## paper-tables: the paper's Tables I-IV on covsim's benchmark (results/paper-tables.md) from the
## shipped models; generates the benchmark dataset first if it is missing (about 4 minutes)
paper-tables: setup
	$(CARGO) build --release --quiet
	test -d data/benchmark || ./target/release/covsim dataset generate --out data/benchmark --per-category 1000 --seed 0
	./target/release/covsim suite --config suites/paper.toml --out results/paper
	./target/release/covsim suite --config suites/paper-execution.toml --out results/paper-execution
	./target/release/covsim paper-tables --geometric results/paper --execution results/paper-execution --out results/paper-tables.md
