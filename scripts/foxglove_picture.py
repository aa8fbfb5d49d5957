#!/usr/bin/env python3
"""Render one frame of a priostack recording's Foxglove channels to a PNG, headless.

    python foxglove_picture.py REC.mcap OUT.png [--time SECONDS]

Draws, at one time, what Foxglove's 3D panel shows (docs/FOXGLOVE.md): the arm
(link origins as a polyline, and the /priostack/body geometry placed by the
/tf tree), the ToF points coloured by fate, the scene boxes, the obstacle
clusters and the contact arrows. --time is the controller time in seconds
(the recording's log time / 1e9); every channel shows its last message at or
before it. Without --time: the time with the most fate-0 points among the
times that have a contact arrow, else the time with the most fate-0 points.
Needs mcap, mcap-protobuf-support, numpy and matplotlib
(examples/requirements.txt).
"""

import argparse
import bisect
import json
import os
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

TOF_PREFIX = "/priostack/tof/"
TASK_PREFIX = "/priostack/task/"
# docs/FOXGLOVE.md, "ToF point fates".
FATES = {0: ("limegreen", "cluster"), 1: ("gold", "noise"), 2: ("grey", "far"),
         3: ("royalblue", "self"), 4: ("red", "invalid"), 5: ("white", "unclassified")}
NUMPY_TYPE = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}


# --------------------------------------------------------------------------- reading

def read_recording(path):
    factory = DecoderFactory()
    decoders = {}
    out = defaultdict(list)
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            topic = channel.topic
            if topic.startswith("/priostack/input/") or topic in ("/priostack/cycle", "/priostack/monitor"):
                continue
            if channel.message_encoding == "json":
                value = json.loads(message.data)
            elif channel.message_encoding == "protobuf":
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = decoders[channel.id] = factory.decoder_for("protobuf", schema)
                value = dec(message.data) if dec else None
            else:
                continue
            out[topic].append((message.log_time, value))
    return out


def at(msgs, t, fallback_first=False):
    """The last message at or before t (or the first one if asked and none is)."""
    if not msgs:
        return None
    i = bisect.bisect_right([m[0] for m in msgs], t)
    if i == 0:
        return msgs[0][1] if fallback_first else None
    return msgs[i - 1][1]


def cloud(pc):
    """PointCloud -> (N x 3 float array, N fates), from the message's own fields."""
    f = {e.name: (e.offset, e.type) for e in pc.fields}
    if pc.point_stride <= 0 or not all(k in f for k in ("x", "y", "z")):
        return np.zeros((0, 3)), np.zeros(0, int)
    names = [k for k in ("x", "y", "z", "fate") if k in f]
    dt = np.dtype({"names": names, "formats": [NUMPY_TYPE[f[k][1]] for k in names],
                   "offsets": [f[k][0] for k in names], "itemsize": pc.point_stride})
    n = len(pc.data) // pc.point_stride
    a = np.frombuffer(pc.data[:n * pc.point_stride], dtype=dt)
    p = np.column_stack([a["x"], a["y"], a["z"]]).astype(float)
    if pc.HasField("pose"):
        p = (pose_matrix(pc.pose) @ np.c_[p, np.ones(len(p))].T).T[:, :3]
    fate = a["fate"].astype(int) if "fate" in names else np.full(n, 5)
    return p, fate


# --------------------------------------------------------------------------- geometry

def quat_matrix(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    n = x * x + y * y + z * z + w * w
    if n == 0:
        return np.eye(3)
    s = 2.0 / n
    return np.array([
        [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
        [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
        [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
    ])


def pose_matrix(pose):
    m = np.eye(4)
    m[:3, :3] = quat_matrix(pose.orientation) if pose.HasField("orientation") else np.eye(3)
    m[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return m


class Tree:
    def __init__(self, tf_msg, root):
        self.root = root
        self.parent = {}
        for tr in (tf_msg.transforms if tf_msg is not None else []):
            m = np.eye(4)
            m[:3, :3] = quat_matrix(tr.rotation)
            m[:3, 3] = [tr.translation.x, tr.translation.y, tr.translation.z]
            self.parent[tr.child_frame_id] = (tr.parent_frame_id, m)

    def to_root(self, frame):
        m, cur, seen = np.eye(4), frame, set()
        while cur != self.root:
            if cur not in self.parent or cur in seen:
                return None
            seen.add(cur)
            p, t = self.parent[cur]
            m = t @ m
            cur = p
        return m

    def chain(self, tip):
        out, cur = [tip], tip
        while cur != self.root and cur in self.parent:
            cur = self.parent[cur][0]
            out.append(cur)
        return out[::-1]


def apply(m, pts):
    pts = np.asarray(pts, float).reshape(-1, 3)
    return (m[:3, :3] @ pts.T).T + m[:3, 3]


def cube_faces(size):
    h = np.array([size.x, size.y, size.z]) / 2
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return c, idx


def sphere_faces(size, nu=14, nv=8):
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = np.linspace(0, np.pi, nv)
    r = np.array([size.x, size.y, size.z]) / 2
    pts = np.array([[np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)] for b in v for a in u]) * r
    idx = [(i * nu + j, i * nu + (j + 1) % nu, (i + 1) * nu + (j + 1) % nu, (i + 1) * nu + j)
           for i in range(nv - 1) for j in range(nu)]
    return pts, idx


def cylinder_faces(prim, n=16):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rx, ry, h = prim.size.x / 2, prim.size.y / 2, prim.size.z / 2
    bs = prim.bottom_scale if prim.bottom_scale or prim.top_scale else 1.0
    ts = prim.top_scale if prim.bottom_scale or prim.top_scale else 1.0
    bottom = np.c_[rx * bs * np.cos(a), ry * bs * np.sin(a), np.full(n, -h)]
    top = np.c_[rx * ts * np.cos(a), ry * ts * np.sin(a), np.full(n, h)]
    idx = [(j, (j + 1) % n, n + (j + 1) % n, n + j) for j in range(n)]
    idx += [tuple(range(n)), tuple(range(n, 2 * n))]
    return np.vstack([bottom, top]), idx


def rgba(c, default, alpha=None):
    if c is None or (c.r == 0 and c.g == 0 and c.b == 0 and c.a == 0):
        col = list(matplotlib.colors.to_rgba(default))
    else:
        col = [c.r, c.g, c.b, c.a]
    if alpha is not None:
        col[3] = min(col[3], alpha) if col[3] > 0 else alpha
    return tuple(col)


class Scene:
    """Accumulates polygons, lines and the points that bound the view."""

    def __init__(self, ax):
        self.ax = ax
        self.bounds = []

    def polys(self, pts, idx, colour, edge=None, lw=0.3):
        faces = [[pts[i] for i in f] for f in idx]
        pc = Poly3DCollection(faces, facecolors=[colour], edgecolors=edge or (0, 0, 0, 0.25), linewidths=lw)
        self.ax.add_collection3d(pc)
        self.bounds.append(pts)

    def entity(self, e, tree, default, alpha=None, label_texts=True):
        base = tree.to_root(e.frame_id) if e.frame_id else np.eye(4)
        if base is None:
            print(f"foxglove_picture: entity {e.id}: frame {e.frame_id!r} not in /tf, skipped", file=sys.stderr)
            return
        for p in e.cubes:
            pts, idx = cube_faces(p.size)
            self.polys(apply(base @ pose_matrix(p.pose), pts), idx, rgba(p.color, default, alpha))
        for p in e.spheres:
            pts, idx = sphere_faces(p.size)
            self.polys(apply(base @ pose_matrix(p.pose), pts), idx, rgba(p.color, default, alpha), lw=0)
        for p in e.cylinders:
            pts, idx = cylinder_faces(p)
            self.polys(apply(base @ pose_matrix(p.pose), pts), idx, rgba(p.color, default, alpha), lw=0)
        for p in e.triangles:
            pts = apply(base @ pose_matrix(p.pose), [[q.x, q.y, q.z] for q in p.points])
            ind = list(p.indices) or list(range(len(pts)))
            idx = [tuple(ind[i:i + 3]) for i in range(0, len(ind) - 2, 3)]
            if idx:
                self.polys(pts, idx, rgba(p.color, default, alpha), lw=0.2)
        for p in e.lines:
            pts = apply(base @ pose_matrix(p.pose), [[q.x, q.y, q.z] for q in p.points])
            ind = list(p.indices) or list(range(len(pts)))
            col = rgba(p.color, default)
            if p.type == 2:  # LINE_LIST
                segs = [(ind[i], ind[i + 1]) for i in range(0, len(ind) - 1, 2)]
            else:            # LINE_STRIP, LINE_LOOP
                segs = list(zip(ind, ind[1:])) + ([(ind[-1], ind[0])] if p.type == 1 and ind else [])
            for i, j in segs:
                self.ax.plot(*zip(pts[i], pts[j]), color=col, lw=1.2, ls="--")
        for p in e.arrows:
            m = base @ pose_matrix(p.pose)
            length = p.shaft_length + p.head_length
            tail, d = m[:3, 3], m[:3, 0] * length
            self.ax.quiver(*tail, *d, color=rgba(p.color, "darkorange"), lw=2.5,
                           arrow_length_ratio=(p.head_length / length) if length > 0 else 0.3)
            self.bounds.append(np.array([tail, tail + d]))
        if label_texts:
            for p in e.texts:
                pos = apply(base @ pose_matrix(p.pose), [[0, 0, 0]])[0]
                self.ax.text(*pos, " " + p.text, fontsize=8, color="black")


# --------------------------------------------------------------------------- time

def choose_time(rec):
    """(time, why): most fate-0 points among times with a contact arrow, else most fate-0."""
    events = []
    for topic in rec:
        if topic.startswith(TOF_PREFIX) or topic == "/priostack/contacts":
            events += [(t, topic, v) for t, v in rec[topic]]
    events.sort(key=lambda e: e[0])
    fate0, contact = {}, False
    best = {True: None, False: None}  # has contact -> (count, time)
    i = 0
    while i < len(events):
        t = events[i][0]
        while i < len(events) and events[i][0] == t:
            _, topic, v = events[i]
            if topic == "/priostack/contacts":
                contact = any(len(e.arrows) for e in v.entities)
            else:
                fate0[topic] = int((cloud(v)[1] == 0).sum())
            i += 1
        n = sum(fate0.values())
        for key in {contact, False}:
            if best[key] is None or n > best[key][0]:
                best[key] = (n, t)
    if best[True] is not None:
        return best[True][1], f"most fate-0 points ({best[True][0]}) with a contact"
    if best[False] is not None:
        return best[False][1], f"most fate-0 points ({best[False][0]}), no contact recorded"
    tfs = rec.get("/tf", [])
    if tfs:
        return tfs[len(tfs) // 2][0], "middle /tf message (no ToF)"
    return 0, "no /tf"


# --------------------------------------------------------------------------- main

def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("out")
    ap.add_argument("--time", type=float, help="controller time in seconds (default: chosen, see above)")
    args = ap.parse_args()

    rec = read_recording(args.recording)
    stack = at(rec.get("/priostack/stack", []), 0, fallback_first=True) or {}
    robot = stack.get("robot", {})
    if args.time is not None:
        t, why = int(round(args.time * 1e9)), "--time"
    else:
        t, why = choose_time(rec)
    tf_msg = at(rec.get("/tf", []), t, fallback_first=True)
    if tf_msg is None:
        sys.exit("foxglove_picture: the recording has no /tf")
    base = robot.get("base")
    if not base:  # the root of the /tf tree
        children = {tr.child_frame_id for tr in tf_msg.transforms}
        roots = [tr.parent_frame_id for tr in tf_msg.transforms if tr.parent_frame_id not in children]
        base = roots[0] if roots else "world"
    tree = Tree(tf_msg, base)

    fig = plt.figure(figsize=(12, 9), dpi=100)
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    sc = Scene(ax)

    # the arm
    tip = robot.get("tip")
    if tip is None or tip not in tree.parent:
        leaves = set(tree.parent) - {p for p, _ in tree.parent.values()}
        leaves = [f for f in leaves if not f.startswith("tof/")]
        tip = max(leaves, key=lambda f: len(tree.chain(f))) if leaves else base
    chain = tree.chain(tip)
    origins = np.array([tree.to_root(link)[:3, 3] for link in chain])
    body = at(rec.get("/priostack/body", []), t, fallback_first=True)
    for e in (body.entities if body is not None else []):
        sc.entity(e, tree, "slategrey", alpha=0.35)
    ax.plot(*origins.T, "-o", color="black", lw=2, ms=4, label="link origins")
    sc.bounds.append(origins)
    for f in tree.parent:
        if f.startswith("tof/"):
            m = tree.to_root(f)
            if m is not None:
                ax.scatter(*m[:3, 3], marker="^", s=14, color="purple")

    # the scene, obstacles and contacts
    for topic, colour, alpha in (("/priostack/scene", "tan", 0.3), ("/priostack/obstacles", "orangered", 0.25)):
        msg = at(rec.get(topic, []), t, fallback_first=(topic == "/priostack/scene"))
        for e in (msg.entities if msg is not None else []):
            sc.entity(e, tree, colour, alpha=alpha)
    contacts = at(rec.get("/priostack/contacts", []), t)
    n_arrows = 0
    for e in (contacts.entities if contacts is not None else []):
        sc.entity(e, tree, "darkorange")
        n_arrows += len(e.arrows)

    # ToF points
    pts, fates = [], []
    for topic in sorted(k for k in rec if k.startswith(TOF_PREFIX)):
        pc = at(rec[topic], t)
        if pc is not None:
            p, f = cloud(pc)
            pts.append(p)
            fates.append(f)
    pts = np.vstack(pts) if pts else np.zeros((0, 3))
    fates = np.concatenate(fates) if fates else np.zeros(0, int)
    near = pts[np.isin(fates, [0, 1, 3])]
    if len(near):
        sc.bounds.append(near)

    # equal scaling around what matters; far points (fates 2, 4) may fall outside
    allp = np.vstack([b for b in sc.bounds if len(b)]) if sc.bounds else np.zeros((1, 3))
    lo, hi = allp.min(0), allp.max(0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.1, 0.1)
    inside = np.all(np.abs(pts - centre) <= half, axis=1) if len(pts) else np.zeros(0, bool)
    for fate, (colour, name) in FATES.items():
        sel = (fates == fate) & inside
        total = int((fates == fate).sum())
        if total:
            ax.scatter(*pts[sel].T, s=10, color=colour, edgecolors="black" if fate == 5 else "none",
                       linewidths=0.3, depthshade=False, label=f"{fate} {name} ({total})")
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=22, azim=-60)
    ax.legend(loc="upper left", fontsize=9, title="ToF fates", title_fontsize=9)

    tasks = []
    for task in stack.get("tasks", []):
        name = task.get("name")
        state = at(rec.get(TASK_PREFIX + str(name), []), t)
        act = state.get("activation") if isinstance(state, dict) else None
        tasks.append(f"{name} ({act:.2f})" if isinstance(act, (int, float)) else str(name))
    outside = int((~inside).sum())
    title = (f"{os.path.basename(args.recording)}  t = {t / 1e9:.3f} s  ({why})\n"
             f"{len(pts)} ToF points" + (f", {outside} outside the view" if outside else "")
             + f", {n_arrows} contact arrows")
    if tasks:
        title += "\ntasks: " + ", ".join(tasks)
    ax.set_title(title, fontsize=10)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.92)
    fig.savefig(args.out, dpi=100)
    print(json.dumps({"time": t, "time_s": t / 1e9, "why": why, "points": int(len(pts)),
                      "contact_arrows": n_arrows, "out": os.path.abspath(args.out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
