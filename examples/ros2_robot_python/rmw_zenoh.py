"""rmw_zenoh's wire conventions in Python (Jazzy 0.2.x / Kilted 0.6.x, as
docs/ROS2.md states them with their sources), written independently of
priostack's Rust code, so that the tests talk to priostack the way a ROS 2
node on rmw_zenoh_cpp does:

- data key expression  <domain>/<topic without outer slashes>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash>
- liveliness tokens    @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]
                       ('/' in names mangled to '%', empty namespace '%')
- attachment           zenoh-ext serialization of (int64 sequence, int64 source timestamp ns, uint8[16] GID)
- GID                  XXH3-128 of the entity's liveliness token, low 64 bits first
- payload              CDR with the 4-byte encapsulation header (rosbags' serializer)

Type hashes come from rosbags' own RIHS01 implementation.
"""

import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import Int64, UInt8, z_deserialize, z_serialize

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def dds_name(typename):
    pkg, kind, name = typename.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def demangle_type(dds):
    pkg, kind, _, name = dds.split("::")
    return f"{pkg}/{kind}/{name[:-1]}"


def type_hash(typename):
    return TYPESTORE.hash_rihs01(typename)


def data_key(domain, topic, typename):
    return f"{domain}/{topic.strip('/')}/{dds_name(typename)}/{type_hash(typename)}"


def mangle(name):
    return name.replace("/", "%") if name else "%"


def gid_of(token):
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(16, "little")


def attachment(sequence, stamp_ns, gid):
    return z_serialize((Int64(sequence), Int64(stamp_ns), [UInt8(b) for b in gid]))


def read_attachment(zbytes):
    seq, ts, gid = z_deserialize(tuple[Int64, Int64, list[UInt8]], zbytes)
    return int(seq), int(ts), bytes(int(b) for b in gid)


def parse_token(key):
    """An rmw_zenoh liveliness token as the graph cache reads it (None if it is not one)."""
    parts = key.split("/")
    if len(parts) < 9 or parts[0] != "@ros2_lv" or any(p == "" for p in parts):
        return None
    e = {"domain": int(parts[1]), "zid": parts[2], "nid": parts[3], "id": parts[4], "kind": parts[5],
         "namespace": parts[7].replace("%", "/") if parts[7] != "%" else "", "node": parts[8]}
    if e["kind"] in ("MP", "MS", "SS", "SC"):
        if len(parts) < 13:
            return None
        e.update(topic=parts[9].replace("%", "/"), type=demangle_type(parts[10]), hash=parts[11], qos=parts[12])
    return e


class Node:
    """A ROS 2 node on rmw_zenoh: a zenoh session plus its liveliness tokens."""

    def __init__(self, session, domain, name, namespace=""):
        self.session, self.domain, self.name, self.namespace = session, domain, name, namespace
        self.zid = str(session.zid())
        self.next_id = 1
        self.tokens = [session.liveliness().declare_token(
            f"@ros2_lv/{domain}/{self.zid}/0/0/NN/%/{mangle(namespace)}/{name}")]

    def _endpoint(self, kind, topic, typename, qos):
        eid, self.next_id = self.next_id, self.next_id + 1
        token = (f"@ros2_lv/{self.domain}/{self.zid}/0/{eid}/{kind}/%/{mangle(self.namespace)}/{self.name}/"
                 f"{mangle(topic)}/{dds_name(typename)}/{type_hash(typename)}/{qos}")
        self.tokens.append(self.session.liveliness().declare_token(token))
        return token

    def publisher(self, topic, typename, qos="::,10:,:,:,,"):
        return Publisher(self, topic, typename, self._endpoint("MP", topic, typename, qos))

    def subscribe(self, topic, typename, callback, qos="::,10:,:,:,,"):
        self._endpoint("MS", topic, typename, qos)
        return self.session.declare_subscriber(data_key(self.domain, topic, typename), callback)

    def graph(self):
        """What `ros2 node list` and `ros2 topic list -t` would show, from the liveliness tokens."""
        nodes, topics = set(), {}
        for reply in self.session.liveliness().get(f"@ros2_lv/{self.domain}/**", timeout=2.0):
            if reply.ok is None:
                continue
            e = parse_token(str(reply.ok.key_expr))
            if e is None:
                continue
            nodes.add(f"{e['namespace']}/{e['node']}")
            if "topic" in e:
                topics.setdefault(e["topic"], set()).add(e["type"])
        return sorted(nodes), {t: sorted(v) for t, v in sorted(topics.items())}

    def tokens_of(self, kind, topic):
        out = []
        for reply in self.session.liveliness().get(f"@ros2_lv/{self.domain}/**", timeout=2.0):
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr)
            e = parse_token(key)
            if e and e["kind"] == kind and e.get("topic") == topic:
                out.append(key)
        return out


class Publisher:
    def __init__(self, node, topic, typename, token):
        self.typename = typename
        self.gid = gid_of(token)
        self.sequence = 0
        self.pub = node.session.declare_publisher(data_key(node.domain, topic, typename))

    def put(self, cdr, stamp_ns, sequence=None, gid=None, attach=True):
        """Publish with the next sequence number (or `sequence`, which then
        does not advance the publisher's own: for injected duplicates)."""
        if sequence is None:
            self.sequence += 1
        seq = self.sequence if sequence is None else sequence
        att = attachment(seq, stamp_ns, gid or self.gid) if attach else None
        self.pub.put(bytes(cdr), attachment=att)

    def put_msg(self, msg, stamp_ns, **kw):
        self.put(TYPESTORE.serialize_cdr(msg, self.typename), stamp_ns, **kw)


def open_session(mode, connect=(), listen=()):
    c = zenoh.Config()
    c.insert_json5("mode", f'"{mode}"')
    if connect:
        c.insert_json5("connect/endpoints", str(list(connect)).replace("'", '"'))
    if listen:
        c.insert_json5("listen/endpoints", str(list(listen)).replace("'", '"'))
    c.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(c)
