#!/usr/bin/env python3
"""Check the Foxglove channels of a priostack recording (docs/FOXGLOVE.md).

    python check_recording.py REC.mcap --priostack BIN [--expect-obstacles]
        [--expect-contacts] [--expect-boxes] [--samples N]

Reads the MCAP with `mcap`; the protobuf channels are decoded from the
schemas stored in the file (mcap-protobuf-support's decoder factory), the JSON
channels with json. Checks:

  * /tf: N messages spread over the run; each is compared with the
    /priostack/cycle message of the same log time: its q through
    `BIN robot URDF --base B --tip T --q ...` (the controller's own forward
    kinematics) against the /tf transforms composed from the base link to
    every link of the chain, position and rotation within 1e-9. Every ToF
    sensor frame `tof/<input>/<s>` hangs from a link of the chain.
  * /priostack/body has an entity on a link; /robot_description has a URDF.
  * /priostack/tof/<input>: the PointCloud layout is the documented one
    (stride 17, x/y/z float32, red/green/blue/alpha/fate uint8), fates 0-5
    with the documented colours.
  * --expect-obstacles: fate-0 points and obstacle cubes; --expect-contacts:
    contact arrows; --expect-boxes: scene cubes.

Prints a JSON summary on stdout (keys: ok, file, topics, tf, body_entities,
robot_description_bytes, points, obstacle_entities, contact_entities,
scene_boxes, failures); exits 1, with every failure on stderr, if a check
fails.
"""

import argparse
import json
import os
import subprocess
import sys
from collections import Counter, defaultdict

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

TOL = 1e-9
STRIDE = 17
# name -> (offset, foxglove.PackedElementField.NumericType): UINT8 = 1, FLOAT32 = 7.
LAYOUT = {
    "x": (0, 7), "y": (4, 7), "z": (8, 7),
    "red": (12, 1), "green": (13, 1), "blue": (14, 1), "alpha": (15, 1),
    "fate": (16, 1),
}
NUMPY_TYPE = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}
FATES = {0: "green", 1: "yellow", 2: "grey", 3: "blue", 4: "red", 5: "white"}
TOF_PREFIX = "/priostack/tof/"


class Failures:
    def __init__(self):
        self.items = []

    def __call__(self, msg):
        self.items.append(msg)
        print("FAIL " + msg, file=sys.stderr)


def colour_class_ok(fate, r, g, b):
    """Loose check that an RGB value is the colour docs/FOXGLOVE.md names for a fate."""
    hi, lo = max(r, g, b), min(r, g, b)
    if fate == 0:   # green
        return g > r + 40 and g > b + 40
    if fate == 1:   # yellow
        return r > b + 60 and g > b + 60
    if fate == 2:   # grey
        return hi - lo <= 40 and hi >= 40
    if fate == 3:   # blue
        return b > r + 40 and b > g + 20
    if fate == 4:   # red
        return r > g + 60 and r > b + 60
    if fate == 5:   # white
        return lo >= 200 and hi - lo <= 40
    return False


# --------------------------------------------------------------------------- reading

def read_recording(path):
    """All messages as {topic: [(log_time, decoded, schema_name)]}, in log-time order."""
    factory = DecoderFactory()
    decoders = {}
    out = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = channel.topic
            if topic.startswith("/priostack/input/"):
                out[topic].append((message.log_time, None, None))  # counted, not decoded
                continue
            enc = channel.message_encoding
            sname = schema.name if schema is not None else ""
            if enc == "json":
                value = json.loads(message.data)
            elif enc == "protobuf":
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = factory.decoder_for(enc, schema)
                    if dec is None:
                        raise SystemExit(f"{topic}: protobuf channel without a protobuf schema")
                    decoders[channel.id] = dec
                value = dec(message.data)
            else:
                value = None
            out[topic].append((message.log_time, value, sname))
    return out


# --------------------------------------------------------------------------- geometry

def quat_matrix(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0 else 0.0
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def tf_matrix(t):
    m = np.eye(4)
    m[:3, :3] = quat_matrix(t.rotation)
    m[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return m


def compose_to(tree, base, link):
    """base <- link from {child: (parent, 4x4 parent <- child)}; None if not reachable."""
    m = np.eye(4)
    cur, seen = link, set()
    while cur != base:
        if cur not in tree or cur in seen:
            return None
        seen.add(cur)
        parent, t = tree[cur]
        m = t @ m
        cur = parent
    return m


def run_fk(binary, urdf, base, tip, q):
    cmd = [binary, "robot", urdf, "--base", base, "--tip", tip,
           "--q=" + ",".join(repr(float(v)) for v in q)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return None, f"`{' '.join(cmd)}` failed ({p.returncode}): {p.stderr.strip()}"
    return json.loads(p.stdout)["frames"], None


# --------------------------------------------------------------------------- checks

def decode_cloud(pc, topic, t, fail):
    """PointCloud -> structured numpy array (fields taken from the message)."""
    fields = {f.name: (f.offset, f.type) for f in pc.fields}
    if pc.point_stride != STRIDE or fields != LAYOUT:
        fail(f"{topic} @ {t} ns: layout stride {pc.point_stride}, fields {fields} "
             f"differ from the documented stride {STRIDE}, fields {LAYOUT}")
    if pc.point_stride <= 0 or len(pc.data) % pc.point_stride != 0:
        fail(f"{topic} @ {t} ns: {len(pc.data)} data bytes are not a multiple of the stride {pc.point_stride}")
        return None
    for name, (off, typ) in fields.items():
        if typ not in NUMPY_TYPE or off + np.dtype(NUMPY_TYPE[typ]).itemsize > pc.point_stride:
            fail(f"{topic} @ {t} ns: field {name} (offset {off}, type {typ}) does not fit the stride")
            return None
    dt = np.dtype({"names": list(fields), "formats": [NUMPY_TYPE[ty] for _, ty in fields.values()],
                   "offsets": [o for o, _ in fields.values()], "itemsize": pc.point_stride})
    return np.frombuffer(pc.data, dtype=dt)


def check_tf(rec, stack, args, fail, summary):
    robot = stack.get("robot", {})
    urdf, base, tip = robot.get("urdf"), robot.get("base"), robot.get("tip")
    if not (urdf and base and tip):
        fail(f"/priostack/stack: robot.urdf/base/tip missing ({robot})")
        return
    if not os.path.isabs(urdf):
        # The stack message carries the path already resolved against the stack's
        # directory (config::validate); record.dir is that directory.
        urdf = os.path.join(stack.get("record", {}).get("dir", ""), urdf)
    if not os.path.isfile(urdf):
        fail(f"/priostack/stack: URDF {urdf} does not exist here")
        return
    tfs = rec.get("/tf", [])
    info = summary["tf"]
    info["messages"] = len(tfs)
    if not tfs:
        fail("/tf: no messages")
        return
    cycles = {}
    for t, c, _ in rec.get("/priostack/cycle", []):
        cycles[t] = c  # several cycles at one log time: the last one written
    n = max(1, min(args.samples, len(tfs)))
    idx = sorted({round(i * (len(tfs) - 1) / max(1, n - 1)) for i in range(n)})
    max_pos = max_rot = 0.0
    links = []
    for i in idx:
        t, msg, _ = tfs[i]
        cyc = cycles.get(t)
        if cyc is None:
            near = min(cycles, key=lambda c: abs(c - t)) if cycles else None
            fail(f"/tf @ {t} ns: no /priostack/cycle message with that log time"
                 + (f" (nearest {near} ns)" if near is not None else " (no cycles recorded)"))
            continue
        q = cyc.get("q")
        if not isinstance(q, list) or not all(isinstance(v, (int, float)) for v in q):
            fail(f"/priostack/cycle @ {t} ns: q is not a list of finite numbers: {q}")
            continue
        for tr in msg.transforms:
            ts = tr.timestamp.seconds * 1_000_000_000 + tr.timestamp.nanos
            if tr.HasField("timestamp") and ts != t:
                fail(f"/tf @ {t} ns: transform {tr.child_frame_id} has timestamp {ts} ns != log time")
                break
        tree = {}
        for tr in msg.transforms:
            if tr.child_frame_id in tree:
                fail(f"/tf @ {t} ns: frame {tr.child_frame_id} has two transforms")
            tree[tr.child_frame_id] = (tr.parent_frame_id, tf_matrix(tr))
        frames, err = run_fk(args.priostack, urdf, base, tip, q)
        if err:
            fail(f"/tf @ {t} ns: {err}")
            continue
        links = list(frames)
        for link, fr in frames.items():
            m = compose_to(tree, base, link)
            if m is None:
                fail(f"/tf @ {t} ns: link {link} is not connected to the base {base}")
                continue
            dp = float(np.abs(m[:3, 3] - np.array(fr["position"], float)).max())
            dr = float(np.abs(m[:3, :3] - np.array(fr["rotation"], float)).max())
            max_pos, max_rot = max(max_pos, dp), max(max_rot, dr)
            if dp > TOL or dr > TOL:
                fail(f"/tf @ {t} ns: link {link} differs from `priostack robot` "
                     f"(position {dp:.3e}, rotation {dr:.3e} > {TOL})")
        info["checked_times"].append(t)
    info["links"] = links
    info["max_fk_error"] = {"position": max_pos, "rotation": max_rot}
    info["max_error"] = max(max_pos, max_rot)
    # ToF sensor frames: every /tf message, hung from a chain link.
    tof, reported = {}, set()
    for t, msg, _ in tfs:
        for tr in msg.transforms:
            if tr.child_frame_id.startswith("tof/"):
                tof.setdefault(tr.child_frame_id, tr.parent_frame_id)
                key = (tr.child_frame_id, tr.parent_frame_id)
                if links and tr.parent_frame_id not in links and key not in reported:
                    reported.add(key)
                    fail(f"/tf @ {t} ns: ToF frame {tr.child_frame_id} hangs from "
                         f"{tr.parent_frame_id!r}, not a link of the chain")
    bad = [f for f in tof if len(f.split("/")) != 3 or not f.split("/")[2].isdigit()]
    if bad:
        fail(f"/tf: ToF frames not of the form tof/<input>/<s>: {sorted(bad)}")
    info["tof_frames"] = sorted(tof)
    for topic in rec:
        if topic.startswith(TOF_PREFIX):
            inp = topic[len(TOF_PREFIX):]
            if not any(f.startswith(f"tof/{inp}/") for f in tof):
                fail(f"/tf: no ToF sensor frame tof/{inp}/<s> although {topic} is recorded")


def entities_with(rec, topic, kind):
    return [e for _, m, _ in rec.get(topic, []) for e in m.entities if len(getattr(e, kind)) > 0]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("--priostack", required=True, help="the priostack binary (for `priostack robot`)")
    ap.add_argument("--expect-obstacles", action="store_true")
    ap.add_argument("--expect-contacts", action="store_true")
    ap.add_argument("--expect-boxes", action="store_true")
    ap.add_argument("--samples", type=int, default=5, help="/tf messages checked against FK (default 5)")
    args = ap.parse_args()

    fail = Failures()
    rec = read_recording(args.recording)
    summary = {
        "ok": False, "file": os.path.abspath(args.recording),
        "topics": {t: len(v) for t, v in sorted(rec.items())},
        "tf": {"messages": 0, "checked_times": [], "links": [], "tof_frames": [],
               "max_fk_error": None, "max_error": None},
        "body_entities": 0, "robot_description_bytes": 0,
        "points": {"clouds": 0, "total": 0, "by_fate": {}, "by_input": {}, "colours": {}},
        "obstacle_entities": 0, "contact_entities": 0, "scene_boxes": 0,
    }

    stacks = rec.get("/priostack/stack", [])
    stack = stacks[0][1] if stacks else None
    if stack is None:
        fail("/priostack/stack: no message")
    else:
        check_tf(rec, stack, args, fail, summary)
    base = (stack or {}).get("robot", {}).get("base")
    links = set(summary["tf"]["links"])
    if not links:  # FK did not run: the links /tf names
        links = {base} | {f for _, m, _ in rec.get("/tf", [])[:1] for tr in m.transforms
                          for f in (tr.parent_frame_id, tr.child_frame_id) if not f.startswith("tof/")}

    body = [e for _, m, _ in rec.get("/priostack/body", []) for e in m.entities]
    summary["body_entities"] = len(body)
    on_links = [e for e in body if e.frame_id in links]
    if not on_links:
        fail(f"/priostack/body: no entity on a link of the chain "
             f"({len(body)} entities, frames {sorted({e.frame_id for e in body})})")

    descs = rec.get("/robot_description", [])
    text = descs[0][1].get("data", "") if descs and isinstance(descs[0][1], dict) else ""
    summary["robot_description_bytes"] = len(text)
    if "<robot" not in text:
        fail(f"/robot_description: no URDF text ({len(descs)} messages)")

    pts = summary["points"]
    by_fate, colours = Counter(), {}
    for topic in sorted(t for t in rec if t.startswith(TOF_PREFIX)):
        inp = Counter()
        for t, pc, _ in rec[topic]:
            pts["clouds"] += 1
            if base and pc.frame_id != base:
                fail(f"{topic} @ {t} ns: frame_id {pc.frame_id!r}, not the base {base!r}")
            a = decode_cloud(pc, topic, t, fail)
            if a is None or "fate" not in a.dtype.names:
                continue
            for fate, r, g, b in set(zip(a["fate"].tolist(), a["red"].tolist(),
                                         a["green"].tolist(), a["blue"].tolist())):
                if fate not in FATES:
                    fail(f"{topic} @ {t} ns: unknown fate {fate}")
                elif not colour_class_ok(fate, r, g, b):
                    fail(f"{topic} @ {t} ns: fate {fate} coloured ({r}, {g}, {b}), not {FATES[fate]}")
                colours.setdefault(str(fate), [r, g, b])
            if not np.isfinite(a["x"]).all() or not np.isfinite(a["y"]).all() or not np.isfinite(a["z"]).all():
                fail(f"{topic} @ {t} ns: non-finite point coordinates")
            inp.update(a["fate"].tolist())
        by_fate.update(inp)
        pts["by_input"][topic[len(TOF_PREFIX):]] = {str(k): v for k, v in sorted(inp.items())}
    pts["by_fate"] = {str(k): v for k, v in sorted(by_fate.items())}
    pts["total"] = sum(by_fate.values())
    pts["colours"] = dict(sorted(colours.items()))

    obstacles = entities_with(rec, "/priostack/obstacles", "cubes")
    contacts = entities_with(rec, "/priostack/contacts", "arrows")
    boxes = entities_with(rec, "/priostack/scene", "cubes")
    summary["obstacle_entities"] = len(obstacles)
    summary["contact_entities"] = len(contacts)
    summary["scene_boxes"] = len({e.id for e in boxes})
    if args.expect_obstacles:
        if by_fate.get(0, 0) == 0:
            fail(f"{TOF_PREFIX}<input>: no point with fate 0 (by fate: {pts['by_fate']})")
        if not obstacles:
            fail("/priostack/obstacles: no entity with a cube")
    if args.expect_contacts and not contacts:
        fail("/priostack/contacts: no entity with an arrow")
    if args.expect_boxes and not boxes:
        fail("/priostack/scene: no entity with a cube")

    summary["failures"] = fail.items
    summary["ok"] = not fail.items
    print(json.dumps(summary, indent=1))
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
