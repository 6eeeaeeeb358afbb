"""CDR serialisation of the messages the simulator records, byte for byte as DDS sends them.

rclpy's `serialize_message` pads differently from the DDS wire (an empty double sequence
still gets aligned, trailing bytes are left uninitialised), which strict readers such as
rosbags reject. These few layouts are what rmw_fastrtps puts on the wire (XCDR1, little
endian, alignment relative to the payload after the 4-byte encapsulation header, a sequence
of zero elements unaligned). Pure Python, no rclpy; a type not listed here raises KeyError.
"""

from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


class _Buffer:
    """Payload being written; `pos` is relative to the payload start (after encapsulation)."""

    def __init__(self):
        self.parts = [ENCAPSULATION]
        self.pos = 0
        self.doubles_at: list[tuple[int, int]] = []  # (payload offset, count) of each float64 run

    def align(self, n: int) -> None:
        pad = -self.pos % n
        if pad:
            self.parts.append(b"\x00" * pad)
            self.pos += pad

    def raw(self, data: bytes) -> None:
        self.parts.append(data)
        self.pos += len(data)

    def uint32(self, value: int) -> None:
        self.align(4)
        self.raw(struct.pack("<I", value))

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.uint32(len(data))
        self.raw(data)

    def doubles(self, values) -> None:
        """Fixed-size run of float64 (a struct of doubles or a fixed array)."""
        self.align(8)
        data = np.asarray(values, dtype="<f8").tobytes()
        self.doubles_at.append((self.pos, len(data) // 8))
        self.raw(data)

    def double_sequence(self, values) -> None:
        data = np.asarray(values, dtype="<f8").tobytes()
        self.uint32(len(data) // 8)
        if data:
            self.align(8)
            self.doubles_at.append((self.pos, len(data) // 8))
            self.raw(data)

    def header(self, header) -> None:
        self.align(4)
        self.raw(struct.pack("<iI", header.stamp.sec, header.stamp.nanosec))
        self.string(header.frame_id)

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def _joint_state(b: _Buffer, m) -> None:
    b.header(m.header)
    b.uint32(len(m.name))
    for name in m.name:
        b.string(name)
    b.double_sequence(m.position)
    b.double_sequence(m.velocity)
    b.double_sequence(m.effort)


def _xyz(v):
    return (v.x, v.y, v.z)


def _pose_stamped(b: _Buffer, m) -> None:
    b.header(m.header)
    o = m.pose.orientation
    b.doubles((*_xyz(m.pose.position), o.x, o.y, o.z, o.w))


def _twist_stamped(b: _Buffer, m) -> None:
    b.header(m.header)
    b.doubles((*_xyz(m.twist.linear), *_xyz(m.twist.angular)))


def _wrench_stamped(b: _Buffer, m) -> None:
    b.header(m.header)
    b.doubles((*_xyz(m.wrench.force), *_xyz(m.wrench.torque)))


def _string(b: _Buffer, m) -> None:
    b.string(m.data)


def _clock(b: _Buffer, m) -> None:
    b.raw(struct.pack("<iI", m.clock.sec, m.clock.nanosec))


WRITERS = {
    "sensor_msgs/msg/JointState": _joint_state,
    "geometry_msgs/msg/PoseStamped": _pose_stamped,
    "geometry_msgs/msg/TwistStamped": _twist_stamped,
    "geometry_msgs/msg/WrenchStamped": _wrench_stamped,
    "std_msgs/msg/String": _string,
    "rosgraph_msgs/msg/Clock": _clock,
}


def message_type(msg) -> str:
    """'pkg/msg/Type' of a generated ROS message instance."""
    cls = type(msg)
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def serialize(msg, msg_type: str | None = None) -> bytes:
    """The CDR bytes (encapsulation header included) DDS would carry for `msg`."""
    buffer = _Buffer()
    WRITERS[msg_type or message_type(msg)](buffer, msg)
    return buffer.bytes()


class Template:
    """The CDR bytes of a stamped message whose layout never changes (same names, same array
    lengths, same frame): per message only the stamp and the float64 runs are rewritten in
    place, in the order the message lays them out (JointState: position, velocity, effort;
    PoseStamped: position and orientation x, y, z, w as one run of 7)."""

    def __init__(self, msg, msg_type: str):
        buffer = _Buffer()
        WRITERS[msg_type](buffer, msg)
        self._bytes = bytearray(buffer.bytes())
        offset = len(ENCAPSULATION)
        self._runs = [
            np.frombuffer(self._bytes, dtype="<f8", count=n, offset=offset + pos)
            for pos, n in buffer.doubles_at
        ]

    def fill(self, t_ns: int, *runs) -> bytes:
        """The message at time `t_ns` [ns] with these float64 runs."""
        struct.pack_into("<iI", self._bytes, len(ENCAPSULATION), *divmod(t_ns, 1_000_000_000))
        for view, values in zip(self._runs, runs, strict=True):
            view[:] = values
        return bytes(self._bytes)
