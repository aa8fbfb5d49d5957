#!/usr/bin/env python3
"""Checks of the MuJoCo plant that need no priostack controller.

    python selftest.py            # all checks
    python selftest.py fk skin    # some of them
    python selftest.py fake-controller --stack S --seconds N   # (used by `lockstep`)

Checks: model (loads, masses), menagerie (its body frames = the URDF's joint
origins), hold (zero command + gravity compensation holds the start poses),
fk (panda_link7 / panda_tcp against an independent numpy URDF chain),
fk-priostack (every link against `priostack robot`, the controller's own
kinematics; needs $PRIOSTACK),
skin (a box pressed against the forearm and the hand gives counts on the
right taxels), tof (a wall in front of a ring sensor reads its distance),
lockstep (the plant process against a fake controller over iceoryx2:
frames, stamps, sequences, determinism of the command log), bench (the
plant's own cost per step, without IPC waits; reported, not checked).
"""

import argparse
import json
import math
import os
import struct
import subprocess
import sys
import tempfile
import time
import tomllib

import mujoco
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import model as pmodel  # noqa: E402
import plant as pplant  # noqa: E402

REPO = pmodel.REPO
URDF = os.path.join(REPO, "configs/robots/panda.urdf")
SCENE = os.path.join(REPO, "configs/scenes/pick_place.toml")
STACK = os.path.join(REPO, "configs/stacks/proxy_tact.toml")
PY = sys.executable
FAILS = []


def check(cond, what):
    print(("  ok   " if cond else "  FAIL ") + what)
    if not cond:
        FAILS.append(what)


def toml_value(v):
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    return repr(v)


def write_scene(path, boxes, starts):
    with open(path, "w") as f:
        for b in boxes:
            f.write("[[box]]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in b.items()) + "\n")
        for i, q in enumerate(starts):
            f.write(f"[[start]]\nname = \"s{i}\"\nq = {toml_value(list(map(float, q)))}\n\n")


def write_stack(path, prefix, transport="iceoryx2"):
    """proxy_tact.toml's inputs/output with absolute paths and private topics."""
    with open(path, "w") as f:
        f.write(f'[robot]\nurdf = "{URDF}"\nbase = "panda_link0"\ntip = "panda_tcp"\nrate_hz = 1000.0\n\n')
        f.write(f'[inputs.joints]\ntransport = "{transport}"\ntopic = "{prefix}/joint_state"\nkind = "joint_state"\n\n')
        f.write(f'[inputs.skin]\ntransport = "{transport}"\ntopic = "{prefix}/skin"\nkind = "tactile"\n'
                f'calibration = "{REPO}/configs/skins/panda.toml"\n\n')
        f.write(f'[inputs.tof]\ntransport = "{transport}"\ntopic = "{prefix}/tof"\nkind = "tof"\n'
                f'calibration = "{REPO}/configs/sensors/tof_ring.toml"\n\n')
        f.write(f'[output]\ntransport = "{transport}"\ntopic = "{prefix}/command"\n')


def make_plant(tmp, boxes, q, extra=()):
    scene = os.path.join(tmp, f"scene_{len(os.listdir(tmp))}.toml")
    write_scene(scene, boxes, [q])
    stack = os.path.join(tmp, "stack.toml")
    write_stack(stack, f"mjselftest{os.getpid()}_{len(os.listdir(tmp))}")
    args = pplant.parse_args(["--stack", stack, "--scene", scene, "--start", "1", *extra])
    return pplant.Plant(args)


# --------------------------------------------------------------------------- checks

def t_model():
    print("model")
    m, info = pmodel.build(URDF, SCENE)
    check(m.nq == 7 and m.nu == 14 and m.na == 7, f"7 joints, 7 impedance + 7 feed-forward actuators (nq={m.nq}, nu={m.nu}, na={m.na})")
    check(m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST and m.opt.timestep == 0.001,
          "implicitfast, 1 ms")
    mass = float(m.body_mass[2:].sum())
    check(abs(mass - 16.822132) < 1e-6, f"moving mass {mass:.4f} kg (links 1-7 + hand + fingers)")
    check(len(info["box_geoms"]) == 3, "3 scene boxes")
    arm = [g for g in range(m.ngeom) if g not in info["box_geoms"]]
    check(all(m.geom_contype[g] == 1 and m.geom_conaffinity[g] == 0 for g in arm)
          and all(m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 1 for g in info["box_geoms"]),
          "arm geoms collide with boxes only")


def quat_of_rpy(rpy):
    return pmodel.mat_quat(pmodel.rpy_matrix(rpy))


def t_menagerie():
    print("menagerie frames = URDF joint origins")
    with open(pmodel.INERTIALS, "rb") as f:
        fr = tomllib.load(f)["menagerie_frame"]
    _, joints = pmodel.parse_urdf(URDF)
    byc = {j["child"]: j for j in joints}
    worst = 0.0
    for link, e in fr.items():
        j = byc[link]
        q1 = np.array(e["quat"], float)
        q1 /= np.linalg.norm(q1)
        q2 = quat_of_rpy(j["rpy"])
        dq = min(np.abs(q1 - q2).max(), np.abs(q1 + q2).max())
        dp = np.abs(np.array(e["pos"], float) - j["xyz"]).max()
        worst = max(worst, dq, dp)
        check(dq < 1e-6 and dp < 1e-12, f"{link}: pos diff {dp:.1e}, quat diff {dq:.1e}")
    return worst


def t_hold():
    print("hold (zero command, gravity compensation, 1 s)")
    with tempfile.TemporaryDirectory() as tmp:
        sc = tomllib.load(open(SCENE, "rb"))
        for i, st in enumerate(sc["start"]):
            p = make_plant(tmp, [], st["q"])
            p.reset()
            m, d = p.m, p.d
            zero = np.zeros(7)
            for _ in range(1000):
                mujoco.mj_step1(m, d)
                p.apply(zero)
                mujoco.mj_step2(m, d)
            drift = float(np.abs(d.qpos - p.q0).max())
            check(drift < 1e-3, f"start {i + 1}: drift {drift:.2e} rad")


def urdf_fk(joints, q, tip):
    """Independent chain: T = prod Trans(xyz) Rot(rpy) Rot(axis, q)."""
    byc = {j["child"]: j for j in joints}
    chain = []
    link = tip
    while link in byc:
        chain.append(byc[link])
        link = byc[link]["parent"]
    chain.reverse()
    T = np.eye(4)
    qi = 0
    for j in chain:
        A = np.eye(4)
        A[:3, :3] = pmodel.rpy_matrix(j["rpy"])
        A[:3, 3] = j["xyz"]
        T = T @ A
        if j["type"] == "revolute":
            ax = j["axis"] / np.linalg.norm(j["axis"])
            th = q[qi]
            qi += 1
            K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
            Rj = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K
            B = np.eye(4)
            B[:3, :3] = Rj
            T = T @ B
    return T


def t_fk():
    print("forward kinematics vs numpy URDF chain")
    m, info = pmodel.build(URDF, None)
    d = mujoco.MjData(m)
    _, joints = pmodel.parse_urdf(URDF)
    rng = np.random.default_rng(0)
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for tip in ("panda_link7", "panda_tcp"):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, tip)
            T = urdf_fk(joints, q, tip)
            e = max(np.abs(T[:3, 3] - d.xpos[b]).max(), np.abs(T[:3, :3] - d.xmat[b].reshape(3, 3)).max())
            worst = max(worst, e)
    check(worst <= 1e-9, f"20 random q, panda_link7 and panda_tcp: max |diff| {worst:.2e}")
    return worst


def taxel_world(p, body, tid):
    ids, P, N = p.skin.by_body[body]
    k = int(np.where(ids == tid)[0][0])
    R = p.d.xmat[body].reshape(3, 3)
    return p.d.xpos[body] + R @ P[k], R @ N[k], R


def box_rpy(Rb):
    return [math.atan2(Rb[2, 1], Rb[2, 2]), -math.asin(max(-1.0, min(1.0, Rb[2, 0]))),
            math.atan2(Rb[1, 0], Rb[0, 0])]


def frame_x(x):
    x = x / np.linalg.norm(x)
    a = np.array([0, 0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0, 0])
    y = np.cross(a, x)
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def press_box(tmp, q, link, tid, depth, half=(0.01, 0.012, 0.012)):
    """A box over taxel `tid`, its -x face perpendicular to the taxel normal,
    moved along the normal until it is `depth` m inside the arm's collision
    geometry (MuJoCo contacts the convex hulls of the meshes)."""
    p0 = make_plant(tmp, [], q)
    p0.reset()
    body = mujoco.mj_name2id(p0.m, mujoco.mjtObj.mjOBJ_BODY, link)
    ids = p0.skin.by_body[body][0]
    if tid is None:
        tid = int(ids[len(ids) // 2])
    pos, n, _ = taxel_world(p0, body, tid)
    Rb = frame_x(n)
    x = Rb[:, 0]
    far = pos + x * (half[0] + 0.05)
    box = {"name": "press", "center": list(map(float, far)), "half_extents": list(half), "rpy": box_rpy(Rb)}
    p1 = make_plant(tmp, [box], q)
    p1.reset()
    gb = p1.info["box_geoms"][0]
    m1, d1 = p1.m, p1.d
    c = far.copy()
    moved = 0.0
    for _ in range(30):  # slide along the normal until the box touches
        d1.geom_xpos[gb] = c
        gaps = [(mujoco.mj_geomDistance(m1, d1, g, gb, 0.5, None), int(m1.geom_bodyid[g]))
                for g in range(m1.ngeom) if g != gb]
        gap, first = min(gaps)
        if gap < 1e-6:
            break
        c = c - x * gap
        moved += gap
    if first != body:
        return None
    gap = moved
    c = c - x * depth
    box["center"] = list(map(float, c))
    return box, body, tid, gap - 0.05


def t_skin():
    print("skin: a box pressed 3 mm into the collision geometry over a taxel (0.5 s, arm holding)")
    q = [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]
    with tempfile.TemporaryDirectory() as tmp:
        for link, cands in (("panda_link5", range(0, 584, 37)), ("panda_link5", range(300, 584, 23)),
                            ("panda_hand", range(584, 1140, 29))):
            for tid in cands:
                r = press_box(tmp, q, link, tid, 0.003)
                if r is not None:
                    break
            box, body, tid, off = r
            p = make_plant(tmp, [box], q)
            p.reset()
            ids = p.skin.by_body[body][0]
            m, d = p.m, p.d
            zero = np.zeros(7)
            for k in range(500):
                mujoco.mj_step1(m, d)
                p.apply(zero)
                mujoco.mj_step2(m, d)
                p.after_step(k, None)
            rng = np.random.default_rng(5)
            p.skin.frame(p.contacts, rng)
            v = p.skin.raw.astype(float) - p.skin.baseline
            ftot = sum(c[3] for c in p.contacts)
            bodies = {c[0] for c in p.contacts}
            on_link = v[ids].sum()
            off_link = np.delete(v, ids)
            top = int(np.argmax(v))
            pos_t, _, _ = taxel_world(p, body, tid)
            pos_top, _, _ = taxel_world(p, body, top) if top in ids else (None, None, None)
            dist = float(np.linalg.norm(pos_top - pos_t)) if pos_top is not None else float("inf")
            print(f"    {link} taxel {tid}: hull surface {off * 1000:+.1f} mm from the taxel along its normal; "
                  f"after 0.5 s: {len(p.contacts)} contacts, {ftot:.2f} N, max pen {p.max_pen * 1000:.2f} mm, "
                  f"q deflection {np.abs(d.qpos - p.q0).max():.2e} rad")
            check(len(p.contacts) > 0 and bodies == {body}, f"{link} taxel {tid}: contacts only on {link}")
            check(top in ids and dist <= 3 * p.skin.pitch,
                  f"{link} taxel {tid}: strongest taxel {top} is {dist * 1000:.1f} mm from it")
            expect = p.skin.cpn * ftot
            check(abs(on_link - expect) < 0.05 * expect + 20 * 3 * math.sqrt(len(ids)),
                  f"{link}: counts above baseline on the link {on_link:.0f} ~ 250/N x {ftot:.2f} N = {expect:.0f}")
            check(np.abs(off_link).max() < 5 * 20,
                  f"{link}: taxels of other links within noise (max |v| {np.abs(off_link).max():.0f})")
            check(p.t_unsensed <= 0.1 * p.t_contact,
                  f"{link}: steps with an unsensed contact {p.t_unsensed} of {p.t_contact} in contact (<= 10 %)")


def t_tof():
    print("ToF: a wall 0.2 m in front of a ring sensor")
    q = [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]
    with tempfile.TemporaryDirectory() as tmp:
        p0 = make_plant(tmp, [], q)
        p0.reset()
        for si in (0, 2, 5):
            s = p0.tof.sensors[si]
            b = s["body"]
            Rl = p0.d.xmat[b].reshape(3, 3)
            o = p0.d.xpos[b] + Rl @ s["pos"]
            Rs = Rl @ s["R"]
            zax = Rs[:, 2]
            # wall: a thin box, 0.2 m along the view axis, face perpendicular to it
            half = [0.005, 0.5, 0.5]
            x = zax
            a = np.array([0, 0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0, 0])
            y = np.cross(a, x); y /= np.linalg.norm(y); z = np.cross(x, y)
            Rb = np.stack([x, y, z], axis=1)
            c = o + zax * (0.2 + half[0])
            rpy = [math.atan2(Rb[2, 1], Rb[2, 2]), -math.asin(Rb[2, 0]), math.atan2(Rb[1, 0], Rb[0, 0])]
            p = make_plant(tmp, [{"name": "wall", "center": list(map(float, c)), "half_extents": half, "rpy": rpy}], q)
            p.reset()
            mujoco.mj_step1(p.m, p.d)
            p.tof.frame(p.m, p.d, np.random.default_rng(3))
            off = sum(t["zones"] for t in p.tof.sensors[:si])
            dist = p.tof.dist[off:off + 64].astype(float)
            st = p.tof.status[off:off + 64]
            valid = st == 5
            mujoco.mj_step1(p0.m, p0.d)
            p0.tof.frame(p0.m, p0.d, np.random.default_rng(3))
            free = ~np.isfinite(p0.tof.perp[off:off + 64])
            med = float(np.median(dist[valid & free]))
            check(valid.sum() >= 56 and abs(med - 200) <= 3,
                  f"sensor {si}: {valid.sum()}/64 valid, median {med:.1f} mm (200 expected), "
                  f"std {dist[valid & free].std():.1f} mm (7 expected)")
            check(set(np.unique(st)) <= {4, 5}, f"sensor {si}: statuses {sorted(set(np.unique(st).tolist()))}")
            # exact perpendicular distance before noise: every sub-ray sees the plane at 0.2 m
            pp = p.tof.perp[off:off + 64][free]
            print(f"    sensor {si}: {int((~free).sum())} zones see the arm itself (no wall)")
            check(np.abs(pp - 0.2).max() < 1e-9, f"sensor {si}: noiseless perpendicular distance 0.2 m "
                  f"in the {len(pp)} zones that do not see the arm (max err {np.abs(pp - 0.2).max():.1e})")
            # zone direction: zone 0 of elbow_0 looks along (0.89227, -0.31926, -0.31926) in panda_link3
            if si == 0:
                u0 = s["R"] @ np.array([math.tan(math.radians(-19.6875))] * 2 + [1.0])
                u0 /= np.linalg.norm(u0)
                check(np.abs(u0 - [0.89227, -0.31926, -0.31926]).max() < 1e-5,
                      f"elbow_0 zone 0 direction in panda_link3 {np.round(u0, 5)}")
        # no wall: everything 255 or 4 (except the arm itself / scene-less)
        p0.tof.frame(p0.m, (mujoco.mj_step1(p0.m, p0.d), p0.d)[1], np.random.default_rng(3))
        st = p0.tof.status
        check(((st == 255) | (st == 4) | (st == 5)).all(),
              f"no boxes: {int((st == 255).sum())} no-target, {int((st == 5).sum())} hits (the arm itself)")


# --------------------------------------------------------------------------- fake controller

def fake_controller(stack, seconds_idle=3.0, out=None):
    """Answers every joint state with a command stamped like it. qdot depends on
    q, the last skin frame and the last ToF frame, so that the command log
    depends on everything the plant publishes."""
    st = tomllib.load(open(stack, "rb"))
    tr = pplant.Iox2()
    inputs = {v["kind"]: v for v in st["inputs"].values()}
    js = tr.subscriber(inputs["joint_state"]["topic"])
    sk = tr.subscriber(inputs["tactile"]["topic"])
    tf = tr.subscriber(inputs["tof"]["topic"])
    msg = pplant.Message(pplant.MSG_COMMAND, 8 + 56)
    struct.pack_into("<II", msg.buf, 32, 7, 0)
    arr = np.frombuffer(msg.buf, "<f8", 7, 40)
    pub = tr.publisher(st["output"]["topic"], msg.n)
    stats = {"states": 0, "skin": 0, "tof": 0, "bad": 0, "skin_stamps": [], "tof_stamps": [],
             "seq_ok": True, "last_seq": {}}
    skin_mean = 0.0
    tof_mean = 0.0
    q0 = None
    last = time.monotonic()

    def seqcheck(name, data):
        seq = struct.unpack_from("<Q", data, 16)[0]
        pid = struct.unpack_from("<I", data, 8)[0]
        prev = stats["last_seq"].get(name)
        if prev is not None and prev[0] == pid and seq != prev[1] + 1:
            stats["seq_ok"] = False
        stats["last_seq"][name] = (pid, seq)

    while time.monotonic() - last < seconds_idle:
        got = False
        while True:
            data = sk()
            if data is None:
                break
            seqcheck("skin", data)
            n = struct.unpack_from("<I", data, 32)[0]
            if len(data) != 40 + 2 * n or n != 1140:
                stats["bad"] += 1
                continue
            stats["skin"] += 1
            stats["skin_stamps"].append(struct.unpack_from("<Q", data, 24)[0])
            skin_mean = float(np.frombuffer(data, "<u2", n, 40).mean()) - 10000.0
        while True:
            data = tf()
            if data is None:
                break
            seqcheck("tof", data)
            ns, zps = struct.unpack_from("<HH", data, 32)
            if len(data) != 40 + 3 * ns * zps or ns * zps != 512:
                stats["bad"] += 1
                continue
            stats["tof"] += 1
            stats["tof_stamps"].append(struct.unpack_from("<Q", data, 24)[0])
            tof_mean = float(np.frombuffer(data, "<u2", 512, 40).mean())
        data = js()
        if data is not None:
            seqcheck("js", data)
            got = True
            last = time.monotonic()
            stamp = struct.unpack_from("<Q", data, 24)[0]
            q = np.frombuffer(data, "<f8", 7, 40)
            if q0 is None:
                q0 = q.copy()
            stats["states"] += 1
            t = stamp * 1e-9
            arr[:] = 0.2 * math.sin(2 * math.pi * 0.5 * t) - 0.5 * (q - q0)
            arr[0] += 1e-4 * skin_mean + 1e-6 * tof_mean
            msg.stamp(stamp)
            pub.send(msg.buf, msg.addr, msg.n)
        if not got:
            time.sleep(0)
    stats.pop("last_seq")
    if out:
        json.dump(stats, open(out, "w"))
    return stats


def run_lockstep(tmp, seed, seconds=2.0, tag="a"):
    stack = os.path.join(tmp, "stack.toml")
    prefix = f"mjselftest{os.getpid()}{tag}"
    write_stack(stack, prefix)
    fc_out = os.path.join(tmp, f"fc_{tag}.json")
    fc = subprocess.Popen([PY, __file__, "fake-controller", "--stack", stack, "--out", fc_out])
    time.sleep(0.5)
    summ = os.path.join(tmp, f"summary_{tag}.json")
    log = os.path.join(tmp, f"cmd_{tag}.csv")
    trace = os.path.join(tmp, f"trace_{tag}.csv")
    t0 = time.monotonic()
    rc = subprocess.call([PY, os.path.join(HERE, "plant.py"), "--stack", stack, "--start", "1",
                          "--seed", str(seed), "--seconds", str(seconds), "--summary", summ,
                          "--command-log", log, "--trace", trace])
    wall = time.monotonic() - t0
    fc.wait(timeout=30)
    return rc, json.load(open(summ)), open(log).read(), json.load(open(fc_out)), open(trace).read(), wall


def without_publisher(log):
    """A command log without its publisher column."""
    return [line.split(",", 1)[1] for line in log.strip().split("\n")]


def t_lockstep():
    print("lockstep over iceoryx2 against a fake controller")
    with tempfile.TemporaryDirectory() as tmp:
        rc, s, log, fc, trace, wall = run_lockstep(tmp, 1, 2.0, "a")
        check(rc == 0 and s["ended"] == "seconds", f"plant exit {rc}, ended {s['ended']!r}")
        check(s["steps"] == 2000 and s["commands_received"] == 2000,
              f"{s['steps']} steps, {s['commands_received']} commands")
        check(fc["states"] >= 2000 and fc["bad"] == 0 and fc["seq_ok"],
              f"controller saw {fc['states']} states, {fc['skin']} skin, {fc['tof']} ToF frames, "
              f"bad {fc['bad']}, sequences 1,2,3.. {fc['seq_ok']}")
        sk = sorted(set(fc["skin_stamps"]))
        check(sk == [k * 50_000_000 for k in range(40)], f"skin stamps 0, 50, ..., 1950 ms ({len(sk)})")
        tf = sorted(set(fc["tof_stamps"]))
        exp = [math.ceil(n * 1000 / 15) * 1_000_000 for n in range(30)]
        check(tf == exp, f"ToF stamps at ceil(n*1000/15) ms: {[x // 1_000_000 for x in tf[:5]]}...")
        rows = log.strip().split("\n")
        check(len(rows) == 2001 and rows[1].split(",", 1)[1].startswith("1,0,0,"),
              f"command log {len(rows) - 1} rows")
        check(len(trace.strip().split("\n")) == 201, "trace: 200 rows (every 10 ms)")
        print(f"    plant {s['plant_us_per_step']:.1f} us/step of own work, {wall:.2f} s wall for 2 s sim "
              f"({wall / 2000 * 1e6:.0f} us per lockstep round trip incl. the Python controller)")
        rc2, s2, log2, _, _, _ = run_lockstep(tmp, 1, 2.0, "b")
        # Bit-identical but for the first column: each controller run has a
        # publisher id of its own.
        check(rc2 == 0 and without_publisher(log2) == without_publisher(log),
              "same seed: bit-identical command log")
        rc3, s3, log3, _, _, _ = run_lockstep(tmp, 2, 2.0, "c")
        check(rc3 == 0 and without_publisher(log3) != without_publisher(log), "another seed: another command log (noise reaches the controller)")
        # no controller at all -> exit 2
        stack = os.path.join(tmp, "stack_none.toml")
        write_stack(stack, f"mjselftest{os.getpid()}none")
        rc4 = subprocess.call([PY, os.path.join(HERE, "plant.py"), "--stack", stack, "--start-timeout", "1"],
                              stderr=subprocess.DEVNULL)
        check(rc4 == 2, f"no controller: exit {rc4}")
        return s


def t_bench():
    print("bench: plant work per step without IPC waits (zero command answered at once)")
    sc = tomllib.load(open(SCENE, "rb"))
    with tempfile.TemporaryDirectory() as tmp:
        p = make_plant(tmp, sc["box"], sc["start"][0]["q"])
        p.reset()
        m, d = p.m, p.d
        cmd = bytearray(96)
        pplant.HEADER.pack_into(cmd, 0, b"PSTK", 1, 2, 7, 64, 1, 0)
        struct.pack_into("<II", cmd, 32, 7, 0)
        N = 5000
        t_skin = t_tof = 0.0
        perf = time.perf_counter
        tof_steps = p.tof.due_steps()
        next_tof = next(tof_steps)
        t0 = perf()
        c0 = time.thread_time()
        for k in range(N):
            stamp = k * 1_000_000
            if k % 50 == 0:
                a = perf()
                p.skin.frame(p.contacts, p.skin_rng)
                p.skin.msg.stamp(stamp)
                p.skin_pub.send(p.skin.msg.buf, p.skin.msg.addr, p.skin.msg.n)
                t_skin += perf() - a
            mujoco.mj_step1(m, d)
            if k == next_tof:
                a = perf()
                p.tof.frame(m, d, p.tof_rng)
                p.tof.msg.stamp(stamp)
                p.tof_pub.send(p.tof.msg.buf, p.tof.msg.addr, p.tof.msg.n)
                t_tof += perf() - a
                next_tof = next(tof_steps)
            p.publish_state(stamp)
            struct.pack_into("<QQ", cmd, 16, k + 1, stamp)
            data = bytes(cmd)
            p.parse_command(data, 7)
            qc = np.frombuffer(data, "<f8", 7, 40)
            p.apply(qc)
            mujoco.mj_step2(m, d)
            p.after_step(k, None)
        tot = perf() - t0
        cpu = time.thread_time() - c0
        print(f"    total {tot / N * 1e6:.1f} us/step wall, {cpu / N * 1e6:.1f} us/step CPU (thread time) over {N} steps; of it skin {t_skin / N * 1e6:.1f}"
              f" (one frame {t_skin / (N / 50) * 1e3:.2f} ms), ToF {t_tof / N * 1e6:.1f}"
              f" (one frame {t_tof / math.ceil(N * 15 / 1000) * 1e3:.2f} ms)")
        # A measurement, not a check: the machines are shared and noisy.
        print(f"    plant work {cpu / N * 1e6:.1f} us/step CPU (load average {os.getloadavg()[0]:.1f})")


def t_fk_priostack():
    """MuJoCo's body poses against priostack's own forward kinematics
    (`priostack robot`, the Rust URDF chain the controller uses), every link,
    random q. The binary: $PRIOSTACK (the tests set it)."""
    print("forward kinematics vs `priostack robot`")
    exe = os.environ.get("PRIOSTACK")
    if not exe:
        check(False, "set PRIOSTACK to the priostack binary")
        return
    m, info = pmodel.build(URDF, None)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
    worst, links = 0.0, 0
    for _ in range(5):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out = subprocess.run([exe, "robot", URDF, "--base", "panda_link0", "--tip", "panda_tcp",
                              "--q", ",".join(repr(float(x)) for x in q)],
                             capture_output=True, text=True, check=True)
        frames = json.loads(out.stdout)["frames"]
        for name, f in frames.items():
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            check(b >= 0, f"priostack's frame {name} is a MuJoCo body")
            e = max(np.abs(np.array(f["position"]) - d.xpos[b]).max(),
                    np.abs(np.array(f["rotation"]) - d.xmat[b].reshape(3, 3)).max())
            worst = max(worst, e)
            links += 1
    check(links >= 5 * 9, f"{links} frames compared")
    check(worst <= 1e-9, f"5 random q, every frame: max |diff| {worst:.2e}")


ALL = {"model": t_model, "menagerie": t_menagerie, "hold": t_hold, "fk": t_fk, "skin": t_skin,
       "tof": t_tof, "bench": t_bench, "lockstep": t_lockstep, "fk-priostack": t_fk_priostack}


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "fake-controller":
        ap = argparse.ArgumentParser()
        ap.add_argument("cmd")
        ap.add_argument("--stack", required=True)
        ap.add_argument("--out", default=None)
        ap.add_argument("--idle", type=float, default=3.0)
        a = ap.parse_args()
        fake_controller(a.stack, a.idle, a.out)
        return 0
    names = sys.argv[1:] or [n for n in ALL if n != "fk-priostack" or os.environ.get("PRIOSTACK")]
    for n in names:
        ALL[n]()
    print(f"\n{len(FAILS)} failure(s)" + ("" if not FAILS else ": " + "; ".join(FAILS)))
    return 1 if FAILS else 0


if __name__ == "__main__":
    sys.exit(main())
