"""A PSM's jaw as its own CRTK device inside the simulated arm (the dVRK's `jaw/servo_jp`,
`jaw/move_jp`, `jaw/servo_jf`, `jaw/measured_js`, `jaw/setpoint_js`). Pure (no ROS).

The jaw is one of the arm's joints (named "jaw"); its commands touch that joint only: the
arm's Cartesian commands keep the jaw where it was put, a whole-arm joint command replaces it.
A jaw move shares the arm's `is_busy` (the dVRK's jaw reports on the arm's operating state).
With the tool absent (`emulate_tool_present` false) every jaw command is refused.

Closing squeezes, as on the dVRK: its tool files let the jaw be commanded SQUEEZE below the
physical stop (dvrk_python's `jaw.close()` moves to -20 deg), the jaw stops at its joint limit
and its PID presses on with the error it keeps; positions below that, or beyond the open
stop, are refused.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.motion import JointMove
from sim_bridge.states import Mode, Refused

JAW = "jaw"  # the jaw joint's name in the description
SQUEEZE = math.radians(20.0)  # [rad] commanded range below the closed stop (the dVRK's -20 deg)


class Jaw:
    """index: the jaw's joint in the arm's order; limits: (lo, hi) [rad] the physical stops;
    commands within (lo - SQUEEZE, hi)."""

    def __init__(self, index: int, limits):
        self.k = index
        self.lo, self.hi = (float(x) for x in limits)
        self.closed = self.lo - SQUEEZE  # the lowest commanded angle [rad]
        self.present = True
        self.reset()

    def reset(self) -> None:
        self.goal: float | None = None  # held under the arm's Cartesian commands
        self.move: JointMove | None = None
        self.t = 0.0
        self.effort: float | None = None  # jaw/servo_jf [N m]

    @property
    def moving(self) -> bool:
        return self.move is not None

    def _angle(self, verb: str, values) -> float:
        self._present(verb)
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != 1:
            raise Refused(f"{verb} refused: position: {values.size} values, expected 1 (the jaw)")
        angle = float(values[0])
        if not (math.isfinite(angle) and self.closed <= angle <= self.hi):
            raise Refused(
                f"{verb} refused: position {angle:.4g} rad outside the jaw's commanded range "
                f"[{self.closed:.4g}, {self.hi:.4g}] (closed to squeezing, open)"
            )
        return angle

    def _present(self, verb: str) -> None:
        if not self.present:
            raise Refused(f"{verb} refused: the tool is absent (emulate_tool_present is false)")

    def servo_jp(self, values) -> float:
        """A jaw setpoint (1,) [rad]; returns it (the arm puts it in its setpoint)."""
        angle = self._angle("jaw/servo_jp", values)
        self.move, self.effort, self.goal = None, None, angle
        return angle

    def move_jp(self, values, start: float, velocity: float, acceleration: float) -> None:
        """A jaw goal (1,) [rad], reached along the arm's joint profile from `start` [rad]."""
        angle = self._angle("jaw/move_jp", values)
        self.move = JointMove([start], [angle], velocity, acceleration)
        self.t, self.effort, self.goal = 0.0, None, angle

    def servo_jf(self, values) -> None:
        """A jaw effort (1,) [N m], on top of the jaw's gravity compensation."""
        self._present("jaw/servo_jf")
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != 1 or not np.all(np.isfinite(values)):
            raise Refused(
                f"jaw/servo_jf refused: effort must be 1 finite value, got {values.tolist()}"
            )
        self.move, self.goal, self.effort = None, None, float(values[0])

    def tracked(self, q_d: float) -> float:
        """What a setpoint q_d [rad] can reach: a squeeze below the closed stop, the stop."""
        return min(max(q_d, self.lo), self.hi)

    def step(self, dt: float) -> tuple[float, float, bool]:
        """Advance a jaw move by dt [s]: (q_d, v_d) of the jaw and whether the move ended."""
        self.t += dt
        q, v = self.move(self.t)
        done = self.t >= self.move.duration
        if done:
            self.move = None
        return float(q[0]), float(v[0]), done


class JawCommands:
    """The jaw's commands of `sim_bridge.arm.Arm` (its `jaw`, a Jaw or None): the jaw is
    commanded within the arm's position mode, so a jaw command holds an arm that tracks no
    setpoint; a jaw move ends in goal_reached and the arm's is_busy as the arm's moves do."""

    def _jaw(self, verb: str):
        self._require(verb, motion=True)
        if self.jaw is None:
            raise Refused(f"{verb} refused: {self.robot.name} has no joint named 'jaw'")
        return self.jaw

    def _jaw_commanded(self, was_moving: bool) -> None:
        """A jaw command went through: the arm holds in its position mode around it."""
        if self.mode is not Mode.POSITION:
            self._end_move(reached=False, keep_jaw=True)
            self._hold(self.q)
        if was_moving and not self.jaw.moving:
            self._jaw_ended(reached=False)

    def jaw_servo_jp(self, values) -> None:
        """The jaw's setpoint (1,) [rad], within its limits (jaw/servo_jp)."""
        jaw = self._jaw("jaw/servo_jp")
        was_moving = jaw.moving
        angle = jaw.servo_jp(values)
        self._jaw_commanded(was_moving)
        self.q_d[jaw.k], self.v_d[jaw.k] = angle, 0.0

    def jaw_move_jp(self, values) -> None:
        """The jaw's goal (1,) [rad] along the arm's joint profile (jaw/move_jp; is_busy)."""
        jaw = self._jaw("jaw/move_jp")
        self._check_idle("jaw/move_jp")
        start = self.q_d[jaw.k] if self.mode is Mode.POSITION else self.q[jaw.k]
        v = self.move_velocity * self.velocity_ratio
        jaw.move_jp(values, start, v, self.move_acceleration * self.acceleration_ratio)
        self._jaw_commanded(False)
        self.is_busy = True
        self.outbox.append(("state", None))

    def jaw_servo_jf(self, values) -> None:
        """The jaw's effort (1,) [N m] over its gravity compensation (jaw/servo_jf)."""
        jaw = self._jaw("jaw/servo_jf")
        was_moving = jaw.moving
        jaw.servo_jf(values)
        self._jaw_commanded(was_moving)

    def emulate_tool_present(self, present: bool) -> None:
        """PSM: whether a tool is in; without one every jaw command is refused."""
        if self.jaw is None:
            raise Refused(f"emulate_tool_present refused: {self.robot.name} has no jaw")
        self.jaw.present = bool(present)
        if not present:
            self._release_jaw()

    def _release_jaw(self) -> None:
        """A command of the whole arm: the jaw's own move, goal and effort end."""
        if self.jaw is not None:
            was_moving = self.jaw.moving
            self.jaw.reset()
            if was_moving:
                self._jaw_ended(reached=False)

    def _jaw_ended(self, *, reached: bool) -> None:
        if self.move is None:
            self.is_busy = False
        self.outbox += [("goal_reached", reached), ("state", None)]

    def jaw_setpoint_js(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(q_d, v_d, effort) (1,) each of the jaw, as the whole arm's setpoint_js; None."""
        setpoint = self.setpoint_js() if self.jaw is not None else None
        if setpoint is None:
            return None
        k, effort = self.jaw.k, self.jaw.effort
        return setpoint[0][k : k + 1], setpoint[1][k : k + 1], np.array([effort or 0.0])

    def _jaw_held(self) -> float:
        """Where a command of the PSM's other joints (the dVRK's PSM joint space, without the
        jaw) leaves the jaw [rad]: its setpoint."""
        k = self.jaw.k if self.jaw is not None else 0
        return self.q_d[k] if self.mode in (Mode.POSITION, Mode.MOVE) else self.q[k]

    def _jaw_period(self, q, v) -> None:
        """One control period of the jaw's own move or effort, in the arm's setpoint."""
        jaw, k = self.jaw, self.jaw.k
        if jaw.moving:
            self.q_d[k], self.v_d[k], done = jaw.step(self.dt)
            if done:
                self._jaw_ended(reached=True)
        else:  # jaw/servo_jf: the jaw's PID lets go (its setpoint follows it)
            self.q_d[k], self.v_d[k] = q[k], v[k]


def find_jaw(robot) -> Jaw | None:
    """The arm's jaw device, or None when it has no joint named JAW."""
    names = list(robot.joint_names)
    if JAW not in names:
        return None
    k = names.index(JAW)
    return Jaw(k, robot.joint_limits[k])


__all__ = ["JAW", "Jaw", "JawCommands", "find_jaw"]
