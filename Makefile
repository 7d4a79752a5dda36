# The few commands a developer repeats. The README's Quick start is the reference for CI.
.PHONY: build-dev build wheel wheel-smoke test test-py test-rs lint bench bench-rs docs docs-clean

build-dev:            ## optimized editable build (fast to compile): needs an active virtualenv
	maturin develop --profile dev-opt

build:                ## the release build, as pip builds it
	pip install .

wheel:                ## the abi3 wheel (CPython 3.9+) into dist/, to install without Rust
	maturin build --release --out dist

wheel-smoke:          ## build the wheel, install it in a fresh virtualenv, smoke-test it there (CI)
	bash .ci/wheel-smoke

test: test-py test-rs ## everything CI runs

test-py:
	python -m pytest

test-rs:
	cargo test

lint:
	cargo fmt --all -- --check
	cargo clippy --all-targets -- -D warnings
	cargo clippy --features python --lib -- -D warnings
	ruff check python tests benches examples docs
	mypy

bench:                ## the Python comparison table (quadrs vs NumPy reference and scipy)
	python benches/compare.py

bench-rs:             ## criterion benches of the Rust core
	cargo bench

docs:                 ## the documentation site in docs/_build/html, warnings as errors (pip install ".[docs]")
	sphinx-build -W --keep-going -b html docs docs/_build/html

docs-clean:           ## remove the built site, the generated gallery and the API stubs
	rm -rf docs/_build docs/auto_examples docs/api/generated docs/sg_execution_times.rst
