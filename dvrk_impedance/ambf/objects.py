"""The object handles of the AMBF-style client: `RigidBody` and `World`, AMBF's method names.

A handle keeps the latest State its topic delivered and the Command it publishes. Setters only
change the Command; the client's background thread publishes each changed Command at most at
the client's rate (AMBF's 1 kHz) and repeats an unchanged one every KEEPALIVE (AMBF's client
repeats every Command at 1 kHz: here that stream alone would saturate a loaded machine), well
inside the simulator's 0.5 s watchdog. Getters read the latest State (a handle is
handed out once its first State arrived). As in AMBF's client, a body's wrench is dropped when
no setter was called for 0.1 s and the World's throttling when `update()` was not called for
2 s (client-side watchdogs); the simulator's own 0.5 s watchdogs cover a client that died.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin

__all__ = ["RigidBody", "World", "BODY_WATCHDOG", "KEEPALIVE", "WORLD_WATCHDOG"]

BODY_WATCHDOG = 0.1  # [s] AMBF's client: wrench commands expire after this
WORLD_WATCHDOG = 2.0  # [s] AMBF's client: throttling expires after this without update()
KEEPALIVE = 0.1  # [s] an unchanged Command is published again after this


class _Handle:
    """One object: its State subscription, its Command publisher and the Command."""

    def __init__(self, name: str, cmd, watchdog: float):
        self._name = name
        self._cmd = cmd
        self._state = None
        self._lock = threading.Lock()  # the Command, shared with the publisher thread
        self._received = threading.Condition()
        self._pub = None
        self._sub = None
        self._watchdog = watchdog
        self._acknowledged = time.monotonic()
        self._commanded = False  # published once a setter was called
        self._changed = False  # a setter was called since the last publication
        self._published_at = -1e9

    def ros_cb(self, msg) -> None:
        with self._received:
            self._state = msg
            self._received.notify_all()

    def _wait_for_state(self, predicate, timeout: float, what: str):
        with self._received:
            ready = self._received.wait_for(
                lambda: self._state is not None and predicate(), timeout
            )
            if not ready:
                raise TimeoutError(f"{self._name}: {what} within {timeout} s")
            return self._state

    def state(self):
        """The latest State message (raises if none ever arrived)."""
        s = self._state
        if s is None:
            raise TimeoutError(f"{self._name}: no State received yet")
        return s

    def get_name(self) -> str:
        return self._name

    def get_sim_step(self) -> int:
        return self.state().sim_step

    def get_sim_time(self) -> float:
        return self.state().sim_time

    def get_wall_time(self) -> float:
        return self.state().wall_time

    def is_active(self) -> bool:
        return self._commanded

    def _acknowledge(self) -> None:
        self._acknowledged = time.monotonic()
        self._commanded = self._changed = True

    def run_publisher(self, now: float) -> None:
        """Publish the Command if it changed or KEEPALIVE passed (the client's thread, at its
        rate), the client-side watchdog first."""
        if not self._commanded or not (self._changed or now - self._published_at >= KEEPALIVE):
            return
        with self._lock:
            if now - self._acknowledged > self._watchdog:
                self._clear_command()
            self._publish(now)

    def _publish(self, now: float) -> None:
        self._pub.publish(self._cmd)
        self._published_at, self._changed = now, False

    def _clear_command(self) -> None:
        raise NotImplementedError


class World(_Handle):
    """The world: step throttling (AMBF's WorldCmd) and the world's State."""

    def __init__(self, cmd):
        super().__init__("World", cmd, WORLD_WATCHDOG)
        self._reset_pub = None

    def enable_throttling(self, enable: bool) -> None:
        with self._lock:
            self._cmd.enable_step_throttling = bool(enable)
        self._acknowledge()

    def set_num_step_skips(self, n: int) -> None:
        """Physics steps per update() while throttled, 1..100 (as AMBF's client allows)."""
        if not (isinstance(n, int | np.integer) and 1 <= n <= 100):
            raise ValueError(f"set_num_step_skips: n must be an integer in 1..100, got {n!r}")
        with self._lock:
            self._cmd.n_skip_steps = int(n)
        self._acknowledge()

    def update(self) -> None:
        """Toggle step_clock and publish now: one grant of n_skip_steps steps."""
        self._acknowledge()
        with self._lock:
            self._cmd.step_clock = not self._cmd.step_clock
            self._publish(time.monotonic())

    def wait_for_step(self, sim_step: int, timeout: float = 1.0) -> int:
        """Block until World/State shows sim_step >= `sim_step`; returns the step shown.
        (Not in AMBF's client: its scripts sleep instead.)"""
        state = self._wait_for_state(
            lambda: self._state.sim_step >= sim_step, timeout, f"sim_step {sim_step} not reached"
        )
        return state.sim_step

    def get_loop_freq(self) -> int:
        return self.state().dynamic_loop_freq

    def reset(self) -> None:
        """Back to the initial state (AMBF's World/Command/Reset)."""
        from std_msgs.msg import Empty

        self._reset_pub.publish(Empty())

    def _clear_command(self) -> None:
        self._cmd.enable_step_throttling = False


def _joint_index(state, joint) -> int:
    names = list(state.joint_names)
    if isinstance(joint, str):
        if joint not in names:
            raise KeyError(f"joint {joint!r} not found; joints: {names}")
        return names.index(joint)
    k = int(joint)
    if not 0 <= k < len(state.joint_positions):
        raise IndexError(f"joint index {joint} outside 0..{len(state.joint_positions) - 1}")
    return k


class RigidBody(_Handle):
    """A body; a multibody's root body also carries its joints (names, states, commands)."""

    def __init__(self, name: str, cmd, types):
        super().__init__(name, cmd, BODY_WATCHDOG)
        self._types = types  # RigidBodyCmd, for its TYPE_* constants

    # --- joints ----------------------------------------------------------------------------

    def get_joint_names(self) -> list[str]:
        return list(self.state().joint_names)

    def get_num_joints(self) -> int:
        return len(self.state().joint_positions)

    def get_joint_idx_from_name(self, name: str) -> int:
        return _joint_index(self.state(), name)

    def get_joint_pos(self, joint) -> float:
        s = self.state()
        return float(s.joint_positions[_joint_index(s, joint)])

    def get_joint_vel(self, joint) -> float:
        s = self.state()
        return float(s.joint_velocities[_joint_index(s, joint)])

    def get_joint_effort(self, joint) -> float:
        s = self.state()
        return float(s.joint_efforts[_joint_index(s, joint)])

    def get_all_joint_pos(self) -> list[float]:
        return list(self.state().joint_positions)

    def get_all_joint_vel(self) -> list[float]:
        return list(self.state().joint_velocities)

    def get_all_joint_effort(self) -> list[float]:
        return list(self.state().joint_efforts)

    def _set_joint(self, pairs, kind) -> None:
        s = self.state()
        index = [(_joint_index(s, j), float(x)) for j, x in pairs]
        with self._lock:
            cmds, types = list(self._cmd.joint_cmds), list(self._cmd.joint_cmds_types)
            need = max(k for k, _ in index) + 1
            if len(cmds) < need:  # as AMBF's client: the arrays grow to the highest joint set
                cmds += [0.0] * (need - len(cmds))
                types += [self._types.TYPE_FORCE] * (need - len(types))
            for k, x in index:
                cmds[k], types[k] = x, kind
            self._cmd.joint_cmds, self._cmd.joint_cmds_types = cmds, types
        self._acknowledge()

    def _set_multiple(self, values, index, kind) -> None:
        values, n = list(values), self.get_num_joints()
        index = list(index) if index is not None else []
        if not index:
            index = list(range(len(values)))
        if len(values) == n:  # AMBF's form: a full list, the entries at `index` used
            pairs = [(k, values[k]) for k in index]
        elif len(values) == len(index):
            pairs = list(zip(index, values, strict=True))
        else:
            raise ValueError(
                f"{len(values)} values for joints {index}: give one value per index or one per "
                f"joint ({n})"
            )
        self._set_joint(pairs, kind)

    def set_joint_effort(self, joint, effort: float) -> None:
        self._set_joint([(joint, effort)], self._types.TYPE_FORCE)

    def set_joint_pos(self, joint, position: float) -> None:
        self._set_joint([(joint, position)], self._types.TYPE_POSITION)

    def set_joint_vel(self, joint, velocity: float) -> None:
        self._set_joint([(joint, velocity)], self._types.TYPE_VELOCITY)

    def set_multiple_joint_effort(self, efforts, index=None) -> None:
        self._set_multiple(efforts, index, self._types.TYPE_FORCE)

    def set_multiple_joint_pos(self, positions, index=None) -> None:
        self._set_multiple(positions, index, self._types.TYPE_POSITION)

    def set_multiple_joint_vel(self, velocities, index=None) -> None:
        self._set_multiple(velocities, index, self._types.TYPE_VELOCITY)

    # --- the body --------------------------------------------------------------------------

    def get_mass(self) -> float:
        return self.state().mass

    def get_inertia(self):
        """Principal inertia (geometry_msgs/Point x, y, z) [kg m^2]."""
        return self.state().p_inertia

    def get_pos(self):
        return self.state().pose.position

    def get_rot(self):
        return self.state().pose.orientation

    def get_rpy(self) -> list[float]:
        o = self.state().pose.orientation
        R = pin.Quaternion(o.w, o.x, o.y, o.z).normalized().toRotationMatrix()
        return pin.rpy.matrixToRpy(R).tolist()

    def get_pose(self) -> list[float]:
        """[x, y, z, roll, pitch, yaw] in the world frame (AMBF's order)."""
        p = self.get_pos()
        return [p.x, p.y, p.z, *self.get_rpy()]

    def get_linear_vel(self):
        return self.state().twist.linear

    def get_angular_vel(self):
        return self.state().twist.angular

    def get_children_names(self) -> list[str]:
        return list(self.state().children_names)

    def get_num_of_children(self) -> int:
        return len(self.state().children_names)

    def set_wrench(self, wrench) -> None:
        """A geometry_msgs/Wrench on the body, world axes, at its centre of mass."""
        with self._lock:
            self._cmd.cartesian_cmd_type = self._types.TYPE_FORCE
            self._cmd.wrench = wrench
        self._acknowledge()

    def wrench_command(self, fx, fy, fz, nx, ny, nz) -> None:
        from geometry_msgs.msg import Wrench

        w = Wrench()
        w.force.x, w.force.y, w.force.z = float(fx), float(fy), float(fz)
        w.torque.x, w.torque.y, w.torque.z = float(nx), float(ny), float(nz)
        self.set_wrench(w)

    def set_force(self, fx, fy, fz) -> None:
        t = self._cmd.wrench.torque
        self.wrench_command(fx, fy, fz, t.x, t.y, t.z)

    def set_torque(self, nx, ny, nz) -> None:
        f = self._cmd.wrench.force
        self.wrench_command(f.x, f.y, f.z, nx, ny, nz)

    def _clear_command(self) -> None:
        f, t = self._cmd.wrench.force, self._cmd.wrench.torque
        f.x = f.y = f.z = t.x = t.y = t.z = 0.0
