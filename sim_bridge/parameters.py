"""The simulator's parameters: one table (`PARAMETERS`) of `dvrk_impedance.parameter_spec.Spec`,
from which the node declares and validates them and `dvrk-sim --help` / `--params-template`
print them. Only the move ratios may change at run time.
"""

from __future__ import annotations

import numpy as np

from dvrk_impedance.control.parameters import ENGINES
from dvrk_impedance.parameter_spec import REALTIME_PRIORITY, Spec, Type

MODES = ("realtime", "lockstep")
PUSH = 7  # wrench_schedule values per push: t, fx, fy, fz, tx, ty, tz


def _ro(*args, **kw) -> Spec:
    return Spec(*args, read_only=True, **kw)


def _positive(name, default, description, unit="", maximum=None, **kw) -> Spec:
    return _ro(name, Type.DOUBLE, default, description, unit, 0.0, maximum,
               exclusive_minimum=True, **kw)  # fmt: skip


def _ratio(name, description) -> Spec:
    return Spec(name, Type.DOUBLE, 1.0, description, "", 0.0, 1.0, exclusive_minimum=True)


# fmt: off
PARAMETERS = (
    _ro("robot", Type.STRING, "mtm", "mtm, kuka or a path to an ADF file"),
    _ro("overlay", Type.STRING, "",
        "the simulated arm's calibration: an inertial overlay YAML (its masses and centres of "
        "mass in the physics: a 'true' arm) or a dVRK gc-MTMx.json (the arm's own gravity "
        "compensation only); empty: the description as it is"),
    _ro("arm", Type.STRING, "", "topic namespace; empty: MTMR / KUKA"),
    _positive("physics_dt", 0.001, "MuJoCo time step", "s", 0.1),
    _positive("control_period", 0.001,
              "time one control step advances (a whole multiple of physics_dt)", "s", 1.0),
    _ro("mode", Type.STRING, "realtime",
        "realtime: paced by the wall clock; lockstep: stepped by the servo_jf answers",
        choices=MODES),
    _positive("real_time_factor", 1.0, "simulated s per wall s (pacing)", "", 1000.0),
    _positive("watchdog_timeout", 0.030,
              "zero effort after this long (simulated) without a valid servo_jf", "s", 10.0),
    _positive("lockstep_timeout", 1.0,
              "lockstep: wall time to wait for an answer before stepping on with zero effort",
              "s", 3600.0),
    _ro("interfaces", Type.STRING_ARRAY, ["crtk"],
        "interface adapters (sim_bridge.adapters): crtk (always on), ambf"),
    _ro("ambf_namespace", Type.STRING, "/ambf/env/",
        "AMBF interface: topic namespace of the bodies and the World"),
    _ro("engine", Type.STRING, "compiled",
        "where the world's step, the servo_jf reading and the arm's inverse kinematics "
        "(servo_cp, move_cp) run: compiled (the C++ core) or python (the reference)",
        choices=ENGINES),
    _ro("start_enabled", Type.BOOL, False,
        "start (and reset) ENABLED, homed and effort-driven (scenarios); else DISABLED"),
    _ro("home_joint_positions", Type.DOUBLE_ARRAY, [],
        "the pose `home` drives to; empty: the description's home", "rad"),
    _ro("servo_p", Type.DOUBLE_ARRAY, [],
        "joint PID proportional gains; empty: the dVRK's (MTM) or 8 Hz critically damped",
        "N m/rad", minimum=0.0),
    _ro("servo_d", Type.DOUBLE_ARRAY, [], "joint PID derivative gains; empty: as servo_p",
        "N m s/rad", minimum=0.0),
    _positive("move_velocity", 1.0, "move_* joint speed", "rad/s", 100.0),
    _positive("move_acceleration", 2.0, "move_* joint acceleration", "rad/s^2", 1000.0),
    _ratio("move_velocity_ratio",
           "fraction of move_velocity used (trajectory_j/set_ratio sets both ratios)"),
    _ratio("move_acceleration_ratio", "fraction of move_acceleration used"),
    _positive("tracking_error_limit", 0.3,
              "position modes: a joint this far from its setpoint faults the arm", "rad", 10.0),
    _ro("state_rate", Type.DOUBLE, 0.0,
        "state topics' rate; 0: every control period (lockstep with servo_jf: always)", "Hz",
        0.0, 100_000.0),
    REALTIME_PRIORITY,
    _ro("scene", Type.STRING, "", "scene YAML file (objects: boxes)"),
    _ro("record", Type.STRING, "", "MCAP bag path of the sim's own traffic"),
    _ro("record_topics", Type.STRING_ARRAY, [],
        "more topics to record, 'topic' or 'topic:pkg/msg/Type'"),
    _ro("initial_joint_positions", Type.DOUBLE_ARRAY, [],
        "start (and reset) pose in joint order; empty: the description's home", "rad"),
    _positive("max_applied_force", 1000.0,
              "largest force of a push (sim/applied_wrench, wrench_schedule, an AMBF body "
              "wrench); beyond it the push is refused", "N", 1e6),
    _positive("max_applied_torque", 100.0, "largest torque of a push, as max_applied_force",
              "N m", 1e5),
    _ro("wrench_schedule", Type.DOUBLE_ARRAY, [],
        f"pushes at the tip, {PUSH} numbers each: t, fx, fy, fz, tx, ty, tz (base frame)",
        "s, N, N m"),
)
# fmt: on

BY_NAME = {p.name: p for p in PARAMETERS}


def declare(node) -> dict:
    """Declare every parameter on `node`; {name: checked value}. ValueError naming a bad one."""
    from dvrk_impedance.ros.declare import declare as declare_specs

    values = declare_specs(node, PARAMETERS)
    for spec in PARAMETERS:
        values[spec.name] = spec.check(values[spec.name])
    values["record_topics"] = [t for t in values["record_topics"] if t]
    schedule = values["wrench_schedule"]
    if len(schedule) % PUSH:
        raise ValueError(
            f"wrench_schedule: expected {PUSH} numbers per push (t, fx, fy, fz, tx, ty, tz), "
            f"got {len(schedule)}: {schedule!r}"
        )
    values["wrench_schedule"] = [
        (round(schedule[k] * 1e9), np.array(schedule[k + 1 : k + PUSH], dtype=float))
        for k in range(0, len(schedule), PUSH)
    ]
    limits = values["max_applied_force"], values["max_applied_torque"]
    for k, (_, wrench) in enumerate(values["wrench_schedule"]):
        check_push(wrench, *limits, f"wrench_schedule: push #{k + 1}")
    return values


def check_push(wrench: np.ndarray, force_limit: float, torque_limit: float, field: str) -> None:
    """Refuse a push (6,) [N; N m] whose force or torque is beyond its limit [N, N m]
    (max_applied_force, max_applied_torque): such a push makes the physics unstable.
    Raises CommandError (a ValueError) naming `field`."""
    from sim_bridge.world import CommandError

    for part, size, limit, unit, name in (
        ("force", np.linalg.norm(wrench[:3]), force_limit, "N", "max_applied_force"),
        ("torque", np.linalg.norm(wrench[3:]), torque_limit, "N m", "max_applied_torque"),
    ):
        if size > limit:
            raise CommandError(
                f"{field}: {part} of {size:.4g} {unit} beyond the simulator's {name} "
                f"({limit:g} {unit})",
                "bound",
            )


def make_arm(p: dict, world, robot):
    """The arm's own controller (sim_bridge.arm.Arm) from the checked parameters `p`, at the
    world's initial pose; ValueError naming a bad parameter."""
    from sim_bridge.arm import Arm

    home = p["home_joint_positions"] or None
    if home is not None:
        try:
            home = world._check_initial(home)  # the same checks: length, finite, limits
        except ValueError as exc:
            raise ValueError(f"parameter home_joint_positions: {exc}") from None
    for name in ("servo_p", "servo_d"):
        if p[name] and len(p[name]) != world.n:
            raise ValueError(f"parameter {name}: {len(p[name])} gains, expected {world.n}")
    arm = Arm(
        robot,
        control_period=world.control_period,
        home=home,
        p_gains=p["servo_p"] or None,
        d_gains=p["servo_d"] or None,
        move_velocity=p["move_velocity"],
        move_acceleration=p["move_acceleration"],
        tracking_limit=p["tracking_error_limit"],
        start_enabled=p["start_enabled"],
        engine=p["engine"],
    )
    apply_dynamic(arm, p)
    arm.reset(world.initial_joint_positions)
    return arm


DYNAMIC = {"move_velocity_ratio": "velocity_ratio", "move_acceleration_ratio": "acceleration_ratio"}


def apply_dynamic(arm, values: dict) -> None:
    """Set the parameters that may change at run time (all or none); ValueError if bad."""
    checked = {n: BY_NAME[n].check(v) for n, v in values.items() if n in DYNAMIC}
    before = arm.ratio
    for name, value in checked.items():
        setattr(arm, DYNAMIC[name], value)
    if arm.ratio != before:
        arm.outbox.append(("ratio", arm.ratio))  # trajectory_j/ratio follows
