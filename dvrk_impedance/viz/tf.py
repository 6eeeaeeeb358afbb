"""The robot's link frames as tf transforms, read from MuJoCo's state (no ROS).

`LinkFrames` maps the URDF links of `viz.urdf` onto the bodies of a compiled MuJoCo model of
the same description (the simulator's `World.model`, or the renderer's). Each period it turns
the bodies' world poses (`data.xpos`, `data.xquat`) into one transform per URDF joint, parent
link -> child link, plus the arm's base frame -> the root link, and serialises them as a
tf2_msgs/TFMessage. The base frame is the root body's frame, so scene objects and the arm's
Cartesian topics (frame `<arm>_base`) sit in the same tree.
"""

from __future__ import annotations

import struct
from types import SimpleNamespace as Msg

import mujoco
import numpy as np

from dvrk_impedance.bags import cdr
from dvrk_impedance.viz.urdf import links

__all__ = ["LinkFrames", "stamp"]

TF_TYPE = "tf2_msgs/msg/TFMessage"


def stamp(t_ns: int) -> Msg:
    """builtin_interfaces/Time of a time in ns."""
    return Msg(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(L, 3) vectors v rotated by unit (w, x, y, z) quaternions q, row by row."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~10x this on a few rows (its generic broadcasting set-up).
    return a[:, _YZX] * b[:, _ZXY] - a[:, _ZXY] * b[:, _YZX]


_YZX, _ZXY = [1, 2, 0], [2, 0, 1]


class LinkFrames:
    """tf of a robot's links from a MuJoCo model of it (see module docstring).

    robot: the `Robot` (or its `Description`) the model was built from; model: its compiled
    `mujoco.MjModel` (bodies named as in the description); base_frame: frame id of the root
    body's frame, e.g. "MTMR_base".
    """

    def __init__(self, robot, model, *, base_frame: str):
        d = getattr(robot, "description", robot)
        self.links = links(d)
        self.base_frame = base_frame
        self.parents = [base_frame] + [link.parent for link in self.links[1:]]
        self.children = [link.name for link in self.links]
        index = {link.name: k for k, link in enumerate(self.links)}
        self._body = np.array([model.body(link.body).id for link in self.links], dtype=int)
        # Parent rows: the root's parent is the root itself (then replaced by the identity).
        self._parent_row = np.array([index.get(link.parent, 0) for link in self.links])
        self._offset = np.array([link.offset for link in self.links], dtype=float)
        self._template: bytearray | None = None
        self._rows = [(int(b), o.copy()) for b, o in zip(self._body, self._offset, strict=True)]
        self._parents_of = self._parent_row.tolist()
        n = len(self.links)
        self._p, self._t, self._r = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 4))
        self._r[0, 0] = 1.0
        self._inv, self._lever = np.zeros(4), np.zeros(3)

    def world_poses(self, data) -> tuple[np.ndarray, np.ndarray]:
        """(L, 3) positions and (L, 4) (w, x, y, z) orientations of the link frames in
        MuJoCo's world frame."""
        q = data.xquat[self._body]
        return data.xpos[self._body] + _rotate(q, self._offset), q

    def transforms(self, data) -> tuple[np.ndarray, np.ndarray]:
        """(L, 3) translations [m] and (L, 4) (x, y, z, w) rotations, row k the pose of link
        `children[k]` in frame `parents[k]` (row 0: the root link in the base frame)."""
        # One MuJoCo call per link and quantity: numpy's per-operation cost on 10-row
        # arrays is three times this.
        xpos, xquat = data.xpos, data.xquat
        p, t, r = self._p, self._t, self._r
        inv, lever = self._inv, self._lever
        for k, (b, offset) in enumerate(self._rows):
            mujoco.mju_rotVecQuat(lever, offset, xquat[b])
            mujoco.mju_add3(p[k], xpos[b], lever)
        for k in range(1, len(self._rows)):
            b, parent = self._rows[k][0], self._parents_of[k]
            mujoco.mju_negQuat(inv, xquat[self._rows[parent][0]])
            mujoco.mju_sub3(lever, p[k], p[parent])
            mujoco.mju_rotVecQuat(t[k], lever, inv)
            mujoco.mju_mulQuat(r[k], inv, xquat[b])
            mujoco.mju_normalize4(r[k])
        # The root link's frame *is* the base frame (the body's own, pivot offset zero).
        return t.copy(), r[:, [1, 2, 3, 0]]

    def message(self, data, t_ns: int) -> Msg:
        """The tf2_msgs/TFMessage of the current state, stamped t_ns (duck-typed fields)."""
        t, r = self.transforms(data)
        s = stamp(t_ns)
        return Msg(
            transforms=[
                Msg(
                    header=Msg(stamp=s, frame_id=parent),
                    child_frame_id=child,
                    transform=Msg(
                        translation=Msg(x=tx, y=ty, z=tz),
                        rotation=Msg(x=rx, y=ry, z=rz, w=rw),
                    ),
                )
                for parent, child, (tx, ty, tz), (rx, ry, rz, rw) in zip(
                    self.parents, self.children, t.tolist(), r.tolist(), strict=True
                )
            ]
        )

    def cdr(self, data, t_ns: int) -> bytes:
        """CDR bytes of `message(data, t_ns)`, ready for BagWriter.write: the frame names
        are laid out once, each call only fills the stamps and the poses in."""
        if self._template is None:
            self._layout()
        t, r = self.transforms(data)
        poses = np.concatenate((t, r), axis=1)
        buf = self._template
        when = struct.pack("<iI", int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000))
        for k, (at_stamp, at_pose) in enumerate(self._offsets):
            buf[at_stamp : at_stamp + 8] = when
            buf[at_pose : at_pose + 56] = poses[k].tobytes()
        return bytes(buf)

    def compiled_layout(self) -> tuple:
        """(bodies, parent rows, offsets, CDR bytes, (stamp, pose) offsets): what the compiled
        core needs to write `cdr` itself (`_compiled.Run.set_frames`)."""
        if self._template is None:
            self._layout()
        return (self._body.tolist(), self._parent_row.tolist(), list(self._offset),
                bytes(self._template), list(self._offsets))  # fmt: skip

    def _layout(self) -> None:
        """The message's bytes with zero stamps and poses, and where each goes (the layout
        of `bags.cdr`: XCDR1, little endian, alignment relative to the payload)."""
        out = bytearray(cdr.ENCAPSULATION)
        offsets = []

        def align(n):
            out.extend(b"\x00" * (-(len(out) - 4) % n))

        def string(text):
            raw = text.encode() + b"\x00"
            align(4)
            out.extend(struct.pack("<I", len(raw)) + raw)

        out.extend(struct.pack("<I", len(self.children)))
        for parent, child in zip(self.parents, self.children, strict=True):
            align(4)
            at_stamp = len(out)
            out.extend(bytes(8))
            string(parent)
            string(child)
            align(8)
            offsets.append((at_stamp, len(out)))
            out.extend(bytes(56))
        self._template, self._offsets = out, offsets
