"""The 1 kHz messages as CDR bytes, packed and unpacked with ``struct`` (the lockstep hot path).

rclpy turns a message object into C and back through the message class's Python property
setters, and building the object costs as much again: measured here, 24 us to build a
LegSensors, 20 us more in ``publish`` than publishing its bytes, and about 50 us for
``rclpy.serialization`` either way. A three-process ring passing LegSensors ran 1,325-1,532
laps/s with message objects and 2,105-2,409 laps/s with the bytes of this module (same runs).

The bytes are the messages' standard ROS 2 wire form, the one rmw_fastrtps writes: an XCDR1
little-endian encapsulation (``00 01 00 00``), then the fields in declaration order, each
aligned to its size from the start of the data. Every other subscriber, the recorder and tools
like ``rosbags`` read them as the message; ``test_wire`` checks both ways against
``rclpy.serialization``. Data in any other encapsulation (big-endian, XCDR2) is decoded by
``rclpy.serialization``. Only flat messages are handled: a ``std_msgs/Header`` first, then
primitive fields (LegSensors, HopperState, TorqueCommand, AppliedTorque).
"""

from __future__ import annotations

import struct

_CDR_LE = b"\x00\x01\x00\x00"
_PRIMITIVES = {"double": ("d", 8), "float": ("f", 4), "int64": ("q", 8), "uint64": ("Q", 8),
               "int32": ("i", 4), "uint32": ("I", 4), "int16": ("h", 2), "uint16": ("H", 2),
               "int8": ("b", 1), "uint8": ("B", 1), "octet": ("B", 1), "boolean": ("?", 1)}


class FlatCodec:
    """Encode and decode one flat message type.

    ``encode(sec, nanosec, frame_id, *values)`` -> bytes, and ``decode(data)`` -> the tuple
    ``(sec, nanosec, frame_id, *values)``; ``frame_id`` is ``bytes`` (UTF-8, no NUL) and the
    values follow the message's field order (``fields``)."""

    def __init__(self, msg_type) -> None:
        types = msg_type.get_fields_and_field_types()
        names = list(types)
        if not names or names[0] != "header" or types["header"] != "std_msgs/Header":
            raise TypeError(f"{msg_type.__name__}: a flat message starts with a std_msgs/Header")
        rest = [(n, types[n]) for n in names[1:]]
        bad = [f"{n}: {t}" for n, t in rest if t not in _PRIMITIVES]
        if bad:
            raise TypeError(f"{msg_type.__name__}: not a primitive field: {', '.join(bad)}")
        self.msg_type = msg_type
        self.fields = tuple(n for n, _t in rest)
        self._codes = [_PRIMITIVES[t] for _n, t in rest]
        # by frame_id length in bytes: (packing, unpacking) layouts of the whole message
        self._layouts: dict[int, tuple[struct.Struct, struct.Struct]] = {}

    def _layout(self, n: int) -> tuple[struct.Struct, struct.Struct]:
        """The whole message for a frame_id of n bytes: encapsulation, stamp, the string's
        length (with its NUL), the string and its NUL, then each field after its padding.
        Packing writes the encapsulation and the length; unpacking skips them."""
        fields = []
        offset = 12 + n + 1  # from the start of the data, after the encapsulation
        for code, size in self._codes:
            pad = -offset % size
            fields.append(f"{pad}x{code}" if pad else code)
            offset += pad + size
        rest = "".join(fields)
        layout = self._layouts[n] = (struct.Struct(f"<4siII{n}sx{rest}"),
                                     struct.Struct(f"<4xiI4x{n}sx{rest}"))
        return layout

    def encode(self, sec: int, nanosec: int, frame_id: bytes, *values) -> bytes:
        n = len(frame_id)
        packing = (self._layouts.get(n) or self._layout(n))[0]
        return packing.pack(_CDR_LE, sec, nanosec, n + 1, frame_id, *values)

    def decode(self, data: bytes) -> tuple:
        if data[:4] == _CDR_LE and len(data) >= 16:
            n = int.from_bytes(data[12:16], "little") - 1
            if n >= 0:
                unpacking = (self._layouts.get(n) or self._layout(n))[1]
                if len(data) >= unpacking.size:
                    return unpacking.unpack_from(data)
        return self._decode_other(data)

    def _decode_other(self, data: bytes) -> tuple:
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(data, self.msg_type)
        stamp = msg.header.stamp
        return (stamp.sec, stamp.nanosec, msg.header.frame_id.encode(),
                *(getattr(msg, f) for f in self.fields))


def split_ns(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec) of a builtin_interfaces/Time."""
    return ns // 1_000_000_000, ns % 1_000_000_000
