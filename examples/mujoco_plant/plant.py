#!/usr/bin/env python3
"""MuJoCo plant for priostack: a Franka Panda with its tactile skin and elbow
ToF ring, publishing joint state / skin / ToF and applying joint-velocity
commands, over iceoryx2 or zenoh, in docs/PAYLOADS.md's wire format.

Lockstep (default; docs/PAYLOADS.md "Sim time"):
    priostack run --sim-time configs/stacks/proxy_tact.toml &
    python plant.py --stack configs/stacks/proxy_tact.toml --start 1 --seed 1
Real time:
    priostack run configs/stacks/proxy_tact.toml &
    python plant.py --stack configs/stacks/proxy_tact.toml --real-time
"""

import argparse
import ctypes
import json
import math
import os
import struct
import sys
import time
import tomllib
from fractions import Fraction

import mujoco
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import model as pmodel  # noqa: E402

REPO = pmodel.REPO
MAGIC = b"PSTK"
HEADER = struct.Struct("<4sHHIIQQ")  # magic, version, type, publisher, body_len, sequence, stamp_ns
SEQ_STAMP = struct.Struct("<QQ")      # at offset 16
MSG_JOINT_STATE, MSG_COMMAND, MSG_TACTILE, MSG_TOF = 1, 2, 3, 4
DT = pmodel.TIMESTEP
DT_NS = 1_000_000

# ToF model constants: the built-in simulator's (docs/PAYLOADS.md).
TOF_SIGMA_MM = 7.0
TOF_DROPOUT = 0.01
TOF_STATUS_VALID, TOF_STATUS_DROPPED, TOF_STATUS_NONE = 5, 4, 255
TOF_SUBRAYS = 2  # per side: 2 x 2 sub-rays per zone
SKIN_NOISE = 20.0  # counts
SKIN_RATE_STEPS = 50  # 20 Hz at 1 kHz
BRAKE_DECEL = 10.0  # rad/s^2, real-time mode stale-command brake
STALE_S = 0.020


# --------------------------------------------------------------------------- transports

def set_timer_slack(ns=1000):
    """Linux: make short sleeps short (the default timer slack is 50 us)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, ctypes.c_ulong(ns), 0, 0, 0)  # PR_SET_TIMERSLACK
    except Exception:
        pass


def publisher_id():
    """A fresh non-zero u32 per run and topic (OS entropy; never seeds anything)."""
    while True:
        v = int.from_bytes(os.urandom(4), "little")
        if v:
            return v


class Iox2:
    SETTINGS = dict(alignment=8, history=1, buffer=16, borrowed=2, pubs=4, subs=8, nodes=20)

    def __init__(self):
        import iceoryx2 as iox2
        self.iox2 = iox2
        iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
        self.node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
        self.services = {}

    def service(self, name):
        if name not in self.services:
            iox2 = self.iox2
            self.services[name] = (
                self.node.service_builder(iox2.ServiceName.new(name))
                .publish_subscribe(iox2.Slice[ctypes.c_uint8])
                .payload_alignment(iox2.Alignment.new(8))
                .history_size(1)
                .subscriber_max_buffer_size(16)
                .subscriber_max_borrowed_samples(2)
                .max_publishers(4)
                .max_subscribers(8)
                .max_nodes(20)
                .enable_safe_overflow(True)
                .open_or_create()
            )
        return self.services[name]

    def publisher(self, topic, size):
        pub = self.service(topic).publisher_builder().initial_max_slice_len(size).create()

        class P:
            def __init__(self):
                self.pub = pub
                # The iceoryx2 wheel's `loan_slice_uninit` and `payload()`
                # wrap the native methods in typing checks that cost ~15 us a
                # call; the lockstep loop calls them every step, so use the
                # native ones where this wheel has them.
                self.loan = getattr(pub, "__loan_slice_uninit", pub.loan_slice_uninit)

            def send(self, buf, addr, n):
                s = self.loan(n)
                ctypes.memmove(s.payload_ptr, addr, n)
                s.assume_init().send()
        return P()

    def subscriber(self, topic):
        sub = self.service(topic).subscriber_builder().buffer_size(16).create()
        string_at = ctypes.string_at

        def recv():
            r = sub.receive()
            if r is None:
                return None
            n = getattr(r, "__slice_len", None)
            if n is None:
                n = r.payload().number_of_elements
            data = string_at(r.payload_ptr, n)
            r.delete()
            return data
        return recv


class Zenoh:
    def __init__(self, connect):
        import zenoh
        self.zenoh = zenoh
        cfg = zenoh.Config()
        # A peer that connects to priostack's session (configs/zenoh/peer.json5
        # listens on tcp/127.0.0.1:7447) and listens on nothing itself.
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("connect/endpoints", json.dumps([connect]))
        cfg.insert_json5("listen/endpoints", "[]")
        cfg.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(cfg)

    def publisher(self, topic, size):
        z = self.zenoh
        try:
            pub = self.session.declare_publisher(topic, congestion_control=z.CongestionControl.BLOCK)
        except TypeError:
            pub = self.session.declare_publisher(topic)

        class P:
            def send(self, buf, addr, n):
                pub.put(bytes(buf[:n]))
        return P()

    def subscriber(self, topic):
        sub = self.session.declare_subscriber(topic, self.zenoh.handlers.FifoChannel(256))

        def recv():
            s = sub.try_recv()
            if s is None:
                return None
            return s.payload.to_bytes()
        recv.sub = sub
        return recv


class Message:
    """A preallocated wire message with numpy views onto its arrays."""

    def __init__(self, msg_type, body_len):
        self.n = 32 + body_len
        self.buf = bytearray(self.n + 8)
        self.cbuf = (ctypes.c_char * len(self.buf)).from_buffer(self.buf)
        self.addr = ctypes.addressof(self.cbuf)
        self.pid = publisher_id()
        self.seq = 0
        HEADER.pack_into(self.buf, 0, MAGIC, 1, msg_type, self.pid, body_len, 0, 0)

    def stamp(self, stamp_ns):
        self.seq += 1
        SEQ_STAMP.pack_into(self.buf, 16, self.seq, stamp_ns)


# --------------------------------------------------------------------------- sensors

def load_toml(path):
    with open(path, "rb") as f:
        return tomllib.load(f)


class Skin:
    NORMAL_BAND = 0.03  # m, see spread()

    def __init__(self, m, calib_path):
        c = load_toml(calib_path)
        sk = c["skin"]
        self.baseline = float(sk["baseline"])
        self.min_raw, self.max_raw = float(sk["min_raw"]), float(sk["max_raw"])
        self.pitch = float(sk["pitch"])
        if "counts_per_newton" not in sk:
            raise SystemExit(f"{calib_path}: [skin] has no counts_per_newton: the plant turns contact "
                             f"forces into counts with it (docs/PAYLOADS.md, \"Tactile frames\")")
        self.cpn = float(sk["counts_per_newton"])
        self.sigma = self.pitch
        taxels = []
        for p in c["patch"]:
            for t in p["taxels"]:
                taxels.append((t["id"], p["link"], t["position"], t["normal"]))
        taxels.sort(key=lambda t: t[0])
        assert [t[0] for t in taxels] == list(range(len(taxels))), "taxel ids must be 0..n-1"
        self.n = len(taxels)
        self.by_body = {}
        for link in sorted({t[1] for t in taxels}):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
            if b < 0:
                raise SystemExit(f"skin calibration: link {link} not in the model")
            ids = np.array([t[0] for t in taxels if t[1] == link])
            P = np.array([t[2] for t in taxels if t[1] == link], dtype=float)
            N = np.array([t[3] for t in taxels if t[1] == link], dtype=float)
            self.by_body[b] = (ids, P, N)
        self.force = np.zeros(self.n)
        self.msg = Message(MSG_TACTILE, 8 + 2 * self.n)
        struct.pack_into("<II", self.msg.buf, 32, self.n, 0)
        self.raw = np.frombuffer(self.msg.buf, dtype="<u2", count=self.n, offset=40)
        self.tmp = np.empty(self.n)

    def spread(self, body, p, n_out, fn, accumulate):
        """Force fn (N) at contact point p (link frame), arm->box direction
        n_out (unit, link frame). The skin is a layer over the arm, and MuJoCo's
        contacts are on the convex hulls of the collision meshes, up to a few cm
        off the taxels: a taxel is under the contact when its outward normal
        faces the box (N.n_out > 0), it lies within NORMAL_BAND of p along
        n_out, and its distance from p perpendicular to n_out (lateral) is
        small. Sensed: a taxel under it within 2 pitch laterally. The force is
        spread with a Gaussian of the lateral distance, sigma = pitch, over the
        taxels within 3 sigma, weights normalised (total conserved).
        Returns True if sensed."""
        e = self.by_body.get(body)
        if e is None:
            return False
        ids, P, N = e
        rel = P - p
        along = rel @ n_out
        lat2 = (rel * rel).sum(axis=1) - along * along
        ok = (N @ n_out > 0.0) & (np.abs(along) <= self.NORMAL_BAND)
        sensed = bool(np.any(ok & (lat2 <= (2 * self.pitch) ** 2)))
        if sensed and accumulate:
            near = ok & (lat2 <= (3 * self.sigma) ** 2)
            w = np.exp(-lat2[near] / (2 * self.sigma ** 2))
            self.force[ids[near]] += fn * w / w.sum()
        return sensed

    def frame(self, contacts, rng):
        self.force[:] = 0.0
        for (body, p, n_out, fn, _pen) in contacts:
            self.spread(body, p, n_out, fn, True)
        t = self.tmp
        np.multiply(self.force, self.cpn, out=t)
        t += self.baseline
        t += rng.normal(0.0, SKIN_NOISE, self.n)
        np.rint(t, out=t)
        np.clip(t, self.min_raw, self.max_raw, out=t)
        self.raw[:] = t


class Tof:
    def __init__(self, m, calib_path):
        c = load_toml(calib_path)
        dflt = c.get("defaults", {})
        self.rate_hz = float(dflt.get("rate_hz", 15.0))
        self.sensors = []
        for s in c["tof"]:
            g = {**dflt, **s}
            n = int(g["zones"])
            fov = float(g["fov_deg"])
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, g["link"])
            if b < 0:
                raise SystemExit(f"ToF calibration: link {g['link']} not in the model")
            pitch = fov / n
            dirs = np.empty((n * n * TOF_SUBRAYS * TOF_SUBRAYS, 3))
            r = 0
            for k in range(n * n):
                i, j = divmod(k, n)
                ti = (i - (n - 1) / 2) * pitch
                tj = (j - (n - 1) / 2) * pitch
                for a in range(TOF_SUBRAYS):
                    for bb in range(TOF_SUBRAYS):
                        ax = math.radians(ti + ((a + 0.5) / TOF_SUBRAYS - 0.5) * pitch)
                        ay = math.radians(tj + ((bb + 0.5) / TOF_SUBRAYS - 0.5) * pitch)
                        v = np.array([math.tan(ax), math.tan(ay), 1.0])
                        dirs[r] = v / np.linalg.norm(v)
                        r += 1
            self.sensors.append({
                "name": g.get("name", ""), "body": b, "n": n, "zones": n * n,
                "pos": np.array(g["position"], dtype=float),
                "R": pmodel.rpy_matrix(g["rpy"]), "dirs": dirs, "uz": dirs[:, 2].copy(),
                "max_range": float(g["max_range"]),
                "geomid": np.zeros(len(dirs), dtype=np.int32), "dist": np.zeros(len(dirs)),
                "vec": np.zeros(3 * len(dirs)),
            })
        self.total = sum(s["zones"] for s in self.sensors)
        zs = {s["zones"] for s in self.sensors}
        ns, zps = (len(self.sensors), zs.pop()) if len(zs) == 1 else (1, self.total)
        self.msg = Message(MSG_TOF, 8 + 3 * self.total)
        struct.pack_into("<HHI", self.msg.buf, 32, ns, zps, 0)
        self.dist = np.frombuffer(self.msg.buf, dtype="<u2", count=self.total, offset=40)
        self.status = np.frombuffer(self.msg.buf, dtype=np.uint8, count=self.total, offset=40 + 2 * self.total)
        self.perp = np.zeros(self.total)
        self.body_ids = np.array([s["body"] for s in self.sensors])
        self.positions = np.array([s["pos"] for s in self.sensors])
        # All sub-rays of all sensors in one array, in their link's frame; per
        # sensor a view of it (mj_multiRay writes into the views).
        nr = sum(len(s["dirs"]) for s in self.sensors)
        self.dirs_link = np.zeros((nr, 3))
        self.vec_all = np.zeros((nr, 3))
        self.dist_all = np.zeros(nr)
        self.uz_all = np.zeros(nr)
        self.perp_sub = np.zeros(nr)
        self.pnt = np.zeros((len(self.sensors), 3))
        o = 0
        for i, s in enumerate(self.sensors):
            n = len(s["dirs"])
            sl = slice(o, o + n)
            self.dirs_link[sl] = s["dirs"] @ s["R"].T
            self.uz_all[sl] = s["uz"]
            s["slice"], s["index"], s["nrays"] = sl, i, n
            s["vec"] = self.vec_all[sl].reshape(-1)
            s["dist"] = self.dist_all[sl]
            o += n
        self.groups = []
        for b in dict.fromkeys(s["body"] for s in self.sensors):
            idx = [i for i, s in enumerate(self.sensors) if s["body"] == b]
            if idx == list(range(idx[0], idx[-1] + 1)):
                self.groups.append((b, slice(self.sensors[idx[0]]["slice"].start, self.sensors[idx[-1]]["slice"].stop),
                                    slice(idx[0], idx[-1] + 1)))
            else:
                for i in idx:
                    self.groups.append((b, self.sensors[i]["slice"], slice(i, i + 1)))

    def due_steps(self):
        """Step k of the n-th frame: the first step at or after n / rate_hz."""
        rate = Fraction(str(self.rate_hz))
        n = 0
        while True:
            yield math.ceil(Fraction(n) * 1000 / rate)
            n += 1

    def frame(self, m, d, rng):
        xmat, xpos = d.xmat, d.xpos
        for b, sl, idx in self.groups:  # sensors grouped by link: one matmul per link
            Rl = xmat[b].reshape(3, 3)
            self.pnt[idx] = xpos[b] + self.positions[idx] @ Rl.T
            np.matmul(self.dirs_link[sl], Rl.T, out=self.vec_all[sl])
        r = self.dist_all
        for s in self.sensors:
            sl = s["slice"]
            mujoco.mj_multiRay(m, d, self.pnt[s["index"]], s["vec"], None, 1, s["body"], s["geomid"],
                               s["dist"], None, s["nrays"], s["max_range"])
        # perpendicular distance r * u_z; no hit (-1) -> inf; nearest sub-ray per zone
        np.multiply(r, self.uz_all, out=self.perp_sub)
        self.perp_sub[r < 0] = np.inf
        np.min(self.perp_sub.reshape(self.total, -1), axis=1, out=self.perp)
        hit = self.perp < np.inf
        mm = self.perp * 1000.0
        mm += rng.normal(0.0, TOF_SIGMA_MM, self.total)
        np.rint(mm, out=mm)
        np.clip(mm, 0, 65535, out=mm)
        mm[~hit] = 0.0
        drop = rng.random(self.total) < TOF_DROPOUT
        self.dist[:] = mm
        self.status[:] = np.where(hit, TOF_STATUS_VALID, TOF_STATUS_NONE)
        self.dist[drop] = 0
        self.status[drop] = TOF_STATUS_DROPPED

    def origins(self, d):
        R = d.xmat[self.body_ids].reshape(-1, 3, 3)
        return d.xpos[self.body_ids] + np.einsum("kij,kj->ki", R, self.positions)


# --------------------------------------------------------------------------- plant

class Plant:
    def __init__(self, args):
        self.args = args
        stack_path = os.path.abspath(args.stack)
        stack_dir = os.path.dirname(stack_path)
        stack = load_toml(stack_path)
        rel = lambda p: p if os.path.isabs(p) else os.path.normpath(os.path.join(stack_dir, p))
        urdf = rel(stack["robot"]["urdf"])
        scene_path = args.scene or os.path.join(REPO, "configs/scenes/pick_place.toml")
        self.scene = load_toml(scene_path)
        self.m, self.info = pmodel.build(urdf, scene_path)
        m = self.m
        self.d = mujoco.MjData(m)
        self.dof = len(self.info["joints"])
        starts = self.scene.get("start", [])
        if not 1 <= args.start <= len(starts):
            raise SystemExit(f"--start {args.start}: the scene has {len(starts)} [[start]] poses")
        self.q0 = np.array(starts[args.start - 1]["q"], dtype=float)

        self.inputs = {}
        for name, inp in stack.get("inputs", {}).items():
            kind = inp.get("kind")
            self.inputs.setdefault(kind, []).append((name, inp))
        if "joint_state" not in self.inputs:
            raise SystemExit("stack has no joint_state input")
        transport = lambda t: args.transport or t.get("transport", "iceoryx2")
        # --topic-prefix: runs in parallel each on topics of their own (the
        # controller side prefixes the same way: core/cli/src/experiment_external.rs).
        topic = lambda t: f"{args.topic_prefix}/{t['topic']}" if args.topic_prefix else t["topic"]
        self.transports = {}

        def tr(kind):
            if kind not in self.transports:
                if kind == "iceoryx2":
                    self.transports[kind] = Iox2()
                elif kind == "zenoh":
                    self.transports[kind] = Zenoh(args.zenoh_connect)
                else:
                    raise SystemExit(f"transport {kind!r} not supported by this plant")
            return self.transports[kind]

        js = self.inputs["joint_state"][0][1]
        self.js_msg = Message(MSG_JOINT_STATE, 8 + 16 * self.dof)
        struct.pack_into("<II", self.js_msg.buf, 32, self.dof, 0)
        self.js_arr = np.frombuffer(self.js_msg.buf, dtype="<f8", count=2 * self.dof, offset=40)
        self.js_pub = tr(transport(js)).publisher(topic(js), self.js_msg.n)
        # --fault wrong-dof: one state with a joint too few, same publisher run.
        self.js_short = Message(MSG_JOINT_STATE, 8 + 16 * (self.dof - 1))
        self.js_short.pid = self.js_msg.pid
        HEADER.pack_into(self.js_short.buf, 0, MAGIC, 1, MSG_JOINT_STATE, self.js_msg.pid,
                         8 + 16 * (self.dof - 1), 0, 0)
        struct.pack_into("<II", self.js_short.buf, 32, self.dof - 1, 0)

        self.skin = self.tof = None
        if "tactile" in self.inputs:
            t = self.inputs["tactile"][0][1]
            self.skin = Skin(m, rel(t["calibration"]))
            self.skin_pub = tr(transport(t)).publisher(topic(t), self.skin.msg.n)
        if "tof" in self.inputs:
            t = self.inputs["tof"][0][1]
            self.tof = Tof(m, rel(t["calibration"]))
            self.tof_pub = tr(transport(t)).publisher(topic(t), self.tof.msg.n)
        out = stack["output"]
        self.cmd_recv = tr(transport(out)).subscriber(topic(out))
        self.cmd_topic = topic(out)

        ss = np.random.SeedSequence(args.seed)
        self.skin_rng, self.tof_rng = [np.random.default_rng(s) for s in ss.spawn(2)]

        # ground truth
        self.box_geoms = np.array(self.info["box_geoms"], dtype=int)
        self.is_box = np.zeros(m.ngeom, dtype=bool)
        self.is_box[self.box_geoms] = True
        self.box_c = np.array([m.geom_pos[g] for g in self.box_geoms]) if len(self.box_geoms) else np.zeros((0, 3))
        self.box_R = np.zeros((len(self.box_geoms), 9))
        for i, g in enumerate(self.box_geoms):
            mujoco.mju_quat2Mat(self.box_R[i], m.geom_quat[g])
        self.box_R = self.box_R.reshape(-1, 3, 3)
        self.box_h = np.array([m.geom_size[g] for g in self.box_geoms]) if len(self.box_geoms) else np.zeros((0, 3))
        self.contacts = []
        self.f6 = np.zeros(6)
        self.t_contact = 0
        self.t_unsensed = 0
        self.link_contact = {}
        self.max_pen = 0.0
        self.max_tau = np.zeros(self.dof)
        self.commands = 0
        self.unanswered = 0
        self.cmd_log = [] if args.command_log else None
        self.trace_rows = [] if args.trace else None

    # ---------------------------------------------------------------- physics pieces
    def reset(self):
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.q0
        d.qvel[:] = 0.0
        n = self.dof
        d.act[:n] = self.q0  # q_d = q at the start
        d.ctrl[:] = 0.0
        self.tmp = np.zeros(self.dof)
        # cached views (MjData arrays are never reallocated)
        self.v_ctrl2 = d.ctrl.reshape(2, n)
        self.v_applied, self.v_bias, self.v_gravcomp = d.qfrc_applied, d.qfrc_bias, d.qfrc_gravcomp
        self.v_qpos, self.v_qvel, self.v_act = d.qpos, d.qvel, d.qfrc_actuator
        mujoco.mj_forward(m, d)
        self.classify()

    @property
    def q_d(self):
        return self.d.act[:self.dof]

    def classify(self):
        """Arm-box contacts of the last forward pass: (body, p_link, n_arm->box_link, f_n, pen)."""
        m, d = self.m, self.d
        out = []
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            if self.is_box[g1] == self.is_box[g2]:
                continue
            arm, sign = (g1, 1.0) if not self.is_box[g1] else (g2, -1.0)
            body = int(m.geom_bodyid[arm])
            mujoco.mj_contactForce(m, d, i, self.f6)
            R = d.xmat[body].reshape(3, 3)
            p = R.T @ (c.pos - d.xpos[body])
            n = R.T @ (sign * c.frame[:3])
            out.append((body, p, n, float(self.f6[0]), float(-c.dist)))
        self.contacts = out
        return out

    def apply(self, qc):
        """Joint impedance tau = K (q_d - q) + D (qc - qdot) + g(q), |tau| <= TAU_MAX,
        q_d integrating qc (model.py: integrated-velocity and feed-forward
        actuators, gravity compensation through the actuators, joint
        actfrcrange); plus Coriolis/centrifugal compensation (qfrc_bias minus
        the gravity part) through qfrc_applied. Call between mj_step1 and mj_step2."""
        ctrl = self.v_ctrl2
        ctrl[0] = qc
        ctrl[1] = qc
        np.subtract(self.v_bias, self.v_gravcomp, out=self.v_applied)

    def after_step(self, k, q_before):
        d = self.d
        tmp = self.tmp
        np.add(self.v_act, self.v_applied, out=tmp)
        np.abs(tmp, out=tmp)
        np.maximum(self.max_tau, tmp, out=self.max_tau)
        unsensed = False
        fsum = 0.0
        if d.ncon:
            cs = self.classify()
            if cs:
                self.t_contact += 1
                bodies = set()
                for (body, p, n, fn, pen) in cs:
                    bodies.add(body)
                    fsum += fn
                    if pen > self.max_pen:
                        self.max_pen = pen
                    if not unsensed and not (self.skin and self.skin.spread(body, p, n, fn, False)):
                        unsensed = True
                for b in bodies:
                    self.link_contact[b] = self.link_contact.get(b, 0) + 1
                if unsensed:
                    self.t_unsensed += 1
        else:
            self.contacts = []
        if self.trace_rows is not None and q_before is not None:
            mind = ""
            if self.tof is not None and len(self.box_c):
                o = self.tof.origins(d)
                loc = np.einsum("bji,sbj->sbi", self.box_R, o[:, None, :] - self.box_c[None])
                ex = np.maximum(np.abs(loc) - self.box_h[None], 0.0)
                mind = repr(float(np.sqrt((ex ** 2).sum(axis=2)).min()))
            self.trace_rows.append((k * DT, q_before, fsum, len(self.contacts), mind, int(unsensed)))

    def publish_state(self, stamp):
        a = self.js_arr
        n = self.dof
        a[:n] = self.v_qpos
        a[n:] = self.v_qvel
        msg = self.js_msg
        msg.stamp(stamp)
        self.js_pub.send(msg.buf, msg.addr, msg.n)

    def publish_skin(self, stamp):
        """A skin frame from the last step's contacts."""
        self.skin.frame(self.contacts, self.skin_rng)
        msg = self.skin.msg
        msg.stamp(stamp)
        self.skin_pub.send(msg.buf, msg.addr, msg.n)

    def publish_tof(self, stamp):
        """A ToF frame from this step's kinematics (after mj_step1)."""
        self.tof.frame(self.m, self.d, self.tof_rng)
        msg = self.tof.msg
        msg.stamp(stamp)
        self.tof_pub.send(msg.buf, msg.addr, msg.n)

    def publish_faulty_state(self, fault, stamp):
        """--fault at its step: the state as a broken plant would publish it.
        Returns the stamp the controller's answer will carry."""
        msg = self.js_msg
        if fault == "stamp-backwards":
            stamp -= 5 * DT_NS  # 5 ms before the previous state
        elif fault == "duplicate":
            msg.seq -= 1  # the previous state's sequence again
        elif fault == "unordered":
            seq = msg.seq
            msg.seq -= 3  # two below the previous state's
            self.publish_state(stamp)
            msg.seq = seq + 1
            return stamp
        elif fault == "wrong-dof":
            msg.seq += 1
            short = self.js_short
            n = self.dof - 1
            SEQ_STAMP.pack_into(short.buf, 16, msg.seq, stamp)
            struct.pack_into(f"<{2 * n}d", short.buf, 40, *self.v_qpos[:n], *self.v_qvel[:n])
            self.js_pub.send(short.buf, short.addr, short.n)
            return stamp
        self.publish_state(stamp)
        return stamp

    @staticmethod
    def parse_command(data, dof):
        if len(data) != 40 + 8 * dof or data[:4] != MAGIC:
            return None
        _, ver, typ, _pub, blen, seq, stamp = HEADER.unpack_from(data, 0)
        if ver != 1 or typ != MSG_COMMAND or blen != len(data) - 32:
            return None
        ndof, flags = struct.unpack_from("<II", data, 32)
        if ndof != dof:
            return None
        return seq, stamp, flags

    # ---------------------------------------------------------------- lockstep
    def run_lockstep(self):
        a = self.args
        m, d = self.m, self.d
        self.reset()
        recv = self.cmd_recv
        dof = self.dof
        parse = self.parse_command
        tof_steps = self.tof.due_steps() if self.tof else None
        next_tof = next(tof_steps) if tof_steps else -1
        max_steps = int(round(a.seconds / DT)) if a.seconds else None
        perf = time.perf_counter
        mono = time.monotonic
        work = 0.0
        k = 0
        ended = "controller finished"
        exit_code = 0
        wall0 = perf()
        q_before = None
        trace = self.trace_rows is not None
        cmd_log = self.cmd_log
        spin_polls = a.spin_polls
        poll_sleep = a.poll_sleep_us * 1e-6
        sleep = time.sleep
        sched_yield = os.sched_yield
        long_wait = spin_polls + 2000
        fault = a.fault
        fault_k = int(round(a.fault_at / DT)) if fault else -1
        no_skin_from = fault_k if fault == "stop-skin" else None
        no_tof_from = fault_k if fault == "stop-tof" else None
        held = np.zeros(dof)  # the command applied while none answers
        last_cmd_k = -1
        last_answer = mono()
        streak = 0
        set_timer_slack()
        cpu0 = time.process_time()
        while True:
            if max_steps is not None and k >= max_steps:
                ended = "seconds"
                break
            if k == fault_k and fault == "stop":
                ended = "fault: stop"
                print(f"plant: --fault stop: publishing nothing more after {k * DT:.3f} s",
                      file=sys.stderr)
                # Stay up, silent (a hung plant process), for --idle-exit
                # seconds, then write the summary.
                while mono() - last_answer < a.idle_exit:
                    sleep(0.05)
                break
            t0 = perf()
            stamp = k * DT_NS
            if (self.skin is not None and k % SKIN_RATE_STEPS == 0
                    and (no_skin_from is None or k < no_skin_from)):
                self.publish_skin(stamp)
            mujoco.mj_step1(m, d)
            if k == next_tof:
                if no_tof_from is None or k < no_tof_from:
                    self.publish_tof(stamp)
                next_tof = next(tof_steps)
            if trace and k % 10 == 0:
                q_before = d.qpos.copy()
            else:
                q_before = None
            if k == fault_k:
                answer = self.publish_faulty_state(fault, stamp)
            else:
                answer = stamp
                self.publish_state(stamp)
            t1 = perf()
            work += t1 - t0
            # ---- wait for the command answering this state
            spins = 0
            deadline = None
            first = self.commands == 0
            limit = a.start_timeout if first else a.answer_timeout
            last_republish = mono()
            got = None
            while True:
                data = recv()
                if data is not None:
                    h = parse(data, dof)
                    if h is not None and h[1] == answer:
                        got = (data, h)
                        break
                    continue
                spins += 1
                if spins <= spin_polls:
                    continue
                # The controller shares the cores: after a few polls give the
                # core away at every poll (sched_yield, or a short sleep with
                # --poll-sleep-us; timer slack is lowered to 1 us), and after
                # ~2000 polls (a controller that is not answering quickly:
                # starting, finished) sleep 200 us between polls.
                if spins > long_wait:
                    sleep(0.0002)
                elif poll_sleep > 0:
                    sleep(poll_sleep)
                else:
                    sched_yield()
                if spins & 63 == 0 or first:
                    now = mono()
                    if deadline is None:
                        deadline = now + limit
                    elif now > deadline:
                        break
                    if first and now - last_republish > 0.05:
                        # Before the first answer: republish step 0 (same stamp, new
                        # sequence) so that a controller started late sees all inputs.
                        last_republish = now
                        for pub, msg in self._frames_at_start():
                            msg.stamp(stamp)
                            pub.send(msg.buf, msg.addr, msg.n)
            if got is None:
                if self.commands == 0:
                    ended = "no command received"
                    exit_code = 2
                    print(f"plant: no command answering the joint state stamped {stamp} ns arrived on "
                          f"`{self.cmd_topic}` within {limit} s: is `priostack run --sim-time` running "
                          f"on this stack?", file=sys.stderr)
                    break
                if mono() - last_answer > a.idle_exit:
                    # The controller has finished (or gone): the states since
                    # its last answer were not discarded, just never read.
                    self.unanswered -= streak
                    break
                # Unanswered (the controller discarded this state): step on
                # with the last command, braking once it is 20 ms old in
                # simulated time, as a robot would (docs/PAYLOADS.md, "Sim time").
                self.unanswered += 1
                streak += 1
                if (k - last_cmd_k) * DT > STALE_S:
                    np.copysign(np.maximum(np.abs(held) - BRAKE_DECEL * DT, 0.0), held, out=held)
                t2 = perf()
                self.apply(held)
                mujoco.mj_step2(m, d)
                self.after_step(k, q_before)
                k += 1
                work += perf() - t2
                continue
            t2 = perf()
            data, (seq, _st, flags) = got
            qc = np.frombuffer(data, dtype="<f8", count=dof, offset=40)
            held[:] = qc
            last_cmd_k = k
            streak = 0
            last_answer = mono()
            self.commands += 1
            if cmd_log is not None:
                cmd_log.append(data)
            self.apply(qc)
            mujoco.mj_step2(m, d)
            self.after_step(k, q_before)
            k += 1
            work += perf() - t2
        wall = perf() - wall0
        self.cpu_s = time.process_time() - cpu0
        return self.finish(k, ended, wall, work, exit_code)

    def _frames_at_start(self):
        out = []
        if self.skin is not None:
            out.append((self.skin_pub, self.skin.msg))
        if self.tof is not None and self.tof.msg.seq > 0:
            out.append((self.tof_pub, self.tof.msg))
        out.append((self.js_pub, self.js_msg))
        return out

    # ---------------------------------------------------------------- real time
    def run_realtime(self):
        a = self.args
        m, d = self.m, self.d
        self.reset()
        recv, dof, parse = self.cmd_recv, self.dof, self.parse_command
        tof_steps = self.tof.due_steps() if self.tof else None
        next_tof = next(tof_steps) if tof_steps else -1
        max_steps = int(round(a.seconds / DT)) if a.seconds else None
        perf = time.perf_counter
        qc = np.zeros(dof)
        last_rx = None
        k = 0
        work = 0.0
        ended = "controller finished"
        exit_code = 0
        wall0 = perf()
        next_t = wall0
        trace = self.trace_rows is not None
        while True:
            if max_steps is not None and k >= max_steps:
                ended = "seconds"
                break
            t0 = perf()
            newest = None
            while True:
                data = recv()
                if data is None:
                    break
                h = parse(data, dof)
                if h is not None:
                    newest = data
            if newest is not None:
                last_rx = t0
                qc[:] = np.frombuffer(newest, dtype="<f8", count=dof, offset=40)
                self.commands += 1
                if self.cmd_log is not None:
                    self.cmd_log.append(newest)
            if last_rx is None:
                qc[:] = 0.0
                if t0 - wall0 > a.start_timeout:
                    ended, exit_code = "no command received", 2
                    print(f"plant: no command on `{self.cmd_topic}` within {a.start_timeout} s",
                          file=sys.stderr)
                    break
            elif t0 - last_rx > STALE_S:
                if t0 - last_rx > a.idle_exit:
                    break
                mag = np.abs(qc)
                qc[:] = np.sign(qc) * np.maximum(mag - BRAKE_DECEL * DT, 0.0)
            stamp = time.time_ns()
            if self.skin is not None and k % SKIN_RATE_STEPS == 0:
                self.publish_skin(stamp)
            mujoco.mj_step1(m, d)
            if k == next_tof:
                self.publish_tof(stamp)
                next_tof = next(tof_steps)
            q_before = d.qpos.copy() if trace and k % 10 == 0 else None
            self.publish_state(stamp)
            self.apply(qc)
            mujoco.mj_step2(m, d)
            self.after_step(k, q_before)
            k += 1
            t1 = perf()
            work += t1 - t0
            next_t += DT
            delay = next_t - perf()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_t = perf()  # far behind: do not try to catch up
        wall = perf() - wall0
        return self.finish(k, ended, wall, work, exit_code)

    # ---------------------------------------------------------------- output
    def finish(self, steps, ended, wall, work, exit_code):
        a = self.args
        m = self.m
        name = lambda b: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        summary = {
            "sim_time_s": steps * DT,
            "steps": steps,
            "commands_received": self.commands,
            "states_unanswered": self.unanswered,
            "t_contact_s": self.t_contact * DT,
            "t_unsensed_s": self.t_unsensed * DT,
            "link_contact_s": {name(b): n * DT for b, n in sorted(self.link_contact.items())},
            "max_penetration_m": self.max_pen,
            "max_abs_tau_nm": [float(x) for x in self.max_tau],
            "ended": ended,
            "wall_s": wall,
            "plant_us_per_step": (work / steps * 1e6) if steps else None,
            "plant_cpu_s": getattr(self, "cpu_s", None),
            "mode": "real-time" if a.real_time else "lockstep",
            "start": a.start,
            "seed": a.seed,
            "stack": a.stack,
        }
        if a.summary:
            with open(a.summary, "w") as f:
                json.dump(summary, f, indent=2)
        if self.cmd_log is not None:
            with open(a.command_log, "w") as f:
                # The columns of `priostack sim-robot --command-log`.
                f.write("publisher,sequence,stamp_ns,flags," + ",".join(f"qdot{i}" for i in range(self.dof)) + "\n")
                for data in self.cmd_log:
                    pub = struct.unpack_from("<I", data, 8)[0]
                    seq, stamp = SEQ_STAMP.unpack_from(data, 16)
                    flags = struct.unpack_from("<I", data, 36)[0]
                    q = struct.unpack_from(f"<{self.dof}d", data, 40)
                    f.write(f"{pub},{seq},{stamp},{flags}," + ",".join(repr(x) for x in q) + "\n")
        if self.trace_rows is not None:
            with open(a.trace, "w") as f:
                f.write("t," + ",".join(f"q{i}" for i in range(self.dof))
                        + ",contact_force_n,contacts,min_tof_box_m,unsensed\n")
                for (t, q, fs, nc, mind, un) in self.trace_rows:
                    f.write(f"{t:.3f}," + ",".join(repr(float(x)) for x in q) + f",{fs!r},{nc},{mind},{un}\n")
        print(json.dumps({k: summary[k] for k in ("sim_time_s", "steps", "commands_received", "t_contact_s",
                                                   "t_unsensed_s", "ended", "wall_s", "plant_us_per_step")}),
              file=sys.stderr)
        return exit_code


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stack", required=True, help="priostack stack TOML")
    ap.add_argument("--scene", default=None, help="scene TOML (default configs/scenes/pick_place.toml)")
    ap.add_argument("--start", type=int, default=1, help="1-based index into the scene's [[start]]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--transport", choices=["iceoryx2", "zenoh"], default=None,
                    help="override the stack's transport of every topic")
    ap.add_argument("--zenoh-connect", default="tcp/127.0.0.1:7447",
                    help="zenoh endpoint to connect to (priostack's configs/zenoh/peer.json5 listens here)")
    ap.add_argument("--real-time", action="store_true", help="1 kHz wall clock instead of lockstep sim time")
    ap.add_argument("--seconds", type=float, default=None, help="sim-time limit, s")
    ap.add_argument("--idle-exit", type=float, default=2.0,
                    help="wall seconds without a command after which the controller counts as finished")
    ap.add_argument("--start-timeout", type=float, default=10.0,
                    help="wall seconds to wait for the first command (exit 2 if none)")
    ap.add_argument("--spin-polls", type=int, default=5,
                    help="lockstep: polls of the command topic before sleeping between polls")
    ap.add_argument("--poll-sleep-us", type=float, default=20.0,
                    help="lockstep: sleep between polls once the spin polls are used up, us "
                         "(0: sched_yield instead)")
    ap.add_argument("--answer-timeout", type=float, default=1.0,
                    help="lockstep: wall seconds to wait for the command answering a state before "
                         "stepping on without one (the controller discarded the state)")
    ap.add_argument("--topic-prefix", default="",
                    help="put every topic under PREFIX/ (parallel runs; `priostack experiment --plant mujoco`)")
    ap.add_argument("--fault", default=None,
                    choices=["stamp-backwards", "duplicate", "unordered", "wrong-dof", "stop-skin", "stop-tof",
                             "stop"],
                    help="lockstep: misbehave once at --fault-at (a state stamped 5 ms back, a repeated or a "
                         "backwards sequence, a joint too few) or from then on (skin, ToF or everything silent)")
    ap.add_argument("--fault-at", type=float, default=2.0, help="simulated time of --fault, s")
    ap.add_argument("--summary", default=None, help="ground-truth summary JSON")
    ap.add_argument("--command-log", default=None, help="CSV of every applied command")
    ap.add_argument("--trace", default=None, help="CSV every 10 ms of sim time")
    return ap.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    plant = Plant(args)
    if args.real_time:
        return plant.run_realtime()
    return plant.run_lockstep()


if __name__ == "__main__":
    sys.exit(main())
