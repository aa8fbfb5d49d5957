#!/usr/bin/env bash
# Regenerates docs/PERFORMANCE.md: criterion benches (kinematics, perception,
# composition, whole cycle, the iceoryx2 and zenoh input paths beside the raw
# middleware), the Python peer comparison, `priostack bench`, and a 60 s
# `priostack run` at 1 kHz against `priostack sim-robot` over iceoryx2; then
# writes the markdown with every figure, its baseline and the ratio.
#   bash scripts/perf.sh                              (about 15 minutes on 2 cores)
#   PERF_PARTS="transports run" bash scripts/perf.sh  (only those parts; the other
#       sections are kept from the current docs/PERFORMANCE.md, marked as such)
# Parts: engine cycle peers bench isolation transports run. Sections measured by
# scripts of their own (benches/ctl, benches/foxglove, the MuJoCo experiment)
# are carried over from the current report as they are.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
cd "$repo"
target="${CARGO_TARGET_DIR:-$repo/target}"
export CARGO_TARGET_DIR="$target"
out="$target/perf"
mkdir -p "$out"
parts="${PERF_PARTS:-engine cycle peers bench isolation transports run}"
want() { [[ " $parts " == *" $1 "* ]]; }
report_args=()

if want engine; then
    cargo bench -p priostack-engine --bench kinematics --bench perception --bench compose 2>&1 | tee "$out/bench-engine.log"
fi
if want cycle; then
    cargo bench -p priostack-sim --bench cycle 2>&1 | tee "$out/bench-cycle.log"
fi
if want transports; then
    cargo bench -p priostack-iceoryx2 --bench input_path 2>&1 | tee "$out/bench-iceoryx2.log"
    cargo bench -p priostack-zenoh --bench input_path 2>&1 | tee "$out/bench-zenoh.log"
fi
if want peers; then
    bash benches/peers/run.sh 2>&1 | tee "$out/peers.log"
    report_args+=(--peers benches/peers/out/peer.json)
fi
if want bench || want isolation || want run; then
    cargo build -q --release -p priostack-cli -p priostack-plugin-host \
        -p priostack-plugin-contact -p priostack-plugin-trajectory -p priostack-plugin-obstacle
fi
export PRIOSTACK_PLUGIN_PATH="$target/release"
if want bench; then
    "$target/release/priostack" bench \
        configs/stacks/proxy_tact.toml --seconds 30 --json "$out/priostack-bench.json" | tee "$out/priostack-bench.log"
    report_args+=(--bench "$out/priostack-bench.json")
fi
if want isolation; then
    # The paper stack in process and with every plugin in its own host
    # process, in alternating rounds so that load from other jobs falls on
    # both alike.
    rm -f "$out"/iso-*.json
    # One isolated task: the paper stack with only `avoid` in a host process.
    one="$out/proxy_tact_isolated_avoid.toml"
    sed -e "s|\"\.\./|\"$repo/configs/|g" \
        -e 's|^plugin = "obstacle"$|plugin = "obstacle"\nisolation = "process"|' \
        configs/stacks/proxy_tact.toml >"$one"
    grep -q '^isolation = "process"$' "$one"
    for round in 1 2 3; do
        for variant in none one process; do
            stack=configs/stacks/proxy_tact.toml
            [[ $variant == one ]] && stack="$one"
            [[ $variant == process ]] && stack=configs/stacks/proxy_tact_isolated.toml
            "$target/release/priostack" bench "$stack" --seconds 10 \
                --json "$out/iso-$variant-$round.json" | tee -a "$out/isolation.log"
        done
    done
    report_args+=(--isolation "$out")
fi
if want run; then
    # The simulated robot in the background, the controller for 60 s at the
    # stack's 1 kHz, both over iceoryx2 (the stack's transport).
    rm -f "$out/run-60s.json"
    cp /proc/loadavg "$out/run-60s.loadavg" 2>/dev/null || true
    "$target/release/priostack" sim-robot --stack configs/stacks/proxy_tact.toml \
        --transport iceoryx2 --seconds 120 >"$out/sim-robot.log" 2>&1 &
    robot=$!
    trap 'kill "$robot" 2>/dev/null || true' EXIT
    "$target/release/priostack" run configs/stacks/proxy_tact.toml --seconds 60 \
        --startup-timeout 30 --json "$out/run-60s.json" 2>&1 | tee "$out/run-60s.log"
    kill "$robot" 2>/dev/null || true
    wait "$robot" 2>/dev/null || true
    trap - EXIT
    report_args+=(--run "$out/run-60s.json" --run-load "$out/run-60s.loadavg")
fi
if want engine; then
    report_args+=(--engine-log "$out/bench-engine.log")
fi

# Sections whose inputs this run did not produce are kept from the current
# report, dated by its last commit.
prev="$out/PERFORMANCE.previous.md"
cp docs/PERFORMANCE.md "$prev" 2>/dev/null || : >"$prev"
kept_date="$(git log -1 --format='perf.sh run committed %cs' -- docs/PERFORMANCE.md 2>/dev/null || true)"
python3 scripts/perf_report.py --criterion "$target/criterion" "${report_args[@]}" \
    --keep "$prev" --keep-date "${kept_date:-an earlier run}" --date "$(date -u '+%Y-%m-%d %H:%M UTC'), parts: $parts" \
    > docs/PERFORMANCE.md
echo "wrote docs/PERFORMANCE.md"
