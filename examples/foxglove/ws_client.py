#!/usr/bin/env python3
"""A minimal Foxglove WebSocket client for priostack's live view (docs/FOXGLOVE.md).

    python ws_client.py ws://127.0.0.1:8765 --topic /tf [--topic ...] --messages N
        --timeout S [--asset URI]

Speaks the Foxglove WebSocket protocol as a client (subprotocol
`foxglove.sdk.v1`): waits for `serverInfo`, subscribes to the requested topics
as they are advertised, decodes every message (protobuf from the advertised
FileDescriptorSet, or JSON) until each topic has N messages, and with --asset
fetches one asset (the server must have the `assets` capability). With
--stall S it instead stops reading once subscribed, for S seconds (a viewer
that hangs).

Prints a JSON summary on stdout (keys: ok, url, subprotocol, server {name,
capabilities, supported_encodings, metadata}, advertised {topic: {channel_id,
encoding, schema_name, schema_encoding}}, topics {topic: {count,
last_log_time, encoding, schema_name, and child_frame_ids for
foxglove.FrameTransforms, last_entities/last_deletions for
foxglove.SceneUpdate, last_points for foxglove.PointCloud}}, status, asset
{uri, status, bytes, error}, elapsed_s, error). Exits 1, with the reason on
stderr, on a timeout or a protocol error.
"""

import argparse
import asyncio
import base64
import json
import struct
import sys
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.asyncio.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
# Binary opcodes, server -> client.
OP_MESSAGE_DATA, OP_TIME, OP_SERVICE_CALL_RESPONSE, OP_FETCH_ASSET_RESPONSE, OP_PLAYBACK_STATE = 1, 2, 3, 4, 5
JSON_OPS = {"serverInfo", "status", "removeStatus", "advertise", "unadvertise", "parameterValues",
            "advertiseServices", "unadvertiseServices", "connectionGraphUpdate", "serviceCallFailure"}


class ProtocolError(Exception):
    pass


def protobuf_class(schema_name, fds_bytes):
    """The message class of `schema_name` from a serialized FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(fds_bytes)
    files = {f.name: f for f in fds.file}
    pool = descriptor_pool.DescriptorPool()
    added = set()

    def add(name):
        if name in added:
            return
        added.add(name)
        fd = files.get(name)
        if fd is None:  # a well-known type left out of the set
            fd = descriptor_pb2.FileDescriptorProto()
            descriptor_pool.Default().FindFileByName(name).CopyToProto(fd)
        for dep in fd.dependency:
            add(dep)
        pool.Add(fd)

    for name in files:
        add(name)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class Client:
    def __init__(self, args):
        self.args = args
        self.want = list(dict.fromkeys(args.topic))
        self.server = None
        self.channels = {}        # channel id -> channel JSON
        self.decoders = {}        # channel id -> bytes -> (decoded, kind)
        self.subs = {}            # subscription id -> channel id
        self.next_sub = 1
        self.topics = {t: {"count": 0, "last_log_time": None} for t in self.want}
        self.frames = {t: set() for t in self.want}
        self.advertised = {}
        self.status = []
        self.asset = None
        self.asset_request = 7
        self.ignored_ops = set()

    # ---------------------------------------------------------------- state

    def done(self):
        if self.server is None:
            return False
        if any(self.topics[t]["count"] < self.args.messages for t in self.want):
            return False
        return self.args.asset is None or self.asset is not None

    def progress(self):
        parts = [f"{t}: {self.topics[t]['count']}/{self.args.messages}"
                 + ("" if t in self.advertised else " (not advertised)") for t in self.want]
        if self.server is None:
            parts.insert(0, "no serverInfo")
        if self.args.asset is not None and self.asset is None:
            parts.append(f"asset {self.args.asset}: no response")
        return ", ".join(parts) or "nothing"

    def summary(self):
        topics = {}
        for t, s in self.topics.items():
            s = dict(s)
            if s.get("schema_name") == "foxglove.FrameTransforms" or self.frames[t]:
                s["child_frame_ids"] = sorted(self.frames[t])
            topics[t] = s
        out = {
            "url": self.args.url,
            "server": None if self.server is None else {
                "name": self.server.get("name"),
                "capabilities": self.server.get("capabilities", []),
                "supported_encodings": self.server.get("supportedEncodings", []),
                "metadata": self.server.get("metadata", {}),
            },
            "advertised": dict(sorted(self.advertised.items())),
            "topics": topics,
            "status": self.status,
        }
        if self.args.asset is not None:
            out["asset"] = self.asset or {"uri": self.args.asset, "status": None, "bytes": None, "error": None}
        if self.ignored_ops:
            out["ignored_ops"] = sorted(self.ignored_ops)
        return out

    # ---------------------------------------------------------------- handling

    async def on_text(self, ws, text):
        try:
            msg = json.loads(text)
        except json.JSONDecodeError as e:
            raise ProtocolError(f"text message is not JSON ({e}): {text[:200]!r}")
        op = msg.get("op") if isinstance(msg, dict) else None
        if op is None:
            raise ProtocolError(f"text message without `op`: {text[:200]!r}")
        if self.server is None and op != "serverInfo":
            raise ProtocolError(f"first message is {op!r}, not serverInfo")
        if op == "serverInfo":
            if not isinstance(msg.get("name"), str) or not isinstance(msg.get("capabilities"), list):
                raise ProtocolError(f"serverInfo without name/capabilities: {msg}")
            self.server = msg
            if self.args.asset is not None:
                if "assets" not in msg["capabilities"]:
                    raise ProtocolError(f"--asset: the server has no `assets` capability ({msg['capabilities']})")
                await ws.send(json.dumps({"op": "fetchAsset", "uri": self.args.asset,
                                          "requestId": self.asset_request}))
        elif op == "advertise":
            await self.on_advertise(ws, msg)
        elif op == "unadvertise":
            for cid in msg.get("channelIds", []):
                ch = self.channels.pop(cid, None)
                self.decoders.pop(cid, None)
                if ch is not None and self.advertised.get(ch["topic"], {}).get("channel_id") == cid:
                    del self.advertised[ch["topic"]]
        elif op == "status":
            self.status.append({"level": msg.get("level"), "message": msg.get("message"), "id": msg.get("id")})
        elif op in JSON_OPS:
            pass
        else:
            self.ignored_ops.add(op)

    async def on_advertise(self, ws, msg):
        schemas = {s["id"]: s for s in msg.get("schemas", [])}  # foxglove.sdk.v1.1 schema table
        channels = msg.get("channels")
        if not isinstance(channels, list):
            raise ProtocolError(f"advertise without channels: {str(msg)[:200]}")
        new_subs = []
        for ch in channels:
            try:
                cid, topic, enc = ch["id"], ch["topic"], ch["encoding"]
            except KeyError as e:
                raise ProtocolError(f"advertised channel without {e}: {ch}")
            if "schemaId" in ch:
                s = schemas.get(ch["schemaId"], {})
                ch = dict(ch, schemaName=s.get("name", ""), schemaEncoding=s.get("encoding"),
                          schema=s.get("data", ""))
            self.channels[cid] = ch
            self.advertised[topic] = {"channel_id": cid, "encoding": enc,
                                      "schema_name": ch.get("schemaName", ""),
                                      "schema_encoding": ch.get("schemaEncoding")}
            if topic not in self.topics:
                continue
            self.decoders[cid] = self.make_decoder(ch)
            sid = self.next_sub
            self.next_sub += 1
            self.subs[sid] = cid
            new_subs.append({"id": sid, "channelId": cid})
            self.topics[topic].update(encoding=enc, schema_name=ch.get("schemaName", ""))
        if new_subs:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": new_subs}))

    def make_decoder(self, ch):
        enc, name = ch["encoding"], ch.get("schemaName", "")
        if enc == "json":
            return lambda data: json.loads(data)
        if enc == "protobuf":
            if ch.get("schemaEncoding") != "protobuf":
                raise ProtocolError(f"{ch['topic']}: protobuf channel with schemaEncoding {ch.get('schemaEncoding')!r}")
            try:
                cls = protobuf_class(name, base64.b64decode(ch.get("schema", ""), validate=True))
            except Exception as e:  # binascii.Error, DecodeError, KeyError, TypeError
                raise ProtocolError(f"{ch['topic']}: cannot load protobuf schema {name!r}: {e}")
            return cls.FromString
        raise ProtocolError(f"{ch['topic']}: unsupported message encoding {enc!r}")

    def on_binary(self, data):
        if not data:
            raise ProtocolError("empty binary message")
        op = data[0]
        if op == OP_MESSAGE_DATA:
            if len(data) < 13:
                raise ProtocolError(f"MessageData of {len(data)} bytes")
            sid, log_time = struct.unpack_from("<IQ", data, 1)
            cid = self.subs.get(sid)
            if cid is None:
                raise ProtocolError(f"MessageData for unknown subscription {sid}")
            ch = self.channels.get(cid)
            if ch is None:
                return  # unadvertised meanwhile
            topic = ch["topic"]
            try:
                value = self.decoders[cid](bytes(data[13:]))
            except Exception as e:
                raise ProtocolError(f"{topic} @ {log_time} ns: cannot decode a {ch.get('schemaName')!r} message: {e}")
            s = self.topics[topic]
            s["count"] += 1
            s["last_log_time"] = log_time
            name = ch.get("schemaName", "")
            if name == "foxglove.FrameTransforms":
                self.frames[topic].update(tr.child_frame_id for tr in value.transforms)
            elif name == "foxglove.SceneUpdate":
                s["last_entities"] = len(value.entities)
                s["last_deletions"] = len(value.deletions)
            elif name == "foxglove.PointCloud":
                s["last_points"] = len(value.data) // value.point_stride if value.point_stride else None
        elif op == OP_FETCH_ASSET_RESPONSE:
            if len(data) < 10:
                raise ProtocolError(f"FetchAssetResponse of {len(data)} bytes")
            rid, status, elen = struct.unpack_from("<IBI", data, 1)
            body = bytes(data[10:])
            if rid != self.asset_request:
                raise ProtocolError(f"FetchAssetResponse for unknown request {rid}")
            if status == 0:
                self.asset = {"uri": self.args.asset, "status": "ok", "bytes": len(body) - elen, "error": None}
            elif status == 1:
                self.asset = {"uri": self.args.asset, "status": "error", "bytes": 0,
                              "error": body[:elen].decode("utf-8", "replace")}
            else:
                raise ProtocolError(f"FetchAssetResponse with status {status}")
        elif op in (OP_TIME, OP_SERVICE_CALL_RESPONSE, OP_PLAYBACK_STATE):
            pass
        else:
            raise ProtocolError(f"binary message with unknown opcode {op}")

    async def run(self):
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.args.timeout
        async with connect(self.args.url, subprotocols=[SUBPROTOCOL], max_size=None, compression=None,
                           proxy=None, open_timeout=self.args.timeout, ping_interval=None) as ws:
            self.subprotocol = ws.subprotocol
            if ws.subprotocol != SUBPROTOCOL:
                raise ProtocolError(f"server chose subprotocol {ws.subprotocol!r}, not {SUBPROTOCOL}")
            while not self.done():
                if self.args.stall and len(self.subs) >= len(self.topics) > 0:
                    # A viewer that stops reading: websockets buffers a few
                    # messages, then the TCP window closes on the server.
                    await asyncio.sleep(self.args.stall)
                    self.stalled = True
                    return
                remaining = deadline - loop.time()
                if remaining <= 0:
                    raise asyncio.TimeoutError
                msg = await asyncio.wait_for(ws.recv(), remaining)
                if isinstance(msg, str):
                    await self.on_text(ws, msg)
                else:
                    self.on_binary(msg)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("url", help="ws://HOST:PORT")
    ap.add_argument("--topic", action="append", default=[], help="topic to subscribe to (repeatable)")
    ap.add_argument("--messages", type=int, default=1, help="messages to receive on every topic (default 1)")
    ap.add_argument("--timeout", type=float, default=10.0, help="give up after S seconds (default 10)")
    ap.add_argument("--asset", help="fetch this asset URI (e.g. package://...)")
    ap.add_argument("--stall", type=float, default=0.0,
                    help="once subscribed to every topic, stop reading for S seconds, then leave")
    args = ap.parse_args()

    client = Client(args)
    client.subprotocol = None
    client.stalled = False
    t0 = time.monotonic()
    error = None
    try:
        asyncio.run(client.run())
    except ProtocolError as e:
        error = f"protocol error: {e}"
    except (asyncio.TimeoutError, TimeoutError):
        error = f"timeout after {args.timeout} s: {client.progress()}"
    except OSError as e:
        error = f"cannot connect to {args.url}: {e}"
    except Exception as e:  # websockets.exceptions.*: handshake refused, connection closed
        error = f"{type(e).__name__}: {e} ({client.progress()})"
    out = {"ok": error is None, "subprotocol": client.subprotocol, **client.summary(),
           "elapsed_s": round(time.monotonic() - t0, 3), "stalled": client.stalled, "error": error}
    print(json.dumps(out, indent=1))
    if error:
        print(f"ws_client: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
