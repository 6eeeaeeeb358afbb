"""The controller's pure core: parameters in, joint torques out, no ROS.

`PARAMETERS` is the one table of the controller's parameters (name, default, description,
read-only): the node declares them from it, validation and the README come from it too.
`Controller` holds the laws of `dvrk_impedance.control.laws`, the Cartesian target and the safety
stage; `configure()` applies a set of parameter changes atomically (all or none) and
`update()` runs one control cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dvrk_impedance.control import laws as control
from dvrk_impedance.control import trajectory
from dvrk_impedance.control.laws import CartesianTarget, JointTarget

MODES = ("gravity", "joint_pd", "computed_torque", "impedance", "pd_baseline")
TRAJECTORIES = ("hold", "line", "circle")


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: object
    description: str
    read_only: bool = False


PARAMETERS = (
    ParameterSpec("robot", "mtm", "robot description: mtm, kuka or a path to an ADF file", True),
    ParameterSpec("arm", "", "topic namespace; empty: MTMR for the MTM, KUKA for the KUKA", True),
    ParameterSpec("mode", "gravity", "control law: " + " | ".join(MODES)),
    ParameterSpec(
        "stiffness",
        [200.0, 200.0, 200.0, 0.2, 0.2, 0.2],
        "impedance K (6): [N/m] x3, [N m/rad] x3, base frame",
    ),
    ParameterSpec(
        "damping", [], "impedance D (6): [N s/m] x3, [N m s/rad] x3; empty: from damping_ratio"
    ),
    ParameterSpec(
        "damping_ratio", 1.0, "zeta: D = 2 zeta sqrt(Lambda K), or sqrt(M_d K) with inertia"
    ),
    ParameterSpec(
        "inertia", [], "desired inertia M_d (6): [kg] x3, [kg m^2] x3; empty: M_d = Lambda"
    ),
    ParameterSpec("nullspace_stiffness", 0.0, "posture stiffness for redundant arms [N m/rad]"),
    ParameterSpec("nullspace_damping", 0.0, "posture damping for redundant arms [N m s/rad]"),
    ParameterSpec("use_measured_wrench", False, "feed spatial/measured_cf to the law as F_ext"),
    ParameterSpec(
        "joint_stiffness",
        [],
        "joint_pd [N m/rad] / computed_torque [1/s^2] gains (n); empty: defaults",
    ),
    ParameterSpec(
        "joint_damping",
        [],
        "joint_pd [N m s/rad] / computed_torque [1/s] gains (n); empty: defaults",
    ),
    ParameterSpec(
        "baseline_stiffness",
        [3000.0, 3000.0, 3000.0, 1.0, 1.0, 1.0],
        "pd_baseline Kp (6): [N/m] x3, [N m/rad] x3",
    ),
    ParameterSpec(
        "baseline_damping",
        [60.0, 60.0, 60.0, 0.02, 0.02, 0.02],
        "pd_baseline Kd (6): [N s/m] x3, [N m s/rad] x3",
    ),
    ParameterSpec(
        "use_gravity_compensation",
        True,
        "add g(q); false when the arm adds its own (a dVRK with use_gravity_compensation)",
    ),
    ParameterSpec(
        "damping_design",
        "diagonal",
        "with M_d = Lambda: diagonal (2 zeta sqrt(Lambda_ii K_ii)) or modal (every mode damped)",
    ),
    ParameterSpec(
        "use_feedforward",
        True,
        "impedance: cancel target acceleration and task Coriolis; false: the paper's plain law",
    ),
    ParameterSpec("max_torque_rate", 1000.0, "torque-rate limit per joint [N m/s]; 0: none"),
    ParameterSpec("gain_time_constant", 0.05, "first-order filter on gain changes [s]", True),
    ParameterSpec(
        "trajectory", "hold", "target: " + " | ".join(TRAJECTORIES) + " (from the pose at start)"
    ),
    ParameterSpec("trajectory_direction", [1.0, 0.0, 0.0], "line direction (3), base frame"),
    ParameterSpec("trajectory_extent", 0.1, "line length [m]"),
    ParameterSpec("trajectory_speed", 0.05, "cruise speed [m/s]"),
    ParameterSpec("trajectory_loops", 1, "back-and-forth loops (line) or turns (circle)"),
    ParameterSpec("trajectory_radius", 0.03, "circle radius [m]"),
    ParameterSpec("trajectory_normal", [0.0, 0.0, 1.0], "circle plane normal (3), base frame"),
    ParameterSpec("trajectory_acceleration", 0.5, "peak acceleration of start/stop ramps [m/s^2]"),
    ParameterSpec("trajectory_delay", 0.0, "hold the start pose this long before moving [s]"),
    ParameterSpec(
        "stale_timeout", 0.05, "no measured_js for this long (node clock) stops commanding [s]"
    ),
    ParameterSpec(
        "stale_wall_timeout", 1.0, "same, in wall time, when running on simulated time [s]"
    ),
)
SPECS = {p.name: p for p in PARAMETERS}

# Defaults that depend on the robot (the table's are the MTM's).
ROBOT_DEFAULTS = {
    "kuka": {
        "stiffness": [1500.0, 1500.0, 1500.0, 100.0, 100.0, 100.0],
        "nullspace_stiffness": 20.0,
        "nullspace_damping": 2.0,
        "baseline_stiffness": [20000.0, 20000.0, 20000.0, 500.0, 500.0, 500.0],
        "baseline_damping": [800.0, 800.0, 800.0, 20.0, 20.0, 20.0],
    },
}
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


def robot_key(robot: str) -> str:
    return {"kuka_lbr": "kuka"}.get(robot, robot)


def default_parameters(robot: str = "mtm") -> dict:
    """Parameter name -> default for this robot."""
    values = {p.name: p.default for p in PARAMETERS}
    values["robot"] = robot
    values.update(ROBOT_DEFAULTS.get(robot_key(robot), {}))
    return values


def _number(name, value, *, minimum=0.0, strict=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if integer and int(value) != value:
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    if value < minimum or (strict and value == minimum):
        raise ValueError(f"{name}: expected {'>' if strict else '>='} {minimum}, got {value!r}")
    return int(value) if integer else float(value)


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
        self.t0 = None  # time of the trajectory's start [s]
        self.oMstart = None
        self.joint_hold = None
        self.tau = np.zeros(self.n)
        self.target = None
        self._F_ext = None
        self.configure(values, initial=True)

    # --- configuration --------------------------------------------------------------------

    def _joint_gains(self, mode, values):
        Kp, Kd = values["joint_stiffness"], values["joint_damping"]
        table = JOINT_GAINS[mode]
        default = table.get(robot_key(str(values["robot"])), table.get("*", (50.0, 5.0)))
        return (Kp if len(Kp) else default[0]), (Kd if len(Kd) else default[1])

    def _check(self, values: dict) -> dict:
        """Validate a full parameter set; returns the normalised values or raises ValueError."""
        v = dict(values)
        if v["mode"] not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {v['mode']!r}")
        designs = control.CartesianImpedance.DAMPING_DESIGNS
        if v["damping_design"] not in designs:
            raise ValueError(
                f"damping_design: expected one of {', '.join(designs)}, got {v['damping_design']!r}"
            )
        if v["trajectory"] not in TRAJECTORIES:
            raise ValueError(
                f"trajectory: expected one of {', '.join(TRAJECTORIES)}, got {v['trajectory']!r}"
            )
        for name in (
            "damping_ratio",
            "nullspace_stiffness",
            "nullspace_damping",
            "max_torque_rate",
            "gain_time_constant",
            "trajectory_delay",
            "stale_timeout",
            "stale_wall_timeout",
        ):
            v[name] = _number(name, v[name])  # fmt: skip
        for name in (
            "trajectory_extent",
            "trajectory_speed",
            "trajectory_radius",
            "trajectory_acceleration",
        ):
            v[name] = _number(name, v[name], strict=True)
        v["trajectory_loops"] = _number(
            "trajectory_loops", v["trajectory_loops"], minimum=1, integer=True
        )
        for name in ("trajectory_direction", "trajectory_normal"):
            vec = np.array(v[name], dtype=float) if len(v[name]) == 3 else None
            if vec is None or not np.all(np.isfinite(vec)) or np.linalg.norm(vec) < 1e-9:
                raise ValueError(
                    f"{name}: expected a non-zero finite 3-vector, got {list(v[name])!r}"
                )
        control.validate_gain("stiffness", v["stiffness"], 6)
        if len(v["damping"]):
            control.validate_gain("damping", v["damping"], 6)
        if len(v["inertia"]):
            control.validate_gain("inertia", v["inertia"], 6, positive=True)
        control.validate_gain("baseline_stiffness", v["baseline_stiffness"], 6)
        control.validate_gain("baseline_damping", v["baseline_damping"], 6)
        for mode in ("joint_pd", "computed_torque"):
            Kp, Kd = self._joint_gains(mode, v)
            control.validate_gain("joint_stiffness", Kp, self.n, allow_scalar=True)
            control.validate_gain("joint_damping", Kd, self.n, allow_scalar=True)
        return v

    def _impedance_gains(self, v):
        damping = list(v["damping"])
        return dict(
            K=v["stiffness"],
            D=damping if damping else None,
            zeta=None if damping else v["damping_ratio"],
            M_d=list(v["inertia"]) or None,
            K_null=v["nullspace_stiffness"],
            D_null=v["nullspace_damping"],
        )

    def _build_laws(self, v):
        common = dict(
            dt=self.dt,
            max_torque_rate=v["max_torque_rate"] or None,
            gain_time_constant=v["gain_time_constant"],
        )
        gc = bool(v["use_gravity_compensation"])
        Kp_pd, Kd_pd = self._joint_gains("joint_pd", v)
        Kp_ct, Kd_ct = self._joint_gains("computed_torque", v)
        gains = self._impedance_gains(v)
        return {
            "gravity": control.GravityCompensation(
                self.robot, dt=self.dt, max_torque_rate=common["max_torque_rate"]
            ),
            "joint_pd": control.JointPD(
                self.robot, Kp_pd, Kd_pd, use_gravity_compensation=gc, **common
            ),
            "computed_torque": control.ComputedTorque(
                self.robot, Kp_ct, Kd_ct, use_gravity_compensation=gc, **common
            ),
            "impedance": control.CartesianImpedance(
                self.robot,
                gains.pop("K"),
                **gains,
                use_gravity_compensation=gc,
                use_feedforward=bool(v["use_feedforward"]),
                damping_design=v["damping_design"],
                **common,
            ),
            "pd_baseline": control.PDBaseline(
                self.robot,
                v["baseline_stiffness"],
                v["baseline_damping"],
                use_gravity_compensation=gc,
                **common,
            ),
        }

    def configure(self, changes: dict, *, initial: bool = False) -> None:
        """Apply parameter changes atomically: on ValueError nothing changed.

        Gain changes go through the laws' first-order filters (no torque jump); a new
        mode starts from the last torque through the rate limiter; a new trajectory starts
        from the current target pose at the next cycle.
        """
        for name in changes:
            if name not in SPECS:
                raise ValueError(f"{name}: no such parameter")
            if SPECS[name].read_only and not initial and changes[name] != self.params.get(name):
                raise ValueError(f"{name}: read-only (set it at start-up)")
        values = self._check({**self.params, **changes})
        rebuild = initial or any(
            values[k] != self.params.get(k)
            for k in (
                "max_torque_rate",
                "gain_time_constant",
                "use_gravity_compensation",
                "use_feedforward",
                "damping_design",
            )
        )
        if rebuild:
            laws = self._build_laws(values)  # validates every law's gains
            if not initial:
                for law in laws.values():
                    law.reset(self.tau.copy())
        else:
            laws = self.laws
            # Constructing throw-away laws validates without touching the live ones.
            self._build_laws(values)
            imp = laws["impedance"]
            imp.set_gains(**self._impedance_gains(values))
            laws["pd_baseline"].set_gains(
                Kp=values["baseline_stiffness"], Kd=values["baseline_damping"]
            )
            for mode in ("joint_pd", "computed_torque"):
                Kp, Kd = self._joint_gains(mode, values)
                laws[mode].set_gains(Kp=Kp, Kd=Kd)
        old = self.params
        self.params, self.laws = values, laws
        if values["mode"] != old.get("mode") and not initial:
            self.laws[values["mode"]].reset(self.tau.copy())
            self.joint_hold = None
        trajectory_keys = [k for k in values if k.startswith("trajectory")]
        if initial or any(values[k] != old.get(k) for k in trajectory_keys):
            self.target_generator = None  # rebuilt from the current target at the next cycle

    # --- targets --------------------------------------------------------------------------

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

    def set_measured_wrench(self, wrench) -> None:
        """Latest measured wrench (6,) [N; N m] at the tip in the base frame. The simulator
        reports the contact force the robot exerts; the law wants the one it receives."""
        self._F_ext = -np.asarray(wrench, dtype=float)

    # --- one cycle ------------------------------------------------------------------------

    def update(self, t: float, q, v, *, dt: float | None = None) -> np.ndarray:
        """Torque (n,) [N m] for the state at time t [s] (q (n,) [rad], v (n,) [rad/s])."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        dt = self.dt if dt is None else dt
        mode = self.params["mode"]
        law = self.laws[mode]
        terms = self.robot.compute(q, v)
        if self.target_generator is None:
            start = self.target.oMd if self.target is not None else terms.oMee.copy()
            self.target_generator = self._make_trajectory(start)
            self.t0 = t
        if self.t0 is None:
            self.t0 = t
        self.target = self.target_generator(t - self.t0 - self.params["trajectory_delay"])
        if mode == "gravity":
            tau = law.torque(q, v, dt=dt, terms=terms)
        elif mode in ("joint_pd", "computed_torque"):
            if self.joint_hold is None:
                self.joint_hold = JointTarget(q.copy())
            tau = law.torque(q, v, self.joint_hold, dt=dt, terms=terms)
        else:
            F_ext = self._F_ext if self.params["use_measured_wrench"] else None
            tau = law.torque(q, v, self.target, F_ext, dt=dt, terms=terms)
        self.tau = tau
        return tau


__all__ = [
    "PARAMETERS",
    "MODES",
    "TRAJECTORIES",
    "Controller",
    "ParameterSpec",
    "default_parameters",
    "CartesianTarget",
]
