"""MuJoCo model of the Franka Emika Panda built from priostack's URDF.

Kinematics, joint limits and collision meshes: configs/robots/panda.urdf (the
meshes `package://franka_description/...` resolve next to the URDF).
Inertials: panda_inertials.toml (their source and licence: README.md,
"Model"). Scene: static boxes from a scene TOML (configs/scenes/*.toml).

    import model
    m, info = model.build(urdf_path, scene_path)
"""

import math
import os
import tomllib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
INERTIALS = os.path.join(HERE, "panda_inertials.toml")

# Franka's published joint-impedance gains (README.md, "Model", names the
# source), N m/rad and N m s/rad.
K_GAINS = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
D_GAINS = np.array([50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0])
# Franka joint torque limits, N m (datasheet; the URDF's `effort`).
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
# Joint armature (reflected rotor inertia), kg m^2; see README ("Model").
ARMATURE = 0.0
TIMESTEP = 0.001
# Contact compliance of arm-box contacts: MuJoCo's defaults, written out.
SOLREF = (0.02, 1.0)
SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)

ARM_CONTYPE, ARM_CONAFFINITY = 1, 0   # arm geoms: collide with boxes only
BOX_CONTYPE, BOX_CONAFFINITY = 0, 1   # boxes: collide with arm geoms only


def rpy_matrix(rpy):
    """R = Rz(yaw) Ry(pitch) Rx(roll) (URDF convention)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def mat_quat(R):
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _vec(s, default="0 0 0"):
    return np.array([float(x) for x in (s if s is not None else default).split()])


def parse_urdf(path):
    """Links (collision elements) and joints of a URDF, with xml.etree."""
    root = ET.parse(path).getroot()
    links = {}
    for link in root.findall("link"):
        cols = []
        for c in link.findall("collision"):
            o = c.find("origin")
            xyz = _vec(o.get("xyz") if o is not None else None)
            rpy = _vec(o.get("rpy") if o is not None else None)
            g = c.find("geometry")[0]
            cols.append({"type": g.tag, "attrib": dict(g.attrib), "xyz": xyz, "rpy": rpy})
        links[link.get("name")] = cols
    joints = []
    for j in root.findall("joint"):
        o = j.find("origin")
        lim = j.find("limit")
        ax = j.find("axis")
        joints.append({
            "name": j.get("name"),
            "type": j.get("type"),
            "parent": j.find("parent").get("link"),
            "child": j.find("child").get("link"),
            "xyz": _vec(o.get("xyz") if o is not None else None),
            "rpy": _vec(o.get("rpy") if o is not None else None),
            "axis": _vec(ax.get("xyz") if ax is not None else None, "1 0 0"),
            "lower": float(lim.get("lower")) if lim is not None and lim.get("lower") else None,
            "upper": float(lim.get("upper")) if lim is not None and lim.get("upper") else None,
            "effort": float(lim.get("effort")) if lim is not None and lim.get("effort") else None,
            "velocity": float(lim.get("velocity")) if lim is not None and lim.get("velocity") else None,
        })
    return links, joints


def resolve_mesh(filename, urdf_dir):
    if filename.startswith("package://"):
        return os.path.join(urdf_dir, filename[len("package://"):])
    return filename if os.path.isabs(filename) else os.path.join(urdf_dir, filename)


def load_scene(path):
    with open(path, "rb") as f:
        return tomllib.load(f)


def build(urdf_path, scene_path=None, armature=ARMATURE, with_boxes=True, extra_boxes=()):
    """Returns (MjModel, info). info: joint names, arm body names, box geom ids..."""
    urdf_path = os.path.abspath(urdf_path)
    urdf_dir = os.path.dirname(urdf_path)
    links, joints = parse_urdf(urdf_path)
    with open(INERTIALS, "rb") as f:
        inert = tomllib.load(f)

    spec = mujoco.MjSpec()
    spec.modelname = "panda_priostack"
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.autolimits = True
    spec.compiler.degree = False  # radians, as in the URDF

    children = {}
    for j in joints:
        children.setdefault(j["parent"], []).append(j)
    child_links = {j["child"] for j in joints}
    roots = [n for n in links if n not in child_links]
    assert roots == ["panda_link0"] or "panda_link0" in roots, roots
    meshes = {}
    info = {"joints": [], "arm_bodies": [], "limits": []}

    def add_geoms(body, lname):
        for k, c in enumerate(links[lname]):
            g = body.add_geom()
            g.name = f"{lname}_col{k}"
            g.pos = c["xyz"]
            g.quat = mat_quat(rpy_matrix(c["rpy"]))
            g.contype, g.conaffinity = ARM_CONTYPE, ARM_CONAFFINITY
            g.solref, g.solimp = SOLREF, SOLIMP
            if c["type"] == "mesh":
                fn = resolve_mesh(c["attrib"]["filename"], urdf_dir)
                if fn not in meshes:
                    mname = f"mesh_{len(meshes)}_{os.path.splitext(os.path.basename(fn))[0]}"
                    m = spec.add_mesh()
                    m.name = mname
                    m.file = fn
                    meshes[fn] = mname
                g.type = mujoco.mjtGeom.mjGEOM_MESH
                g.meshname = meshes[fn]
            elif c["type"] == "capsule":
                g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
                g.size = [float(c["attrib"]["radius"]), float(c["attrib"]["length"]) / 2, 0]
            elif c["type"] == "cylinder":
                g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
                g.size = [float(c["attrib"]["radius"]), float(c["attrib"]["length"]) / 2, 0]
            elif c["type"] == "box":
                g.type = mujoco.mjtGeom.mjGEOM_BOX
                g.size = [float(x) / 2 for x in c["attrib"]["size"].split()]
            elif c["type"] == "sphere":
                g.type = mujoco.mjtGeom.mjGEOM_SPHERE
                g.size = [float(c["attrib"]["radius"]), 0, 0]

    def set_inertial(body, lname):
        li = inert["link"].get(lname)
        if li is None:
            return
        body.explicitinertial = True
        body.mass = li["mass"]
        body.ipos = li["pos"]
        body.fullinertia = li["fullinertia"]

    def add_link(parent_body, lname, pos, quat, joint=None):
        body = parent_body.add_body()
        body.name = lname
        body.pos = pos
        body.quat = quat
        set_inertial(body, lname)
        if joint is not None and joint["type"] in ("revolute", "continuous"):
            jt = body.add_joint()
            jt.name = joint["name"]
            jt.type = mujoco.mjtJoint.mjJNT_HINGE
            jt.axis = joint["axis"]
            jt.armature = armature
            if joint["type"] == "revolute":
                jt.range = [joint["lower"], joint["upper"]]
                jt.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            info["joints"].append(joint["name"])
            info["limits"].append((joint["lower"], joint["upper"], joint["effort"], joint["velocity"]))
        add_geoms(body, lname)
        info["arm_bodies"].append(lname)
        if lname == "panda_hand":
            for side in ("left", "right"):
                fb = body.add_body()
                fb.name = f"panda_{side}finger_mass"
                fb.pos = inert["finger"]["pos"]
                fb.explicitinertial = True
                fb.mass = inert["finger"]["mass"]
                fb.fullinertia = inert["finger"]["fullinertia"]
        for j in children.get(lname, []):
            if j["type"] == "prismatic":
                continue  # fingers: not part of the chain (URDF comment)
            add_link(body, j["child"], j["xyz"], mat_quat(rpy_matrix(j["rpy"])), j)
        return body

    add_link(spec.worldbody, "panda_link0", [0, 0, 0], [1, 0, 0, 0])

    # Joint impedance, all inside MuJoCo (one ctrl write per step, see plant.py):
    # actuator imp_J (integrated velocity): act = q_d integrates ctrl = qdot_cmd
    #   (clamped to the joint range, actearly: the force uses the updated q_d),
    #   force = K (q_d - q) - D qdot; the damping is implicit in implicitfast.
    # actuator ff_J (motor): force = D qdot_cmd (ctrl = qdot_cmd again).
    # Gravity: body gravcomp = 1 routed through the actuators (joint actgravcomp),
    # so joint actfrcrange = +-TAU_MAX clips the total torque
    # K (q_d - q) + D (qdot_cmd - qdot) + g(q). Coriolis/centrifugal terms are
    # added by plant.py through qfrc_applied (qfrc_bias - qfrc_gravcomp).
    for i, jn in enumerate(info["joints"]):
        a = spec.add_actuator()
        a.name = f"imp_{jn}"
        a.target = jn
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gp = [0.0] * 10
        gp[0] = float(K_GAINS[i])
        bp = [0.0] * 10
        bp[1], bp[2] = -float(K_GAINS[i]), -float(D_GAINS[i])
        a.gainprm, a.biasprm = gp, bp
        a.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.actrange = list(info["limits"][i][:2])
        a.actearly = True
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    for i, jn in enumerate(info["joints"]):
        a = spec.add_actuator()
        a.name = f"ff_{jn}"
        a.target = jn
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        gp = [0.0] * 10
        gp[0] = float(D_GAINS[i])
        a.gainprm = gp
        a.biastype = mujoco.mjtBias.mjBIAS_NONE
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    for b in spec.bodies:
        if b.name in info["arm_bodies"] or b.name.endswith("finger_mass"):
            b.gravcomp = 1.0
    for i, jn in enumerate(info["joints"]):
        jt = spec.joint(jn)
        jt.actgravcomp = True
        jt.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        jt.actfrcrange = [-float(TAU_MAX[i]), float(TAU_MAX[i])]

    boxes = []
    if with_boxes and scene_path is not None:
        boxes = list(load_scene(scene_path).get("box", []))
    boxes += list(extra_boxes)
    for k, b in enumerate(boxes):
        g = spec.worldbody.add_geom()
        g.name = f"box_{b.get('name', k)}"
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.pos = b["center"]
        g.size = b["half_extents"]
        g.quat = mat_quat(rpy_matrix(b.get("rpy", [0.0, 0.0, 0.0])))
        g.contype, g.conaffinity = BOX_CONTYPE, BOX_CONAFFINITY
        g.solref, g.solimp = SOLREF, SOLIMP
        g.rgba = [0.8, 0.3, 0.2, 1]

    m = spec.compile()
    info["spec"] = spec
    info["box_geoms"] = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"box_{b.get('name', k)}")
                         for k, b in enumerate(boxes)]
    info["boxes"] = boxes
    info["joint_ids"] = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in info["joints"]]
    info["urdf_joints"] = joints
    return m, info


if __name__ == "__main__":
    import sys
    urdf = sys.argv[1] if len(sys.argv) > 1 else os.path.join(REPO, "configs/robots/panda.urdf")
    scene = sys.argv[2] if len(sys.argv) > 2 else os.path.join(REPO, "configs/scenes/pick_place.toml")
    m, info = build(urdf, scene)
    print(f"nq={m.nq} nbody={m.nbody} ngeom={m.ngeom} nu={m.nu} mass={sum(m.body_mass):.4f} kg")
    for i in range(m.nbody):
        print(i, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i), m.body_mass[i])
