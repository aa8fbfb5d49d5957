#!/usr/bin/env python3
"""The control cycle with the Foxglove view off and on (docs/PERFORMANCE.md,
"Foxglove view"): a release `priostack run --in-process` of the paper's stack
at 1 kHz from start 2, in alternating rounds without the view and with
`--foxglove` and a WebSocket client (examples/foxglove/ws_client.py)
subscribed to every channel for the whole run. Prints each run's cycle
times and deadline misses (from `run --json`) and what the client received,
as JSON. Allocations on the control thread are counted by
core/foxglove/tests/live.rs, not here.

    python3 benches/foxglove/measure.py BINARY [--rounds 3] [--seconds 20] [--rt-priority N]
"""

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TOPICS = [
    "/tf",
    "/priostack/tof/tof",
    "/priostack/obstacles",
    "/priostack/contacts",
    "/priostack/body",
    "/priostack/task/contact",
    "/priostack/task/trajectory",
    "/priostack/task/avoid",
    "/priostack/age/tof",
    "/priostack/monitor",
]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port, limit=30.0):
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise SystemExit(f"nothing listens on {port} after {limit} s")


def one_run(binary, seconds, view, out_dir, index, rt_priority):
    summary = os.path.join(out_dir, f"run-{index}.json")
    cmd = [binary, "run", "--in-process", os.path.join(REPO, "configs/stacks/proxy_tact.toml"),
           "--start", "2", "--seconds", str(seconds), "--json", summary]
    if rt_priority:
        cmd += ["--rt-priority", str(rt_priority)]
    client = None
    if view:
        port = free_port()
        cmd += ["--foxglove", f"127.0.0.1:{port}"]
    run = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if view:
        wait_for_port(port)
        args = [sys.executable, os.path.join(REPO, "examples/foxglove/ws_client.py"),
                f"ws://127.0.0.1:{port}", "--messages", "1000000", "--timeout", str(seconds + 10)]
        for t in TOPICS:
            args += ["--topic", t]
        client = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    _, err = run.communicate(timeout=seconds + 60)
    if run.returncode != 0:
        raise SystemExit(f"run exited {run.returncode}: {err.decode()}")
    received = None
    if client:
        out, _ = client.communicate(timeout=seconds + 30)
        report = json.loads(out)
        received = {t: v.get("count", 0) for t, v in report.get("topics", {}).items()}
    with open(summary) as f:
        s = json.load(f)
    return {
        "view": view,
        "cycles": s["cycles"],
        "cycle_us": s["cycle_us"],
        "deadline_misses": s["deadline_misses"],
        "received": received,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rt-priority", type=int, help="run the control thread under SCHED_FIFO")
    a = ap.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as d:
        for r in range(a.rounds):
            for view in (False, True):
                runs.append(one_run(a.binary, a.seconds, view, d, len(runs), a.rt_priority))
                print(json.dumps(runs[-1]), file=sys.stderr)
    med = lambda view, key: statistics.median(x["cycle_us"][key] for x in runs if x["view"] == view)
    out = {
        "rt_priority": a.rt_priority,
        "runs": runs,
        "median_of_runs": {
            ("on" if v else "off"): {k: med(v, k) for k in ("p50", "p99", "max")} for v in (False, True)
        },
    }
    out["ratio_on_off"] = {k: out["median_of_runs"]["on"][k] / out["median_of_runs"]["off"][k]
                           for k in ("p50", "p99", "max")}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
