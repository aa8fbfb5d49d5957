#!/usr/bin/env python3
"""A lab's own tactile-skin driver, in Python, publishing to priostack over
iceoryx2 shared memory (the `iceoryx2` package from PyPI).

It writes frames in priostack's documented wire layout (docs/PAYLOADS.md):
a 32-byte header, an 8-byte prefix and one raw u16 per taxel, into a sample
loaned from shared memory, and sends it. The service settings must be the
ones priostack uses for every topic (transports/iceoryx2 `SERVICE`).

This demo "presses" a patch of taxels: from --press-after seconds on, taxels
[--first, --first + --count) read --level counts above the baseline; all
others read the baseline, with a little noise.

    python3 driver.py --topic panda/skin --taxels 1140 --seconds 10
"""

import argparse
import ctypes
import os
import random
import struct
import sys
import time

import iceoryx2 as iox2

MAGIC = b"PSTK"
SCHEMA_VERSION = 1
MSG_TACTILE = 3
HEADER = struct.Struct("<4sHHIIQQ")  # magic, version, type, publisher, body_len, sequence, stamp_ns
PREFIX = struct.Struct("<II")  # taxels, reserved

# The settings of every priostack iceoryx2 service (docs/PAYLOADS.md,
# "iceoryx2 services"; a service created with less is one priostack cannot open).
PAYLOAD_TYPE_NAME = "u8"  # iox2.Slice[ctypes.c_uint8]: dynamic slice, element size 1
PAYLOAD_ALIGNMENT = 8
HISTORY_SIZE = 1
SUBSCRIBER_MAX_BUFFER_SIZE = 16
SUBSCRIBER_MAX_BORROWED_SAMPLES = 2
MAX_PUBLISHERS = 4
MAX_SUBSCRIBERS = 8


def priostack_service(node, name):
    """The builder of the publish-subscribe service `name` with priostack's
    settings; finish it with `.open_or_create()` (or `.create()`)."""
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .payload_alignment(iox2.Alignment.new(PAYLOAD_ALIGNMENT))
        .history_size(HISTORY_SIZE)
        .subscriber_max_buffer_size(SUBSCRIBER_MAX_BUFFER_SIZE)
        .subscriber_max_borrowed_samples(SUBSCRIBER_MAX_BORROWED_SAMPLES)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
    )


def tactile_message(raw, sequence, publisher):
    body = PREFIX.pack(len(raw), 0) + struct.pack(f"<{len(raw)}H", *raw)
    header = HEADER.pack(MAGIC, SCHEMA_VERSION, MSG_TACTILE, publisher, len(body), sequence, time.time_ns())
    return header + body


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--topic", default="panda/skin")
    ap.add_argument("--taxels", type=int, default=1140)  # configs/skins/panda.toml
    ap.add_argument("--rate", type=float, default=20.0, help="frames per second")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--baseline", type=int, default=10000)
    ap.add_argument("--press-after", type=float, default=1.0)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--count", type=int, default=12)
    ap.add_argument("--level", type=int, default=600)
    args = ap.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    service = priostack_service(node, args.topic).open_or_create()
    size = HEADER.size + PREFIX.size + 2 * args.taxels
    publisher = service.publisher_builder().initial_max_slice_len(size).create()
    # A new id per run tells subscribers the sequence starts again.
    publisher_id = (time.time_ns() ^ (os.getpid() << 16)) & 0xFFFFFFFF or 1

    rng = random.Random(1)
    period = 1.0 / args.rate
    started = time.monotonic()
    sequence = 0
    while time.monotonic() - started < args.seconds:
        sequence += 1
        pressed = time.monotonic() - started >= args.press_after
        raw = [args.baseline + rng.randint(-20, 20) for _ in range(args.taxels)]
        if pressed:
            for k in range(args.first, min(args.first + args.count, args.taxels)):
                raw[k] = args.baseline + args.level
        msg = tactile_message(raw, sequence, publisher_id)
        sample = publisher.loan_slice_uninit(len(msg))
        # Write the frame straight into the shared-memory sample.
        ctypes.memmove(sample.payload().as_ptr(), msg, len(msg))
        sample.assume_init().send()
        time.sleep(max(0.0, started + sequence * period - time.monotonic()))
    print(f"published {sequence} tactile frames of {args.taxels} taxels on {args.topic}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
