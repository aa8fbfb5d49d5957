#!/usr/bin/env python3
"""Reference frames and point Jacobians from pinocchio, for checking our URDF kinematics.

An independent implementation: pinocchio (PyPI `pin`, with urdfdom as its URDF parser)
computes what our Rust model computes, from the same URDF file.

Usage
-----
    python pinocchio_frames.py REQUEST.json
        REQUEST = {"urdf": "/abs/path.urdf", "base": LINK, "tip": LINK,
                   "joints": [chain joint names, base to tip],
                   "links": [link names whose frames are wanted],
                   "cases": [{"q": [one value per chain joint], "link": LINK,
                              "point": [x, y, z]}]}
        prints {"cases": [{"frames": {LINK: {"position": [x, y, z],
                                             "rotation": [[3x3, row-major]]}},
                           "jacobian": [[n], [n], [n]]}]}
        Every frame is the link's pose in the BASE link's frame. "jacobian" is the 3 x n
        linear-velocity Jacobian of `point` (fixed in `link`) with respect to the chain
        joints in the request's order, in base-frame coordinates.

    python pinocchio_frames.py --self-test URDF BASE TIP [--cases N] [--seed S]
        Finds the chain base->tip, runs random cases through the same code path as a
        request, and checks (a) the Jacobian against central finite differences of the
        point's position, (b) every chain link's pose against a plain-numpy forward
        kinematics read straight from the XML (ElementTree, not urdfdom). Prints one JSON
        line with max_fd_error and max_xml_fk_error; exits 1 if either is over 1e-6.

    python pinocchio_frames.py --resolve RELATIVE_PATH
        Prints the absolute path of a file inside this interpreter's site-packages
        (e.g. a URDF shipped by example-robot-data); exits 1 if it does not exist.

Conventions
-----------
- Joints of the model not on the chain stay at pin.neutral (0 for revolute/prismatic,
  angle 0 for continuous, identity for floating/planar).
- Continuous joints: pinocchio stores them as (cos q, sin q) (nq=2, nv=1); a request's
  value is the angle.
- Mimic joints: the model is built with mimic=False (pinocchio's default), so a mimic
  joint is an ordinary joint of its own; off the chain it sits at neutral (0, ignoring
  the mimic offset). A chain may not contain one (our Rust model refuses them too).
- No package directories are given and no mesh is ever loaded: kinematics only.
- A UTF-8 byte order mark is stripped and CRLF/CR line ends become LF before the text
  goes to pinocchio (buildModelFromXML). If urdfdom still refuses the text (it refuses
  processing instructions other than <?xml ...?>, and tabs or newlines inside
  xyz/rpy attributes, both legal XML), it gets the document's canonical form instead:
  ElementTree's parse re-serialised, which is what a conforming XML parser reports.

Errors print {"error": "..."} on stdout and a message on stderr, and exit 2.
"""

import json
import math
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin


class RequestError(Exception):
    pass


# --------------------------------------------------------------------------------------
# Loading


def read_urdf_text(path):
    with open(path, "rb") as f:
        raw = f.read()
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    text = raw.decode("utf-8")
    return text.replace("\r\n", "\n").replace("\r", "\n")


class _StdoutToStderr:
    """urdfdom/console_bridge may print; keep our stdout for the one JSON document."""

    def __enter__(self):
        sys.stdout.flush()
        self.saved = os.dup(1)
        os.dup2(2, 1)

    def __exit__(self, *exc):
        sys.stdout.flush()
        os.dup2(self.saved, 1)
        os.close(self.saved)


def canonical_xml(text):
    """The document as any conforming XML parser sees it, re-serialised by ElementTree:
    comments, processing instructions and the DOCTYPE dropped, CDATA turned into text,
    attribute values normalised (tab/CR/LF become spaces, XML 1.0 section 3.3.3)."""
    return ET.tostring(ET.fromstring(text), encoding="unicode")


def load_model(path):
    """(model, text, how): how is "as-is" or, when urdfdom refused the text as it is
    (it refuses any processing instruction other than <?xml ...?>, and tabs or line
    breaks inside vector attributes), "canonical" (see canonical_xml)."""
    text = read_urdf_text(path)
    with _StdoutToStderr():
        try:
            return pin.buildModelFromXML(text), text, "as-is"
        except Exception as e:  # pinocchio raises ValueError / RuntimeError
            first = e
        try:
            canon = canonical_xml(text)
        except ET.ParseError as e:
            raise RequestError(f"{path} is not well-formed XML: {e}") from e
        try:
            return pin.buildModelFromXML(canon), text, "canonical"
        except Exception as e:
            raise RequestError(
                f"pinocchio refused {path}: {first}; and its canonical form: {e}"
            ) from e


def body_frame(model, name):
    if not model.existFrame(name, pin.FrameType.BODY):
        links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        raise RequestError(f"no link '{name}' in the model (links: {', '.join(links)})")
    return model.getFrameId(name, pin.FrameType.BODY)


def chain_joints(model, base, tip):
    """Moving joints from base to tip (URDF order), walking up pinocchio's frame tree."""
    fb, ft = body_frame(model, base), body_frame(model, tip)
    names = []
    f = ft
    while f != fb:
        fr = model.frames[f]
        if fr.type == pin.FrameType.JOINT:
            names.append(fr.name)
        if fr.parentFrame == f:  # reached the universe frame without meeting base
            raise RequestError(f"link '{tip}' is not below link '{base}'")
        f = fr.parentFrame
    names.reverse()
    return names


def chain_slots(model, joints):
    """For each chain joint: (idx_q, nq, idx_v)."""
    slots = []
    for name in joints:
        if not model.existJointName(name):
            raise RequestError(f"no moving joint '{name}' in the model")
        jid = model.getJointId(name)
        nq, nv = model.nqs[jid], model.nvs[jid]
        kind = model.joints[jid].shortname()
        if nv != 1 or nq not in (1, 2) or "Mimic" in kind:
            raise RequestError(
                f"joint '{name}' is a {kind} (nq={nq}, nv={nv}); a chain joint must be "
                "revolute, continuous or prismatic"
            )
        slots.append((model.idx_qs[jid], nq, model.idx_vs[jid]))
    return slots


def configuration(model, slots, values):
    q = pin.neutral(model)
    for (iq, nq, _), v in zip(slots, values):
        if nq == 1:
            q[iq] = v
        else:  # continuous: (cos, sin)
            q[iq] = math.cos(v)
            q[iq + 1] = math.sin(v)
    return q


# --------------------------------------------------------------------------------------
# The request


def finite_vector(x, n, what):
    if not isinstance(x, list) or len(x) != n:
        raise RequestError(f"{what} must be a list of {n} numbers")
    out = []
    for v in x:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise RequestError(f"{what} holds a non-finite or non-number value: {v!r}")
        out.append(float(v))
    return out


def pose_json(M):
    return {
        "position": [float(v) for v in M.translation],
        "rotation": [[float(v) for v in row] for row in M.rotation],
    }


class Solver:
    def __init__(self, urdf, base, tip, joints):
        self.model, self.text, self.loaded = load_model(urdf)
        self.data = self.model.createData()
        self.base = base
        self.fb = body_frame(self.model, base)
        found = chain_joints(self.model, base, tip)
        if joints is None:
            joints = found
        if list(joints) != found:
            raise RequestError(
                f"request joints {list(joints)} are not pinocchio's chain {base}->{tip}: {found}"
            )
        self.joints = list(joints)
        self.slots = chain_slots(self.model, self.joints)

    def case(self, qvals, links, link, point):
        m, d = self.model, self.data
        q = configuration(m, self.slots, qvals)
        pin.computeJointJacobians(m, d, q)  # also runs forward kinematics
        pin.updateFramePlacements(m, d)
        oMb = d.oMf[self.fb]
        frames = {}
        for name in links:
            frames[name] = pose_json(oMb.actInv(d.oMf[body_frame(m, name)]))
        fl = body_frame(m, link)
        J6 = pin.getFrameJacobian(m, d, fl, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        r = d.oMf[fl].rotation @ np.asarray(point)  # point offset, world axes
        Jw = J6[:3, :] - pin.skew(r) @ J6[3:, :]  # v_p = v_o + w x r
        Jb = oMb.rotation.T @ Jw  # base axes (base is not moved by chain joints)
        cols = [iv for (_, _, iv) in self.slots]
        J = Jb[:, cols]
        return {"frames": frames, "jacobian": [[float(v) for v in row] for row in J]}

    def point_in_base(self, qvals, link, point):
        m, d = self.model, self.data
        pin.framesForwardKinematics(m, d, configuration(m, self.slots, qvals))
        bMl = d.oMf[self.fb].actInv(d.oMf[body_frame(m, link)])
        return bMl.rotation @ np.asarray(point) + bMl.translation


def run_request(req):
    for key in ("urdf", "base", "tip", "joints", "cases"):
        if key not in req:
            raise RequestError(f"request has no '{key}'")
    s = Solver(req["urdf"], req["base"], req["tip"], req["joints"])
    n = len(s.joints)
    links = list(req.get("links", []))
    for name in links:
        body_frame(s.model, name)
    out = []
    for i, c in enumerate(req["cases"]):
        q = finite_vector(c.get("q"), n, f"cases[{i}].q")
        point = finite_vector(c.get("point", [0.0, 0.0, 0.0]), 3, f"cases[{i}].point")
        out.append(s.case(q, links, c["link"], point))
    return {"cases": out}


# --------------------------------------------------------------------------------------
# Self-test


def _floats(s, default):
    return [float(v) for v in s.split()] if s is not None else default


def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _axis_angle(a, t):
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


class XmlChain:
    """Plain URDF forward kinematics from ElementTree: a check on pinocchio's reading."""

    def __init__(self, text, base, tip):
        root = ET.fromstring(text)
        self.parent_joint = {}
        for j in root.findall("joint"):
            self.parent_joint[j.find("child").get("link")] = j
        self.base = base
        self.path = []  # joints base->tip
        cur = tip
        while cur != base:
            j = self.parent_joint[cur]
            self.path.append(j)
            cur = j.find("parent").get("link")
        self.path.reverse()
        self.moving = [j for j in self.path if j.get("type") != "fixed"]

    def limits(self, j):
        lim = j.find("limit")
        if j.get("type") == "continuous" or lim is None:
            return (-4.0, 4.0)
        lo, hi = float(lim.get("lower", "0")), float(lim.get("upper", "0"))
        if j.get("type") == "revolute":
            lo, hi = max(lo, -math.pi), min(hi, math.pi)
        return (lo, hi)

    def poses(self, qvals):
        """{link: (R, t)} in the base frame for every link on the path."""
        qmap = dict(zip([j.get("name") for j in self.moving], qvals))
        R, t = np.eye(3), np.zeros(3)
        out = {self.base: (R, t)}
        for j in self.path:
            o = j.find("origin")
            xyz = _floats(o.get("xyz") if o is not None else None, [0.0] * 3)
            rpy = _floats(o.get("rpy") if o is not None else None, [0.0] * 3)
            t = t + R @ np.array(xyz)
            R = R @ _rpy(*rpy)
            kind = j.get("type")
            if kind != "fixed":
                ax = j.find("axis")
                a = np.array(_floats(ax.get("xyz") if ax is not None else None, [1.0, 0, 0]))
                a = a / np.linalg.norm(a)
                v = qmap[j.get("name")]
                if kind in ("revolute", "continuous"):
                    R = R @ _axis_angle(a, v)
                elif kind == "prismatic":
                    t = t + R @ (a * v)
                else:
                    raise RequestError(f"self-test: joint type {kind} on the chain")
            out[j.find("child").get("link")] = (R, t)
        return out


def self_test(urdf, base, tip, ncases=25, seed=1):
    import random

    rng = random.Random(seed)
    s = Solver(urdf, base, tip, None)
    xc = XmlChain(s.text, base, tip)
    xml_names = [j.get("name") for j in xc.moving]
    if xml_names != s.joints:
        raise RequestError(f"chain differs: XML {xml_names} vs pinocchio {s.joints}")
    links = list(xc.poses([0.0] * len(xml_names)).keys())
    kinds = [s.model.joints[s.model.getJointId(n)].shortname() for n in s.joints]
    h = 1e-6
    max_fd = max_fk = 0.0
    for _ in range(ncases):
        q = [rng.uniform(*xc.limits(j)) for j in xc.moving]
        link = rng.choice(links)
        point = [rng.uniform(-0.3, 0.3) for _ in range(3)]
        res = s.case(q, links, link, point)
        J = np.array(res["jacobian"]).reshape(3, len(q))
        for k in range(len(q)):
            qp, qm = list(q), list(q)
            qp[k] += h
            qm[k] -= h
            col = (s.point_in_base(qp, link, point) - s.point_in_base(qm, link, point)) / (2 * h)
            max_fd = max(max_fd, float(np.max(np.abs(col - J[:, k]))))
        ref = xc.poses(q)
        for name in links:
            R, t = ref[name]
            fr = res["frames"][name]
            max_fk = max(
                max_fk,
                float(np.max(np.abs(np.array(fr["rotation"]) - R))),
                float(np.max(np.abs(np.array(fr["position"]) - t))),
            )
    # Would pinocchio read the file as it is, without our BOM/CRLF normalisation?
    with _StdoutToStderr():
        try:
            pin.buildModelFromUrdf(urdf)
            direct = "ok"
        except Exception as e:
            direct = f"refused: {e}".splitlines()[0][:200]
    return {
        "urdf": urdf,
        "base": base,
        "tip": tip,
        "dof": len(s.joints),
        "joints": s.joints,
        "kinds": kinds,
        "model_nq": s.model.nq,
        "model_nv": s.model.nv,
        "cases": ncases,
        "max_fd_error": max_fd,
        "max_xml_fk_error": max_fk,
        "pinocchio_read": s.loaded,
        "direct_buildModelFromUrdf": direct,
    }


# --------------------------------------------------------------------------------------


def fail(msg):
    print(json.dumps({"error": msg}))
    print(f"pinocchio_frames: {msg}", file=sys.stderr)
    sys.exit(2)


def main(argv):
    try:
        if len(argv) >= 2 and argv[1] == "--resolve":
            import sysconfig

            if len(argv) != 3:
                fail("usage: pinocchio_frames.py --resolve RELATIVE_PATH")
            p = os.path.join(sysconfig.get_paths()["purelib"], argv[2])
            print(p)
            sys.exit(0 if os.path.isfile(p) else 1)
        if len(argv) >= 2 and argv[1] == "--self-test":
            args = argv[2:]
            opts = {"--cases": 25, "--seed": 1}
            pos = []
            i = 0
            while i < len(args):
                if args[i] in opts:
                    opts[args[i]] = int(args[i + 1])
                    i += 2
                else:
                    pos.append(args[i])
                    i += 1
            if len(pos) != 3:
                fail("usage: pinocchio_frames.py --self-test URDF BASE TIP [--cases N] [--seed S]")
            r = self_test(*pos, ncases=opts["--cases"], seed=opts["--seed"])
            print(json.dumps(r))
            sys.exit(0 if r["max_fd_error"] < 1e-6 and r["max_xml_fk_error"] < 1e-6 else 1)
        if len(argv) != 2:
            fail("usage: pinocchio_frames.py REQUEST.json | --self-test URDF BASE TIP")
        with open(argv[1], "r", encoding="utf-8") as f:
            req = json.load(f)
        print(json.dumps(run_request(req)))
    except RequestError as e:
        fail(str(e))
    except (OSError, ValueError, KeyError, TypeError) as e:
        fail(f"{type(e).__name__}: {e}")


if __name__ == "__main__":
    main(sys.argv)
