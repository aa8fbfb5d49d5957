#!/usr/bin/env python3
"""Change a running priostack controller from Python with eclipse-zenoh
alone: swap its stack for another file, then change one task parameter
(docs/MONITORING.md, "Remote changes"). The controller must set
`[monitor] allow_remote_writes = true`.

    python3 ctl.py --connect tcp/127.0.0.1:7447 --prefix priostack/panda \\
        --swap ../../configs/stacks/tact_same_inputs.toml --set trajectory.peak_velocity=0.03

Prints each answer as JSON; exits 1 if any request was refused.
"""

import argparse
import getpass
import json
import os
import sys

import zenoh


def request(session, prefix, verb, payload, timeout=30.0):
    """One request to PREFIX/ctl/VERB; the controller's JSON answer (None if none came)."""
    payload = dict(payload, user=getpass.getuser())
    for reply in session.get(f"{prefix}/ctl/{verb}", payload=json.dumps(payload), timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_string())
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447")
    ap.add_argument("--prefix", default="priostack/panda")
    ap.add_argument("--swap", help="a stack file to swap in")
    ap.add_argument("--set", action="append", default=[], help="TASK.PARAM=VALUE (a TOML value); repeatable")
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    session = zenoh.open(conf)
    refused = False
    steps = []
    if args.swap:
        with open(args.swap) as f:
            steps.append(("swap", {"path": os.path.abspath(args.swap), "text": f.read()}))
    for s in args.set:
        param, _, value = s.partition("=")
        steps.append(("set", {"param": param, "value": value}))
    steps.append(("status", {}))
    for verb, payload in steps:
        answer = request(session, args.prefix, verb, payload)
        if answer is None:
            print(json.dumps({"request": verb, "ok": False, "error": "no answer"}))
            refused = True
            continue
        if verb == "status":
            answer = {"ok": answer["ok"], "tasks": answer["tasks"], "changes": answer["changes"]}
        print(json.dumps({"request": verb, **answer}))
        refused |= not answer.get("ok")
    session.close()
    return 1 if refused else 0


if __name__ == "__main__":
    sys.exit(main())
