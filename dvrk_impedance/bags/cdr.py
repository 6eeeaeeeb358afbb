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
        self.raw(np.asarray(values, dtype="<f8").tobytes())

    def double_sequence(self, values) -> None:
        data = np.asarray(values, dtype="<f8").tobytes()
        self.uint32(len(data) // 8)
        if data:
            self.align(8)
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


def _tf_message(b: _Buffer, m) -> None:
    b.uint32(len(m.transforms))
    for t in m.transforms:
        b.header(t.header)
        b.string(t.child_frame_id)
        r = t.transform.rotation
        b.doubles((*_xyz(t.transform.translation), r.x, r.y, r.z, r.w))


def _floats(b: _Buffer, values) -> None:
    b.align(4)
    b.raw(np.asarray(values, dtype="<f4").tobytes())


def _octets(b: _Buffer, data) -> None:
    b.uint32(len(data))
    b.raw(bytes(data))


def _marker(b: _Buffer, m) -> None:
    b.header(m.header)
    b.string(m.ns)
    b.align(4)
    b.raw(struct.pack("<iii", m.id, m.type, m.action))
    o = m.pose.orientation
    b.doubles((*_xyz(m.pose.position), o.x, o.y, o.z, o.w, *_xyz(m.scale)))
    c = m.color
    _floats(b, (c.r, c.g, c.b, c.a))
    b.raw(struct.pack("<iI", m.lifetime.sec, m.lifetime.nanosec))
    b.raw(struct.pack("<?", m.frame_locked))
    b.uint32(len(m.points))
    if m.points:
        b.doubles([x for p in m.points for x in _xyz(p)])
    b.uint32(len(m.colors))
    if m.colors:
        _floats(b, [x for c in m.colors for x in (c.r, c.g, c.b, c.a)])
    b.string(m.texture_resource)
    b.header(m.texture.header)
    b.string(m.texture.format)
    _octets(b, m.texture.data)
    b.uint32(len(m.uv_coordinates))
    if m.uv_coordinates:
        _floats(b, [x for uv in m.uv_coordinates for x in (uv.u, uv.v)])
    b.string(m.text)
    b.string(m.mesh_resource)
    b.string(m.mesh_file.filename)
    _octets(b, m.mesh_file.data)
    b.raw(struct.pack("<?", m.mesh_use_embedded_materials))


def _marker_array(b: _Buffer, m) -> None:
    b.uint32(len(m.markers))
    for marker in m.markers:
        _marker(b, marker)


WRITERS = {
    "sensor_msgs/msg/JointState": _joint_state,
    "geometry_msgs/msg/PoseStamped": _pose_stamped,
    "geometry_msgs/msg/TwistStamped": _twist_stamped,
    "geometry_msgs/msg/WrenchStamped": _wrench_stamped,
    "std_msgs/msg/String": _string,
    "rosgraph_msgs/msg/Clock": _clock,
    "tf2_msgs/msg/TFMessage": _tf_message,
    "visualization_msgs/msg/MarkerArray": _marker_array,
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
