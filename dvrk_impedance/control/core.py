"""The controller's pure core: parameters in, joint torques out, no ROS.

`Controller` holds the laws (`dvrk_impedance.control.laws`, `.impedance`), the Cartesian
target and the safety stage; `configure()` applies a set of parameter changes atomically (all
or none), checked against the one parameter table (`dvrk_impedance.control.parameters`, whose
`rebuilds` says what a change rebuilds), and `update()` runs one control cycle.
"""

from __future__ import annotations

import numpy as np

from dvrk_impedance.control import trajectory
from dvrk_impedance.control.impedance import CartesianImpedance
from dvrk_impedance.control.laws import ComputedTorque, GravityCompensation, JointPD, PDBaseline
from dvrk_impedance.control.parameters import (
    GAINS,
    LAWS,
    MODE,
    MODES,
    PARAMETERS,
    SPECS,
    TRAJECTORIES,
    TRAJECTORY,
    robot_key,
)
from dvrk_impedance.control.targets import CartesianTarget, JointTarget, Waypoints
from dvrk_impedance.parameter_spec import check_all
from dvrk_impedance.parameter_spec import defaults as spec_defaults

JOINT_GAINS = {  # joint_pd: the dVRK's PID gains; computed_torque: 20 rad/s, critical
    "joint_pd": {
        "mtm": (
            [100.0, 80.0, 80.0, 3.0, 1.0, 0.4, 0.15],
            [10.0, 5.0, 5.0, 0.35, 0.028, 0.015, 0.005],
        ),
        "kuka": (
            [800.0, 800.0, 500.0, 500.0, 200.0, 100.0, 50.0],
            [40.0, 40.0, 25.0, 25.0, 10.0, 5.0, 2.0],
        ),
    },
    "computed_torque": {"*": (400.0, 40.0)},
}


def default_parameters(robot: str = "mtm") -> dict:
    """Parameter name -> default for this robot."""
    values = spec_defaults(PARAMETERS, robot_key(robot))
    values["robot"] = robot
    return values


class Controller:
    """One arm's control: the active law, the target and the limits.

    robot: dvrk_impedance.model.robot.Robot; params: values for (a subset of) PARAMETERS;
    dt: nominal control period [s] (the node passes the measured one each cycle).
    """

    def __init__(self, robot, params: dict | None = None, *, dt: float = 1e-3):
        self.robot = robot
        self.n = robot.nv
        self.dt = dt
        values = default_parameters(str((params or {}).get("robot", "mtm")))
        values.update(params or {})
        self.params = {}
        self.laws = {}
        self.target_generator = None
        self.waypoints: Waypoints | None = None  # the target's waypoints, see targets
        self.t0 = None  # time of the trajectory's start [s]
        self.joint_hold = None
        self.tau = np.zeros(self.n)
        self._target = None
        self._F_ext = None
        self._servo_cf = None  # (6,) spatial wrench added at the tip (servo_cf), or None
        self._periods = None  # the compiled core's twin (engine "compiled"), see control.compiled
        if values.get("engine", "compiled") == "compiled":
            from dvrk_impedance.control.compiled import CompiledPeriods

            self._periods = CompiledPeriods(robot)
        self.configure(values, initial=True)

    @property
    def engine(self) -> str:
        """Where the periods run: "compiled" (the C++ core) or "python" (the reference)."""
        return "python" if self._periods is None else "compiled"

    @property
    def compiled_core(self):
        """The compiled controller (`_compiled.Controller`) the periods run in, or None: for
        loops that run whole periods in the core (the in-process engine)."""
        return None if self._periods is None else self._periods.core

    @property
    def target_pose(self) -> np.ndarray:
        """oMd (4, 4) of the last period's target, base frame: what a node publishes as the
        setpoint each period, without building the whole target."""
        if self._periods is None:
            return self._target.oMd
        return self._periods.core.oMd

    @property
    def target(self) -> CartesianTarget | None:
        """The last period's target (base frame), None before the first period."""
        if self._periods is None:
            return self._target
        target = self._periods.target()
        return None if target is None else CartesianTarget(*target)

    # --- configuration --------------------------------------------------------------------

    def _joint_gains(self, mode, values):
        """(stiffness, damping) of a joint law: the parameters, or the robot's defaults."""
        Kp, Kd = values["joint_stiffness"], values["joint_damping"]
        table = JOINT_GAINS[mode]
        default = table.get(robot_key(str(values["robot"])), table.get("*", (50.0, 5.0)))
        return (Kp if len(Kp) else default[0]), (Kd if len(Kd) else default[1])

    @staticmethod
    def _impedance_gains(v):
        damping = list(v["damping"]) or None
        return dict(
            stiffness=v["stiffness"],
            damping=damping,
            damping_ratio=None if damping else v["damping_ratio"],
            inertia=list(v["inertia"]) or None,
            nullspace_stiffness=v["nullspace_stiffness"],
            nullspace_damping=v["nullspace_damping"],
            stiffness_negative=list(v["stiffness_negative"]) or None,
            damping_negative=list(v["damping_negative"]) or None,
        )

    def _build_laws(self, v):
        common = dict(
            dt=self.dt,
            max_torque_rate=v["max_torque_rate"] or None,
            gain_time_constant=v["gain_time_constant"],
            use_gravity_compensation=bool(v["use_gravity_compensation"]),
        )
        return {
            "gravity": GravityCompensation(
                self.robot, dt=self.dt, max_torque_rate=common["max_torque_rate"]
            ),
            "joint_pd": JointPD(self.robot, *self._joint_gains("joint_pd", v), **common),
            "computed_torque": ComputedTorque(
                self.robot, *self._joint_gains("computed_torque", v), **common
            ),
            "impedance": CartesianImpedance(
                self.robot,
                **self._impedance_gains(v),
                use_feedforward=bool(v["use_feedforward"]),
                damping_design=v["damping_design"],
                **common,
            ),
            "pd_baseline": PDBaseline(
                self.robot, v["baseline_stiffness"], v["baseline_damping"], **common
            ),
        }

    def _set_gains(self, v):
        """Send (validated) gains to the live laws, through their filters."""
        self.laws["impedance"].set_gains(**self._impedance_gains(v))
        self.laws["pd_baseline"].set_gains(
            stiffness=v["baseline_stiffness"], damping=v["baseline_damping"]
        )
        for mode in ("joint_pd", "computed_torque"):
            Kp, Kd = self._joint_gains(mode, v)
            self.laws[mode].set_gains(stiffness=Kp, damping=Kd)

    def configure(self, changes: dict, *, initial: bool = False) -> None:
        """Apply parameter changes atomically: on ValueError nothing changed.

        Each value is checked once, against its entry in PARAMETERS (type, length, bounds);
        what the change then does follows the entry's `rebuilds`: LAWS rebuilds the laws
        (they start from the last torque through the rate limiter), GAINS goes through the
        live laws' first-order filters (no torque jump), MODE switches the law (from the last
        torque), TRAJECTORY restarts the target from the current one at the next cycle.
        """
        for name in changes:
            spec = SPECS.get(name)
            if spec is None:
                raise ValueError(f"{name}: no such parameter")
            if spec.read_only and not initial and changes[name] != self.params.get(name):
                raise ValueError(f"{name}: read-only (set it at start-up)")
        checked = check_all(PARAMETERS, changes, {"joints": self.n})
        values = {**self.params, **checked}
        if len(values["waypoints"]) % 3:
            raise ValueError(
                f"waypoints: expected [dx, dy, dz] triples [m], got {len(values['waypoints'])} "
                "values"
            )
        if self._periods is not None and not initial:
            self._periods.pull(self)  # the filters and limiter as the compiled periods left them
        changed = {k for k in checked if initial or checked[k] != self.params.get(k)}
        kinds = {SPECS[k].rebuilds for k in changed}
        if initial or LAWS in kinds:
            laws = self._build_laws(values)  # nothing live is touched until all are built
            if not initial:
                for law in laws.values():
                    law.reset(self.tau.copy())
            self.laws = laws
        elif GAINS in kinds:
            self._set_gains(values)
        old_mode = self.params.get("mode")
        self.params = values
        if MODE in kinds and not initial and values["mode"] != old_mode:
            self.laws[values["mode"]].reset(self.tau.copy())
            self.joint_hold = None
        if initial or TRAJECTORY in kinds:
            self.target_generator = None  # rebuilt from the current target at the next cycle
            self.waypoints = self._make_waypoints()
        if self._periods is not None:
            if initial or TRAJECTORY in kinds:
                self._make_trajectory(np.eye(4))  # refused here, not in a compiled period
            self._periods.push(
                self,
                restart_trajectory=initial or TRAJECTORY in kinds,
                reset_joint_hold=MODE in kinds and not initial,
            )

    # --- targets --------------------------------------------------------------------------

    def _make_waypoints(self) -> Waypoints | None:
        v = self.params
        if not v["waypoints"]:
            return None
        return Waypoints(
            v["waypoints"], v["waypoint_band"], v["waypoint_loops"], v["waypoint_delay"]
        )

    def _make_trajectory(self, oMstart):
        v = self.params
        kind = v["trajectory"]
        if kind == "line":
            return trajectory.Line(
                oMstart, v["trajectory_direction"], v["trajectory_extent"], v["trajectory_speed"],
                v["trajectory_loops"], v["trajectory_acceleration"],
            )  # fmt: skip
        if kind == "circle":
            return trajectory.Circle.through(
                oMstart, v["trajectory_radius"], v["trajectory_normal"], v["trajectory_speed"],
                v["trajectory_loops"], v["trajectory_acceleration"],
            )  # fmt: skip
        return trajectory.Hold(oMstart)

    def servo_cp(self, oMd) -> None:
        """Hold a new desired pose (4,4) in the base frame, as the dVRK's servo_cp."""
        oMd = np.asarray(oMd, dtype=float)
        if oMd.shape != (4, 4) or not np.all(np.isfinite(oMd)):
            raise ValueError(f"servo_cp: expected a finite (4, 4) pose, got {oMd!r}")
        self.target_generator = trajectory.Hold(oMd)
        self.t0 = None
        if self._periods is not None:
            self._periods.servo_cp(oMd)

    def restart_target(self) -> None:
        """Start the trajectory again from the next measured pose (e.g. the arm's clock went
        back: a simulator reset)."""
        self._target = None
        self.target_generator = None
        self.waypoints = self._make_waypoints()
        if self._periods is not None:
            self._periods.restart_target()

    def set_measured_wrench(self, wrench) -> None:
        """Latest measured wrench (6,) [N; N m] at the tip in the base frame. The simulator
        reports the contact force the robot exerts; the law wants the one it receives."""
        self._F_ext = -np.asarray(wrench, dtype=float)
        if self._periods is not None:
            self._periods.set_measured_wrench(self._F_ext)

    def servo_cf(self, wrench) -> None:
        """Add a wrench (6,) [N; N m], base axes at the tip, to every cycle's torque
        (tau += J^T w) until replaced, as the dVRK's spatial/servo_cf on top of the arm's own
        law: the teleoperation's force feedback reaches the operator's hand this way while
        the impedance law keeps running. A zero wrench clears it; ValueError if malformed."""
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"servo_cf: expected 6 finite values [N; N m], got {w.tolist()}")
        self._servo_cf = w.copy() if w.any() else None
        if self._periods is not None:
            self._periods.servo_cf(self._servo_cf)

    # --- one cycle ------------------------------------------------------------------------

    def update(self, t: float, q, v, *, dt: float | None = None) -> np.ndarray:
        """Torque (n,) [N m] for the state at time t [s] (q (n,) [rad], v (n,) [rad/s])."""
        if self._periods is not None:  # the binding converts q and v (float64, (n,))
            self.tau = tau = self._periods.update(t, q, v, self.dt if dt is None else dt)
            if self.waypoints is not None:
                self._advance_waypoints(t, self._periods.core.data.oMee)
            return tau
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        dt = self.dt if dt is None else dt
        mode = self.params["mode"]
        law = self.laws[mode]
        terms = self.robot.compute(q, v)
        if self.target_generator is None:
            start = self._target.oMd if self._target is not None else terms.oMee.copy()
            self.target_generator = self._make_trajectory(start)
            self.t0 = t
        if self.t0 is None:
            self.t0 = t
        self._target = self.target_generator(t - self.t0 - self.params["trajectory_delay"])
        if mode == "gravity":
            tau = law.torque(q, v, dt=dt, terms=terms)
        elif mode in ("joint_pd", "computed_torque"):
            if self.joint_hold is None:
                self.joint_hold = JointTarget(q.copy())
            tau = law.torque(q, v, self.joint_hold, dt=dt, terms=terms)
        else:
            F_ext = self._F_ext if self.params["use_measured_wrench"] else None
            tau = law.torque(q, v, self._target, F_ext, dt=dt, terms=terms)
        if self._servo_cf is not None:
            tau = tau + terms.J.T @ self._servo_cf
        self.tau = tau
        if self.waypoints is not None:
            self._advance_waypoints(t, terms.oMee)
        return tau

    def _advance_waypoints(self, t: float, oMtip: np.ndarray) -> None:
        """After the period: the tip of the state just answered may turn the target (held
        from the next period on)."""
        oMd = self.waypoints.advance(t, oMtip)
        if oMd is not None:
            self.servo_cp(oMd)


__all__ = [
    "PARAMETERS",
    "SPECS",
    "MODES",
    "TRAJECTORIES",
    "CartesianTarget",
    "Controller",
    "default_parameters",
    "robot_key",
]
