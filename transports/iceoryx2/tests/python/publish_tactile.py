"""Publish priostack tactile frames on an iceoryx2 topic from Python.

Usage: python publish_tactile.py TOPIC TAXELS COUNT

The service settings are those of priostack_iceoryx2::SERVICE
(transports/README.md); the message layout is docs/PAYLOADS.md
(core/engine/src/wire): 32-byte header, 8-byte prefix, u16 taxels.
"""

import ctypes
import struct
import sys
import time

import iceoryx2 as iox2

TACTILE = 3


def frame(publisher_id: int, seq: int, raw: list[int]) -> bytes:
    body = struct.pack("<II", len(raw), 0) + struct.pack(f"<{len(raw)}H", *raw)
    header = struct.pack(
        "<4sHHIIQQ", b"PSTK", 1, TACTILE, publisher_id, len(body), seq, time.time_ns()
    )
    return header + body


def main() -> None:
    topic, taxels, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    service = (
        node.service_builder(iox2.ServiceName.new(topic))
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .payload_alignment(iox2.Alignment.new(8))
        .history_size(1)
        .subscriber_max_buffer_size(16)
        .subscriber_max_borrowed_samples(2)
        .max_publishers(4)
        .max_subscribers(8)
        .enable_safe_overflow(True)
        .open_or_create()
    )
    msg_len = 40 + 2 * taxels
    publisher = (
        service.publisher_builder()
        .initial_max_slice_len(msg_len)
        .allocation_strategy(iox2.AllocationStrategy.Static)
        .create()
    )
    print("ready", flush=True)
    for seq in range(1, count + 1):
        msg = frame(4242, seq, [10_000 + seq + i for i in range(taxels)])
        sample = publisher.loan_slice_uninit(len(msg))
        ctypes.memmove(sample.payload_ptr, msg, len(msg))
        sample.assume_init().send()
        time.sleep(0.01)
    print("sent", flush=True)
    # Stay until the subscriber has what it needs.
    sys.stdin.readline()


if __name__ == "__main__":
    main()
