# Set-up and checks. `make run` and `make test` each do the whole set-up on a
# fresh machine: a virtualenv in .venv, the wheel built by maturin, installed
# with pip, then the job.

VENV    ?= .venv
PY      := $(VENV)/bin/python
SOURCES := Cargo.toml pyproject.toml README.md $(shell find rust python -type f -not -name '*.pyc')

.PHONY: install run test lint bench clean

$(VENV)/bin/python:
	python3 -m venv $(VENV)

$(VENV)/.deps: | $(VENV)/bin/python
	$(PY) -m pip install -q "maturin>=1.9,<2" "numpy>=1.24" "pytest>=7" "scipy>=1.10" "distributed>=2023.1" "hypothesis>=6.100" "matplotlib>=3.6" "mypy==2.4.1" "ruff==0.17.7"
	touch $@

$(VENV)/.installed: $(VENV)/.deps $(SOURCES)
	rm -rf target/wheels
	$(VENV)/bin/maturin build --release --out target/wheels
	$(PY) -m pip install -q --force-reinstall --no-deps target/wheels/beliefplan-*.whl
	touch $@

install: $(VENV)/.installed

run: install
	$(VENV)/bin/beliefplan run light-dark

test: lint install
	cargo test --release
	RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --quiet
	cargo run --release --quiet --example plan_light_dark -- 200 10
	cargo run --release --quiet --example platt_vs_ours -- 200 10
	$(PY) -m pytest tests/python -q
	$(PY) -m mypy.stubtest beliefplan._core --allowlist tests/stubtest_allowlist.txt
	$(PY) -m mypy

# Format and lint: fast, so first.
lint: $(VENV)/.deps
	cargo fmt --check
	$(VENV)/bin/ruff format --check python tests/python benches examples/python
	$(VENV)/bin/ruff check python tests/python benches examples/python
	cargo clippy --all-targets --features python -- -D warnings

bench:
	cargo bench --bench planner
	cargo bench --bench filter
	cargo bench --bench platt

clean:
	rm -rf $(VENV) target/wheels
