#!/usr/bin/env python3
"""Interop between chainrig recordings and the official Python MCAP libraries.

  interop.py check PATH [--expect-frames N] [--expect-json N] [--expect-attachments N]
      Read a chainrig recording with mcap.reader.make_reader and decode every
      /can/* message with mcap_ros2's DecoderFactory, the way ROS 2 tooling
      would. Exit 1 on any problem.

  interop.py write-foreign PATH [--frames N]
      Write a recording as a ROS 2 socketcan driver would (mcap_ros2.writer,
      topic /from_can_bus, frame_id can0), with the reference rig protocol,
      so chainrig's reader can be tested against a producer it did not write.

  interop.py multibody PATH
      Read a `chainrig multibody --mcap` time series with make_reader: every
      channel must be JSON with a jsonschema schema (what Foxglove plots);
      every message is validated against its schema (an object with exactly
      the declared properties, "required" present, integer/number types);
      log_time is monotonic per topic and equals publish_time and the
      message's own t_s in ns. Prints a JSON summary (per topic: schema
      name and encodings, property names, message count, first/last
      log_time) on stdout. Exit 1 on any problem.

  interop.py write-campaign PATH --spec JSON
      Write another tool's ROS 2 campaign with the official mcap Writer:
      can_msgs/msg/Frame (CDR) at --rate-hz on the rig's 4 ids, and run
      events as JSON on /rig/events in that tool's own shape ({"event":
      "run_start", "t_ns", "run", "condition", "repeat", "speed_rpm",
      "torque_nm"}). SPEC: {"lead_s", "gap_s", "repeats", "run_margin_s",
      "conditions": [[id, speed_rpm, torque_out_raw, torque_in_raw,
      plateau_s], ...]}; torques in the DBC's 0.0001 N·m steps, so the test
      knows each run's efficiency exactly (out_raw / in_raw at equal speeds).
      Optional: "silent_gaps": true leaves the bus silent between runs (a
      recorder that pauses), "start_offset_s" puts run_start that long after
      the plateau's first frame (negative: before it; default run_margin_s),
      "set_point": "input" gives torque_nm as the input shaft's set point.
"""

import argparse
import json
import re
import struct
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer

CAN_TOPIC = re.compile(r"^/can/([^/]+)/(rx|tx)$")
RIG_IDS = (0x101, 0x102, 0x111, 0x112)

# As rosbag2 stores it: the top-level type, then each dependency after 80 '='
# and a MSG: line. Comments are kept on purpose: real recordings have them,
# and readers must cope.
FOREIGN_FRAME_MSGDEF = """\
std_msgs/Header header
uint32 id
bool is_rtr
bool is_extended
bool is_error
uint8 dlc
uint8[8] data
================================================================================
MSG: std_msgs/Header
# Standard metadata for higher-level stamped data types.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id
================================================================================
MSG: builtin_interfaces/Time
# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 1e9).
uint32 nanosec
"""

# Keys each JSON topic must carry (the schemas' "required").
JSON_REQUIRED = {"/rig/events": ("type",), "/rig/signals": ("t_session_s",), "/rig/results": ()}


def check(path, expect_frames, expect_json, expect_attachments):
    problems = []
    frames_by_topic = Counter()
    frames_by_id = Counter()
    json_by_topic = Counter()
    other = Counter()
    factory = DecoderFactory()

    def problem(msg):
        if len(problems) < 20:
            print(f"PROBLEM: {msg}", file=sys.stderr)
        problems.append(msg)

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[factory])
        summary = reader.get_summary()
        if summary is None:
            problem("no summary section")
        elif not summary.chunk_indexes:
            problem("summary has no chunk indexes")
        elif summary.statistics is None:
            problem("summary has no statistics")

        # log_time_order=False: file order, which is how chainrig wrote it.
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            m = CAN_TOPIC.match(topic)
            is_frame = schema is not None and schema.name == "can_msgs/msg/Frame"
            if m and not is_frame:
                problem(f"{topic}: schema {schema and schema.name!r}")
                continue
            if is_frame:
                # Our topics name the interface; a foreign producer's frame_id does.
                iface = m.group(1) if m else None
                if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                    problem(f"{topic}: encodings {schema.encoding}/{channel.message_encoding}")
                    continue
                decode = factory.decoder_for(channel.message_encoding, schema)
                try:
                    msg = decode(message.data)
                except Exception as e:  # noqa: BLE001 - any decode failure is the finding
                    problem(f"{topic} seq {message.sequence}: decode failed: {e}")
                    continue
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                limit = 1 << 29 if msg.is_extended else 1 << 11
                if not 0 <= msg.id < limit:
                    problem(f"{topic} seq {message.sequence}: id 0x{msg.id:x} out of range")
                if not 0 <= msg.dlc <= 8:
                    problem(f"{topic} seq {message.sequence}: dlc {msg.dlc}")
                if len(msg.data) != 8:
                    problem(f"{topic} seq {message.sequence}: data has {len(msg.data)} bytes")
                if stamp != message.log_time or message.publish_time != message.log_time:
                    problem(
                        f"{topic} seq {message.sequence}: stamp {stamp}, "
                        f"log_time {message.log_time}, publish_time {message.publish_time}"
                    )
                if iface is not None and msg.header.frame_id != iface:
                    problem(f"{topic}: frame_id {msg.header.frame_id!r}, expected {iface!r}")
                frames_by_topic[topic] += 1
                frames_by_id[msg.id] += 1
            elif channel.message_encoding == "json":
                if schema is None or schema.encoding != "jsonschema":
                    problem(f"{topic}: JSON channel without a jsonschema schema")
                    continue
                try:
                    json.loads(schema.data)
                    doc = json.loads(message.data)
                except ValueError as e:
                    problem(f"{topic} seq {message.sequence}: bad JSON: {e}")
                    continue
                if not isinstance(doc, dict):
                    problem(f"{topic} seq {message.sequence}: not a JSON object")
                    continue
                for key in JSON_REQUIRED.get(topic, ()):
                    if key not in doc:
                        problem(f"{topic} seq {message.sequence}: missing {key!r}")
                json_by_topic[topic] += 1
            else:
                other[topic] += 1

        # A topic-filtered read goes through the chunk indexes; without
        # message indexes every chunk must still be scanned, not skipped.
        filtered = sum(
            1 for _ in reader.iter_messages(topics=list(json_by_topic) or ["/rig/events"])
        )
        if filtered != sum(json_by_topic.values()):
            problem(f"topic-filtered read found {filtered} JSON messages")

        attachments = list(reader.iter_attachments())
        metadata = list(reader.iter_metadata())

    n_frames = sum(frames_by_topic.values())
    n_json = sum(json_by_topic.values())
    print(f"{path}: {n_frames} frames, {n_json} JSON, {sum(other.values())} other")
    for topic, n in sorted(frames_by_topic.items()):
        print(f"  {topic}: {n}")
    for can_id, n in sorted(frames_by_id.items()):
        print(f"  id 0x{can_id:03x}: {n}")
    for topic, n in sorted(json_by_topic.items()):
        print(f"  {topic}: {n}")
    for a in attachments:
        print(f"  attachment {a.name} ({a.media_type}, {len(a.data)} bytes)")
    for m in metadata:
        print(f"  metadata {m.name}: {len(m.metadata)} keys")

    if expect_frames is not None and n_frames != expect_frames:
        problem(f"expected {expect_frames} frames, found {n_frames}")
    if expect_json is not None and n_json != expect_json:
        problem(f"expected {expect_json} JSON messages, found {n_json}")
    if expect_attachments is not None and len(attachments) != expect_attachments:
        problem(f"expected {expect_attachments} attachments, found {len(attachments)}")
    if problems:
        print(f"{len(problems)} problem(s)", file=sys.stderr)
        return 1
    print("ok")
    return 0


def rig_payload(can_id, k):
    """Reference protocol payload for the k-th frame of can_id (see docs/design.md)."""
    counter = k % 256
    if can_id in (0x101, 0x102):
        # Torque int32 @0 in 0.0001 N·m, Counter u8 @32, Status u8 @40.
        torque = 250_000 + 3_000 * ((k * 37) % 17) - (0 if can_id == 0x101 else 6_000)
        return struct.pack("<iBBxx", torque, counter, 0)
    # Speed int32 @0 in 0.001 rpm, Angle u16 @32, Counter u8 @48, Status u8 @56.
    speed = 120_000 if can_id == 0x111 else 60_000
    angle = (k * 131) % 65536
    return struct.pack("<iHBB", speed, angle, counter, 0)


def write_foreign(path, n_frames):
    t0 = 1_700_000_000_000_000_000
    with open(path, "wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("can_msgs/msg/Frame", FOREIGN_FRAME_MSGDEF)
        for i in range(n_frames):
            can_id = RIG_IDS[i % 4]
            k = i // 4
            # 1 kHz per id, the four ids a few microseconds apart.
            t = t0 + k * 1_000_000 + (i % 4) * 5_000
            writer.write_message(
                topic="/from_can_bus",
                schema=schema,
                message={
                    "header": {
                        "stamp": {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000},
                        "frame_id": "can0",
                    },
                    "id": can_id,
                    "is_rtr": False,
                    "is_extended": False,
                    "is_error": False,
                    "dlc": 8,
                    "data": rig_payload(can_id, k),
                },
                log_time=t,
                publish_time=t,
                sequence=i,
            )
        writer.finish()
    print(f"wrote {n_frames} frames to {path}")
    return 0


def json_type_ok(kind, value):
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return False


def multibody(path):
    problems = []
    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            problems.append("no summary section with statistics")
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            t = topics.get(topic)
            if t is None:
                if schema is None:
                    problems.append(f"{topic}: no schema")
                    continue
                try:
                    doc = json.loads(schema.data)
                except ValueError as e:
                    problems.append(f"{topic}: schema is not JSON: {e}")
                    continue
                t = topics[topic] = {
                    "topic": topic,
                    "schema_name": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "properties": sorted(doc.get("properties", {})),
                    "required": sorted(doc.get("required", [])),
                    "count": 0,
                    "first_log_time": None,
                    "last_log_time": None,
                    "_types": {k: v.get("type") for k, v in doc.get("properties", {}).items()},
                }
                if doc.get("type") != "object":
                    problems.append(f"{topic}: schema type {doc.get('type')!r}, expected 'object'")
            where = f"{topic} seq {message.sequence}"
            try:
                msg = json.loads(message.data)
            except ValueError as e:
                problems.append(f"{where}: bad JSON: {e}")
                continue
            if not isinstance(msg, dict):
                problems.append(f"{where}: not a JSON object")
                continue
            types = t["_types"]
            for key in t["required"]:
                if key not in msg:
                    problems.append(f"{where}: missing required {key!r}")
            for key, value in msg.items():
                if key not in types:
                    problems.append(f"{where}: {key!r} is not in the schema")
                elif not json_type_ok(types[key], value):
                    problems.append(f"{where}: {key!r} = {value!r} is not a {types[key]}")
            last = t["last_log_time"]
            if last is not None and message.log_time <= last:
                problems.append(f"{where}: log_time {message.log_time} not after {last}")
            if message.publish_time != message.log_time:
                problems.append(f"{where}: publish_time {message.publish_time} != log_time")
            if "t_s" in msg and round(msg["t_s"] * 1e9) != message.log_time:
                problems.append(f"{where}: t_s {msg['t_s']} but log_time {message.log_time}")
            if t["first_log_time"] is None:
                t["first_log_time"] = message.log_time
            t["last_log_time"] = message.log_time
            t["count"] += 1
    for t in topics.values():
        del t["_types"]
    for p in problems[:20]:
        print(f"PROBLEM: {p}", file=sys.stderr)
    print(json.dumps({"topics": sorted(topics.values(), key=lambda t: t["topic"]), "problems": len(problems)}))
    return 1 if problems else 0


def frame_cdr(t, can_id, data):
    """can_msgs/msg/Frame in CDR (little endian), frame_id "can0"."""
    return (
        b"\x00\x01\x00\x00"
        + struct.pack("<iII5s", t // 1_000_000_000, t % 1_000_000_000, 5, b"can0\x00")
        + b"\x00\x00\x00"  # align id to 4
        + struct.pack("<I???B", can_id, False, False, False, 8)
        + data
    )


def write_campaign(path, spec, rate_hz):
    from mcap.writer import Writer, CompressionType

    period = int(round(1e9 / rate_hz))
    t0 = 1_700_000_000_000_000_000
    frames = 0
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="interop.py write-campaign")
        fs = w.register_schema(name="can_msgs/msg/Frame", encoding="ros2msg", data=FOREIGN_FRAME_MSGDEF.encode())
        fc = w.register_channel(topic="/from_can_bus", message_encoding="cdr", schema_id=fs)
        es = w.register_schema(name="other_tool/RunEvent", encoding="jsonschema", data=b'{"type": "object"}')
        ec = w.register_channel(topic="/rig/events", message_encoding="json", schema_id=es)
        # The timeline: (duration_s, speed_rpm, out_raw, in_raw, events).
        segments = [(spec["lead_s"], 0.0, 0, 0, None)]
        run = 0
        for cond in spec["conditions"]:
            cid, speed, out_raw, in_raw, plateau_s = cond
            for r in range(spec["repeats"]):
                segments.append((plateau_s, speed, out_raw, in_raw, (run, cid, r)))
                segments.append((spec["gap_s"], 0.0, 0, 0, None))
                run += 1
        t = t0
        k = 0
        angle_rev = 0.0
        seq = 0
        silent = spec.get("silent_gaps", False)
        for dur, speed, out_raw, in_raw, ev in segments:
            n = int(round(dur * rate_hz))
            seg_t0 = t
            if silent and ev is None and seg_t0 != t0:
                t += n * period
                continue
            if ev is not None:
                _, cid, r = ev
                ts = seg_t0 + int(round(spec.get("start_offset_s", spec["run_margin_s"]) * 1e9))
                te = seg_t0 + n * period - int(spec["run_margin_s"] * 1e9)
                set_raw = in_raw if spec.get("set_point", "output") == "input" else out_raw
                start = {"event": "run_start", "t_ns": ts, "run": ev[0], "condition": cid, "repeat": r,
                         "speed_rpm": speed, "torque_nm": set_raw / 10000.0}
                end = {"event": "run_end", "t_ns": te, "run": ev[0]}
            pending = [] if ev is None else [(ts, start), (te, end)]
            for i in range(n):
                while pending and pending[0][0] <= t:
                    et, e = pending.pop(0)
                    w.add_message(channel_id=ec, log_time=et, publish_time=et, sequence=seq, data=json.dumps(e).encode())
                    seq += 1
                c = k % 256
                raw_angle = int(angle_rev % 1.0 * 65536) % 65536
                speed_raw = int(round(speed * 1000))
                payloads = (
                    (0x101, struct.pack("<iBBxx", in_raw, c, 0)),
                    (0x102, struct.pack("<iBBxx", out_raw, c, 0)),
                    (0x111, struct.pack("<iHBB", speed_raw, raw_angle, c, 0)),
                    (0x112, struct.pack("<iHBB", speed_raw, raw_angle, c, 0)),
                )
                for j, (can_id, data) in enumerate(payloads):
                    tj = t + j * 5_000
                    w.add_message(channel_id=fc, log_time=tj, publish_time=tj, sequence=seq, data=frame_cdr(tj, can_id, data))
                    seq += 1
                    frames += 1
                angle_rev += speed / 60.0 / rate_hz
                k += 1
                t += period
            for et, e in pending:
                w.add_message(channel_id=ec, log_time=et, publish_time=et, sequence=seq, data=json.dumps(e).encode())
                seq += 1
        w.finish()
    print(json.dumps({"frames": frames, "runs": run}))
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="mode", required=True)
    c = sub.add_parser("check")
    c.add_argument("path")
    c.add_argument("--expect-frames", type=int)
    c.add_argument("--expect-json", type=int)
    c.add_argument("--expect-attachments", type=int)
    w = sub.add_parser("write-foreign")
    w.add_argument("path")
    w.add_argument("--frames", type=int, default=400)
    mb = sub.add_parser("multibody")
    mb.add_argument("path")
    wc = sub.add_parser("write-campaign")
    wc.add_argument("path")
    wc.add_argument("--spec", required=True)
    wc.add_argument("--rate-hz", type=float, default=1000.0)
    args = parser.parse_args()
    if args.mode == "multibody":
        return multibody(args.path)
    if args.mode == "write-campaign":
        return write_campaign(args.path, json.loads(args.spec), args.rate_hz)
    if args.mode == "check":
        return check(args.path, args.expect_frames, args.expect_json, args.expect_attachments)
    return write_foreign(args.path, args.frames)


if __name__ == "__main__":
    sys.exit(main())
