"""The original work's experiments as scenario files, read and validated. Pure: no ROS.

A scenario (config/scenarios/*.yaml) names the robot, the scene, the controller parameters, a
duration, timed events and a `check` (its kind and numbers); `runs` lists variants (other
gains, modes or configurations) and `quick` the overrides the test suite uses. `plan()` turns
a scenario into runs after validating all of it, so that a bad file fails before any process
starts, naming the file and the key; :mod:`.checks` turns the runs' bags into a verdict.

`waypoints: {offsets: [[dx, dy, dz], ...], band, loops, delay}` [m, s] become the
controller's waypoint parameters: the target at each offset from the tip's first position in
turn, the next once the tip is within `band` of it (the original work's loops), decided in the
controller's period, so that a run over DDS is the in-process one.

Event kinds: `push: [fx, fy, fz]` or `[fx, fy, fz, tx, ty, tz]` [N, N m] at the tip in the
base frame (zero clears it), `set: {parameter: value}` on the controller.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from dvrk_impedance.control import core
from dvrk_impedance.model.robot import config_dir, default_arm, load

# Per check kind: the keys it needs (and their types), then the ones it may have.
NUMBER = (int, float)
CHECK_KEYS = {
    "hold": ({"max_drift": NUMBER}, {}),
    "tracking": ({"rms_max": NUMBER, "max_max": NUMBER}, {}),
    "disturbance": (
        {"overshoot_max": NUMBER, "settling_max": NUMBER, "band": NUMBER},
        {"axis": str},
    ),
    "stiffness": ({"tolerance": NUMBER}, {"axis": str, "steady": NUMBER}),
    "damping": ({"tolerance": NUMBER, "band": NUMBER}, {"axis": str}),
    "selective": ({"ratio_min": NUMBER, "band": NUMBER, "return_time": NUMBER}, {}),
    "gain_sweep": ({"band": NUMBER}, {"smoothing": int, "speedup_min": NUMBER}),
    "obstacle": (
        {"impedance_moved_max": NUMBER, "baseline_moved_min": NUMBER},
        {"object": str, "contact_min": NUMBER, "target_speed_max": NUMBER},
    ),
    "teleop": (
        {"ratio_tolerance": NUMBER, "slowdown_max": NUMBER, "energy_decay_max": NUMBER},
        {"contact_min": NUMBER, "correlation_min": NUMBER, "settle": NUMBER},
    ),
    "teleop_delay": (  # experiments.teleop_delay
        {"peak_ratio_max": NUMBER, "speed_ratio_max": NUMBER, "energy_decay_max": NUMBER},
        {
            "energy_min": NUMBER,
            "unstable_without_layer": list,
            "contact_min": NUMBER,
            "settle": NUMBER,
        },
    ),
}
CHECKS = tuple(CHECK_KEYS)
PUSHES_NEEDED = {"disturbance": 2, "damping": 2, "selective": 2, "stiffness": 1}
RUN_KEYS = {
    "robot", "duration", "controller", "initial_joint_positions", "scene", "events", "waypoints",
    "teleop",
}  # fmt: skip
TOP_KEYS = RUN_KEYS | {"name", "title", "paper", "check", "runs", "quick", "random_configurations"}


class ScenarioError(ValueError):
    """A scenario file that cannot run: names the file and the key."""


@dataclass
class Run:
    """One simulation of a scenario: who runs, with what, for how long."""

    label: str
    robot: str
    duration: float  # [s] simulated
    controller: dict
    initial_joint_positions: list[float] | None = None
    scene: str = ""  # path of a scene YAML, or ""
    events: list[dict] = field(default_factory=list)
    values: dict = field(default_factory=dict)  # what the check needs to know of this run
    waypoints: dict | None = None  # offsets [m], band [m], loops: the target follows the tip
    teleop: dict | None = None  # this arm (an MTM) drives a PSM: experiments.teleop_inprocess

    @property
    def arm(self) -> str:
        return default_arm(self.robot)


@dataclass
class Scenario:
    name: str
    title: str
    path: Path
    check: dict
    runs: list[Run]
    paper: str = ""  # what the original work reports, and how the rerun compares


def _merge(base: dict, override: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in (override or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def scenario_paths() -> list[Path]:
    return sorted((config_dir() / "scenarios").glob("*.yaml"))


def find(name_or_path: str, folder: str = "scenarios") -> Path:
    """A file given by path, or by the name of a shipped one in config/<folder>."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = config_dir() / folder / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    names = ", ".join(p.stem for p in sorted((config_dir() / folder).glob("*.yaml")))
    kind = folder.rstrip("s")
    raise ScenarioError(f"{name_or_path}: no such {kind} file (shipped: {names})")


# --- validation -----------------------------------------------------------------------------


def _is_number(value) -> bool:
    return isinstance(value, NUMBER) and not isinstance(value, bool) and math.isfinite(value)


def _numbers(value, lengths=None) -> bool:
    ok = isinstance(value, list) and all(_is_number(v) for v in value)
    return ok and (lengths is None or len(value) in lengths)


def _type_ok(value, kind) -> bool:
    if kind is NUMBER:
        return _is_number(value)
    return isinstance(value, kind) and not (kind is int and isinstance(value, bool))


def _check_block(error, check) -> None:
    if not isinstance(check, dict):
        error("check", f"expected a mapping with a 'kind', got {check!r}")
    if check.get("kind") not in CHECK_KEYS:
        error("check.kind", f"must be one of {CHECKS}, got {check.get('kind')!r}")
    required, optional = CHECK_KEYS[check["kind"]]
    for key, kind in {**required, **optional}.items():
        if key not in check:
            if key in required:
                error(f"check.{key}", f"missing (check kind '{check['kind']}' needs it)")
            continue
        if not _type_ok(check[key], kind):
            name = "number" if kind is NUMBER else kind.__name__
            error(f"check.{key}", f"expected a {name}, got {check[key]!r}")
    unknown = sorted(set(check) - {"kind", *required, *optional})
    if unknown:
        error(
            f"check.{unknown[0]}",
            f"unknown key (check kind '{check['kind']}' takes {sorted({*required, *optional})})",
        )
    if "axis" in check and check["axis"] not in ("x", "y", "z"):
        error("check.axis", f"expected x, y or z, got {check['axis']!r}")


def _controller_types(error, where: str, params) -> None:
    """Names and types from the controller's parameter table (SPECS)."""
    if not isinstance(params, dict):
        error(where, f"expected a mapping of controller parameters, got {params!r}")
    for name, value in params.items():
        spec = core.SPECS.get(name)
        if spec is None:
            error(f"{where}.{name}", f"not a controller parameter (known: {sorted(core.SPECS)})")
        default = spec.default
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, (int, float)):
            ok = _is_number(value) and (not isinstance(default, int) or float(value).is_integer())
        elif isinstance(default, list):
            ok = _numbers(value)
        else:
            ok = isinstance(value, type(default))
        if not ok:
            error(
                f"{where}.{name}",
                f"expected {type(default).__name__} like {default!r}, got {value!r}",
            )


def _controller_values(error, where: str, robot_name: str, robot, params: dict) -> None:
    """The values against the controller's own validation (the one dvrk-controller runs)."""
    validate = getattr(core, "validate_parameters", None)
    values = {**params, "robot": robot_name}
    try:
        if validate is not None:
            validate(values)
        else:
            core.Controller(robot, values)
    except ValueError as exc:
        error(where, str(exc))


def _events(error, where: str, events, duration: float) -> None:
    if not isinstance(events, list):
        error(where, f"expected a list of events, got {events!r}")
    for k, event in enumerate(events):
        here = f"{where}[{k}]"
        if not isinstance(event, dict) or len({"push", "set"} & set(event)) != 1:
            error(here, f"each event needs 'at' and one of 'push' or 'set', got {event!r}")
        unknown = sorted(set(event) - {"at", "push", "set"})
        if unknown:
            error(f"{here}.{unknown[0]}", "unknown key (an event has at, push or set)")
        if not _is_number(event.get("at")) or not 0 <= event["at"] <= duration:
            error(
                f"{here}.at",
                f"expected a time in 0..duration ({duration:g} s), got {event.get('at')!r}",
            )
        if "push" in event and not _numbers(event["push"], (3, 6)):
            error(
                f"{here}.push",
                f"expected 3 forces [N] or 6 (forces, torques [N m]), got {event['push']!r}",
            )
        if "set" in event:
            _controller_types(error, f"{here}.set", event["set"])


def waypoint_parameters(spec: dict | None) -> dict:
    """A scenario's `waypoints` block as the controller's parameters (the controller turns
    the target, in its period, over DDS and in-process alike)."""
    if not spec:
        return {}
    return {
        "waypoints": [float(x) for offset in spec["offsets"] for x in offset],
        "waypoint_band": float(spec["band"]),
        "waypoint_loops": int(spec.get("loops", 1)),
        "waypoint_delay": float(spec.get("delay", 0.0)),
    }


def _waypoints(error, where: str, spec) -> None:
    if spec is None:
        return
    if not isinstance(spec, dict):
        error(where, f"expected a mapping of offsets, band, loops, got {spec!r}")
    unknown = sorted(set(spec) - {"offsets", "band", "loops", "delay"})
    if unknown:
        error(f"{where}.{unknown[0]}", "unknown key (waypoints take offsets, band, loops, delay)")
    offsets = spec.get("offsets")
    if not isinstance(offsets, list) or not offsets or not all(_numbers(o, (3,)) for o in offsets):
        error(f"{where}.offsets", f"expected a list of [dx, dy, dz] [m], got {offsets!r}")
    if not _is_number(spec.get("band")) or spec["band"] <= 0:
        error(f"{where}.band", f"expected a positive distance [m], got {spec.get('band')!r}")
    loops = spec.get("loops", 1)
    if not isinstance(loops, int) or isinstance(loops, bool) or loops < 1:
        error(f"{where}.loops", f"expected a positive integer, got {loops!r}")
    if not _is_number(spec.get("delay", 0.0)) or spec.get("delay", 0.0) < 0:
        error(f"{where}.delay", f"expected a time >= 0 [s], got {spec.get('delay')!r}")


def _validate_run(error, where: str, values: dict, kind: str, robots: dict) -> None:
    """One run's merged values: every key, before anything starts."""
    unknown = sorted(set(values) - RUN_KEYS - {"values"})
    if unknown:
        error(f"{where}{unknown[0]}", f"unknown key (a run takes {sorted(RUN_KEYS)})")
    robot_name = values.get("robot")
    if not isinstance(robot_name, str):
        error(f"{where}robot", f"expected a robot name or ADF path, got {robot_name!r}")
    if robot_name not in robots:
        try:
            robots[robot_name] = load(robot_name)
        except Exception as exc:  # noqa: BLE001 - any reason the description cannot load
            error(f"{where}robot", f"cannot load {robot_name!r}: {exc}")
    robot = robots[robot_name]
    duration = values.get("duration")
    if not _is_number(duration) or duration <= 0:
        error(f"{where}duration", f"expected a positive number of seconds, got {duration!r}")
    _controller_types(error, f"{where}controller", values["controller"])
    _controller_values(error, f"{where}controller", robot_name, robot, values["controller"])
    _events(error, f"{where}events", values["events"], float(duration))
    pushes = sum("push" in e for e in values["events"])
    if pushes < PUSHES_NEEDED.get(kind, 0):
        error(
            f"{where}events",
            f"check kind '{kind}' needs {PUSHES_NEEDED[kind]} push events, got {pushes}",
        )
    _waypoints(error, f"{where}waypoints", values.get("waypoints"))
    _teleop(error, f"{where}teleop", values.get("teleop"), kind)
    q0 = values.get("initial_joint_positions")
    if q0 is not None and not _numbers(q0, (robot.nv,)):
        error(f"{where}initial_joint_positions", f"expected {robot.nv} numbers [rad], got {q0!r}")
    scene = values.get("scene") or ""
    if not isinstance(scene, str) or (scene and not _scene_path(scene).is_file()):
        error(
            f"{where}scene", f"no such scene file {scene!r} (looked in {config_dir() / 'scenes'})"
        )


def _teleop(error, where: str, block, kind: str) -> None:
    """A teleop block (and only a teleop check has one): keys, kinds, its PSM and scene."""
    if (block is None) != (kind not in ("teleop", "teleop_delay")):
        error(where, "a teleop check needs a teleop block, and only it takes one")
    if block is None:
        return
    from dvrk_impedance.experiments.teleop_inprocess import TeleopSpec

    try:
        spec = TeleopSpec.from_dict(block, where)
    except ValueError as exc:
        error(where, str(exc).removeprefix(f"{where}: "))
    try:
        load(spec.psm)
    except Exception as exc:  # noqa: BLE001 - any reason the description cannot load
        error(f"{where}.psm", f"cannot load {spec.psm!r}: {exc}")
    if spec.scene and not _scene_path(spec.scene).is_file():
        error(f"{where}.scene", f"no such scene file {spec.scene!r}")
    block["scene"] = str(_scene_path(spec.scene)) if spec.scene else ""


def _scene_path(scene: str) -> Path:
    return Path(scene) if Path(scene).is_absolute() else config_dir() / "scenes" / scene


def _load(path: Path, quick: bool) -> dict:
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not YAML: {exc}") from None
    return _with_quick(doc, path, quick)


def _with_quick(doc, path: Path, quick: bool) -> dict:
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected a mapping")
    if quick:
        if not isinstance(doc.get("quick") or {}, dict):
            raise ScenarioError(f"{path}: quick: expected a mapping of overrides")
        doc = _merge(doc, doc.get("quick") or {})
    return doc


def _variants(error, doc: dict, base: dict) -> list[dict]:
    variants = doc.get("runs") or [{"label": doc.get("name", "run")}]
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        error("runs", f"expected a list of mappings, got {variants!r}")
    for k, v in enumerate(variants):
        if not isinstance(v.get("label", ""), str):
            error(f"runs[{k}].label", f"expected a string, got {v['label']!r}")
    block = doc.get("random_configurations")
    if not block:
        return variants
    if not isinstance(block, dict) or not isinstance(block.get("count"), int) or block["count"] < 1:
        error("random_configurations.count", f"expected a positive integer, got {block!r}")
    if not isinstance(block.get("seed", 0), int):
        error("random_configurations.seed", f"expected an integer, got {block['seed']!r}")
    out = []
    for v in variants:
        robot = load(v.get("robot", base["robot"]))
        lo, hi = np.clip(robot.joint_limits.T, -math.pi, math.pi)
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        rng = np.random.default_rng(int(block.get("seed", 0)))
        qs = rng.uniform(mid - 0.6 * half, mid + 0.6 * half, size=(block["count"], robot.nv))
        label = v.get("label", base["robot"])
        out += [
            {**v, "label": f"{label}_q{k}", "initial_joint_positions": q.tolist()}
            for k, q in enumerate(qs)
        ]
    return out


def plan(path, *, quick: bool = False) -> Scenario:
    """Read and validate a scenario file into its runs (with `quick` overrides for the test
    suite). Raises ScenarioError naming the file and the key of the first problem."""
    path = find(str(path))
    return plan_document(_load(path, quick), path=path)


def plan_document(doc, *, path: Path, quick: bool = False) -> Scenario:
    """A scenario document (as read from `path`, or made by a sweep) validated into its runs."""
    doc = _with_quick(doc, path, quick)

    def error(key, problem):
        raise ScenarioError(f"{path}: {key}: {problem}")

    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        error(unknown[0], f"unknown key (a scenario takes {sorted(TOP_KEYS)})")
    for key in ("name", "title", "paper"):
        if key in doc and not isinstance(doc[key], str):
            error(key, f"expected a string, got {doc[key]!r}")
    if "check" not in doc:
        error("check", "missing (a mapping with the check's kind and numbers)")
    _check_block(error, doc["check"])
    base = {
        "robot": doc.get("robot"),
        "duration": doc.get("duration"),
        "controller": doc.get("controller") or {},
        "initial_joint_positions": doc.get("initial_joint_positions"),
        "scene": doc.get("scene") or "",
        "events": doc.get("events") or [],
        "waypoints": doc.get("waypoints"),
        "teleop": doc.get("teleop"),
        "values": {},
    }
    robots: dict = {}
    runs = []
    for k, variant in enumerate(_variants(error, doc, base)):
        values = _merge(base, {key: v for key, v in variant.items() if key != "label"})
        where = f"runs[{k}] ({variant.get('label', '')})." if doc.get("runs") else ""
        _validate_run(error, where, values, doc["check"]["kind"], robots)
        runs.append(
            Run(
                label=str(variant.get("label", path.stem)),
                robot=values["robot"],
                duration=float(values["duration"]),
                controller={
                    "robot": values["robot"],
                    **values["controller"],
                    **waypoint_parameters(values["waypoints"]),
                },
                initial_joint_positions=values["initial_joint_positions"],
                scene=str(_scene_path(values["scene"])) if values["scene"] else "",
                events=sorted(values["events"], key=lambda e: e["at"]),
                values=values["values"],
                waypoints=values["waypoints"],
                teleop=values.get("teleop"),
            )
        )
    return Scenario(
        name=str(doc.get("name", path.stem)), title=str(doc.get("title", path.stem)),
        path=path, check=doc["check"], runs=runs, paper=" ".join(str(doc.get("paper", "")).split()),
    )  # fmt: skip
