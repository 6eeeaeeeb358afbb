"""CDR serialisation of the messages the simulator records, byte for byte as DDS sends them.

rclpy's `serialize_message` pads differently from the DDS wire (an empty double sequence
still gets aligned, trailing bytes are left uninitialised), which strict readers such as
rosbags reject. These few layouts are what rmw_fastrtps puts on the wire (XCDR1, little
endian, alignment relative to the payload after the 4-byte encapsulation header, a sequence
of zero elements unaligned). Pure Python, no rclpy; a type not listed here raises KeyError.

Decoding (:func:`decode_fixed`): the float64 payload of the fixed-shape types in
:data:`FAST_TYPES` is read as strided numpy views over many messages at once; any other type
goes through mcap_ros2's dynamic decoder (:func:`decode_generic`).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from dvrk_impedance.bags.schemas import BagError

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
        self.doubles_at.append((self.pos, len(values)))
        self.raw(struct.pack(f"<{len(values)}d", *values))

    def double_sequence(self, values) -> None:
        self.uint32(len(values))
        if len(values):
            self.align(8)
            self.doubles_at.append((self.pos, len(values)))
            self.raw(struct.pack(f"<{len(values)}d", *values))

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


def _bool(b: _Buffer, m) -> None:
    b.raw(struct.pack("<?", m.data))


def _operating_state(b: _Buffer, m) -> None:
    b.header(m.header)
    b.string(m.state)
    b.raw(struct.pack("<??", m.is_homed, m.is_busy))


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
    values = [float(v) for v in values]
    b.align(4)
    b.raw(struct.pack(f"<{len(values)}f", *values))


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
    "std_msgs/msg/Bool": _bool,
    "crtk_msgs/msg/OperatingState": _operating_state,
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


# --------------------------------------------------------------------------------------------
# CDR decoding into arrays
# --------------------------------------------------------------------------------------------
# Offsets below are absolute in the message buffer; CDR alignment is relative to byte 4 (after
# the encapsulation header), hence the "- 4" / "+ 4" in the align helpers.

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec


def _align(pos: int, size: int) -> int:
    rel = pos - 4
    return 4 + ((rel + size - 1) & ~(size - 1))


def _read_string(buf: bytes, pos: int) -> tuple[str, int]:
    pos = _align(pos, 4)
    (length,) = _U32.unpack_from(buf, pos)
    pos += 4
    text = buf[pos : pos + length - 1].decode() if length else ""
    return text, pos + length


def _header(buf: bytes) -> tuple[float, str, int]:
    """std_msgs/Header at the start of ``buf`` -> (stamp s, frame_id, next offset)."""
    sec, nanosec = _STAMP.unpack_from(buf, 4)
    frame_id, pos = _read_string(buf, 12)
    return sec + nanosec * 1e-9, frame_id, pos


@dataclass
class _Layout:
    """Where the float64 payload of a fixed-shape message sits: (field, offset, count)."""

    length: int
    spans: list[tuple[str, int, int]]
    names: list[str] = field(default_factory=list)
    frame_id: str = ""


# The frame_id and names of the last JointState parsed: a stream repeats them in every message,
# and decoding them is most of a parse (the hot path of both nodes' subscriptions).
_last_names: tuple[bytes, str, list[str]] = (b"", "", [])


def _joint_state_layout(buf: bytes) -> _Layout:
    global _last_names
    seen, frame_id, names = _last_names
    end = 12 + len(seen)
    if seen and buf[12:end] == seen:
        pos = end
    else:
        _stamp, frame_id, pos = _header(buf)
        pos = _align(pos, 4)
        (count,) = _U32.unpack_from(buf, pos)
        pos += 4
        names = []
        for _ in range(count):
            name, pos = _read_string(buf, pos)
            names.append(name)
        _last_names = (bytes(buf[12:pos]), frame_id, names)
    spans = []
    for key in ("position", "velocity", "effort"):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if n:
            pos = _align(pos, 8)
        spans.append((key, pos, n))
        pos += 8 * n
    return _Layout(pos, spans, list(names), frame_id)


def read_joint_state(data: bytes):
    """One sensor_msgs/JointState's CDR bytes -> (stamp [ns], names, position, velocity,
    effort), the three as float64 views into `data` (a subscriber's hot path: a tenth of
    what building the rclpy message costs). Raises BagError on bytes that are not one."""
    import numpy as np

    try:
        sec, nanosec = _STAMP.unpack_from(data, 4)
        layout = _joint_state_layout(data)
        runs = [np.frombuffer(data, "<f8", count=n, offset=at) for _key, at, n in layout.spans]
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f"not a sensor_msgs/JointState ({len(data)} bytes): {exc}") from None
    return sec * 1_000_000_000 + nanosec, layout.names, *runs


def _stamped_layout(keys: Sequence[tuple[str, int]]) -> Any:
    """Layout function for Header + consecutive float64 groups (PoseStamped, WrenchStamped...)."""

    def layout(buf: bytes) -> _Layout:
        _stamp, frame_id, pos = _header(buf)
        spans = []
        pos = _align(pos, 8)
        for key, n in keys:
            spans.append((key, pos, n))
            pos += 8 * n
        return _Layout(pos, spans, frame_id=frame_id)

    return layout


LAYOUTS = {
    "sensor_msgs/msg/JointState": _joint_state_layout,
    "geometry_msgs/msg/PoseStamped": _stamped_layout([("position", 3), ("orientation", 4)]),
    "geometry_msgs/msg/WrenchStamped": _stamped_layout([("force", 3), ("torque", 3)]),
    "geometry_msgs/msg/TwistStamped": _stamped_layout([("linear", 3), ("angular", 3)]),
    "geometry_msgs/msg/AccelStamped": _stamped_layout([("linear", 3), ("angular", 3)]),
    "geometry_msgs/msg/PointStamped": _stamped_layout([("point", 3)]),
    "geometry_msgs/msg/Vector3Stamped": _stamped_layout([("vector", 3)]),
}


FAST_TYPES = frozenset(LAYOUTS)  # types decoded by the vectorised CDR parser


def decode_fixed(msg_type: str, datas: list[bytes]) -> dict[str, Any]:
    """Decode little-endian CDR messages of a known type into arrays.

    Fast path: when all messages have the same byte length and the same non-numeric bytes
    (frame_id, joint names, sequence lengths) as the first one, the float64 payloads sit at
    the same offsets in every message and are read as strided numpy views in one go.
    Otherwise each message is parsed on its own (ragged arrays are NaN-padded).
    """
    import numpy as np  # lazy, here and below: `import dvrk_impedance.bags` stays fast

    layout_of = LAYOUTS[msg_type]
    n_msgs = len(datas)
    first = layout_of(datas[0])
    out: dict[str, Any] = {"names": first.names, "frame_id": first.frame_id}
    length = len(datas[0])
    same_length = all(len(d) == length for d in datas)
    if same_length and first.length == length:
        rows = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(n_msgs, length)
        structural = np.ones(length, dtype=bool)
        structural[4:12] = False  # header stamp
        for _key, offset, count in first.spans:
            structural[offset : offset + 8 * count] = False
        if np.all(rows[:, structural] == rows[0, structural]):
            sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.float64)
            nanosec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.float64)
            out["stamp"] = sec + nanosec * 1e-9
            for key, offset, count in first.spans:
                block = rows[:, offset : offset + 8 * count].copy()
                out[key] = block.view("<f8").reshape(n_msgs, count)
            return out
    # general path: ragged or varying layouts
    stamps = np.empty(n_msgs)
    values: dict[str, list[tuple[float, ...]]] = {key: [] for key, _o, _c in first.spans}
    for i, buf in enumerate(datas):
        layout = layout_of(buf)
        stamps[i] = _header(buf)[0]
        for key, offset, count in layout.spans:
            values[key].append(struct.unpack_from(f"<{count}d", buf, offset))
    out["stamp"] = stamps
    for key, rows_list in values.items():
        width = max((len(r) for r in rows_list), default=0)
        arr = np.full((n_msgs, width), np.nan)
        for i, row in enumerate(rows_list):
            arr[i, : len(row)] = row
        out[key] = arr
    return out


def decode_generic(schema: Any, datas: list[bytes]) -> dict[str, Any]:
    """Any type, through mcap_ros2's dynamic decoder: a list of message objects (+ stamps)."""
    import numpy as np
    from mcap_ros2.decoder import DecoderFactory

    decoder = DecoderFactory().decoder_for("cdr", schema)
    if decoder is None:
        raise BagError(f"schema {schema.name}: no CDR decoder")
    messages = [decoder(d) for d in datas]
    out: dict[str, Any] = {"messages": messages}
    if schema.name == "rosgraph_msgs/msg/Clock":
        out["clock"] = np.array([m.clock.sec + m.clock.nanosec * 1e-9 for m in messages])
    elif messages and hasattr(messages[0], "header"):
        out["stamp"] = np.array(
            [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in messages]
        )
    return out


class Template:
    """The CDR bytes of a stamped message whose layout never changes (same names, same array
    lengths, same frame): per message only the stamp and the float64 runs are rewritten in
    place, in the order the message lays them out (JointState: position, velocity, effort;
    PoseStamped: position and orientation x, y, z, w as one run of 7)."""

    def __init__(self, msg, msg_type: str):
        import numpy as np

        buffer = _Buffer()
        WRITERS[msg_type](buffer, msg)
        self._bytes = bytearray(buffer.bytes())
        offset = len(ENCAPSULATION)
        self._runs = [
            np.frombuffer(self._bytes, dtype="<f8", count=n, offset=offset + pos)
            for pos, n in buffer.doubles_at
        ]
        # Where the compiled core writes the stamp and the runs (bytes, offsets, counts).
        self.stamp_offset = offset
        self.run_offsets = [(offset + pos, n) for pos, n in buffer.doubles_at]

    @property
    def layout(self) -> bytes:
        """The message's bytes as last filled (the compiled core rewrites stamp and runs)."""
        return bytes(self._bytes)

    def fill(self, t_ns: int, *runs) -> bytes:
        """The message at time `t_ns` [ns] with these float64 runs."""
        struct.pack_into("<iI", self._bytes, len(ENCAPSULATION), *divmod(t_ns, 1_000_000_000))
        for view, values in zip(self._runs, runs, strict=True):
            view[:] = values
        return bytes(self._bytes)
