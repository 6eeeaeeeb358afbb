"""The identify_gravity_* scenarios: identification shown to work on a simulated arm whose
masses the controller's model does not know.

The scenario file (config/scenarios/identification/*.yaml) writes a "true" arm as an overlay
(`true_arm`: masses and centres of mass off the ADF file's); the simulator (the World) runs
that arm, the controller core the file's nominal one. In order:

1. gravity hold with the nominal model at `hold.count` random configurations: it drifts;
2. the excitation (`excitation.count` configurations, each held `excitation.hold` s) moved
   with the simulated arm's own move_jp (`move_velocity` [rad/s], `move_acceleration`
   [rad/s^2], the dVRK's 1 and 2 by default) and recorded to a bag;
3. identification from that bag alone (`dvrk-identify`'s path), written as an overlay;
4. the identified g(q) against the true arm's at `held_out.count` other configurations;
5. gravity hold again, the controller's model loaded with the identified overlay.

Pass: g RMS error / g RMS <= `check.g_rms_max`; the identified hold's drift <=
`check.drift_max` [rad] and the nominal's at least `check.drift_ratio_min` times larger.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import yaml

from dvrk_impedance.calibration import excitation, fit, samples
from dvrk_impedance.calibration.regressor import limits_box
from dvrk_impedance.control.core import Controller
from dvrk_impedance.experiments.scenarios import _merge  # the scenario files' `quick` merge
from dvrk_impedance.model import overlay
from dvrk_impedance.model.robot import config_dir, default_arm, load

FOLDER = "scenarios/identification"
KEYS = {
    "name": str, "title": str, "robot": str, "true_arm": dict, "excitation": dict,
    "identify": dict, "held_out": dict, "hold": dict, "check": dict, "quick": dict,
}  # fmt: skip
BLOCK_KEYS = {
    "excitation": {
        "count": int,
        "hold": float,
        "seed": int,
        "rate": float,
        "move_velocity": float,
        "move_acceleration": float,
    },
    "identify": {"velocity_threshold": float, "settle": float, "com_box": float},
    "held_out": {"count": int, "seed": int},
    "hold": {"count": int, "seed": int, "duration": float},
    "check": {"g_rms_max": float, "drift_max": float, "drift_ratio_min": float},
}


class ScenarioError(ValueError):
    """An identification scenario that cannot run: names the file and the key."""


def scenario_paths() -> list[Path]:
    return sorted((config_dir() / FOLDER).glob("*.yaml"))


def find(name_or_path: str) -> Path:
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = config_dir() / FOLDER / f"{name_or_path}.yaml"
    if shipped.is_file():
        return shipped
    names = ", ".join(p.stem for p in scenario_paths())
    raise ScenarioError(f"{name_or_path}: no such identification scenario (shipped: {names})")


def read(name_or_path: str, *, quick: bool = False) -> dict:
    """The scenario as a dict, validated (every key and type), `quick` overrides applied."""
    path = find(name_or_path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected a mapping")
    for key, value in doc.items():
        if key not in KEYS:
            raise ScenarioError(f"{path}: '{key}': unknown key (known: {sorted(KEYS)})")
        if not isinstance(value, KEYS[key]):
            raise ScenarioError(f"{path}: '{key}': expected a {KEYS[key].__name__}")
    missing = sorted(set(KEYS) - {"quick"} - set(doc))
    if missing:
        raise ScenarioError(f"{path}: '{missing[0]}': missing")
    if quick:
        doc = _merge(doc, doc.get("quick", {}))
    for block, keys in BLOCK_KEYS.items():
        for key, value in doc[block].items():
            kind = keys.get(key)
            if kind is None:
                raise ScenarioError(f"{path}: '{block}.{key}': unknown key (known: {sorted(keys)})")
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not number or (kind is int and not float(value).is_integer()) or value < 0:
                raise ScenarioError(f"{path}: '{block}.{key}': expected a {kind.__name__} >= 0")
    doc["path"] = str(path)
    return doc


def hold_drift(world_robot, model_robot, q0, duration: float, robot_name: str) -> float:
    """Max |q(t) - q0| [rad or m] over `duration` s of gravity compensation alone: the
    controller core's `gravity` mode on model_robot, the World simulating world_robot."""
    from sim_bridge.world import World

    world = World(world_robot, initial_joint_positions=q0)
    controller = Controller(model_robot, {"robot": robot_name, "mode": "gravity"})
    drift = 0.0
    for _ in range(round(duration / world.control_period)):
        q, v, _ = world.measured_js()
        drift = max(drift, float(np.max(np.abs(q - q0))))
        tau = controller.update(world.time, q.copy(), v.copy(), dt=world.control_period)
        world.set_effort(world.check_effort(tau)[0])
        if not world.step():
            return float("inf")
    q, _, _ = world.measured_js()
    return max(drift, float(np.max(np.abs(q - q0))))


def _random(robot, count: int, seed: int) -> np.ndarray:
    lo, hi = limits_box(robot, 0.2)
    return np.random.default_rng(seed).uniform(lo, hi, size=(count, robot.nv))


def run(name_or_path: str, out: Path, *, quick: bool = False, log=print) -> dict:
    """Run an identification scenario; writes the true and identified overlays, the bag,
    the figure and result.json under out/<name>; returns the result (as dvrk-run's)."""
    from sim_bridge.arm import Arm
    from sim_bridge.world import World

    sc = read(name_or_path, quick=quick)
    t_start = time.monotonic()
    work = Path(out) / sc["name"]
    work.mkdir(parents=True, exist_ok=True)
    robot_name = sc["robot"]
    true_path = overlay.write(
        work / "true_arm.yaml", sc["true_arm"], robot=robot_name, source=sc["path"]
    )
    nominal = load(robot_name)
    true = load(robot_name, overlay=true_path)
    arm_name = default_arm(robot_name)
    hold, ex, ident_opts = sc["hold"], sc["excitation"], sc["identify"]

    hold_q = _random(nominal, int(hold["count"]), int(hold["seed"]))
    log(f"  gravity hold, nominal model: {len(hold_q)} configurations x {hold['duration']:g} s")
    drift_nominal = [hold_drift(true, nominal, q, hold["duration"], robot_name) for q in hold_q]

    goals = excitation.configurations(nominal, int(ex["count"]), seed=int(ex.get("seed", 0)))
    log(f"  excitation: {len(goals)} configurations, each held {ex['hold']:g} s (move_jp)")
    world = World(true)
    arm = Arm(
        nominal.copy(), control_period=world.control_period, start_enabled=True,
        move_velocity=ex.get("move_velocity", 1.0),
        move_acceleration=ex.get("move_acceleration", 2.0),
    )  # fmt: skip
    bag = work / f"{sc['name']}.mcap"
    excitation.record(
        world, arm, goals, bag, arm_name=arm_name, hold=ex["hold"],
        rate=ex.get("rate", 100.0), overwrite=True,
    )  # fmt: skip

    t0 = time.monotonic()
    topic = f"/{arm_name}/measured_js"
    found = samples.quasi_static(
        bag, topic, nominal.joint_names,
        velocity_threshold=ident_opts.get("velocity_threshold", 0.01),
        settle=ident_opts.get("settle", 0.5),
    )  # fmt: skip
    ident = fit.identify(nominal, found, com_box=ident_opts.get("com_box", 0.05))
    identify_s = time.monotonic() - t0
    log("  " + fit.report(ident, source=f"{bag} {topic}").replace("\n", "\n  "))
    identified_path = overlay.write(
        work / "identified.yaml", ident.bodies(), robot=robot_name, source=str(bag)
    )
    identified = load(robot_name, overlay=identified_path)

    held = _random(nominal, int(sc["held_out"]["count"]), int(sc["held_out"]["seed"]))
    g_true = np.array([true.gravity(q) for q in held])
    g_id = np.array([identified.gravity(q) for q in held])
    g_nom = np.array([nominal.gravity(q) for q in held])
    scale = float(np.sqrt(np.mean(g_true**2)))
    g_rms = float(np.sqrt(np.mean((g_id - g_true) ** 2))) / scale
    g_rms_nominal = float(np.sqrt(np.mean((g_nom - g_true) ** 2))) / scale

    log(f"  gravity hold, identified model: {len(hold_q)} configurations")
    drift_id = [hold_drift(true, identified, q, hold["duration"], robot_name) for q in hold_q]
    check = sc["check"]
    worst_id, best_nominal = max(drift_id), min(drift_nominal)
    ratios = [a / max(b, 1e-12) for a, b in zip(drift_nominal, drift_id, strict=True)]
    passed = (
        g_rms <= check["g_rms_max"]
        and worst_id <= check["drift_max"]
        and min(ratios) >= check["drift_ratio_min"]
    )
    figure = torque_figure(
        found.q, found.tau, nominal, identified, held, g_true, work / f"{sc['name']}.png"
    )
    rows = [
        {"run": "identification", "configurations": len(found.q), "samples": found.n_samples,
         "base_parameters": ident.base.rank, "condition_number": ident.condition,
         "identify_s": identify_s, "g_rms_error_nominal": g_rms_nominal, "g_rms_error": g_rms},
        {"run": "hold", "max_drift_nominal_rad": max(drift_nominal),
         "min_drift_nominal_rad": best_nominal, "max_drift_identified_rad": worst_id,
         "min_drift_ratio": min(ratios)},
    ]  # fmt: skip
    result = {
        "scenario": sc["name"], "title": sc["title"], "passed": bool(passed), "criteria": check,
        "runs": rows, "figure": str(figure), "bags": [str(bag)],
        "overlays": {"true": str(true_path), "identified": str(identified_path)},
        "drift_nominal_rad": drift_nominal, "drift_identified_rad": drift_id,
        "wall_time_s": time.monotonic() - t_start,
    }  # fmt: skip
    (work / "result.json").write_text(json.dumps(result, indent=2))
    return result


def torque_figure(q, tau, nominal, identified, held, g_true, path: Path) -> Path:
    """Per joint: measured (bag) and true (held-out) torque against what the nominal and the
    identified models predict there; the diagonal is a perfect model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = nominal.nv
    cols = 4
    fig, axes = plt.subplots(-(-n // cols), cols, figsize=(4 * cols, 3.4 * -(-n // cols)))
    pred = {
        "bag, nominal": (tau, np.array([nominal.gravity(x) for x in q]), "tab:red", "x"),
        "bag, identified": (tau, np.array([identified.gravity(x) for x in q]), "tab:blue", "o"),
        "held out, identified": (
            g_true, np.array([identified.gravity(x) for x in held]), "tab:green", "s",
        ),
    }  # fmt: skip
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.axis("off")
            continue
        values = []
        for label, (measured, predicted, color, marker) in pred.items():
            ax.scatter(measured[:, k], predicted[:, k], s=12, c=color, marker=marker, label=label)
            values += [measured[:, k], predicted[:, k]]
        lo, hi = float(np.min(np.concatenate(values))), float(np.max(np.concatenate(values)))
        if max(abs(lo), abs(hi)) < 1e-6:
            ax.text(0.5, 0.9, "no gravity torque on this joint", transform=ax.transAxes,
                    ha="center", fontsize=8)  # fmt: skip
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="predicted = measured")
        ax.set_title(nominal.joint_names[k])
        ax.set_xlabel("measured / true torque [N m]")
        ax.set_ylabel("predicted [N m]")
        if k == 0:
            ax.legend(fontsize=7)
    fig.suptitle("Gravity torque per joint: nominal model (before) and identified (after)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
