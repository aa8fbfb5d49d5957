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
# Every unit, integration and fault test; then the real-time end-to-end
# runs (1 kHz controllers as separate processes) on an otherwise idle
# machine, so that the rest of the suite does not compete with them for the
# cores. Both always run; the script fails if either did.
status=0
cargo nextest run --workspace --locked --no-fail-fast -E 'not binary(e2e)' || status=$?
cargo nextest run --workspace --locked --no-fail-fast -E 'binary(e2e)' || status=$?
exit "$status"
