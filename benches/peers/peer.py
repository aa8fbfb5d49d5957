"""The Proxy-Tact control law as a lab would write it in Python, on the frames
recorded by `core/sim/examples/peer_frames.rs`: pinocchio for kinematics,
numpy for the SVD-based pseudo-inverses, scikit-learn for DBSCAN, scipy for
the taxel connected components. It reproduces priostack's exact math (the
activation-aware SVO-regularised pseudo-inverse with the recursive projector,
the joint-limit level, the saturator, the three tasks) so the outputs can be
compared: same q-dot to 1e-9 relative, same DBSCAN labels, same contacts.

Usage: python peer.py FRAMES.json [OUT.json]
"""

import json
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from sklearn.cluster import DBSCAN

REPO = Path(__file__).resolve().parents[2]
ns = time.perf_counter_ns


def dec(lo, hi, x):
    if x <= lo:
        return 1.0
    if x >= hi:
        return 0.0
    return 0.5 * math.cos(math.pi * (x - lo) / (hi - lo)) + 0.5


def inc(lo, hi, x):
    return 1.0 - dec(lo, hi, x)


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


class Robot:
    def __init__(self, urdf, link_names):
        full = pin.buildModelFromUrdf(str(urdf))
        # The runtime's chain is base → TCP (7 joints); lock anything else (fingers).
        chain = {"panda_joint%d" % k for k in range(1, 8)}
        lock = [j for j in range(1, full.njoints) if full.names[j] not in chain]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        self.data = self.model.createData()
        self.frame = [self.model.getFrameId(n) for n in link_names]
        self.joint = [self.model.frames[f].parentJoint for f in self.frame]

    def update(self, q):
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def pose(self, link):
        m = self.data.oMf[self.frame[link]]
        return m.rotation, m.translation

    def point_jacobian(self, link, p):
        j = self.joint[link]
        J = pin.getJointJacobian(self.model, self.data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        o = self.data.oMi[j].translation
        return J[:3] - skew(np.asarray(p) - o) @ J[3:]


class Skin:
    def __init__(self, spec):
        t = spec["taxels"]
        self.link = np.array([x["link"] for x in t])
        self.pos = np.array([x["position"] for x in t])
        self.nrm = np.array([x["normal"] for x in t])
        rows, cols = [], []
        for k, x in enumerate(t):
            for nb in x["neighbours"]:
                if self.link[nb] == self.link[k]:
                    rows.append(k)
                    cols.append(nb)
        n = len(t)
        self.adj = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
        self.baseline, self.lo, self.hi = spec["baseline"], spec["min_raw"], spec["max_raw"]
        self.threshold, self.min_taxels = spec["threshold"], max(1, spec["min_taxels"])

    def contacts(self, raw, robot):
        v = np.clip(np.asarray(raw), self.lo, self.hi).astype(float) - self.baseline
        active = np.flatnonzero(v > self.threshold)
        if active.size == 0:
            return []
        sub = self.adj[active][:, active]
        k, comp = connected_components(sub, directed=False)
        out = []
        # Order by lowest taxel id, like the runtime.
        firsts = sorted((active[comp == c].min(), c) for c in range(k))
        for _, c in firsts:
            ids = active[comp == c]
            if ids.size < self.min_taxels:
                continue
            f = v[ids]
            force = f.sum()
            R, t = robot.pose(self.link[ids[0]])
            centroid = R @ ((self.pos[ids] * f[:, None]).sum(0) / force) + t
            ns_ = (self.nrm[ids] * f[:, None]).sum(0)
            nn = np.linalg.norm(ns_)
            outward = ns_ / nn if nn > 1e-12 * force else self.nrm[ids[np.argmax(f)]]
            out.append({"link": int(self.link[ids[0]]), "point": centroid,
                        "normal": -(R @ outward), "force": force, "taxels": int(ids.size)})
        return out


class Tof:
    def __init__(self, spec, capsules, hulls):
        self.sensors = spec["sensors"]
        self.units = []
        for s in self.sensors:
            z = s["zones"]
            ang = [math.radians((k - (z - 1) / 2) * s["fov_deg"] / z) for k in range(z)]
            self.units.append(np.array([[math.tan(ang[i]), math.tan(ang[j]), 1.0]
                                        for i in range(z) for j in range(z)]))
        self.dbar, self.eps = spec["max_distance"], spec["eps"]
        self.min_points, self.margin = spec["min_points"], spec["self_filter_margin"]
        self.capsules = capsules
        self.hulls = [dict(h, planes=np.array(h["planes"]), center=np.array(h["center"]))
                      for h in hulls]
        self.dbscan_ns = 0

    def obstacles(self, d_mm, status, robot):
        d_mm, status = np.asarray(d_mm), np.asarray(status)
        pts, spos, off = [], [], 0
        for s, unit in zip(self.sensors, self.units):
            R, t = robot.pose(s["link"])
            Rs = R @ np.array(s["rotation"]).reshape(3, 3)
            ts = R @ np.array(s["position"]) + t
            spos.append(ts)
            n = len(unit)
            d = d_mm[off:off + n] * 1e-3
            st = status[off:off + n]
            off += n
            p = unit * d[:, None]
            ok = ((st == 5) | (st == 9)) & (d <= s["max_range"]) & ((p * p).sum(1) <= self.dbar ** 2)
            pts.append(p[ok] @ Rs.T + ts)
        pts = np.concatenate(pts) if pts else np.zeros((0, 3))
        keep = np.ones(len(pts), bool)
        for c in self.capsules:
            R, t = robot.pose(c["link"])
            a, b = R @ np.array(c["a"]) + t, R @ np.array(c["b"]) + t
            ab = b - a
            l2 = ab @ ab
            tt = np.clip(((pts - a) @ ab) / l2, 0, 1) if l2 > 0 else np.zeros(len(pts))
            dd = pts - (a + tt[:, None] * ab)
            r = c["radius"] + self.margin
            keep &= (dd * dd).sum(1) > r * r
        for h in self.hulls:
            # The runtime's test (ConvexHull::within_local): inside the inner
            # ball, or inside every face plane moved out by the margin.
            R, t = robot.pose(h["link"])
            local = (pts - t) @ R
            rel = local - h["center"]
            r2 = (rel * rel).sum(1)
            near = r2 <= (h["outer"] + self.margin) ** 2
            inner = r2 <= h["inner"] ** 2
            n, d = h["planes"][:, :3], h["planes"][:, 3]
            grown = ((local @ n.T) - d <= self.margin).all(1)
            keep &= ~(near & (inner | grown))
        pts = pts[keep]
        t0 = ns()
        labels = (DBSCAN(eps=self.eps, min_samples=self.min_points).fit(pts).labels_
                  if len(pts) else np.zeros(0, int))
        self.dbscan_ns = ns() - t0
        spos = np.array(spos)
        obs = []
        for c in range(labels.max() + 1 if len(labels) else 0):
            centroid = pts[labels == c].mean(0)
            best = int(np.argmin(((spos - centroid) ** 2).sum(1)))
            obs.append({"sensor": best, "sensor_link": self.sensors[best]["link"],
                        "sensor_position": spos[best], "distance": centroid - spos[best],
                        "centroid": centroid, "points": int((labels == c).sum())})
        return pts, labels, obs


class Trajectory:
    def __init__(self, p, waypoints):
        self.p = p
        self.path = [None] + [np.array(w) for w in waypoints] + ([None] if p.get("return_to_start", True) else [])
        self.segment, self.phase, self.t0, self.until, self.started = 0, "holding", 0.0, 0.0, False

    def _target(self):
        return self.path[min(self.segment + 1, len(self.path) - 1)]

    def _seg_len(self):
        return np.linalg.norm(self._target() - self.path[self.segment])

    def reference(self, t):
        target = self._target()
        if self.phase != "moving":
            return target, np.zeros(3)
        frm = self.path[self.segment]
        L = math.sqrt(((target - frm) ** 2).sum())
        if L < 1e-12:
            return target, np.zeros(3)
        T = math.pi * L / (2 * self.p["peak_velocity"])
        tau = min(max(t - self.t0, 0.0), T)
        s = 0.5 * L * (1 - math.cos(math.pi * tau / T))
        ds = 0.5 * L * (math.pi / T) * math.sin(math.pi * tau / T)
        u = (target - frm) / L
        return frm + s * u, ds * u

    def advance(self, t, xe):
        if not self.started:
            self.path[0] = xe.copy()
            if self.p.get("return_to_start", True):
                self.path[-1] = xe.copy()
            self.segment, self.phase, self.t0, self.started = 0, "moving", t, True
        xr, _ = self.reference(t)
        e = math.sqrt(((xe - xr) ** 2).sum())
        if self.phase == "moving":
            L = math.sqrt(((self._target() - self.path[self.segment]) ** 2).sum())
            if t - self.t0 >= math.pi * L / (2 * self.p["peak_velocity"]):
                self.phase = "holding"
        elif self.phase == "holding" and e <= self.p["reach_tolerance"]:
            if self.segment + 2 >= len(self.path):
                self.phase = "done"
            else:
                self.phase, self.until = "dwelling", t + self.p.get("dwell", 1.0)
        elif self.phase == "dwelling" and t >= self.until:
            self.segment += 1
            self.phase, self.t0 = "moving", t

    def update(self, t, robot, tip):
        R, xe = robot.pose(tip)
        self.advance(t, xe)
        xr, vr = self.reference(t)
        J = robot.point_jacobian(tip, xe)
        return J, -self.p["gain"] * (xe - xr) + vr, np.ones(3)


def compose(levels, n, damping, thr):
    """priostack's composer: X = JP, A^1/2 X = U S V^T, X+ = X~# A^3/2 with SVO weights."""
    qd = np.zeros(n)
    P = np.eye(n)
    for form, J, x, a in levels:
        if J.shape[0] == 0:
            continue
        X = J @ P
        sa = np.sqrt(a)
        U, S, Vt = np.linalg.svd(sa[:, None] * X, full_matrices=False)
        p = np.array([damping * dec(0.0, thr, s) for s in S])
        den = S * S + p
        w = np.where(den > 0, 1.0 / np.where(den > 0, den, 1.0), 0.0)
        Xplus = (Vt.T * (S * w)) @ U.T * (a * sa)[None, :]
        if form == "gradient":
            dq = P @ x
        else:
            dq = P @ (Xplus @ (x - J @ qd))
        P = P - P @ Xplus @ X
        qd = qd + dq
    return qd


class Saturator:
    def __init__(self, lim, dt, last):
        self.l, self.dt, self.last = lim, dt, np.array(last)

    def apply(self, q, qd):
        l, dt = self.l, self.dt
        qd = qd.copy()
        v = np.abs(qd)
        over = v > l["qd_max"]
        sv = min(1.0, (np.asarray(l["qd_max"])[over] / v[over]).min()) if over.any() else 1.0
        sp = 1.0
        for i in range(len(q)):
            vi = sv * qd[i]
            if vi > 0:
                dist = l["q_max"][i] - q[i]
            elif vi < 0:
                dist = q[i] - l["q_min"][i]
            else:
                continue
            a = l["qdd_max"][i]
            vmax = 0.0 if dist <= 0 else a * (math.sqrt(dt * dt + 2 * dist / a) - dt)
            if abs(vi) > vmax:
                sp = min(sp, vmax / abs(vi))
        qd *= sv * sp
        delta = np.abs(qd - self.last)
        lim = np.asarray(l["qdd_max"]) * dt
        over = delta > lim
        if over.any():
            sa = (lim[over] / delta[over]).min()
            if sa < 1.0:
                qd = self.last + sa * (qd - self.last)
        self.last = qd
        return qd


def joint_limit_level(l, q):
    n = len(q)
    ref, act = np.zeros(n), np.zeros(n)
    for i in range(n):
        lo, hi, m = l["q_min"][i], l["q_max"][i], l["margin"]
        act[i] = max(inc(hi - m, hi, q[i]), dec(lo, lo + m, q[i]))
        if q[i] > hi - m:
            ref[i] = -l["gain"] * (q[i] - (hi - m))
        elif q[i] < lo + m:
            ref[i] = l["gain"] * ((lo + m) - q[i])
    return ("reference", np.eye(n), ref, act)


def main():
    rec = json.load(open(sys.argv[1]))
    out_path = sys.argv[2] if len(sys.argv) > 2 else None
    stack_path = REPO / rec["stack"]
    stack = tomllib.loads(stack_path.read_text())
    robot = Robot(rec["urdf"], rec["link_names"])
    n = robot.model.nq
    tip = rec["tip"]
    inputs = rec["inputs"]
    skin_i = next(i["index"] for i in inputs if i["kind"] == "Tactile")
    tof_i = next(i["index"] for i in inputs if i["kind"] == "Tof")
    skin = Skin(inputs[skin_i])
    tof = Tof(inputs[tof_i], rec["capsules"], rec.get("hulls", []))
    names = [i["name"] for i in inputs]
    tasks = []
    for t in stack["task"]:
        p = t["params"]
        if t["plugin"] == "trajectory":
            file, key = p["waypoints"].split("#")
            scene = tomllib.loads((stack_path.parent / file).read_text())
            wps = [w["position"] if isinstance(w, dict) else w for w in scene[key]]
            tasks.append(("trajectory", Trajectory(p, wps), []))
        else:
            tasks.append((t["plugin"], p, [names.index(u) for u in t.get("uses", [])]))
    traj = next(t[1] for t in tasks if t[0] == "trajectory")
    for t, q in rec["prefix"]:  # replay the phase machine only
        robot.update(np.array(q))
        traj.advance(t, robot.pose(tip)[1].copy())
    lim = rec["limits"]
    sat = Saturator(lim, rec["dt"], rec["qdot_prev"])
    comp = rec["composer"]
    contacts, obstacles = [], []
    stamps = {skin_i: None, tof_i: None}
    start = 0.0
    stages = {k: [] for k in ["kinematics", "perception", "tasks", "composition", "limits", "cycle"]}
    task_t = {name: [] for name, _, _ in tasks}
    skin_frame_ns, tof_frame_ns, dbscan_ns = [], [], []
    worst_q, worst_contact, label_mismatch, obstacle_err, tof_frames, skin_frames = 0.0, 0.0, 0, 0.0, 0, 0
    rust = {"cycle": [], **{k: [] for k in ["kinematics", "perception", "tasks", "composition", "limits"]}}
    rust_frame = {"skin": [], "tof": []}
    for cyc in rec["cycles"]:
        t, q = cyc["t"], np.array(cyc["q"])
        c0 = ns()
        robot.update(q)
        c1 = ns()
        out_by_input = {o["input"]: o for o in cyc["outputs"]}
        frames = cyc["frames"]
        for f in frames:
            i = f["input"]
            if f.get("replayed"):  # perceived before the window, at its own q
                robot.update(np.array(f["q_arrival"]))
            s0 = ns()
            if i == skin_i:
                contacts = skin.contacts(f["raw"], robot)
                skin_frame_ns.append(ns() - s0)
                skin_frames += 1
                ref = out_by_input.get(i, {}).get("contacts", [])
                assert len(ref) == len(contacts), f"t={t}: {len(ref)} vs {len(contacts)} contacts"
                for a, b in zip(contacts, ref):
                    for k in ["point", "normal"]:
                        worst_contact = max(worst_contact, np.abs(np.array(a[k]) - b[k]).max())
                    worst_contact = max(worst_contact, abs(a["force"] - b["force"]) / max(1.0, b["force"]))
            else:
                pts, labels, obstacles = tof.obstacles(f["d"], f["status"], robot)
                tof_frame_ns.append(ns() - s0)
                dbscan_ns.append(tof.dbscan_ns)
                tof_frames += 1
                ref = out_by_input.get(i, {})
                if len(ref.get("labels", [])) != len(labels) or np.any(np.array(ref.get("labels", [])) != labels):
                    label_mismatch += 1
                for a, b in zip(obstacles, ref.get("obstacles", [])):
                    obstacle_err = max(obstacle_err, np.abs(a["distance"] - np.array(b["distance"])).max())
            stamps[i] = f["stamp"]
            if f.get("replayed"):
                robot.update(q)
        c2 = ns()
        stale = {}
        for inp in inputs:
            if inp["index"] not in stamps:
                # The joint state: the replay gives every cycle its own.
                stale[inp["index"]] = False
                continue
            i, st = inp["index"], stamps[inp["index"]]
            stale[i] = (t - st > inp["max_age"]) if st is not None else (t - start > inp["max_age"])
        levels = [joint_limit_level(lim, q)]
        for name, p, uses in tasks:
            if any(stale[u] and inputs[u]["on_stale"] == "DropTask" for u in uses):
                continue
            k0 = ns()
            if name == "contact":
                rows = contacts[: p.get("max_contacts", 16)]
                H, v, a = np.zeros((len(rows), n)), np.zeros(n), np.zeros(len(rows))
                for j, c in enumerate(rows):
                    Jc = robot.point_jacobian(c["link"], c["point"])
                    a[j] = inc(p["activation"]["on"], p["activation"]["full"], c["force"])
                    H[j] = np.asarray(c["normal"]) @ Jc
                    v += p["gain"] * a[j] * c["force"] * H[j]
                levels.append(("gradient", H, v, a))
            elif name == "trajectory":
                J, x, a = p.update(t, robot, tip)
                levels.append(("reference", J, x, a))
            elif name == "obstacle":
                H, x, a = [], [], []
                for o in obstacles:
                    if len(H) == p.get("max_obstacles", 8):
                        break
                    d = float(np.sqrt((np.asarray(o["distance"]) ** 2).sum()))
                    if not (math.isfinite(d) and d > 1e-9):
                        continue
                    Jp = robot.point_jacobian(o["sensor_link"], o["sensor_position"])
                    H.append((np.asarray(o["distance"]) / d) @ Jp)
                    x.append(-p["gain"] * d)
                    a.append(dec(p["activation"]["full"], p["activation"]["off"], d))
                levels.append(("reference", np.array(H).reshape(len(H), n), np.array(x), np.array(a)))
            task_t[name].append(ns() - k0)
        c3 = ns()
        qd = compose(levels, n, comp["damping"], comp["sigma_threshold"])
        c4 = ns()
        qd = sat.apply(q, qd)
        c5 = ns()
        for k, a, b in [("kinematics", c0, c1), ("perception", c1, c2), ("tasks", c2, c3),
                        ("composition", c3, c4), ("limits", c4, c5), ("cycle", c0, c5)]:
            stages[k].append(b - a)
        ref = np.array(cyc["qdot"])
        worst_q = max(worst_q, np.abs(qd - ref).max() / max(np.abs(ref).max(), 1e-12))
        rust["cycle"].append(cyc["cycle_ns"])
        for k in ["kinematics", "perception", "tasks", "composition", "limits"]:
            rust[k].append(cyc["stage_ns"][k])
        kinds = {f["input"] for f in frames if not f.get("replayed")}
        if kinds == {skin_i}:
            rust_frame["skin"].append(cyc["stage_ns"]["perception"])
        elif kinds == {tof_i}:
            rust_frame["tof"].append(cyc["stage_ns"]["perception"])

    med = lambda v: float(np.median(v)) / 1e3 if len(v) else float("nan")
    rows = []
    for k in ["kinematics", "perception", "tasks", "composition", "limits", "cycle"]:
        rows.append((k, med(rust[k]), med(stages[k])))
    rows.append(("perception, skin frame", med(rust_frame["skin"]), med(skin_frame_ns)))
    rows.append(("perception, ToF frame", med(rust_frame["tof"]), med(tof_frame_ns)))
    print(f"{len(rec['cycles'])} cycles from t = {rec['from']} s; {skin_frames} skin and {tof_frames} ToF frames")
    print(f"{'stage (median per cycle)':<26}{'Rust µs':>10}{'Python µs':>12}{'Python/Rust':>13}")
    for k, r, p in rows:
        print(f"{k:<26}{r:>10.2f}{p:>12.1f}{p / r if r > 0 else float('nan'):>12.0f}×")
    mean = lambda v: float(np.mean(v)) / 1e3
    p99 = lambda v: float(np.percentile(v, 99.9)) / 1e3
    whole = {"rust_mean_us": mean(rust["cycle"]), "python_mean_us": mean(stages["cycle"]),
             "rust_p999_us": p99(rust["cycle"]), "python_p999_us": p99(stages["cycle"])}
    print(f"{'cycle (mean)':<26}{whole['rust_mean_us']:>10.2f}{whole['python_mean_us']:>12.1f}"
          f"{whole['python_mean_us'] / whole['rust_mean_us']:>12.0f}×")
    print(f"{'cycle (p99.9)':<26}{whole['rust_p999_us']:>10.2f}{whole['python_p999_us']:>12.1f}"
          f"{whole['python_p999_us'] / whole['rust_p999_us']:>12.0f}×")
    print(f"sklearn DBSCAN alone: {med(dbscan_ns):.1f} µs median per ToF frame")
    print(f"max relative q̇ difference: {worst_q:.2e} (limit 1e-9)")
    print(f"max contact difference: {worst_contact:.2e}; ToF frames with different labels: {label_mismatch}/{tof_frames}; max obstacle distance difference: {obstacle_err:.2e}")
    ok = worst_q <= 1e-9 and label_mismatch == 0
    print("outputs identical:", "yes" if ok else "NO")
    if out_path:
        json.dump({"whole_cycle": whole, "stages": [{"stage": k, "rust_us": r, "python_us": p} for k, r, p in rows],
                   "dbscan_python_us": med(dbscan_ns), "max_rel_qdot_diff": worst_q,
                   "label_mismatch_frames": label_mismatch, "tof_frames": tof_frames,
                   "skin_frames": skin_frames, "cycles": len(rec["cycles"]),
                   "max_contact_diff": worst_contact, "identical": ok,
                   "versions": {"pinocchio": pin.__version__, "numpy": np.__version__,
                                "sklearn": __import__("sklearn").__version__}},
                  open(out_path, "w"), indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
