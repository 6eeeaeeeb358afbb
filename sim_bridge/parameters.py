"""The simulator's parameters, declared once: the node declares and validates them from
`PARAMETERS`, and `dvrk-sim --help` / `--params-template` print them from it.

Each entry: (name, type, default, unit, bounds, read_only, description). `type` is one of
"string", "bool", "double", "double_array", "string_array"; bounds are "> 0", ">= 0" or
"(0, 1]" for doubles, a tuple of choices for strings, the group size (an int) or None for
arrays; numbers given as integers are accepted where doubles are expected.
"""

from __future__ import annotations

import array
import math
from typing import NamedTuple

import numpy as np

MODES = ("realtime", "lockstep")


class Parameter(NamedTuple):
    name: str
    type: str
    default: object
    unit: str
    bounds: object
    read_only: bool
    description: str


POSITIVE = "> 0"
RATIO = "(0, 1]"
NON_NEGATIVE = ">= 0"
_BOUND_OK = {POSITIVE: lambda x: x > 0, RATIO: lambda x: 0 < x <= 1, NON_NEGATIVE: lambda x: x >= 0}

PARAMETERS = (
    Parameter("robot", "string", "mtm", "", None, True, "mtm, kuka or a path to an ADF file"),
    Parameter("arm", "string", "", "", None, True, "topic namespace; empty: MTMR / KUKA"),
    Parameter("physics_dt", "double", 0.001, "s", POSITIVE, True, "MuJoCo time step"),
    Parameter(
        "control_period",
        "double",
        0.001,
        "s",
        POSITIVE,
        True,
        "time one control step advances (a whole multiple of physics_dt)",
    ),
    Parameter(
        "mode",
        "string",
        "realtime",
        "",
        MODES,
        True,
        "realtime: paced by the wall clock; lockstep: stepped by the servo_jf answers",
    ),
    Parameter(
        "real_time_factor", "double", 1.0, "", POSITIVE, True, "simulated s per wall s (pacing)"
    ),
    Parameter(
        "watchdog_timeout",
        "double",
        0.030,
        "s",
        POSITIVE,
        True,
        "zero effort after this long (simulated) without a valid servo_jf",
    ),
    Parameter(
        "lockstep_timeout",
        "double",
        1.0,
        "s",
        POSITIVE,
        True,
        "lockstep: wall time to wait for an answer before stepping on with zero effort",
    ),
    Parameter(
        "interfaces",
        "string_array",
        ["crtk"],
        "",
        None,
        True,
        "interface adapters (sim_bridge.adapters); crtk is always on",
    ),
    Parameter(
        "start_enabled",
        "bool",
        False,
        "",
        None,
        True,
        "start (and reset) ENABLED, homed and effort-driven (scenarios); else DISABLED",
    ),
    Parameter(
        "home_joint_positions",
        "double_array",
        None,
        "rad",
        None,
        True,
        "the pose `home` drives to; empty: the description's home",
    ),
    Parameter(
        "servo_p",
        "double_array",
        None,
        "N m/rad",
        None,
        True,
        "joint PID proportional gains; empty: the dVRK's (MTM) or 8 Hz critically damped",
    ),
    Parameter(
        "servo_d",
        "double_array",
        None,
        "N m s/rad",
        None,
        True,
        "joint PID derivative gains; empty: as servo_p",
    ),
    Parameter("move_velocity", "double", 1.0, "rad/s", POSITIVE, True, "move_* joint speed"),
    Parameter(
        "move_acceleration", "double", 2.0, "rad/s^2", POSITIVE, True, "move_* joint acceleration"
    ),
    Parameter(
        "move_velocity_ratio", "double", 1.0, "", RATIO, False, "fraction of move_velocity used"
    ),
    Parameter(
        "move_acceleration_ratio",
        "double",
        1.0,
        "",
        RATIO,
        False,
        "fraction of move_acceleration used",
    ),
    Parameter(
        "tracking_error_limit",
        "double",
        0.3,
        "rad",
        POSITIVE,
        True,
        "position modes: a joint this far from its setpoint faults the arm",
    ),
    Parameter(
        "state_rate",
        "double",
        0.0,
        "Hz",
        NON_NEGATIVE,
        True,
        "state topics' rate; 0: every control period (lockstep with servo_jf: always)",
    ),
    Parameter("scene", "string", "", "", None, True, "scene YAML file (objects: boxes)"),
    Parameter("record", "string", "", "", None, True, "MCAP bag path of the sim's own traffic"),
    Parameter(
        "record_topics",
        "string_array",
        [""],
        "",
        None,
        True,
        "more topics to record, 'topic' or 'topic:pkg/msg/Type'",
    ),
    Parameter(
        "initial_joint_positions",
        "double_array",
        None,
        "rad",
        None,
        True,
        "start (and reset) pose in joint order; empty: the description's home",
    ),
    Parameter(
        "wrench_schedule",
        "double_array",
        None,
        "s, N, N m",
        7,
        True,
        "pushes at the tip, 7 numbers each: t, fx, fy, fz, tx, ty, tz (base frame)",
    ),
)

BY_NAME = {p.name: p for p in PARAMETERS}


def _number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def check(spec: Parameter, value):
    """The value of `spec` as the simulator uses it; ValueError naming the parameter."""
    if spec.type == "double":
        if not (_number(value) and math.isfinite(value)):
            raise ValueError(f"parameter {spec.name} must be a finite number, got {value!r}")
        value = float(value)
        if spec.bounds and not _BOUND_OK[spec.bounds](value):
            raise ValueError(f"parameter {spec.name} must be {spec.bounds}, got {value}")
        return value
    if spec.type == "double_array":
        return _check_array(spec, value)
    if spec.type == "string_array":
        return [t for t in (value or []) if t]
    if spec.type == "string" and isinstance(spec.bounds, tuple) and value not in spec.bounds:
        raise ValueError(f"parameter {spec.name} must be one of {spec.bounds}, got '{value}'")
    return value


def _check_array(spec: Parameter, raw) -> list[float]:
    if raw is None or (isinstance(raw, str) and not raw):
        return []
    if not (
        isinstance(raw, list | tuple | array.array)
        and all(_number(x) and math.isfinite(x) for x in raw)
    ):
        raise ValueError(
            f"parameter {spec.name} must be an array of finite numbers [{spec.unit}], got {raw!r}"
        )
    values = [float(x) for x in raw]
    if isinstance(spec.bounds, int) and len(values) % spec.bounds:
        raise ValueError(
            f"parameter {spec.name} must be finite numbers, {spec.bounds} per push "
            f"({spec.description}), got {values!r}"
        )
    return values


def declare(node) -> dict:
    """Declare every parameter on `node`; {name: checked value}. ValueError on bad input."""
    from rcl_interfaces.msg import ParameterDescriptor

    values = {}
    for spec in PARAMETERS:
        descriptor = ParameterDescriptor(
            description=f"{spec.description} [{spec.unit}]" if spec.unit else spec.description,
            read_only=spec.read_only,
            # Arrays: [0, 1] (integers) is as good as [0.0, 1.0]; an empty one has no type.
            dynamic_typing=spec.type == "double_array",
        )
        raw = node.declare_parameter(spec.name, spec.default, descriptor).value
        values[spec.name] = check(spec, raw)
    schedule = values["wrench_schedule"]
    values["wrench_schedule"] = [
        (round(schedule[k] * 1e9), np.array(schedule[k + 1 : k + 7], dtype=float))
        for k in range(0, len(schedule), 7)
    ]
    return values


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
    )
    apply_dynamic(arm, p)
    arm.reset(world.initial_joint_positions)
    return arm


DYNAMIC = {"move_velocity_ratio": "velocity_ratio", "move_acceleration_ratio": "acceleration_ratio"}


def apply_dynamic(arm, values: dict) -> None:
    """Set the parameters that may change at run time (all or none); ValueError if bad."""
    checked = {n: check(BY_NAME[n], v) for n, v in values.items() if n in DYNAMIC}
    for name, value in checked.items():
        setattr(arm, DYNAMIC[name], value)


def _shown(value) -> str:
    if value is None:
        return "[]"
    if isinstance(value, str):
        return repr(value)
    return str(value).lower() if isinstance(value, bool) else str(value)


def table() -> str:
    """The parameter table as plain text (for --help)."""
    rows = [("name", "type", "default", "unit", "description")]
    for p in PARAMETERS:
        rows.append((p.name, p.type, _shown(p.default), p.unit, p.description))
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    return "\n".join(
        "  " + "  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4]
        for r in rows
    )


def template() -> str:
    """A ROS 2 parameters file with every default and its description (--params-template)."""
    lines = ["dvrk_sim:", "  ros__parameters:"]
    for p in PARAMETERS:
        unit = f" [{p.unit}]" if p.unit else ""
        lines.append(f"    # {p.description}{unit}{' (read-only)' if p.read_only else ''}")
        value = p.default
        if value is None or value == [""]:
            # An empty list has no type in a parameters file: left out, as its default.
            lines.append(f"    # {p.name}: []")
            continue
        if isinstance(value, str):
            value = f"'{value}'"
        else:
            value = _shown(value)
        lines.append(f"    {p.name}: {value}")
    return "\n".join(lines) + "\n"
