"""The robot's link frames as tf transforms, read from MuJoCo's state (no ROS).

`LinkFrames` maps the URDF links of `viz.urdf` onto the bodies of a compiled MuJoCo model of
the same description (the simulator's `World.model`, or the renderer's). Each period it turns
the bodies' world poses (`data.xpos`, `data.xquat`) into one transform per URDF joint, parent
link -> child link, plus the arm's base frame -> the root link, and serialises them as a
tf2_msgs/TFMessage. The base frame is the root body's frame, so scene objects and the arm's
Cartesian topics (frame `<arm>_base`) sit in the same tree.
"""

from __future__ import annotations

from types import SimpleNamespace as Msg

import numpy as np

from dvrk_impedance.bags import cdr
from dvrk_impedance.viz.urdf import links

__all__ = ["LinkFrames", "stamp", "quat_multiply", "quat_conjugate", "quat_of_matrix"]

TF_TYPE = "tf2_msgs/msg/TFMessage"


def stamp(t_ns: int) -> Msg:
    """builtin_interfaces/Time of a time in ns."""
    return Msg(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 4) Hamilton products of (w, x, y, z) quaternions, row by row."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    out = np.array(q, dtype=float)
    out[..., 1:] *= -1.0
    return out


def quat_of_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a rotation matrix (ROS order)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    w, x, y, z = q.tolist()
    return x, y, z, w


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(L, 3) vectors v rotated by unit (w, x, y, z) quaternions q, row by row."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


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

    def world_poses(self, data) -> tuple[np.ndarray, np.ndarray]:
        """(L, 3) positions and (L, 4) (w, x, y, z) orientations of the link frames in
        MuJoCo's world frame."""
        q = data.xquat[self._body]
        return data.xpos[self._body] + _rotate(q, self._offset), q

    def transforms(self, data) -> tuple[np.ndarray, np.ndarray]:
        """(L, 3) translations [m] and (L, 4) (x, y, z, w) rotations, row k the pose of link
        `children[k]` in frame `parents[k]` (row 0: the root link in the base frame)."""
        p, q = self.world_poses(data)
        qp_inv = quat_conjugate(q[self._parent_row])
        t = _rotate(qp_inv, p - p[self._parent_row])
        r = quat_multiply(qp_inv, q)
        r = r / np.linalg.norm(r, axis=1, keepdims=True)
        # The root link's frame *is* the base frame (the body's own, pivot offset zero).
        t[0], r[0] = 0.0, (1.0, 0.0, 0.0, 0.0)
        return t, r[:, [1, 2, 3, 0]]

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
        """CDR bytes of `message(data, t_ns)`, ready for BagWriter.write."""
        return cdr.serialize(self.message(data, t_ns), TF_TYPE)
