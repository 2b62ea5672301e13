"""An independent client of the viewer node's Foxglove WebSocket server (ws-protocol, subprotocol
foxglove.sdk.v1), for the viewer's end-to-end test.

Connects (retrying until the server is up), prints the advertised channels as one JSON line
({"advertised": [...]}), subscribes to the topics asked for, prints {"subscribed": true}, then
decodes each binary MessageData frame (opcode 1, subscription id u32 LE, log time u64 LE, CDR
payload) with mcap-ros2-support's decoder built from the schema text of the advertisement alone,
printing one JSON line per message: {"topic", "log_time", "message": {fields}}. Stops after --count
messages of --until-topic (or --timeout seconds) and prints {"done": {...counters}}.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import time

from mcap_ros2._dynamic import generate_dynamic
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"


def to_plain(value):
    """A decoded ROS 2 message (mcap_ros2 dynamic classes) as JSON-able values."""
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    slots = getattr(value, "__slots__", None)
    if slots:
        return {name: to_plain(getattr(value, name)) for name in slots}
    return str(value)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--subscribe", action="append", default=[], help="a topic to subscribe (repeatable)")
    ap.add_argument("--until-topic", required=True)
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--connect-timeout", type=float, default=20.0)
    args = ap.parse_args()

    deadline = time.monotonic() + args.connect_timeout
    while True:
        try:
            ws = connect(args.url, subprotocols=[SUBPROTOCOL], open_timeout=5, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)

    with ws:
        if ws.subprotocol != SUBPROTOCOL:
            raise SystemExit(f"server chose subprotocol {ws.subprotocol!r}")
        channels = {}
        stop_at = time.monotonic() + args.timeout
        # The server sends serverInfo, then advertise (possibly in several batches).
        while not all(t in {c["topic"] for c in channels.values()} for t in args.subscribe):
            if time.monotonic() > stop_at:
                raise SystemExit(f"not advertised in time: {args.subscribe}; got {sorted(c['topic'] for c in channels.values())}")
            frame = ws.recv(timeout=max(0.1, stop_at - time.monotonic()))
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for channel in msg["channels"]:
                        channels[channel["id"]] = channel
        # Give a batched advertisement a moment to finish, then report what was advertised.
        try:
            while True:
                frame = ws.recv(timeout=0.3)
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":
                        for channel in msg["channels"]:
                            channels[channel["id"]] = channel
        except TimeoutError:
            pass
        print(json.dumps({"advertised": list(channels.values())}), flush=True)

        by_topic = {c["topic"]: c for c in channels.values()}
        decoders = {}
        subscriptions = []
        for sub_id, topic in enumerate(args.subscribe, start=1):
            channel = by_topic[topic]
            if channel["encoding"] != "cdr" or channel["schemaEncoding"] != "ros2msg":
                raise SystemExit(f"{topic}: encoding {channel['encoding']}/{channel['schemaEncoding']}")
            name = channel["schemaName"]
            decoders[sub_id] = (topic, generate_dynamic(name, channel["schema"])[name])
            subscriptions.append({"id": sub_id, "channelId": channel["id"]})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        print(json.dumps({"subscribed": True}), flush=True)

        counts = {t: 0 for t in args.subscribe}
        other_frames = 0
        while counts[args.until_topic] < args.count and time.monotonic() < stop_at:
            try:
                frame = ws.recv(timeout=max(0.1, stop_at - time.monotonic()))
            except (TimeoutError, ConnectionClosed):
                break  # the counts below say how far it got
            if isinstance(frame, str) or frame[0] != 0x01:
                other_frames += 1
                continue
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            topic, decode = decoders[sub_id]
            message = decode(frame[13:])
            counts[topic] += 1
            print(json.dumps({"topic": topic, "log_time": log_time, "message": to_plain(message)}), flush=True)
        print(json.dumps({"done": counts, "other_frames": other_frames}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
