#!/usr/bin/env python3
"""Watch a running priostack controller over zenoh, as any lab's script would.

Asks the controller for its stack (queryable PREFIX/stack), then prints the
state stream (PREFIX/state, schema priostack.monitor/1, docs/MONITORING.md).

    python3 monitor.py --connect tcp/127.0.0.1:7447 --prefix priostack/panda --count 20
"""

import argparse
import json
import sys
import time

import zenoh

SCHEMA = "priostack.monitor/1"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447")
    ap.add_argument("--prefix", default="priostack/panda")
    ap.add_argument("--count", type=int, default=0, help="exit after N states (0: forever)")
    ap.add_argument("--timeout", type=float, default=30.0, help="give up after S s without a state")
    ap.add_argument("--summary", help="write what was received to this JSON file")
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # The controller may not be listening yet: retry for a while.
    deadline = time.monotonic() + args.timeout
    while True:
        try:
            session = zenoh.open(conf)
            break
        except Exception as e:  # zenoh raises ZError
            if time.monotonic() > deadline:
                print(f"cannot connect to {args.connect}: {e}", file=sys.stderr)
                return 1
            time.sleep(0.2)

    stack = None
    deadline = time.monotonic() + args.timeout
    while stack is None and time.monotonic() < deadline:
        for reply in session.get(f"{args.prefix}/stack", timeout=2.0):
            if reply.ok is not None:
                stack = json.loads(reply.ok.payload.to_string())
        if stack is None:
            time.sleep(0.2)
    if stack is None:
        print(f"no answer from {args.prefix}/stack", file=sys.stderr)
        return 1
    if stack.get("schema") != SCHEMA:
        print(f"unknown schema {stack.get('schema')!r}", file=sys.stderr)
        return 1
    tasks = ", ".join(f"{t['priority']}:{t['name']} ({t['plugin']} {t['version']})" for t in stack["tasks"])
    print(f"stack {stack['path']} at {stack['rate_hz']} Hz, {stack['robot']['dof']} DoF; tasks {tasks}")

    sub = session.declare_subscriber(f"{args.prefix}/state")
    received = []
    max_contacts = 0
    last_seen = time.monotonic()
    while args.count == 0 or len(received) < args.count:
        sample = sub.try_recv()
        if sample is None:
            if time.monotonic() - last_seen > args.timeout:
                print(f"no state for {args.timeout} s", file=sys.stderr)
                break
            time.sleep(0.005)
            continue
        last_seen = time.monotonic()
        state = json.loads(sample.payload.to_string())
        if state.get("schema") != SCHEMA:
            print(f"unknown schema {state.get('schema')!r}", file=sys.stderr)
            return 1
        received.append(state)
        max_contacts = max(max_contacts, len(state["contacts"]))
        acts = " ".join(f"{t['name']}={t['activation']:.2f}" for t in state["tasks"])
        near = min((o["distance"] for o in state["obstacles"]), default=None)
        print(
            f"t={state['time']:8.3f} {state['status']:<8} p99={state['cycle_us']['p99']:6.1f}us "
            f"{acts} contacts={len(state['contacts'])} "
            f"nearest={'-' if near is None else f'{near:.3f}'}"
        )
        sys.stdout.flush()
    if args.summary:
        with open(args.summary, "w") as f:
            json.dump(
                {
                    "stack_tasks": [t["name"] for t in stack["tasks"]],
                    "stack_path": stack["path"],
                    "states": len(received),
                    "first_time": received[0]["time"] if received else None,
                    "last_time": received[-1]["time"] if received else None,
                    "last_status": received[-1]["status"] if received else None,
                    "stop_reasons": sorted({s["stop_reason"] for s in received if s.get("stop_reason")}),
                    "max_contacts": max_contacts,
                    "contact_links": sorted({c["link"] for s in received for c in s["contacts"]}),
                    "task_names": [t["name"] for t in received[-1]["tasks"]] if received else [],
                },
                f,
            )
    session.close()
    return 0 if received else 1


if __name__ == "__main__":
    sys.exit(main())
