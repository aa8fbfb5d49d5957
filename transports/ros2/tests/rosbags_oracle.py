"""The independent side of transports/ros2/tests/rosbags.rs: PyPI rosbags'
RIHS01 hashes and CDR (de)serialisation of the ROS 2 Jazzy message
definitions. Reads one JSON request on stdin, writes one JSON answer:

  {"hash": [typename...],
   "serialize": [[typename, fields]...],      fields as JSON, arrays as lists
   "deserialize": [[typename, hex]...]}
  -> {"hash": {...}, "serialize": [hex...], "deserialize": [fields...]}
"""

import json
import sys

import numpy as np
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_JAZZY)
NUMERIC = {"float64": np.float64, "uint16": np.uint16, "uint8": np.uint8}


def build(typename, fields):
    cls = ts.types[typename]
    kwargs = {}
    for name, (kind, arg) in ts.fielddefs[typename][1]:
        v = fields[name]
        if kind == 2:  # nested message
            kwargs[name] = build(arg, v)
        elif kind == 4 and arg[0][0] == 1 and arg[0][1][0] in NUMERIC:  # sequence of a primitive
            kwargs[name] = np.array(v, dtype=NUMERIC[arg[0][1][0]])
        elif kind == 4 and arg[0][0] == 2:  # sequence of messages
            kwargs[name] = [build(arg[0][1], x) for x in v]
        else:
            kwargs[name] = v
    return cls(**kwargs)


def plain(msg):
    if hasattr(msg, "__dataclass_fields__"):
        return {k: plain(getattr(msg, k)) for k in msg.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(msg, np.ndarray):
        return [x.item() for x in msg]
    if isinstance(msg, list):
        return [plain(x) for x in msg]
    return msg


req = json.load(sys.stdin)
out = {
    "hash": {t: ts.hash_rihs01(t) for t in req.get("hash", [])},
    "serialize": [bytes(ts.serialize_cdr(build(t, f), t, little_endian=True)).hex()
                  for t, f in req.get("serialize", [])],
    "deserialize": [plain(ts.deserialize_cdr(bytes.fromhex(h), t)) for t, h in req.get("deserialize", [])],
}
json.dump(out, sys.stdout)
