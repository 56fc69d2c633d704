# covsim's set-up and the two commands of the README. `make demo` and `make test` each run
# `make setup` first, so a fresh clone needs nothing else.

CARGO ?= cargo
DEMO := scenes/demo

.PHONY: setup demo test bench

## setup: fetch MuJoCo 3.17.0 from the pinned, sha256-verified PyPI wheel into vendor/ (idempotent)
setup:
	@tools/fetch-mujoco.sh

## demo: the main job: the paper's geometric metrics of the shipped demo path against its reference
demo: setup
	$(CARGO) run --release --quiet -- metrics --mesh $(DEMO)/panel.obj \
		--path $(DEMO)/panel_raster.txt --reference $(DEMO)/panel_reference.txt --scale-mm 500

## test: the whole test suite (what CI runs); examples are built, they have no tests
test: setup
	$(CARGO) build --examples
	$(CARGO) test --lib --bins --tests --benches

## bench: the coverage benchmark at 400k faces × 5k poses against brute force
bench: setup
	$(CARGO) run --release --quiet -- bench coverage
