#!/usr/bin/env bash
# Python peer comparison: records a lockstep run of Proxy-Tact with the Rust
# runtime (release build), replays it through the Python implementation
# (pinocchio, numpy, scikit-learn) and prints the Python/Rust ratio per stage
# and for the whole cycle, checking both give the same q̇ and DBSCAN labels.
#   bash benches/peers/run.sh [FROM_S] [TO_S]      (default 120 135: contacts and obstacles)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
cd "$repo"
venv="$here/.venv"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q -r "$here/requirements.txt"
fi
mkdir -p "$here/out"
cargo build -q --release -p priostack-sim --example peer_frames \
    -p priostack-plugin-contact -p priostack-plugin-trajectory -p priostack-plugin-obstacle
target="${CARGO_TARGET_DIR:-$repo/target}"
"$target/release/examples/peer_frames" "$here/out/frames.json" "${1:-120}" "${2:-135}"
# urdfdom warns about the URDF's capsule collision elements (kinematics only is used).
"$venv/bin/python" "$here/peer.py" "$here/out/frames.json" "$here/out/peer.json" \
    2> >(grep -v -e "collision element" -e "link.cpp" >&2)
