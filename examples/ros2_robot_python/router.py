#!/usr/bin/env python3
"""A zenoh router standing in for rmw_zenoh's `rmw_zenohd` (which is a plain
zenoh router listening on tcp/[::]:7447): for machines without ROS 2.

    python3 router.py --listen tcp/127.0.0.1:7447

Prints "ready" once listening; runs until SIGTERM or Ctrl-C.
"""

import argparse
import signal
import sys
import threading

from rmw_zenoh import open_session


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default="tcp/127.0.0.1:7447")
    args = ap.parse_args()
    session = open_session("router", listen=[args.listen])
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    print("ready", flush=True)
    while not stop.wait(1.0):
        pass
    session.close()


if __name__ == "__main__":
    main()
