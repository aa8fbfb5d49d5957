#!/usr/bin/env bash
# The main job on a fresh machine: build priostack and its plugins (release)
# and run the paper's experiment (Section IV, Table I) on the built-in
# simulator. Extra arguments go to `priostack experiment` (see --help);
# `--plant mujoco` runs it on MuJoCo instead (examples/mujoco_plant), after
# installing the plant's Python packages (scripts/python-env.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo >/dev/null || { echo "cargo not found: install Rust (https://rustup.rs)" >&2; exit 1; }
cargo build --release --workspace --locked
target="${CARGO_TARGET_DIR:-target}"
extra=()
args=" $* "
if [[ "$args" == *" --plant mujoco "* || "$args" == *" --plant=mujoco "* ]]; then
    extra=(--python "$(bash scripts/python-env.sh)")
fi
exec "$target/release/priostack" experiment "${extra[@]}" "$@"
