#!/usr/bin/env python3
"""The truth `chainrig decode` is checked against: cantools' decoding of the
same frames, read by libraries chainrig shares no code with.

  cantools_decode.py DBC INPUT
      INPUT is an MCAP recording (read with mcap.reader.make_reader, every
      can_msgs/msg/Frame message decoded with mcap_ros2's DecoderFactory) or
      a candump -l log (python-can's CanutilsLogReader). Every data frame
      of a DBC message is decoded with cantools (decode_choices=False,
      scaling=True, allow_truncated=True: a frame shorter than a signal
      needs drops that signal, as cantools documents). For each signal it
      prints one tab-separated line:

          frame_index  message  signal  value_bits  label

      frame_index counts every frame in file order from 0; value_bits is
      the IEEE-754 double as 16 hex digits (so nothing is lost in text);
      label is the VAL_ text cantools gives with decode_choices=True, or
      empty. A multiplexed message whose switch names no page makes
      cantools raise; then the message's top level (switch and plain
      signals) is decoded with the same cantools codec, which is what
      chainrig writes for it.

      The last line is `# frames N short S`: frames read, and frames shorter
      than their DBC message (some signal left out).
"""

import struct
import sys

import cantools
from cantools.database.errors import DecodeError
from cantools.database.utils import decode_data

MCAP_MAGIC = b"\x89MCAP0\r\n"


def frames_of(path):
    """(is_extended, id, is_remote, data bytes) per frame in file order."""
    with open(path, "rb") as f:
        head = f.read(8)
    if head == MCAP_MAGIC:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _schema, channel, _message, frame in reader.iter_decoded_messages(
                log_time_order=False
            ):
                if _schema is None or _schema.name != "can_msgs/msg/Frame":
                    continue
                data = bytes(frame.data)[: frame.dlc]
                yield frame.is_extended, frame.id, frame.is_rtr or frame.is_error, data
    else:
        import can

        with open(path) as f:
            for msg in can.io.CanutilsLogReader(f):
                remote = msg.is_remote_frame or msg.is_error_frame
                data = bytes(msg.data or b"")[: msg.dlc]
                yield msg.is_extended_id, msg.arbitration_id, remote, data


def bits(value):
    # cantools keeps integer signals as Python ints, of any width: written
    # as such ("i" and the digits), they are compared exactly.
    if isinstance(value, int) and not isinstance(value, bool):
        return f"i{value}"
    return struct.pack(">d", float(value)).hex()


def main():
    dbc, path = sys.argv[1], sys.argv[2]
    db = cantools.database.load_file(dbc, strict=False)
    by_id = {(m.is_extended_frame, m.frame_id): m for m in db.messages}
    out = sys.stdout
    n = short = 0
    for index, (ext, can_id, remote, data) in enumerate(frames_of(path)):
        n += 1
        msg = by_id.get((ext, can_id))
        if msg is None or remote:
            continue
        if len(data) < msg.length:
            short += 1
        try:
            values = msg.decode(
                data, decode_choices=False, scaling=True, allow_truncated=True
            )
            labels = msg.decode(
                data, decode_choices=True, scaling=True, allow_truncated=True
            )
        except DecodeError as e:
            if "multiplexer id" not in str(e):
                raise
            node = msg._codecs
            padded = data.ljust(msg.length, b"\xff")[: msg.length]
            values = decode_data(
                padded, msg.length, node["signals"], node["formats"], False, True, False, True
            )
            labels = decode_data(
                padded, msg.length, node["signals"], node["formats"], True, True, False, True
            )
            # Signals beyond the frame's bytes, as allow_truncated drops them.
            for s in node["signals"]:
                seq = s.start if s.byte_order == "little_endian" else 8 * (s.start // 8) + 7 - s.start % 8
                if seq + s.length > 8 * len(data):
                    values.pop(s.name, None)
                    labels.pop(s.name, None)
        for signal in msg.signals:
            if signal.name not in values:
                continue
            label = labels[signal.name]
            text = label.name if hasattr(label, "name") else ""
            out.write(f"{index}\t{msg.name}\t{signal.name}\t{bits(values[signal.name])}\t{text}\n")
    out.write(f"# frames {n} short {short}\n")


if __name__ == "__main__":
    main()
