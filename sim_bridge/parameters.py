"""The simulator's parameters, declared once: the node declares and validates them from
`PARAMETERS`, and `dvrk-sim --help` / `--params-template` print them from it.

Each entry: (name, type, default, unit, bounds, read_only, description). `type` is one of
"string", "bool", "double", "double_array"; bounds are (low, high) for doubles (inclusive, None:
open), a tuple of choices for strings, (exact length,) or None for arrays; numbers given as
integers are accepted where doubles are expected.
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


POSITIVE = (0.0, None)  # > 0 (checked strictly below)
RATIO = (0.0, 1.0)  # (0, 1]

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
        low, high = spec.bounds or (None, None)
        if spec.bounds is POSITIVE and not value > 0:
            raise ValueError(f"parameter {spec.name} must be > 0, got {value}")
        if spec.bounds is RATIO and not 0 < value <= 1:
            raise ValueError(f"parameter {spec.name} must be in (0, 1], got {value}")
        if low is not None and value < low or high is not None and value > high:
            raise ValueError(f"parameter {spec.name} must be in [{low}, {high}], got {value}")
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
