"""The simulated arm's own controller, as the dVRK's: the operating state machine and the
servo loops the real arm runs itself. Pure (numpy and Pinocchio, no ROS).

States (CRTK): DISABLED (motors off; the simulator holds the joints where they were, as
brakes would), ENABLED, PAUSED (holds its setpoint, refuses commands), FAULT (like DISABLED,
after a joint-limit or tracking error or a home not reached; left by `enable`). `home` drives
the arm to its home pose along a joint move (is_busy while it moves and settles, is_homed once
within HOME_TOLERANCE of home and at rest, HOME_SPEED). Commands are refused (`Refused`, the
message says why) unless the arm is enabled, and homed for motion.

Command modes follow the last command received: joint position (servo_jp/jr/jv/cp/cv,
move_jp/jr/cp and hold end in a joint setpoint tracked by the joint PID plus the arm's gravity
compensation), effort (servo_jf: tau as given; servo_cf: tau = J^T w; both plus gravity
compensation when `use_gravity_compensation`), impedance (servo_ci: J^T w(x, x_dot) over the
gravity compensation, as the dVRK's MTM, `dvrk_impedance.servo_ci`) and free (gravity
compensation only). Moves run at the trajectory ratio (in (0, 1]) of the speed limits; a PSM's
jaw is its own device (`sim_bridge.jaw`). The outbox holds (kind, payload): ("state", None)
after every state change, ("goal_reached", bool), ("error", text), ("ratio", r).
"""

from __future__ import annotations

import math

import numpy as np

from dvrk_impedance.servo_ci import ImpedanceGoal
from sim_bridge.jaw import JawCommands, find_jaw
from sim_bridge.joint_gains import default_gains
from sim_bridge.motion import JointMove, Unreachable, dls, inverse_kinematics_for, wrench_torque
from sim_bridge.states import STATE_COMMANDS, Mode, Refused, State

LIMIT_MARGIN = 0.02  # [rad or m] measured beyond a joint limit by this much: FAULT
# Homed means at home, as on the dVRK: after the move the arm holds home until every joint is
# this close and at rest, then says is_homed (the MTM wrist's soft gains still lag ~0.02 rad at
# the move's end, and a joint passing through the tolerance on its way is not home: it swung on
# to 0.02 rad beyond, in the first state a controller took over); not within HOME_SETTLE of the
# move's end: FAULT, the error saying how far off.
HOME_TOLERANCE = 0.01  # [rad or m]
HOME_SPEED = 0.02  # [rad/s or m/s] at rest: this slow, every joint
HOME_SETTLE = 2.0  # [s]


class Arm(JawCommands):
    """robot: dvrk_impedance.model.robot.Robot (its own copy); q in its joint order; engine:
    where servo_cp's and move_cp's inverse kinematics run (python, the reference, or compiled)."""

    def __init__(
        self,
        robot,
        *,
        control_period: float,
        home=None,
        p_gains=None,
        d_gains=None,
        move_velocity: float = 1.0,
        move_acceleration: float = 2.0,
        tracking_limit: float = 0.3,
        start_enabled: bool = False,
        engine: str = "python",
    ):
        self.robot = robot
        # servo_cp's and move_cp's inverse kinematics: the reference, or the compiled core's
        self._inverse_kinematics = inverse_kinematics_for(robot, engine)
        self.n = len(robot.joint_names)
        self.dt = control_period
        self.home = np.array(robot.home if home is None else home, dtype=float)
        p, d = default_gains(robot)
        self.p = np.array(p if p_gains is None else p_gains, dtype=float)
        self.d = np.array(d if d_gains is None else d_gains, dtype=float)
        self.move_velocity, self.move_acceleration = move_velocity, move_acceleration
        self.velocity_ratio = self.acceleration_ratio = 1.0
        self.tracking_limit = tracking_limit
        self.limits = robot.joint_limits
        self.start_enabled = start_enabled
        self.jaw = find_jaw(robot)  # a PSM's jaw device, else None
        self.outbox: list[tuple[str, object]] = []
        self.reset(robot.home if home is None else home)

    def reset(self, q) -> None:
        """The initial state at joint positions q: DISABLED, or ENABLED, homed and in effort
        mode (zero effort) with `start_enabled`."""
        q = np.array(q, dtype=float)
        self.state = State.ENABLED if self.start_enabled else State.DISABLED
        self.is_homed = self.start_enabled
        self.is_busy = False
        self.mode = Mode.EFFORT if self.start_enabled else Mode.BRAKE
        self.q_d, self.v_d = q.copy(), np.zeros(self.n)
        self.q_brake = q.copy()
        self.tau_cmd = np.zeros(self.n)
        self.wrench, self.wrench_body = np.zeros(6), False
        self.twist = None  # servo_cv: (6,) while it drives the setpoint
        self.move: JointMove | None = None
        self.move_t = 0.0
        self.homing = False
        self.use_gravity_compensation = False
        self.cf_orientation_absolute = False
        self.locked_orientation: np.ndarray | None = None
        self.impedance: ImpedanceGoal | None = None  # servo_ci
        if self.jaw is not None:
            self.jaw.reset()
        self.q, self.v = q.copy(), np.zeros(self.n)
        self.outbox.append(("state", None))

    # --- the state machine --------------------------------------------------------------

    def state_command(self, command: str) -> None:
        """Apply a CRTK state command; Refused for an unknown or impossible one. The state is
        reported (outbox "state") whether or not it changed."""
        if command not in STATE_COMMANDS:
            self.outbox.append(("state", None))
            raise Refused(f"state_command '{command}' unknown (expected one of {STATE_COMMANDS})")
        s = self.state
        try:
            if command == "enable":
                if s is not State.ENABLED:
                    self.state = State.ENABLED
                    self._hold(self.q)
            elif command == "disable":
                self._brake()
                self.state = State.DISABLED
            elif command == "home":
                self._home()
            elif command == "unhome":
                if self.is_busy:
                    raise Refused("unhome refused: the arm is moving (send hold first)")
                self.is_homed = False
            elif command == "pause":
                if s is not State.ENABLED:
                    raise Refused(f"pause refused: the arm is {s.value}, not ENABLED")
                self._end_move(reached=False)
                self._hold(self.q_d)
                self.state = State.PAUSED
            elif command == "resume":
                if s is not State.PAUSED:
                    raise Refused(f"resume refused: the arm is {s.value}, not PAUSED")
                self.state = State.ENABLED
        finally:
            self.outbox.append(("state", None))

    def _home(self) -> None:
        if self.state in (State.FAULT, State.PAUSED):
            raise Refused(f"home refused: the arm is {self.state.value} (send enable first)")
        self.state = State.ENABLED  # as the dVRK: home powers a disabled arm first
        self._end_move(reached=False)
        self.homing = True
        self._start_move(self.home)

    def _brake(self) -> None:
        self._end_move(reached=False)
        self.homing = False
        self.mode, self.q_brake = Mode.BRAKE, self.q.copy()

    def _fault(self, why: str) -> None:
        self._brake()
        self.state = State.FAULT
        self.outbox += [("error", f"FAULT: {why}; send enable to recover"), ("state", None)]

    # --- commands -----------------------------------------------------------------------

    def _require(self, verb: str, *, motion: bool) -> None:
        if self.state is not State.ENABLED:
            raise Refused(f"{verb} refused: the arm is {self.state.value} (send enable first)")
        if motion and not self.is_homed:
            raise Refused(f"{verb} refused: the arm is not homed (send home first)")
        if self.homing:
            raise Refused(f"{verb} refused: the arm is homing")

    def _joints(self, verb: str, q, jaw: float = 0.0) -> np.ndarray:
        q = np.array(q, dtype=float).reshape(-1)
        if self.jaw is not None and q.size == self.n - 1:  # the dVRK's PSM joints: no jaw
            q = np.insert(q, self.jaw.k, jaw)
        if q.shape != (self.n,):
            raise Refused(f"{verb} refused: {q.size} joint values, expected {self.n}")
        if not np.all(np.isfinite(q)):
            raise Refused(f"{verb} refused: non-finite values {q.tolist()}")
        return q

    def _within_limits(self, verb: str, q: np.ndarray) -> None:
        lo, hi = self.limits.T
        bad = [
            f"{n} = {x:.4g} outside [{a:.4g}, {b:.4g}]"
            for n, x, a, b in zip(self.robot.joint_names, q, lo, hi, strict=True)
            if not a <= x <= b
        ]
        if bad:
            raise Refused(f"{verb} refused: {'; '.join(bad)}")

    def servo_jp(self, q, v=None) -> None:
        """Joint setpoint q (n,) [rad], optional velocity feed-forward v (n,) [rad/s]."""
        self._require("servo_jp", motion=True)
        q = self._joints("servo_jp", q, self._jaw_held())
        self._within_limits("servo_jp", q)
        v = np.zeros(self.n) if v is None or not len(v) else self._joints("servo_jp velocity", v)
        self._end_move(reached=False)
        self.mode, self.q_d, self.v_d, self.twist = Mode.POSITION, q, v, None

    def servo_jr(self, dq) -> None:
        """Relative joint setpoint dq (n,) [rad]: added to the current setpoint (the measured
        joints when the arm tracks none), as the dVRK's servo_jr."""
        self._require("servo_jr", motion=True)
        q = self._relative("servo_jr", dq)
        self._end_move(reached=False)
        self.mode, self.q_d, self.v_d, self.twist = Mode.POSITION, q, np.zeros(self.n), None

    def _relative(self, verb: str, dq) -> np.ndarray:
        """The setpoint plus dq, refused (naming the joints) outside the limits."""
        dq = self._joints(verb, dq)
        base = self.q_d if self.mode in (Mode.POSITION, Mode.MOVE) else self.q
        if self.move is not None and verb == "move_jr":  # the dVRK: added to the running goal
            base = self.move.q0 + self.move.delta
        q = base + dq
        self._within_limits(verb, q)
        return q

    def trajectory_j_set_ratio(self, ratio: float) -> None:
        """The fraction (0, 1] of move_velocity and move_acceleration the next moves use."""
        r = float(ratio)
        if not (math.isfinite(r) and 0.0 < r <= 1.0):
            raise Refused(f"trajectory_j/set_ratio refused: data {ratio!r} outside (0, 1]")
        self.velocity_ratio = self.acceleration_ratio = r
        self.outbox.append(("ratio", self.ratio))

    @property
    def ratio(self) -> float:
        """trajectory_j/ratio: 0 when the parameters set the two apart, as the dVRK's."""
        return self.velocity_ratio if self.velocity_ratio == self.acceleration_ratio else 0.0

    def servo_jv(self, v) -> None:
        """Joint velocity (n,) [rad/s]: the setpoint integrates it (within the limits)."""
        self._require("servo_jv", motion=True)
        v = self._joints("servo_jv", v)
        self._end_move(reached=False)
        if self.mode is not Mode.POSITION:
            self.q_d = self.q.copy()
        self.mode, self.v_d, self.twist = Mode.POSITION, v, None

    def servo_jf(self, tau) -> None:
        """Joint efforts (n,) [N m], validated by the caller (clamped by the world)."""
        self._require("servo_jf", motion=False)
        self._end_move(reached=False)
        self.mode, self.tau_cmd = Mode.EFFORT, np.asarray(tau, dtype=float)

    def servo_cp(self, T_d) -> None:
        """Tip pose (4, 4): inverse kinematics from the current setpoint, then tracked."""
        self._require("servo_cp", motion=True)
        q = self._solve("servo_cp", T_d)
        self._end_move(reached=False, keep_jaw=True)
        self.mode, self.q_d, self.v_d, self.twist = Mode.POSITION, q, np.zeros(self.n), None
        if self.jaw is not None and self.jaw.goal is not None:
            self.q_d[self.jaw.k] = self.jaw.goal

    def servo_cv(self, twist) -> None:
        """Tip twist (6,) [m/s; rad/s], base axes: integrated through the Jacobian."""
        self._require("servo_cv", motion=True)
        twist = np.asarray(twist, dtype=float)
        if twist.shape != (6,) or not np.all(np.isfinite(twist)):
            raise Refused(f"servo_cv refused: twist must be 6 finite values, got {twist}")
        self._end_move(reached=False, keep_jaw=True)
        if self.mode is not Mode.POSITION:
            self.q_d = self.q.copy()
        self.mode, self.twist = Mode.POSITION, twist

    def servo_cf(self, wrench, *, body: bool) -> None:
        """Tip wrench (6,) [N; N m]: body axes (tip frame; base axes when
        cf_orientation_absolute) or spatial (base axes), at the tip: tau = J^T w."""
        self._require("servo_cf", motion=False)
        wrench = np.asarray(wrench, dtype=float)
        if wrench.shape != (6,) or not np.all(np.isfinite(wrench)):
            raise Refused(f"servo_cf refused: wrench must be 6 finite values, got {wrench}")
        self._end_move(reached=False)
        self.mode, self.wrench, self.wrench_body = Mode.WRENCH, wrench, body

    def servo_ci(self, impedance: ImpedanceGoal) -> None:
        """The dVRK's Cartesian impedance (checked gains) over the gravity compensation."""
        self._require("servo_ci", motion=False)
        self._end_move(reached=False)
        self.mode, self.impedance = Mode.IMPEDANCE, impedance

    def move_jp(self, q) -> None:
        """Joint goal (n,) [rad], interpolated with the velocity and acceleration limits."""
        self._require("move_jp", motion=True)
        q = self._joints("move_jp", q, self._jaw_held())
        self._within_limits("move_jp", q)
        self._check_idle("move_jp")
        self._start_move(q)

    def move_jr(self, dq) -> None:
        """Relative joint goal dq (n,) [rad]: the setpoint plus dq, or, while a move runs, its
        goal plus dq (from where the setpoint is), as the dVRK's move_jr."""
        self._require("move_jr", motion=True)
        q = self._relative("move_jr", dq)
        self.move = None  # a running move is replaced, not interrupted (no goal_reached)
        self._start_move(q)

    def move_cp(self, T_d) -> None:
        """Tip goal (4, 4): its inverse kinematics, then a joint move (as the dVRK does)."""
        self._require("move_cp", motion=True)
        self._check_idle("move_cp")
        self._start_move(self._solve("move_cp", T_d))

    def hold(self) -> None:
        """Stop and hold the current position (ends a move, goal not reached)."""
        self._require("hold", motion=False)
        self._end_move(reached=False)
        self._hold(self.q)

    def free(self) -> None:
        """Gravity compensation only: the arm moves freely."""
        self._require("free", motion=False)
        self._end_move(reached=False)
        self.mode = Mode.FREE

    def lock_orientation(self, R) -> None:
        """MTM: in servo_cf, the wrist holds the tip orientation R (3, 3), base frame."""
        self._require("lock_orientation", motion=False)
        self.locked_orientation = np.array(R, dtype=float)

    def unlock_orientation(self) -> None:
        self.locked_orientation = None

    def _check_idle(self, verb: str) -> None:
        if self.move is not None:
            left = self.move.duration - self.move_t
            raise Refused(f"{verb} refused: a move is running ({left:.2f} s left; hold stops it)")

    def _solve(self, verb: str, T_d) -> np.ndarray:
        T_d = np.asarray(T_d, dtype=float)
        if T_d.shape != (4, 4) or not np.all(np.isfinite(T_d)):
            raise Refused(f"{verb} refused: the pose must be finite")
        try:
            return self._inverse_kinematics(self.robot, T_d, self.q_d)
        except Unreachable as exc:
            raise Refused(f"{verb} refused: {exc}") from None

    def _hold(self, q) -> None:
        self.mode, self.q_d, self.v_d, self.twist = Mode.POSITION, q.copy(), np.zeros(self.n), None

    def _start_move(self, goal: np.ndarray) -> None:
        self._release_jaw()
        start = self.q_d if self.mode in (Mode.POSITION, Mode.MOVE) else self.q
        self.move = JointMove(
            start,
            goal,
            self.move_velocity * self.velocity_ratio,
            self.move_acceleration * self.acceleration_ratio,
        )
        self.move_t, self.mode, self.twist = 0.0, Mode.MOVE, None
        self.is_busy = True
        self.outbox.append(("state", None))

    def _settle(self, q) -> None:
        """A move's time is up: a move ends; homing ends once the joints are at home."""
        if not self.homing:
            self._end_move(reached=True)
            return
        off = float(np.max(np.abs(self.q_d - q)))  # q_d: the goal, once the time is up
        speed = float(np.max(np.abs(self.v)))
        if off <= HOME_TOLERANCE and speed <= HOME_SPEED:
            self._end_move(reached=True)
        elif self.move_t >= self.move.duration + HOME_SETTLE:
            self._fault(
                f"home: unable to reach home position and rest there, still {off:.3f} rad (or m) "
                f"off and moving {speed:.3f} rad/s (or m/s) {HOME_SETTLE:g} s after the move "
                f"(tolerance {HOME_TOLERANCE:g}, at rest below {HOME_SPEED:g})"
            )

    def _end_move(self, *, reached: bool, keep_jaw: bool = False) -> None:
        if not keep_jaw:
            self._release_jaw()
        if self.move is None:
            return
        self.move, self.is_busy = None, False
        if self.homing:
            self.homing = False
            self.is_homed = reached
        else:
            self.outbox.append(("goal_reached", reached))
        self.mode = Mode.POSITION
        self.outbox.append(("state", None))

    # --- one control period -------------------------------------------------------------

    @property
    def effort_driven(self) -> bool:
        """Whether a servo_jf stream drives the arm (lockstep waits for it only then)."""
        return self.state is State.ENABLED and self.mode is Mode.EFFORT

    def update(self, q, v) -> np.ndarray:
        """(n,) joint torques [N m] for one control period at the measured state (q, v)."""
        self.q, self.v = q, v
        mode = self.mode
        if mode is Mode.EFFORT and not self.use_gravity_compensation:
            return self.tau_cmd  # the lockstep hot path
        if mode is Mode.MOVE:
            self.move_t += self.dt
            self.q_d, self.v_d = self.move(self.move_t)
            if self.move_t >= self.move.duration:
                self._settle(q)
        elif mode is Mode.POSITION and self.twist is not None:
            self.v_d = dls(self.robot.jacobian(self.q_d), self.twist)
            self.q_d = np.clip(self.q_d + self.v_d * self.dt, *self.limits.T)
        elif mode is Mode.POSITION and self.v_d.any():  # servo_jv
            self.q_d = np.clip(self.q_d + self.v_d * self.dt, *self.limits.T)
        jaw = self.jaw
        if mode is Mode.POSITION and jaw is not None and (jaw.moving or jaw.effort is not None):
            self._jaw_period(q, v)
        if mode is Mode.BRAKE:
            return self.p * (self.q_brake - q) - self.d * v + self.robot.gravity(q)
        if mode in (Mode.POSITION, Mode.MOVE):
            self._check_position(q)
            if self.mode is Mode.BRAKE:  # just faulted
                return self.p * (self.q_brake - q) - self.d * v + self.robot.gravity(q)
            tau = self.p * (self.q_d - q) + self.d * (self.v_d - v) + self.robot.gravity(q)
            if jaw is not None and jaw.effort is not None:
                tau[jaw.k] += jaw.effort
            return tau
        if mode is Mode.IMPEDANCE:
            w = self.impedance.wrench(self.robot.forward_kinematics(q), self.robot.jacobian(q) @ v)
            tau = wrench_torque(self.robot, q, v, w, False, self.locked_orientation)
            return tau + self.robot.gravity(q)
        if mode is Mode.WRENCH:
            body = self.wrench_body and not self.cf_orientation_absolute
            tau = wrench_torque(self.robot, q, v, self.wrench, body, self.locked_orientation)
        else:
            tau = np.zeros(self.n)
        if mode is Mode.EFFORT:
            tau = self.tau_cmd.copy()
        if mode is Mode.FREE or self.use_gravity_compensation:
            tau += self.robot.gravity(q)
        return tau

    def _check_position(self, q) -> None:
        error = np.abs(self.q_d - q)
        if self.jaw is not None:  # a closed jaw squeezes against its stop: no tracking error
            k = self.jaw.k
            error[k] = abs(self.jaw.tracked(self.q_d[k]) - q[k])
        lo, hi = self.limits.T
        outside = (q < lo - LIMIT_MARGIN) | (q > hi + LIMIT_MARGIN)
        jaw = self.jaw  # a jaw/servo_jf, or a squeeze, holds on at its stop (effort modes do)
        if jaw is not None and (jaw.effort is not None or self.q_d[jaw.k] < jaw.lo):
            outside[jaw.k] = False
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            self._fault(f"joint {self.robot.joint_names[k]} at {q[k]:.4g} beyond its limits")
        elif error.max() > self.tracking_limit:
            worst = int(np.argmax(error))
            self._fault(
                f"tracking error of {self.robot.joint_names[worst]}: {error[worst]:.3g} "
                f"(limit {self.tracking_limit:g})"
            )

    # --- what the arm tracks ------------------------------------------------------------

    def setpoint_js(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(q_d, v_d) the arm tracks in its position modes; None when effort-driven."""
        if self.mode in (Mode.POSITION, Mode.MOVE):
            return self.q_d.copy(), self.v_d.copy()
        if self.mode is Mode.BRAKE:
            return self.q_brake.copy(), np.zeros(self.n)
        return None


__all__ = ["Arm", "Mode", "Refused", "State", "default_gains"]
