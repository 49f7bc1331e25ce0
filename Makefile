# clf-rig: the commands a user and CI run. `make test` is the one command for all tests.
SHELL := /bin/bash
CARGO ?= cargo

.PHONY: test test-rust lint fmt

test: test-rust

test-rust:
	$(CARGO) test --workspace --locked

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

fmt:
	$(CARGO) fmt --all
