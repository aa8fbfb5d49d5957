#!/usr/bin/env python3
"""Latency of `priostack ctl` on loopback (docs/PERFORMANCE.md, "Remote
changes"): a release `priostack run --in-process` of the paper's stack at
1 kHz with remote writes on; a zenoh client (eclipse-zenoh, as
examples/ctl_python) sends swaps Proxy-Tact <-> Tact and, in separate runs,
one stop each. For every request: the client's round trip (query sent ->
answer) and the controller's own figure `latency_ms` (change handed to the
control loop -> applied at a cycle boundary). Prints medians and ranges as
JSON.

    python3 benches/ctl/measure.py BINARY [--swaps 20] [--stops 5]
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

import zenoh

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
STACKS = os.path.join(REPO, "configs", "stacks")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def variant(name, prefix, folder):
    text = open(os.path.join(STACKS, name)).read()
    text = text.replace('"../', f'"{REPO}/configs/').replace(
        'key_prefix = "priostack/panda"', f'key_prefix = "{prefix}"\nallow_remote_writes = true')
    path = os.path.join(folder, name)
    with open(path, "w") as f:
        f.write(text)
    return path


def request(session, prefix, verb, payload):
    t0 = time.perf_counter()
    for reply in session.get(f"{prefix}/ctl/{verb}", payload=json.dumps(payload), timeout=30.0):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_string()), (time.perf_counter() - t0) * 1e3
    return None, None


def controller(binary, stack, port, seconds=120.0, summary=None):
    cmd = [binary, "run", stack, "--in-process", "--listen", f"tcp/127.0.0.1:{port}", "--seconds", str(seconds)]
    if summary:
        cmd += ["--json", summary]
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    for _ in range(100):
        try:
            return p, zenoh.open(conf)
        except zenoh.ZError:
            time.sleep(0.1)
    raise SystemExit("no controller")


def wait_status(session, prefix):
    for _ in range(100):
        a, _ = request(session, prefix, "status", {})
        if a and a.get("ok"):
            return
        time.sleep(0.1)
    raise SystemExit("no ctl answer")


def summary(v):
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "n": len(v)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("binary")
    ap.add_argument("--swaps", type=int, default=20)
    ap.add_argument("--stops", type=int, default=5)
    ap.add_argument("--flood-seconds", type=float, default=8.0)
    args = ap.parse_args()
    folder = tempfile.mkdtemp(prefix="priostack-ctl-bench-")
    prefix = "bench/ctl"
    proxy = variant("proxy_tact.toml", prefix, folder)
    tact = variant("tact_same_inputs.toml", prefix, folder)
    out = {"swap_rtt_ms": [], "swap_applied_ms": [], "stop_rtt_ms": [], "stop_applied_ms": []}

    port = free_port()
    proc, session = controller(args.binary, proxy, port)
    wait_status(session, prefix)
    time.sleep(1.0)
    for i in range(args.swaps):
        path = tact if i % 2 == 0 else proxy
        a, rtt = request(session, prefix, "swap", {"path": path, "text": open(path).read()})
        assert a and a["ok"], a
        out["swap_rtt_ms"].append(rtt)
        out["swap_applied_ms"].append(a["latency_ms"])
        time.sleep(0.2)
    request(session, prefix, "stop", {})
    proc.wait(timeout=30)
    session.close()

    for _ in range(args.stops):
        port = free_port()
        proc, session = controller(args.binary, proxy, port)
        wait_status(session, prefix)
        time.sleep(1.0)
        a, rtt = request(session, prefix, "stop", {})
        assert a and a["ok"], a
        out["stop_rtt_ms"].append(rtt)
        out["stop_applied_ms"].append(a["latency_ms"])
        proc.wait(timeout=30)
        session.close()
    result = {k: summary(v) for k, v in out.items()}

    # The cycle with and without a flood of requests: two runs of the same
    # length, the second with two clients sending `status` queries and
    # swaps of a broken stack (parsed, then refused, on the ctl thread) as
    # fast as they are answered or refused busy.
    import threading
    for name, flood in (("quiet", False), ("flood", True)):
        port = free_port()
        js = os.path.join(folder, f"{name}.json")
        proc, session = controller(args.binary, proxy, port, args.flood_seconds + 2.0, js)
        wait_status(session, prefix)
        stop = threading.Event()
        sent = [0]

        def flooder(verb, payload):
            while not stop.is_set():
                request(session, prefix, verb, payload)
                sent[0] += 1

        threads = []
        if flood:
            bad = {"path": proxy, "text": open(proxy).read().replace("peak_velocity = 0.02", "peak_velocity = -1")}
            threads = [threading.Thread(target=flooder, args=("status", {})),
                       threading.Thread(target=flooder, args=("swap", bad)),
                       threading.Thread(target=flooder, args=("status", {}))]
            for t in threads:
                t.start()
        stdout, _ = proc.communicate(timeout=60)
        stop.set()
        for t in threads:
            t.join()
        session.close()
        j = json.load(open(js))
        busy = [l for l in stdout.splitlines() if l.startswith("ctl:")]
        result[f"cycle_{name}"] = {"p50_us": j["cycle_us"]["p50"], "p99_us": j["cycle_us"]["p99"],
                                   "max_us": j["cycle_us"]["max"], "deadline_misses": j["deadline_misses"],
                                   "cycles": j["cycles"], "requests_answered": sent[0], "busy": busy}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    sys.exit(main())
