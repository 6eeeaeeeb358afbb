"""The original work's experiments as scenario files and their pass criteria. Pure: no ROS.

A scenario (config/scenarios/*.yaml) names the robot, the scene, the controller parameters, a
duration, timed events and a `check` (its kind and numbers); `runs` lists variants (other
gains, modes or configurations) and `quick` the overrides the test suite uses. `plan()` turns
a scenario into runs; `evaluate()` turns the runs' bags into measured numbers and a verdict.

Event kinds: `push: [fx, fy, fz]` [N] at the tip in the base frame (zero clears it),
`set: {parameter: value}` on the controller.
"""

from __future__ import annotations

import copy
import math
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from dvrk_impedance.bags import read_bag
from dvrk_impedance.model.robot import config_dir, default_arm, load

CHECKS = ("hold", "tracking", "disturbance", "stiffness", "selective", "gain_sweep", "obstacle")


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


def find(name_or_path: str) -> Path:
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = config_dir() / "scenarios" / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    names = ", ".join(p.stem for p in scenario_paths())
    raise ScenarioError(f"{name_or_path}: no such scenario file (shipped: {names})")


def plan(path, *, quick: bool = False) -> Scenario:
    """Read a scenario file into its runs (with `quick` overrides for the test suite)."""
    path = find(str(path))
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not YAML: {exc}") from None
    return plan_document(doc, path=path, quick=quick)


def plan_document(doc, *, path: Path, quick: bool = False) -> Scenario:
    """A scenario document (as read from `path`, or made by a sweep) into its runs."""
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected a mapping")
    if quick:
        doc = _merge(doc, doc.get("quick") or {})

    def need(key, kind):
        if not isinstance(doc.get(key), kind):
            raise ScenarioError(f"{path}: '{key}' missing or not a {kind.__name__}")
        return doc[key]

    check = need("check", dict)
    if check.get("kind") not in CHECKS:
        raise ScenarioError(
            f"{path}: check.kind must be one of {CHECKS}, got {check.get('kind')!r}"
        )
    base = {
        "robot": need("robot", str),
        "duration": float(need("duration", (int, float))),
        "controller": doc.get("controller") or {},
        "initial_joint_positions": doc.get("initial_joint_positions"),
        "scene": doc.get("scene") or "",
        "events": doc.get("events") or [],
        "values": {},
    }
    variants = doc.get("runs") or [{"label": doc.get("name", path.stem)}]
    random_block = doc.get("random_configurations")
    if random_block:
        robot = load(base["robot"])
        lo, hi = np.clip(robot.joint_limits.T, -math.pi, math.pi)
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        rng = np.random.default_rng(int(random_block.get("seed", 0)))
        count = int(random_block["count"])
        qs = rng.uniform(mid - 0.6 * half, mid + 0.6 * half, size=(count, robot.nv))
        variants = [
            {
                **v,
                "label": f"{v.get('label', base['robot'])}_q{k}",
                "initial_joint_positions": q.tolist(),
            }
            for v in variants
            for k, q in enumerate(qs)
        ]
    runs = []
    for variant in variants:
        values = _merge(base, {k: v for k, v in variant.items() if k != "label"})
        for event in values["events"]:
            if "at" not in event or not ({"push", "set"} & set(event)):
                raise ScenarioError(
                    f"{path}: each event needs 'at' and 'push' or 'set', got {event}"
                )
        scene = values["scene"]
        if scene and not Path(scene).is_absolute():
            scene = str(config_dir() / "scenes" / scene)
        runs.append(
            Run(
                label=str(variant.get("label", path.stem)),
                robot=values["robot"],
                duration=float(values["duration"]),
                controller={"robot": values["robot"], **values["controller"]},
                initial_joint_positions=values["initial_joint_positions"],
                scene=scene,
                events=sorted(values["events"], key=lambda e: e["at"]),
                values=values["values"],
            )
        )
    return Scenario(
        name=str(doc.get("name", path.stem)), title=str(doc.get("title", path.stem)),
        path=path, check=check, runs=runs,
    )  # fmt: skip


# --- measurements from a run's bag ----------------------------------------------------------


@dataclass
class Trace:
    """A run's recorded signals on the state's time base (header stamps, simulated seconds)."""

    t: np.ndarray  # (N,) [s]
    q: np.ndarray  # (N, n) [rad]
    tau: np.ndarray  # (N, n) commanded [N m]
    tip: np.ndarray  # (N, 3) measured tip position [m], base frame
    target: np.ndarray  # (N, 3) desired tip position (setpoint_cp answering the same state)
    push: np.ndarray  # (N, 3) applied force at the tip [N]
    contact: np.ndarray  # (N, 3) contact force the scene puts on the tip [N]
    tip_velocity: np.ndarray  # (N, 3) [m/s]
    objects: dict  # name -> (N, 3) positions

    @property
    def error(self) -> np.ndarray:
        return self.tip - self.target


def _at(stamps_from, values, stamps_to, fill=np.nan):
    """Values at exactly the given stamps (matched to the microsecond)."""
    index = {round(s * 1e6): k for k, s in enumerate(stamps_from)}
    out = np.full((len(stamps_to), values.shape[1]), fill)
    for k, s in enumerate(stamps_to):
        j = index.get(round(s * 1e6))
        if j is not None:
            out[k] = values[j]
    return out


def trace(bag_path, arm: str) -> Trace:
    bag = read_bag(bag_path)
    ns = f"/{arm}"
    js = bag.topic(f"{ns}/measured_js")
    t = js.stamp
    cp = bag.topic(f"{ns}/measured_cp")
    tip = _at(cp.stamp, cp.position, t)
    target = np.full_like(tip, np.nan)
    if f"{ns}/setpoint_cp" in bag.topics and bag.topics[f"{ns}/setpoint_cp"].count:
        sp = bag.topic(f"{ns}/setpoint_cp")
        target = _at(sp.stamp, sp.position, t)
    jf = bag.topic(f"{ns}/servo_jf")
    tau = _at(jf.stamp, jf.effort, t)
    push = np.zeros((len(t), 3))
    if bag.topics.get(f"{ns}/sim/applied_wrench") and bag.topics[f"{ns}/sim/applied_wrench"].count:
        w = bag.topic(f"{ns}/sim/applied_wrench")
        # Applied at its stamp when stamped ahead (scheduled), else when it arrived (log time).
        applied = np.maximum(w.stamp, w.t)
        order = np.argsort(applied, kind="stable")
        applied, force = applied[order], w.force[order]
        k = np.searchsorted(applied, t, side="right") - 1
        push = np.where((k >= 0)[:, None], force[np.maximum(k, 0)], 0.0)
    cf = bag.topic(f"{ns}/spatial/measured_cf")
    contact = _at(cf.stamp, cf.force, t, fill=0.0)
    cv = bag.topic(f"{ns}/measured_cv")
    velocity = _at(cv.stamp, cv.linear, t)
    objects = {}
    for topic in bag.topics:
        if topic.startswith("/sim/") and topic.endswith("/measured_cp"):
            obj = bag.topic(topic)
            objects[topic.split("/")[2]] = _at(obj.stamp, obj.position, t)
    return Trace(t, js.position, tau, tip, target, push, contact, velocity, objects)


def resisting_force(robot, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(N, 3) force [N] the controller applies at the tip: F = J^T+ (tau - g), per sample."""
    out = np.zeros((len(q), 3))
    for k in range(len(q)):
        J = robot.jacobian(q[k])
        F = np.linalg.lstsq(J.T, tau[k] - robot.gravity(q[k]), rcond=None)[0]
        out[k] = F[:3]
    return out


# --- checks ---------------------------------------------------------------------------------


def _window(tr: Trace, t0: float, t1: float) -> np.ndarray:
    return (tr.t >= tr.t[0] + t0) & (tr.t <= tr.t[0] + t1)


def _event_time(run: Run, kind: str, index: int = 0) -> float:
    times = [e["at"] for e in run.events if kind in e]
    return float(times[index])


def check_hold(scenario, runs, traces):
    limit = float(scenario.check["max_drift"])
    drifts = [float(np.max(np.abs(tr.q - tr.q[0]))) for tr in traces]
    rows = [{"run": r.label, "max_drift_rad": d} for r, d in zip(runs, drifts, strict=True)]
    return max(drifts) < limit, {"max_drift_rad": max(drifts), "limit_rad": limit}, rows


def check_tracking(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        e = np.linalg.norm(tr.error, axis=1)
        e = e[np.isfinite(e)]
        rms, worst = float(np.sqrt(np.mean(e**2))), float(np.max(e))
        ok &= rms < c["rms_max"] and worst < c["max_max"]
        rows.append({"run": run.label, "rms_error_m": rms, "max_error_m": worst})
    return ok, {"rms_max_m": c["rms_max"], "max_max_m": c["max_max"]}, rows


def check_disturbance(scenario, runs, traces):
    c = scenario.check
    axis = "xyz".index(c.get("axis", "y"))
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        t_on, t_off = _event_time(run, "push", 0), _event_time(run, "push", 1)
        dev = tr.error[:, axis]
        after = _window(tr, t_on, run.duration)
        t_rel = tr.t - tr.t[0]
        sign = np.sign(np.nanmean(dev[_window(tr, t_on, t_off)]))
        peak = float(np.nanmax(sign * dev[after]))
        post = _window(tr, t_off, run.duration)
        overshoot = float(max(0.0, np.nanmax(-sign * dev[post]))) / peak
        outside = post & (np.abs(dev) > c["band"])
        last_out = t_rel[outside].max() if outside.any() else t_off
        settling = float(last_out - t_off)
        ok &= overshoot < c["overshoot_max"] and settling <= c["settling_max"]
        rows.append({
            "run": run.label, "peak_deviation_m": peak, "overshoot_ratio": overshoot,
            "settling_time_s": settling,
        })  # fmt: skip
    return ok, {k: c[k] for k in ("overshoot_max", "settling_max", "band")}, rows


def check_stiffness(scenario, runs, traces):
    c = scenario.check
    axis = "xyz".index(c.get("axis", "y"))
    robot = load(runs[0].robot)
    rows, ok = [], True
    products = []
    for run, tr in zip(runs, traces, strict=True):
        K = float(run.controller["stiffness"][axis])
        steady = _window(tr, run.duration - c.get("steady", 0.5), run.duration)
        steady &= np.all(np.isfinite(tr.tau), axis=1)  # states answered before the stop
        d = float(np.nanmean(tr.error[steady, axis]))
        F = float(
            np.mean(resisting_force(robot, tr.q[steady][::10], tr.tau[steady][::10])[:, axis])
        )
        ratio = abs(F) / (K * abs(d))
        ok &= abs(ratio - 1) < c["tolerance"]
        products.append(K * abs(d))
        rows.append({
            "run": run.label, "stiffness_n_per_m": K, "deflection_m": d, "resisting_force_n": F,
            "force_over_k_deflection": ratio,
        })  # fmt: skip
    spread = max(products) / min(products) - 1
    ok &= spread < c["tolerance"]
    return ok, {"tolerance": c["tolerance"], "k_times_deflection_spread": spread}, rows


def check_selective(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        t_on, t_off = _event_time(run, "push", 0), _event_time(run, "push", 1)
        during = _window(tr, t_on, t_off + 0.05)
        peaks = np.nanmax(np.abs(tr.error[during]), axis=0)
        later = _window(tr, t_off + c["return_time"], t_off + c["return_time"] + 0.05)
        xy_back = float(np.nanmax(np.abs(tr.error[later][:, :2])))
        z_off = float(np.nanmin(np.abs(tr.error[later][:, 2])))
        ratio = float(peaks[2] / max(peaks[0], peaks[1]))
        ok &= ratio >= c["ratio_min"] and xy_back < c["band"] and z_off > c["band"]
        rows.append({
            "run": run.label, "peak_deflection_m": peaks.tolist(), "z_over_xy": ratio,
            "xy_after_m": xy_back, "z_after_m": z_off,
        })  # fmt: skip
    return ok, {k: c[k] for k in ("ratio_min", "band", "return_time")}, rows


def check_gain_sweep(scenario, runs, traces):
    c = scenario.check
    rows = []
    for run, tr in zip(runs, traces, strict=True):
        final = tr.target[np.all(np.isfinite(tr.target), axis=1)][-1]  # the line's end
        far = np.linalg.norm(tr.tip - final, axis=1) > c["band"]
        t_rel = tr.t - tr.t[0]
        completion = float(t_rel[far].max()) if far.any() else 0.0
        v = tr.tip_velocity
        width = int(c.get("smoothing", 50))
        kernel = np.ones(width) / width
        smooth = np.column_stack([np.convolve(v[:, i], kernel, mode="same") for i in range(3)])
        noise = np.linalg.norm(v - smooth, axis=1)[width:-width]
        rows.append({
            "run": run.label, "stiffness_n_per_m": float(run.controller["stiffness"][0]),
            "completion_time_s": completion, "peak_velocity_noise_m_s": float(noise.max()),
        })  # fmt: skip
    rows.sort(key=lambda r: r["stiffness_n_per_m"])
    times = [r["completion_time_s"] for r in rows]
    ok = all(a > b for a, b in zip(times, times[1:], strict=False))
    return ok, {"completion_time_decreasing": ok}, rows


def check_obstacle(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        box = tr.objects[c.get("object", "box")]
        moved = float(np.nanmax(np.linalg.norm(box - box[0], axis=1)))
        row = {"run": run.label, "mode": run.controller["mode"], "object_moved_m": moved}
        if run.controller["mode"] == "impedance":
            axis = int(np.argmax(np.abs(run.controller.get("trajectory_direction", [1, 0, 0]))))
            K = float(run.controller["stiffness"][axis])
            touching = np.linalg.norm(tr.contact, axis=1) > c.get("contact_min", 0.1)
            force = np.linalg.norm(tr.contact[touching], axis=1)
            bound = 1.1 * K * np.abs(tr.error[touching, axis])
            speed = (
                np.linalg.norm(np.gradient(tr.target[touching], axis=0), axis=1)
                / np.gradient(tr.t)[touching]
            )
            resting = speed < c.get("target_speed_max", 0.002)
            excess = float(np.max(force[resting] - bound[resting])) if resting.any() else math.inf
            row.update(
                contact_force_max_n=float(force.max()) if force.size else 0.0,
                force_minus_bound_n=excess,
            )
            ok &= moved < c["impedance_moved_max"] and excess <= 0.0
        else:
            ok &= moved > c["baseline_moved_min"]
        rows.append(row)
    return ok, {k: c[k] for k in ("impedance_moved_max", "baseline_moved_min")}, rows


def evaluate(scenario: Scenario, traces: list[Trace]) -> dict:
    """Verdict and numbers of a scenario from its runs' traces (in `scenario.runs` order)."""
    check = globals()[f"check_{scenario.check['kind']}"]
    passed, limits, rows = check(scenario, scenario.runs, traces)
    return {
        "scenario": scenario.name,
        "title": scenario.title,
        "passed": bool(passed),
        "criteria": limits,
        "runs": rows,
    }


def figure(scenario: Scenario, traces: list[Trace], path) -> Path:
    """One PNG per scenario: the signal its claim is about, per run, over the force applied."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kind = scenario.check["kind"]
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), height_ratios=(3, 1))
    axis = "xyz".index(scenario.check.get("axis", "y"))
    for run, tr in zip(scenario.runs, traces, strict=True):
        t = tr.t - tr.t[0]
        label = run.label
        if kind == "hold":
            top.plot(t, np.max(np.abs(tr.q - tr.q[0]), axis=1), label=label)
            top.set_ylabel("max |q - q0| [rad]")
        elif kind == "tracking":
            top.plot(t, 1e3 * np.linalg.norm(tr.error, axis=1), label=label)
            top.set_ylabel("|p - p_d| [mm]")
        elif kind in ("disturbance", "stiffness"):
            top.plot(t, 1e3 * tr.error[:, axis], label=label)
            top.set_ylabel(f"{'xyz'[axis]} - {'xyz'[axis]}_d [mm]")
        elif kind == "selective":
            for i, name in enumerate("xyz"):
                top.plot(t, 1e3 * tr.error[:, i], label=f"{label} {name}")
            top.set_ylabel("p - p_d [mm]")
        elif kind == "gain_sweep":
            top.plot(t, 1e3 * (tr.tip[:, 0] - tr.tip[0, 0]), label=f"{label} tip")
            top.plot(t, 1e3 * (tr.target[:, 0] - tr.target[0, 0]), "k:", lw=0.8)
            top.set_ylabel("x - x(0) [mm]")
        elif kind == "obstacle":
            d = int(np.argmax(np.abs(run.controller.get("trajectory_direction", [1, 0, 0]))))
            top.plot(t, 1e3 * (tr.tip[:, d] - tr.tip[0, d]), label=f"{label} tip")
            top.plot(t, 1e3 * (tr.target[:, d] - tr.target[0, d]), ":", label=f"{label} target")
            for name, p in tr.objects.items():
                if np.nanmax(np.abs(p - p[0])) < 1e-4:
                    continue  # static scenery (the table)
                top.plot(t, 1e3 * (p[:, d] - p[0, d]), "--", label=f"{label} {name}")
            top.set_ylabel(f"{'xyz'[d]} - {'xyz'[d]}(0) [mm]")
        bottom.plot(t, np.linalg.norm(tr.push, axis=1), label=f"{label} push")
        if np.any(tr.contact):
            bottom.plot(t, np.linalg.norm(tr.contact, axis=1), label=f"{label} contact")
    top.set_title("\n".join(textwrap.wrap(scenario.title, 85)), fontsize=10)
    top.grid(True, alpha=0.3)
    if len(scenario.runs) <= 6 or kind != "hold":
        top.legend(fontsize=7, ncol=2)
    bottom.set_ylabel("|force| [N]")
    bottom.set_xlabel("simulated time [s]")
    bottom.grid(True, alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
