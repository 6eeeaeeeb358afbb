"""AMBF's multibody semantics on the world core, pure (no ROS).

What AMBF's server does with its `RigidBodyCmd` and `WorldCmd`, as numpy state machines the
AMBF adapter (sim_bridge/adapters/ambf.py) feeds from messages:

- `JointServo`: per-joint commands of one multibody, each a force, a position or a velocity
  (AMBF's TYPE_FORCE, TYPE_POSITION, TYPE_VELOCITY); positions and velocities go through the
  joint's PID (the ADF's joint `controller {P, I, D}`, else `default_gains`). A command older
  than AMBF's 0.5 s (wall clock) watchdog falls back to zero effort.
- `StepThrottle`: AMBF's step throttling. With throttling on, the physics advances only when a
  WorldCmd's `step_clock` differs from the previous WorldCmd's, by `n_skip_steps` steps; a
  toggle arriving while steps are still owed is absorbed, as in AMBF. A World client silent
  for 0.5 s (wall) releases the throttle: the world runs free.
- `body_states`: what AMBF publishes per body (pose, twist, wrench, mass, principal inertia).

Times given to these classes are wall-clock seconds (time.monotonic()), because AMBF's
watchdogs count wall time whatever the simulation's speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import mujoco
import numpy as np

from sim_bridge.world import CommandError

__all__ = [
    "WATCHDOG_TIMEOUT",
    "JointCommandType",
    "JointGains",
    "JointServo",
    "StepThrottle",
    "apply_body_wrenches",
    "BodyState",
    "body_states",
    "default_gains",
    "joint_gains",
    "topic_name",
]

WATCHDOG_TIMEOUT = 0.5  # [s, wall] AMBF's server watchdog on body and world commands
DEFAULT_BANDWIDTH = 5.0  # [Hz] default joint PID: critically damped at this frequency


class JointCommandType(IntEnum):
    """ambf_msgs/RigidBodyCmd's TYPE_* constants, per joint in `joint_cmds_types`."""

    FORCE = 0
    POSITION = 1
    VELOCITY = 2


def topic_name(name: str) -> str:
    """An object's name as AMBF puts it in topic names: spaces stripped."""
    return name.replace(" ", "")


@dataclass
class JointGains:
    """Per-joint PID gains, each (n,): P [N m/rad], I [N m/(rad s)], D [N m s/rad]."""

    P: np.ndarray
    I: np.ndarray  # noqa: E741 (AMBF's key)
    D: np.ndarray
    source: list[str]  # per joint: "ADF" or "default"


def default_gains(inertia: np.ndarray, bandwidth: float = DEFAULT_BANDWIDTH) -> tuple:
    """(P, I, D), each (n,), critically damped at `bandwidth` [Hz] for the per-joint inertias
    `inertia` (n,) [kg m^2] (the mass matrix diagonal): P = J w^2, I = 0, D = 2 J w."""
    w = 2.0 * np.pi * bandwidth
    J = np.asarray(inertia, dtype=float)
    return J * w * w, np.zeros_like(J), 2.0 * J * w


def joint_gains(robot) -> JointGains:
    """Gains of robot's actuated joints: the ADF's `controller {P, I, D}` where the joint has
    one, else `default_gains` from the joint inertia at home."""
    joints = robot.description.actuated
    gains = np.array(default_gains(np.diag(robot.mass_matrix(robot.home))))  # (3, n)
    source = []
    for k, joint in enumerate(joints):
        given = getattr(joint, "controller", None)
        if given is None:
            source.append("default")
        else:
            gains[:, k] = given
            source.append("ADF")
    return JointGains(*gains, source)


class JointServo:
    """AMBF joint commands of one multibody: force, position (PID) or velocity (PID on a set
    point moving at the commanded velocity), with the 0.5 s wall-clock watchdog.

    gains: JointGains; dt: control period [s] (the PID's time step); limits: (n, 2) joint
    limits [rad or m] a position target must lie within (None: unlimited)."""

    def __init__(
        self, joint_names, gains: JointGains, dt: float, *, limits=None, timeout=WATCHDOG_TIMEOUT
    ):
        self.joint_names = list(joint_names)
        self.n = len(self.joint_names)
        self.gains, self.dt, self.timeout = gains, float(dt), float(timeout)
        unlimited = np.tile([-np.inf, np.inf], (self.n, 1))
        self.limits = unlimited if limits is None else np.asarray(limits, dtype=float)
        self.reset()
        self.commanded_at = -np.inf  # wall time of the last valid command
        self.expired = True

    def reset(self) -> None:
        """Zero effort, PID memory cleared (a world reset)."""
        self.types = np.zeros(self.n, dtype=np.int8)
        self.values = np.zeros(self.n)
        self.active = np.zeros(self.n, dtype=bool)  # joints the last command named
        self._integral = np.zeros(self.n)
        self._target = np.full(self.n, np.nan)  # velocity mode: the moving set point [rad]

    def drop(self) -> None:
        """Every command dropped, as by the watchdog (a world reset)."""
        self.reset()
        self.expired = True

    def check(self, types, cmds, field: str = "joint_cmds") -> tuple[np.ndarray, np.ndarray]:
        """Validated (types (k,), values (k,)) of one command, k <= n. Empty types mean all
        forces (AMBF's client always sends both). Raises CommandError naming the field."""
        values = np.array(cmds, dtype=float).reshape(-1)
        kinds = np.array(types, dtype=np.int64).reshape(-1)
        if values.size > self.n:
            raise CommandError(
                f"{field}: {values.size} values but the multibody has {self.n} joints "
                f"{self.joint_names}",
                "length",
            )
        if kinds.size == 0:
            kinds = np.zeros(values.size, dtype=np.int64)
        if kinds.size != values.size:
            raise CommandError(
                f"joint_cmds_types: {kinds.size} types for {values.size} joint_cmds", "length"
            )
        if not np.all(np.isfinite(values)):
            bad = np.flatnonzero(~np.isfinite(values)).tolist()
            raise CommandError(f"{field}: non-finite values at indices {bad}", "non-finite")
        known = np.isin(kinds, [int(t) for t in JointCommandType])
        if not known.all():
            bad = {int(k): int(kinds[k]) for k in np.flatnonzero(~known)}
            raise CommandError(
                f"joint_cmds_types: unknown types {bad} (index: type); expected "
                + ", ".join(f"{int(t)} (TYPE_{t.name})" for t in JointCommandType),
                "type",
            )
        self._within_limits(kinds, values, field)
        return kinds.astype(np.int8), values

    def _within_limits(self, kinds, values, field) -> None:
        """Position targets outside the joint limits are refused, as CRTK's servo_jp does."""
        k = np.arange(values.size)
        lo, hi = self.limits[k].T
        bad = (kinds == JointCommandType.POSITION) & ((values < lo) | (values > hi))
        if bad.any():
            raise CommandError(
                f"{field}: TYPE_POSITION targets outside the joint limits: "
                + "; ".join(
                    f"{self.joint_names[i]} = {values[i]:.4g} outside [{lo[i]:.4g}, {hi[i]:.4g}]"
                    for i in np.flatnonzero(bad)
                ),
                "limits",
            )

    def command(self, types: np.ndarray, values: np.ndarray, q: np.ndarray, now: float) -> None:
        """Apply a checked command at wall time `now`: joints beyond it get zero effort.
        q: (n,) current positions, the start of a velocity command's set point."""
        k = values.size
        new_types = np.zeros(self.n, dtype=np.int8)
        new_types[:k] = types
        entering = new_types != self.types
        # A joint changing mode starts its PID afresh (no integral wind-up carried over).
        self._integral[entering] = 0.0
        velocity = new_types == JointCommandType.VELOCITY
        start = velocity & (entering | np.isnan(self._target))
        self._target[start] = q[start]
        self._target[~velocity] = np.nan
        self.types = new_types
        self.values = np.zeros(self.n)
        self.values[:k] = values
        self.active = np.zeros(self.n, dtype=bool)
        self.active[:k] = True
        self.commanded_at = now
        self.expired = False

    def watchdog(self, now: float) -> bool:
        """True when the last command just went stale: commands reset to zero effort."""
        if not self.expired and now - self.commanded_at > self.timeout:
            self.expired = True
            self.reset()
            return True
        return False

    def effort(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(n,) joint torques for this control period [N m] from the current q, v (n,)."""
        tau = np.where(self.types == JointCommandType.FORCE, self.values, 0.0)
        tau[~self.active] = 0.0
        servo = self.active & (self.types != JointCommandType.FORCE)
        if not servo.any():
            return tau
        g = self.gains
        position = self.types == JointCommandType.POSITION
        velocity = self.types == JointCommandType.VELOCITY
        self._target[velocity] += self.values[velocity] * self.dt
        q_d = np.where(position, self.values, self._target)
        v_d = np.where(velocity, self.values, 0.0)
        e = np.where(servo, q_d - q, 0.0)
        self._integral[servo] += e[servo] * self.dt
        pid = g.P * e + g.I * self._integral + g.D * (v_d - v)
        tau[servo] = pid[servo]
        return tau


class StepThrottle:
    """AMBF's step throttling, fed with WorldCmd fields and wall times [s]."""

    def __init__(self, *, timeout: float = WATCHDOG_TIMEOUT):
        self.timeout = float(timeout)
        self.enabled = False
        self.step_clock: bool | None = None  # of the previous WorldCmd
        self.n_skip_steps = 1
        self.owed = 0  # steps granted and not yet taken
        self.commanded_at = -np.inf
        self.toggles = 0

    def command(self, enable: bool, step_clock: bool, n_skip_steps: int, now: float) -> None:
        """One WorldCmd. n_skip_steps 0 (the message's default) counts as 1."""
        enable, step_clock = bool(enable), bool(step_clock)
        toggled = self.step_clock is not None and step_clock != self.step_clock
        self.step_clock = step_clock
        self.n_skip_steps = max(1, int(n_skip_steps))
        self.commanded_at = now
        if not enable:
            self.enabled, self.owed = False, 0
            return
        if not self.enabled:
            self.enabled, self.owed = True, 0  # throttling starts held: no step owed
            return
        if toggled:
            self.toggles += 1
            if self.owed == 0:
                self.owed = self.n_skip_steps

    def throttled(self, now: float) -> bool:
        """Whether the physics may only take owed steps; a silent client releases it."""
        if self.enabled and now - self.commanded_at > self.timeout:
            self.enabled, self.owed = False, 0
        return self.enabled

    def take(self) -> int:
        """The owed steps, handed over at once (0 when none): the caller steps them."""
        owed, self.owed = self.owed, 0
        return owed


def apply_body_wrenches(model, data, wrenches: dict[int, np.ndarray]) -> None:
    """Set data.qfrc_applied to the generalised forces of wrenches {body id: (6,) [force N;
    torque N m], world axes, at the body's centre of mass} (AMBF's Cartesian force command)."""
    data.qfrc_applied[:] = 0.0
    for b, w in wrenches.items():
        mujoco.mj_applyFT(model, data, w[:3], w[3:], data.xipos[b], b, data.qfrc_applied)


@dataclass
class BodyState:
    """One body as AMBF reports it, world frame: position (3,) [m], quaternion (4,) (w, x, y, z),
    twist (6,) [linear m/s; angular rad/s] of the body frame's origin, mass [kg], principal
    inertia (3,) [kg m^2]."""

    position: np.ndarray
    quaternion: np.ndarray
    twist: np.ndarray
    mass: float
    inertia: np.ndarray


def body_states(model, data, body_ids: list[int]) -> list[BodyState]:
    """BodyState of each MuJoCo body id, from the current data (kinematics up to date)."""
    out, v = [], np.zeros(6)
    for b in body_ids:
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, v, 0)
        out.append(
            BodyState(
                data.xpos[b].copy(),
                data.xquat[b].copy(),
                np.concatenate((v[3:], v[:3])),  # MuJoCo's order is [angular; linear]
                float(model.body_mass[b]),
                model.body_inertia[b].copy(),
            )
        )
    return out
