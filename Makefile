# clf-rig: the commands a user and CI run. `make test` is the one command for all tests.
SHELL := /bin/bash
CARGO ?= cargo
PYTHON3 ?= python3

# The Python environment for tests, training and benches. It lives outside the clone so a second
# clone on the same machine reuses it; `make clean-venv` removes it.
VENV ?= $(HOME)/.cache/clf-rig/venv
PY := $(VENV)/bin/python
REQ_HASH := $(shell sha256sum requirements-dev.txt | cut -c1-16)
VENV_STAMP := $(VENV)/.clf-rig-requirements-$(REQ_HASH)
# Python files ruff checks (the package, the vendor cross-checks, scripts beside the crates).
PY_SOURCES = $(shell git ls-files '*.py' '*.pyi')

.PHONY: test test-rust test-python lint fmt venv python-ext clean-venv demo reproduce bench test-live

test: test-rust test-python test-live

# The ROS 2 publisher (cargo feature `ros2` of clf-rig) is built and tested with everything else.
FEATURES := --features clf-rig/ros2

test-rust:
	$(CARGO) test --workspace --locked $(FEATURES)

# Python tests: the vendors' own readers and SDKs against our simulators and files
# (tests/python), then the clf_rig package (py/tests, under its own pytest configuration, which
# turns warnings into errors; the vendors' SDKs leave files open, which is not ours to fix). The extension is built in the dev
# profile into the workspace's target/, sharing the artifacts `cargo test` just built.
test-python: python-ext
	$(CARGO) build --locked -p actuator -p gauge -p odisi -p recording --examples
	$(CARGO) build --locked -p clf-rig $(FEATURES)
	$(PY) -m pytest -q tests/python
	cd py && $(PY) -m pytest -q tests

# The live view seen by Foxglove's own client (tests/live, Node >= 18, packages pinned by its
# package-lock.json): clf-rig infer --live on the virtual rig, about 90 s.
test-live:
	$(CARGO) build --locked -p clf-rig
	cd tests/live && npm ci --no-audit --no-fund --silent && CLF_RIG=$${CARGO_TARGET_DIR:-$(CURDIR)/target}/debug/clf-rig npm test --silent

python-ext: venv
	VIRTUAL_ENV=$(VENV) PATH="$(VENV)/bin:$$PATH" $(VENV)/bin/maturin develop --quiet -m py/Cargo.toml

venv: $(VENV_STAMP)

$(VENV_STAMP): requirements-dev.txt
	test -x $(PY) || $(PYTHON3) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements-dev.txt
	rm -f $(VENV)/.clf-rig-requirements-*
	touch $@

clean-venv:
	rm -rf $(VENV)

lint: venv
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings
	$(CARGO) clippy --workspace --all-targets --locked $(FEATURES) -- -D warnings
	$(PY) -m ruff check $(PY_SOURCES)
	$(PY) -m ruff format --check $(PY_SOURCES)

fmt: venv
	$(CARGO) fmt --all
	$(PY) -m ruff format $(PY_SOURCES)

# Every bench (release build; the headline bench first: OMSP bytes in, estimate line out, beside
# the paper-style Python path; the training epoch, previous loop beside current, needs the
# extension built in place: make python-ext), then one table of figure, goal, Python in the same
# run and the machine: reports/bench/table.md, each bench's output beside it.
# BENCH_ONLY="headline ..." runs some of them (names in scripts/bench_table.py); the table keeps
# the others' figures from their last logs.
bench: venv
	CARGO=$(CARGO) CLF_PYTHON=$(PY) ODISI_BENCH_PYTHON=$(PY) $(PY) scripts/bench_table.py $(if $(BENCH_ONLY),--only $(BENCH_ONLY))

# The whole system on the virtual rig: release build, `clf-rig sim`, `clf-rig record` of one
# test id, `clf-rig infer` live with models/default next to the rig's truth, then a summary.
demo:
	CARGO=$(CARGO) scripts/demo.sh

# The paper's study on the virtual rig: `clf-rig record --all` (16 test ids x 3 repetitions, real
# time), the dataset, the 16-fold leave-one-test-id cross-validation with the paper bundle's (models/paper)
# settings, and the report (table beside the paper's, figures) in reports/reproduce/.
# Variables: REPRO_OUT, REPRO_TESTS, REPRO_REPS, REPRO_CV_ARGS, JOBS (see scripts/reproduce.sh).
reproduce:
	VENV=$(VENV) CARGO=$(CARGO) MAKE=$(MAKE) scripts/reproduce.sh
