# clf-rig: the commands a user and CI run. `make test` is the one command for all tests.
SHELL := /bin/bash
CARGO ?= cargo

.PHONY: test test-rust lint fmt demo

test: test-rust

test-rust:
	$(CARGO) test --workspace --locked

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

fmt:
	$(CARGO) fmt --all

# The whole system on the virtual rig: release build, `clf-rig sim`, `clf-rig record` of one
# test id, `clf-rig infer` live with models/default next to the rig's truth, then a summary.
demo:
	CARGO=$(CARGO) scripts/demo.sh
