#!/usr/bin/env python3
"""MDF 4 interop between chainrig and asammdf (an independent reader and writer).

  mdf4_check.py frames MF4 OUT.csv
      Read every CAN bus-logging group (CAN_DataFrame, CAN_RemoteFrame,
      CAN_ErrorFrame) with asammdf and write one row per frame, in time
      order: t_ns (the header's abs_time plus the master's seconds, in ns),
      bus, kind, id, ide, dlc, dir, data (hex).

  mdf4_check.py signals MF4 DBC OUT.csv
      asammdf's extract_bus_logging with DBC, and the file's own signal
      groups (those that are not bus logging), one row per value:
      source (extract|group), message, signal, unit, t_ns, value. Invalid
      values (invalidation bit set) are left out; value-to-text signals
      give their raw number.

  mdf4_check.py contents MF4 OUT.json
      The attachments (name, MIME type, bytes as hex, inflated where
      compressed) and events (name, time in ns after the start, rounded
      from asammdf's seconds) as asammdf gives them.

  mdf4_check.py write MCAP OUT.mf4 --layout plain|deflate|transposed|two-buses
      Write the recording's CAN frames as ASAM CAN bus logging with
      asammdf's own writer (MDF.append of a CAN_DataFrame structure, then
      MDF.save): uncompressed, DZ deflate, DZ transposed deflate, or with
      received frames on bus 1 and sent frames on bus 2 in a second group.
      Times are float64 seconds after a start time on a whole microsecond,
      as asammdf keeps them
      (start on a whole second, which asammdf's header stores exactly).
"""

import argparse
import csv
import json
import sys
from datetime import datetime, timezone

import numpy as np
from asammdf import MDF, Signal
from asammdf.blocks import v4_constants as v4c
from asammdf.blocks.source_utils import Source
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

KINDS = ("CAN_DataFrame", "CAN_RemoteFrame", "CAN_ErrorFrame")


def master_ns(mdf, index, n):
    """The group's times as ns since the epoch: abs_time plus the master's seconds."""
    t = mdf.get_master(index)
    if len(t) != n:
        raise SystemExit(f"group {index}: {len(t)} times for {n} records")
    return [mdf.header.abs_time + int(round(float(x) * 1e9)) for x in t]


def cmd_frames(args):
    mdf = MDF(args.mf4)
    rows = []
    for i, g in enumerate(mdf.groups):
        names = {c.name for c in g.channels}
        kind = next((k for k in KINDS if k in names), None)
        if kind is None or not g.channel_group.flags & v4c.FLAG_CG_BUS_EVENT:
            continue
        s = mdf.get(kind, i).samples
        ts = master_ns(mdf, i, len(s))
        fields = s.dtype.names
        for k, rec in enumerate(s):
            get = lambda f, d=0: rec[f"{kind}.{f}"] if f"{kind}.{f}" in fields else d
            dlc = int(get("DLC"))
            length = int(get("DataLength", dlc))
            data = bytes(get("DataBytes", np.zeros(8, "u1")))[: length if kind != "CAN_RemoteFrame" else 0]
            raw_id = int(get("ID"))
            ide = int(get("IDE", raw_id >> 31))
            rows.append((ts[k], i, k, int(get("BusChannel", 1)), kind, raw_id & 0x1FFFFFFF, ide, dlc, int(get("Dir")), data.hex()))
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_ns", "bus", "kind", "id", "ide", "dlc", "dir", "data"])
        for r in rows:
            w.writerow([r[0], *r[3:]])
    print(f"{len(rows)} frames", file=sys.stderr)


def values(mdf, c, i):
    """A channel's physical values; value-to-text channels give their raw numbers."""
    text = c.conversion is not None and c.conversion.conversion_type in (v4c.CONVERSION_TYPE_TABX, v4c.CONVERSION_TYPE_RTABX)
    return mdf.get(c.name, i, raw=text)


def cmd_signals(args):
    mdf = MDF(args.mf4)
    rows = []
    extracted = mdf.extract_bus_logging({"CAN": [(args.dbc, 0)]}, ignore_value2text_conversion=True)
    for i, g in enumerate(extracted.groups):
        # asammdf names the group "CAN1 - message TorqueIn 0x101 ..." in its comment.
        comment = g.channel_group.comment or ""
        message = comment.split("message ", 1)[1].split(" ")[0]
        for c in g.channels[1:]:
            s = values(extracted, c, i)
            for t, v in zip(master_ns(extracted, i, len(s.samples)), s.samples):
                rows.append(("extract", message, c.name, s.unit, t, repr(float(v))))
    for i, g in enumerate(mdf.groups):
        if g.channel_group.flags & v4c.FLAG_CG_BUS_EVENT:
            continue
        message = g.channel_group.acq_name
        for c in g.channels:
            if c.channel_type == v4c.CHANNEL_TYPE_MASTER:
                continue
            s = values(mdf, c, i)
            t = master_ns(mdf, i, len(s.samples))
            valid = np.ones(len(s.samples), bool) if s.invalidation_bits is None else ~np.asarray(s.invalidation_bits)
            for tt, v, ok in zip(t, s.samples, valid):
                if ok:
                    rows.append(("group", message, c.name, s.unit, tt, repr(float(v))))
    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "message", "signal", "unit", "t_ns", "value"])
        w.writerows(rows)
    print(f"{len(rows)} values", file=sys.stderr)


def cmd_contents(args):
    mdf = MDF(args.mf4)
    attachments = []
    for i, a in enumerate(mdf.attachments):
        data, _path, _md5 = mdf.extract_attachment(i)
        attachments.append({"name": a.file_name, "mime": a.mime, "hex": bytes(data).hex()})
    events = [{"name": e.name, "t_ns": int(round(float(e.value) * 1e9))} for e in mdf.events]
    with open(args.out, "w") as f:
        json.dump({"attachments": attachments, "events": events}, f)


def read_frames(path):
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [c.topic for c in reader.get_summary().channels.values() if c.topic.startswith("/can/")]
        for _schema, channel, message, frame in reader.iter_decoded_messages(topics=topics):
            out.append((message.log_time, channel.topic.endswith("/tx"), frame))
    out.sort(key=lambda x: x[0])
    return out


def bus_signal(frames, start_ns, bus):
    dt = np.dtype(
        [
            ("CAN_DataFrame.BusChannel", "u1"),
            ("CAN_DataFrame.ID", "<u4"),
            ("CAN_DataFrame.IDE", "u1"),
            ("CAN_DataFrame.DLC", "u1"),
            ("CAN_DataFrame.DataLength", "u1"),
            ("CAN_DataFrame.Dir", "u1"),
            ("CAN_DataFrame.DataBytes", "u1", (8,)),
        ]
    )
    arr = np.zeros(len(frames), dtype=dt)
    ts = np.zeros(len(frames), dtype="f8")
    for k, (t, tx, fr) in enumerate(frames):
        data = bytes(fr.data)[:8].ljust(8, b"\0")
        arr[k] = (bus, fr.id, int(fr.is_extended), fr.dlc, fr.dlc, int(tx), np.frombuffer(data, "u1"))
        ts[k] = (t - start_ns) / 1e9
    return Signal(samples=arr, timestamps=ts, name="CAN_DataFrame")


def cmd_write(args):
    frames = [f for f in read_frames(args.mcap) if not f[2].is_rtr and not f[2].is_error]
    # A whole second: asammdf turns its datetime into ns through a float,
    # exact only for such a start.
    start_ns = frames[0][0] // 1_000_000_000 * 1_000_000_000
    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.fromtimestamp(start_ns // 1_000_000_000, tz=timezone.utc)
    groups = (
        [(1, [f for f in frames if not f[1]]), (2, [f for f in frames if f[1]])]
        if args.layout == "two-buses"
        else [(1, frames)]
    )
    for bus, fs in groups:
        src = Source(f"CAN{bus}", f"CAN{bus}", "", v4c.SOURCE_BUS, v4c.BUS_TYPE_CAN)
        mdf.append([bus_signal(fs, start_ns, bus)], acq_name=f"CAN{bus}", acq_source=src, comment="asammdf")
        mdf.groups[-1].channel_group.flags |= v4c.FLAG_CG_BUS_EVENT
    compression = {"plain": 0, "deflate": 1, "transposed": 2, "two-buses": 2}[args.layout]
    mdf.save(args.out, overwrite=True, compression=compression)
    print(f"{len(frames)} frames", file=sys.stderr)


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("frames")
    f.add_argument("mf4")
    f.add_argument("out")
    s = sub.add_parser("signals")
    s.add_argument("mf4")
    s.add_argument("dbc")
    s.add_argument("out")
    c = sub.add_parser("contents")
    c.add_argument("mf4")
    c.add_argument("out")
    w = sub.add_parser("write")
    w.add_argument("mcap")
    w.add_argument("out")
    w.add_argument("--layout", choices=["plain", "deflate", "transposed", "two-buses"], required=True)
    args = p.parse_args()
    {"frames": cmd_frames, "signals": cmd_signals, "contents": cmd_contents, "write": cmd_write}[args.cmd](args)


if __name__ == "__main__":
    main()
