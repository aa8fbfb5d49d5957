#!/usr/bin/env bash
# The test suite on a fresh machine: formatting, lints, every unit,
# integration and end-to-end test of the workspace (one dev build), doc tests.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo >/dev/null || { echo "cargo not found: install Rust (https://rustup.rs)" >&2; exit 1; }
command -v cc >/dev/null || { echo "a C compiler (cc) is needed: the tests build the C example plugin" >&2; exit 1; }
if ! cargo nextest --version >/dev/null 2>&1; then
    cargo install cargo-nextest --locked
fi
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --doc --locked
# Last, so its summary closes the output.
cargo nextest run --workspace --locked --no-fail-fast
