# spikemap: `make demo` runs the main job, `make test` runs everything CI runs.
# Both create .venv on first use and are fast when nothing changed.

VENV       := .venv
PY         := $(VENV)/bin/python
DEPS_STAMP := $(VENV)/.deps-stamp
EXT_STAMP  := $(VENV)/.ext-stamp
RUST_SRC   := $(shell find src neurons/src python/src -name '*.rs' 2>/dev/null) \
              Cargo.toml neurons/Cargo.toml python/Cargo.toml python/pyproject.toml
PYTEST_ARGS ?=

.PHONY: demo test test-rust test-python examples bench lint fmt clean venv ext

demo: $(EXT_STAMP)
	$(PY) -m spikemap.demo --out out/demo

test: test-rust test-python

test-rust:
	cargo test --workspace --exclude spikemap-python

test-python: $(EXT_STAMP)
	HYPOTHESIS_PROFILE=ci $(PY) -m pytest tests/python -q $(PYTEST_ARGS)

examples: $(EXT_STAMP)
	$(PY) -m spikemap.examples --out out/examples
	$(PY) examples/spiking_rasters.py --out out/examples

bench: $(EXT_STAMP)
	cargo bench --bench vsa
	cargo bench --bench bhm
	$(PY) benches/compare.py
	OPENBLAS_NUM_THREADS=1 $(PY) benches/cuba.py
	cargo run --release --example snn_threads
	cargo bench --bench mars_env
	$(PY) benches/mars_env.py
	RAYON_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) benches/obs_path.py
	cargo bench --bench racecar
	$(PY) benches/racecar_env.py

lint:
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets -- -D warnings

fmt:
	cargo fmt --all

venv: $(DEPS_STAMP)
ext: $(EXT_STAMP)

$(PY):
	python3 -m venv $(VENV)

$(DEPS_STAMP): requirements-dev.txt | $(PY)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -r requirements-dev.txt
	touch $@

$(EXT_STAMP): $(DEPS_STAMP) $(RUST_SRC)
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(VENV))/bin:$$PATH \
		$(VENV)/bin/maturin develop --release -m python/Cargo.toml
	touch $@

clean:
	rm -rf target out $(EXT_STAMP)
