#!/usr/bin/env python3
"""Create priostack's iceoryx2 services before priostack starts, and hold them.

A sensor driver or a plant that starts before the controller creates the
services of its topics; priostack then opens them and only succeeds if they
were created with the settings it requires (docs/PAYLOADS.md, "iceoryx2
services"; transports/iceoryx2/src/lib.rs, `SERVICE` and `Iox2Node::service`).
This script creates every service named with --service using exactly those
settings (with `create`, so it fails if the service exists already), checks
what iceoryx2 recorded, prints `created` on stdout, and then keeps the
services alive, publishing nothing, until it is killed (SIGTERM, SIGINT) or
--seconds have passed.

    python3 create_services_first.py --service panda/joint_state \\
        --service panda/skin --service panda/tof --service panda/command

Only the `iceoryx2` package from PyPI is used (version 0.10.0, the version
of the Rust crate priostack links: examples/requirements.txt).
"""

import argparse
import os
import re
import signal
import sys
import time

import iceoryx2 as iox2

# The settings of every priostack iceoryx2 service, shared with the driver
# (docs/PAYLOADS.md, "iceoryx2 services").
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from driver import (  # noqa: E402
    HISTORY_SIZE,
    MAX_PUBLISHERS,
    MAX_SUBSCRIBERS,
    PAYLOAD_ALIGNMENT,
    PAYLOAD_TYPE_NAME,
    SUBSCRIBER_MAX_BORROWED_SAMPLES,
    SUBSCRIBER_MAX_BUFFER_SIZE,
    priostack_service,
)

# priostack does not set these two: it gets iceoryx2 0.10's defaults when it
# creates a service and does not check them when it opens one.
MAX_NODES = 20
SAFE_OVERFLOW = True


def create_service(node, name):
    """Create (never open) the publish-subscribe service `name`."""
    return (
        priostack_service(node, name)
        .max_nodes(MAX_NODES)
        .enable_safe_overflow(SAFE_OVERFLOW)
        .create()
    )


def type_detail(detail):
    """(variant, type name, size, alignment) of an iceoryx2 `TypeDetail`.

    The Python binding has no getters for them; its text is Rust's Debug form,
    `TypeDetail { variant: Dynamic, type_name: StaticString<256> { len: 2,
    data: "u8" }, size: 1, alignment: 8 }`.
    """
    text = str(detail)
    m = re.search(
        r'variant: (\w+),.*data: "(.*)" \}, size: (\d+), alignment: (\d+)', text
    )
    if not m:
        return text
    return (m.group(1), m.group(2), int(m.group(3)), int(m.group(4)))


def recorded_settings(service):
    """The settings iceoryx2 stored for `service`, as comparable values."""
    c = service.static_config
    return {
        "payload": type_detail(c.message_type_details.payload),
        "user header": type_detail(c.message_type_details.user_header),
        "history size": c.history_size,
        "subscriber max buffer size": c.subscriber_max_buffer_size,
        "subscriber max borrowed samples": c.subscriber_max_borrowed_samples,
        "max publishers": c.max_publishers,
        "max subscribers": c.max_subscribers,
        "max nodes": c.max_nodes,
        "safe overflow": c.has_safe_overflow,
    }


EXPECTED = {
    "payload": ("Dynamic", PAYLOAD_TYPE_NAME, 1, PAYLOAD_ALIGNMENT),
    "user header": ("FixedSize", "()", 0, 1),
    "history size": HISTORY_SIZE,
    "subscriber max buffer size": SUBSCRIBER_MAX_BUFFER_SIZE,
    "subscriber max borrowed samples": SUBSCRIBER_MAX_BORROWED_SAMPLES,
    "max publishers": MAX_PUBLISHERS,
    "max subscribers": MAX_SUBSCRIBERS,
    "max nodes": MAX_NODES,
    "safe overflow": SAFE_OVERFLOW,
}


class Stop(Exception):
    pass


def on_signal(signum, _frame):
    raise Stop(signum)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--service",
        action="append",
        required=True,
        metavar="NAME",
        help="service name (= priostack topic) to create; repeat for each topic",
    )
    ap.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="give up after this long (default: hold the services until killed)",
    )
    ap.add_argument("--node-name", default="priostack-create-services-first")
    args = ap.parse_args()

    # Exit cleanly on SIGTERM/SIGINT so the services' shared memory is removed
    # (a SIGKILLed holder leaves a dead node that priostack cleans up on open).
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        return hold(args)
    except Stop:
        # Killed before `created`: the services may not all exist.
        return 1


def hold(args) -> int:
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(args.node_name))
        # Python handles the signals itself (main).
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )

    services = []
    for name in args.service:
        try:
            service = create_service(node, name)
        except Exception as e:  # AlreadyExists, invalid name, ...
            print(f"cannot create service `{name}`: {e!r}", file=sys.stderr)
            return 1
        got = recorded_settings(service)
        wrong = {k: (v, EXPECTED[k]) for k, v in got.items() if v != EXPECTED[k]}
        if wrong:
            print(f"service `{name}` recorded other settings (got, wanted): {wrong}", file=sys.stderr)
            return 1
        print(f"service `{name}`: {got}", file=sys.stderr)
        services.append(service)

    print("created", flush=True)

    # Hold the services (their port factories and the node) until killed.
    started = time.monotonic()
    try:
        while args.seconds is None or time.monotonic() - started < args.seconds:
            time.sleep(0.1)
    except Stop:
        pass
    return 0

if __name__ == "__main__":
    sys.exit(main())
