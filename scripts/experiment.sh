#!/usr/bin/env bash
# The main job on a fresh machine: build priostack and its plugins (release)
# and run the paper's experiment (Section IV, Table I) on the built-in
# simulator. Extra arguments go to `priostack experiment` (see --help).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo >/dev/null || { echo "cargo not found: install Rust (https://rustup.rs)" >&2; exit 1; }
cargo build --release --workspace --locked
target="${CARGO_TARGET_DIR:-target}"
exec "$target/release/priostack" experiment "$@"
