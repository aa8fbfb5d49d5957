#!/usr/bin/env bash
# Regenerates docs/PERFORMANCE.md: criterion benches (kinematics, perception,
# composition, whole cycle), the Python peer comparison and `priostack bench`,
# then writes the markdown with every figure, its baseline and the ratio.
#   bash scripts/perf.sh            (about 8-10 minutes on 2 cores)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
cd "$repo"
target="${CARGO_TARGET_DIR:-$repo/target}"
export CARGO_TARGET_DIR="$target"
out="$target/perf"
mkdir -p "$out"
cargo bench -p priostack-engine --bench kinematics --bench perception --bench compose 2>&1 | tee "$out/bench-engine.log"
cargo bench -p priostack-sim --bench cycle 2>&1 | tee "$out/bench-cycle.log"
bash benches/peers/run.sh 2>&1 | tee "$out/peers.log"
cargo build -q --release -p priostack-cli \
    -p priostack-plugin-contact -p priostack-plugin-trajectory -p priostack-plugin-obstacle
PRIOSTACK_PLUGIN_PATH="$target/release" "$target/release/priostack" bench \
    configs/stacks/proxy_tact.toml --seconds 30 --json "$out/priostack-bench.json" | tee "$out/priostack-bench.log"
python3 scripts/perf_report.py --criterion "$target/criterion" --peers benches/peers/out/peer.json \
    --bench "$out/priostack-bench.json" --engine-log "$out/bench-engine.log" > docs/PERFORMANCE.md
echo "wrote docs/PERFORMANCE.md"
