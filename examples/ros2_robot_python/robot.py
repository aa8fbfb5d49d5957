#!/usr/bin/env python3
"""A ROS 2 "robot" on rmw_zenoh, without ROS: what ros2_control's
joint_state_broadcaster and a JointGroupVelocityController look like on the
wire, for trying priostack's `ros2` transport on a machine with no ROS 2
and no arm. It publishes `sensor_msgs/msg/JointState` on /joint_states at
--rate Hz (names in its own order, with the gripper's joints too),
integrates the `std_msgs/msg/Float64MultiArray` velocities it receives on
/joint_velocity_controller/commands (a command older than 20 ms brakes to
zero, as libfranka's does), and optionally publishes an unloaded tactile
skin (`std_msgs/msg/UInt16MultiArray`) and an empty ToF ring
(`sensor_msgs/msg/PointCloud2`, every zone "no target").

Everything is rmw_zenoh's format (rmw_zenoh.py): key expressions with type
hashes, the 33-byte attachment, liveliness tokens, CDR through rosbags.

    python3 router.py --listen tcp/127.0.0.1:7447 &
    python3 robot.py --connect tcp/127.0.0.1:7447 --summary robot.json
    priostack run configs/stacks/ros2_joint_velocity.toml

It stops at SIGTERM, Ctrl-C or --seconds, and writes a JSON summary:
commands received and how they decoded, the stop flags and monitoring
messages seen, priostack's GID check, and the graph as `ros2 node list` /
`ros2 topic list -t` would show it. --inject sends one kind of bad message
among the good ones (for the refusal tests).
"""

import argparse
import json
import math
import signal
import sys
import threading
import time

import numpy as np

from rmw_zenoh import TYPESTORE, Node, gid_of, open_session, read_attachment

T = TYPESTORE.types
PANDA = [f"panda_joint{i}" for i in range(1, 8)]
START_1 = [1.3, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]  # configs/scenes/pick_place.toml, start 1
COMMAND_TIMEOUT_S = 0.020
INJECTIONS = ["wrong_hash", "truncated", "nan", "missing_joint", "no_attachment", "duplicate", "backwards"]


def header(stamp_ns, frame=""):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
        frame_id=frame)


def empty_layout():
    return T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447")
    ap.add_argument("--mode", default="peer", help="peer, as rmw_zenoh's nodes are, or client")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--joints", default=",".join(PANDA))
    ap.add_argument("--extra-joints", default="panda_finger_joint1,panda_finger_joint2")
    ap.add_argument("--start", default=",".join(map(str, START_1)))
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--state-topic", default="/joint_states")
    ap.add_argument("--command-topic", default="/joint_velocity_controller/commands")
    ap.add_argument("--stop-topic", default="/priostack/stopping")
    ap.add_argument("--monitor-topic", default="/priostack/monitor")
    ap.add_argument("--skin-topic", help="also publish an unloaded skin here (20 Hz)")
    ap.add_argument("--taxels", type=int, default=1140)
    ap.add_argument("--baseline", type=int, default=10000)
    ap.add_argument("--tof-topic", help="also publish an empty ToF ring here (15 Hz)")
    ap.add_argument("--tof-sensors", type=int, default=8)
    ap.add_argument("--tof-zones", type=int, default=64)
    ap.add_argument("--inject", help="comma-separated kinds of bad message, sent in turn every 50 ticks: "
                    + ", ".join(INJECTIONS))
    ap.add_argument("--until-stdin-closes", action="store_true", help="also stop at end of stdin")
    ap.add_argument("--sim-clock", action="store_true",
                    help="stamp headers with a simulator's clock from 0 (as with use_sim_time), not the wall clock")
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--summary")
    args = ap.parse_args()

    kinds = [k for k in (args.inject or "").split(",") if k]
    for k in kinds:
        if k not in INJECTIONS:
            ap.error(f"--inject: unknown kind {k!r} (known: {', '.join(INJECTIONS)})")
    chain = args.joints.split(",")
    extra = [j for j in args.extra_joints.split(",") if j]
    q = np.array([float(x) for x in args.start.split(",")])
    assert len(q) == len(chain), "--start needs one value per joint"
    # The broadcaster's order is not the chain's: fingers first, chain reversed.
    names = extra + chain[::-1]

    session = open_session(args.mode, connect=[args.connect])
    node = Node(session, args.domain, "fake_franka")
    state_pub = node.publisher(args.state_topic, "sensor_msgs/msg/JointState", qos="::,:,:,:,,")
    lock = threading.Lock()
    s = {"commands": 0, "command_errors": [], "last_command": None, "last_command_t": 0.0,
         "attachment_sizes": set(), "command_gids": set(), "command_sequences_increasing": True,
         "last_seq": 0, "stopping": [], "monitor": 0, "monitor_schema": None, "monitor_status": None,
         "max_abs_qdot": 0.0, "nonfinite_commands": 0, "faults_seen": set(),
         "monitor_inputs": None}
    graph = {}

    def snapshot_graph():
        # While the controller runs (its tokens vanish when it exits), off
        # the publishing loop (a liveliness query takes milliseconds).
        while not stop.is_set():
            with lock:
                ready = s["commands"] >= 500
            if ready:
                graph["nodes"], graph["topics"] = node.graph()
                graph["tokens"] = node.tokens_of("MP", args.command_topic)
                return
            time.sleep(0.05)

    def on_command(sample):
        now = time.monotonic()
        try:
            seq, ts, gid = read_attachment(sample.attachment)
            cdr = sample.payload.to_bytes()
            msg = TYPESTORE.deserialize_cdr(cdr, "std_msgs/msg/Float64MultiArray")
            v = np.array(msg.data, dtype=float)
        except Exception as e:  # noqa: BLE001 - every failure is reported
            with lock:
                s["command_errors"].append(repr(e))
            return
        with lock:
            s["attachment_sizes"].add(len(sample.attachment.to_bytes()))
            s["command_gids"].add(gid.hex())
            if seq <= s["last_seq"]:
                s["command_sequences_increasing"] = False
            s["last_seq"] = seq
            if len(v) != len(chain):
                s["command_errors"].append(f"{len(v)} values for {len(chain)} joints")
                return
            if not np.all(np.isfinite(v)):
                s["nonfinite_commands"] += 1
                return
            s["commands"] += 1
            s["last_command"], s["last_command_t"] = v, now
            s["max_abs_qdot"] = max(s["max_abs_qdot"], float(np.max(np.abs(v))))

    def on_stop(sample):
        flag = bool(TYPESTORE.deserialize_cdr(sample.payload.to_bytes(), "std_msgs/msg/Bool").data)
        with lock:
            if not s["stopping"] or s["stopping"][-1] != flag:
                s["stopping"].append(flag)

    def on_monitor(sample):
        text = TYPESTORE.deserialize_cdr(sample.payload.to_bytes(), "std_msgs/msg/String").data
        state = json.loads(text)
        with lock:
            s["monitor"] += 1
            s["monitor_schema"] = state.get("schema")
            s["monitor_status"] = state.get("status")
            s["monitor_inputs"] = state.get("inputs")
            if state.get("last_fault"):
                s["faults_seen"].add(json.dumps(state["last_fault"], sort_keys=True))

    subs = [node.subscribe(args.command_topic, "std_msgs/msg/Float64MultiArray", on_command, qos="::,:,:,:,,"),
            node.subscribe(args.stop_topic, "std_msgs/msg/Bool", on_stop),
            node.subscribe(args.monitor_topic, "std_msgs/msg/String", on_monitor)]
    skin_pub = args.skin_topic and node.publisher(args.skin_topic, "std_msgs/msg/UInt16MultiArray")
    tof_pub = args.tof_topic and node.publisher(args.tof_topic, "sensor_msgs/msg/PointCloud2")
    skin_msg = T["std_msgs/msg/UInt16MultiArray"](
        layout=empty_layout(), data=np.full(args.taxels, args.baseline, dtype=np.uint16))
    tof_fields = [T["sensor_msgs/msg/PointField"](name="distance", offset=0, datatype=4, count=1),
                  T["sensor_msgs/msg/PointField"](name="status", offset=2, datatype=2, count=1)]
    # Status 255: no target (docs/PAYLOADS.md: only 5 and 9 are valid).
    tof_points = np.zeros((args.tof_sensors * args.tof_zones, 4), dtype=np.uint8)
    tof_points[:, 0:2] = np.frombuffer(np.uint16(4000).tobytes(), dtype=np.uint8)
    tof_points[:, 2] = 255

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    if args.until_stdin_closes:
        threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    threading.Thread(target=snapshot_graph, daemon=True).start()

    dt = 1.0 / args.rate
    start = time.monotonic()
    tick = 0
    injected = 0
    last_cdr, last_stamp = None, 0
    print("ready", flush=True)
    while not stop.is_set() and time.monotonic() - start < args.seconds:
        now = time.monotonic()
        with lock:
            fresh = s["last_command"] is not None and now - s["last_command_t"] < COMMAND_TIMEOUT_S
            qdot = s["last_command"] if fresh else np.zeros(len(chain))
        q = q + qdot * dt
        by_name = dict(zip(chain, q)) | {j: 0.04 for j in extra}
        vel = dict(zip(chain, qdot)) | {j: 0.0 for j in extra}
        stamp = time.time_ns()
        header_stamp = round(tick * dt * 1e9) if args.sim_clock else stamp
        msg = T["sensor_msgs/msg/JointState"](
            header=header(header_stamp), name=names,
            position=np.array([by_name[n] for n in names]), velocity=np.array([vel[n] for n in names]),
            effort=np.array([], dtype=np.float64))
        kind = kinds[injected % len(kinds)] if kinds and tick % 50 == 25 else None
        if kind == "duplicate" and last_cdr is not None:
            # Instead of this tick's state, the previous one again (same
            # sequence): the controller has most likely taken it already.
            state_pub.put(last_cdr, last_stamp, sequence=state_pub.sequence)
        else:
            last_cdr, last_stamp = TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"), stamp
            state_pub.put(last_cdr, stamp)
        if kind:
            if kind != "duplicate":
                inject(kind, node, state_pub, args, msg, names, chain, stamp)
            injected += 1
        if skin_pub and tick % max(1, int(args.rate / 20)) == 0:
            skin_pub.put_msg(skin_msg, stamp)
        if tof_pub and tick % max(1, int(args.rate / 15)) == 0:
            tof_pub.put_msg(T["sensor_msgs/msg/PointCloud2"](
                header=header(stamp), height=args.tof_sensors, width=args.tof_zones, fields=tof_fields,
                is_bigendian=False, point_step=4, row_step=4 * args.tof_zones,
                data=tof_points.reshape(-1), is_dense=True), stamp)
        tick += 1
        sleep = start + tick * dt - time.monotonic()
        if sleep > 0:
            time.sleep(sleep)

    stop.set()
    tokens = graph.get("tokens", [])
    with lock:
        gids = sorted(s["command_gids"])
        summary = {
            "ticks": tick, "injected": injected, "q": [float(x) for x in q],
            "commands": s["commands"], "command_errors": s["command_errors"][:10],
            "nonfinite_commands": s["nonfinite_commands"], "max_abs_qdot": s["max_abs_qdot"],
            "attachment_sizes": sorted(s["attachment_sizes"]),
            "command_sequences_increasing": s["command_sequences_increasing"],
            "command_gids": gids,
            # rmw_zenoh's rule: GID = XXH3-128 of the publisher's liveliness token.
            "gids_from_tokens": sorted(gid_of(t).hex() for t in tokens),
            "command_tokens": tokens,
            "stopping": s["stopping"], "monitor": s["monitor"], "monitor_schema": s["monitor_schema"],
            "monitor_status": s["monitor_status"], "faults_seen": sorted(s["faults_seen"]), "monitor_inputs": s["monitor_inputs"],
            "nodes": graph.get("nodes"), "topics": graph.get("topics"),
        }
    for sub in subs:
        sub.undeclare()
    session.close()
    text = json.dumps(summary, indent=1)
    if args.summary:
        with open(args.summary, "w") as f:
            f.write(text)
    else:
        print(text)
    return 0


def inject(kind, node, state_pub, args, good, names, chain, stamp):
    """One bad JointState of `kind` on the state topic."""
    bad = None
    if kind == "wrong_hash":
        key = f"{node.domain}/{args.state_topic.strip('/')}/sensor_msgs::msg::dds_::JointState_/RIHS01_{'0' * 64}"
        node.session.put(key, bytes(TYPESTORE.serialize_cdr(good, "sensor_msgs/msg/JointState")),
                         attachment=__import__("rmw_zenoh").attachment(10**9, stamp, state_pub.gid))
        return
    if kind == "truncated":
        cdr = bytes(TYPESTORE.serialize_cdr(good, "sensor_msgs/msg/JointState"))
        state_pub.put(cdr[: len(cdr) // 2], stamp)
        return
    if kind == "nan":
        pos = good.position.copy()
        pos[names.index(chain[2])] = math.nan
        bad = T["sensor_msgs/msg/JointState"](header=good.header, name=names, position=pos,
                                              velocity=good.velocity, effort=good.effort)
    if kind == "missing_joint":
        keep = [i for i, n in enumerate(names) if n != chain[3]]
        bad = T["sensor_msgs/msg/JointState"](header=good.header, name=[names[i] for i in keep],
                                              position=good.position[keep], velocity=good.velocity[keep],
                                              effort=good.effort)
    if kind == "no_attachment":
        state_pub.put(TYPESTORE.serialize_cdr(good, "sensor_msgs/msg/JointState"), stamp, attach=False)
        return
    if kind == "backwards":
        state_pub.put(TYPESTORE.serialize_cdr(good, "sensor_msgs/msg/JointState"), stamp,
                      sequence=max(1, state_pub.sequence - 10))
        return
    state_pub.put_msg(bad, stamp)


if __name__ == "__main__":
    sys.exit(main())
