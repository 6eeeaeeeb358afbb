"""A scenario's runs, measured: the pass criteria of each check kind (`evaluate`) on each
run's recorded signals (`trace_run`, :mod:`.trace`). Pure: no ROS. The numbers come from
:mod:`.events` and :mod:`.metrics`, the functions dvrk-analyze reports with; the physical
claims are judged on what the simulator applied and measured (its recorded pushes, its
measured_cp), the controller's own view being at most a secondary column.
"""

from __future__ import annotations

import math

import numpy as np

from dvrk_impedance.experiments import events, metrics
from dvrk_impedance.experiments.teleop_check import check_teleop
from dvrk_impedance.experiments.theory import predicted_pulse
from dvrk_impedance.experiments.trace import Trace, read_teleop_trace, read_trace
from dvrk_impedance.model.robot import default_arm, load


def trace_run(run, bag_path) -> Trace:
    """A run's trace over its `duration` (what the run simulated, on any engine); a teleop
    run's has its PSM's (`peer`) and the MTM's feedback force."""
    if run.teleop is None:
        tr = read_trace(bag_path, run.arm)
    else:
        tr = read_teleop_trace(bag_path, run.arm, default_arm(run.teleop.get("psm", "psm")))
    return tr.span(run.duration)


def resisting_force(robot, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(N, 3) force [N] the controller commands at the tip: F = J^T+ (tau - g), per sample."""
    out = np.zeros((len(q), 3))
    for k in range(len(q)):
        J = robot.jacobian(q[k])
        F = np.linalg.lstsq(J.T, tau[k] - robot.gravity(q[k]), rcond=None)[0]
        out[k] = F[:3]
    return out


# --- checks ---------------------------------------------------------------------------------


def _window(tr: Trace, t0: float, t1: float) -> np.ndarray:
    return (tr.time >= t0) & (tr.time <= t1)


def _push_times(run) -> list[float]:
    return [float(e["at"]) for e in run.events if "push" in e]


def _axis(check: dict) -> int:
    return "xyz".index(check.get("axis", "y"))


def check_hold(scenario, runs, traces):
    limit = float(scenario.check["max_drift"])
    drifts = [float(np.max(np.abs(tr.q - tr.q[0]))) for tr in traces]
    rows = [{"run": r.label, "max_drift_rad": d} for r, d in zip(runs, drifts, strict=True)]
    return max(drifts) < limit, {"max_drift_rad": max(drifts), "limit_rad": limit}, rows


def check_tracking(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        row = metrics.tracking_error(tr.error)
        ok &= row["rms_error_m"] < c["rms_max"] and row["max_error_m"] < c["max_max"]
        rows.append({"run": run.label, **row})
    return ok, {"rms_max_m": c["rms_max"], "max_max_m": c["max_max"]}, rows


def _push(run, tr: Trace, axis: int, band: float, steady: float = metrics.DEFAULT_STEADY):
    """The run's first push, on ``axis``, measured as dvrk-analyze measures it
    (:func:`.events.push_on_axis`): when the simulator recorded it, as it applied it; else as
    the scenario scheduled it; None without either."""
    force, _, _ = events.push_force(tr)
    found = events.pushes(tr, force, metrics.DEFAULT_FORCE_MIN)
    if not found and _push_times(run):
        t_on, t_off = (_push_times(run) + [None])[:2]
        found = [(t_on, t_off, float(tr.time[-1]))]
    return events.push_on_axis(tr, force, found[0], axis, band, steady) if found else None


def _pulse_row(response: dict | None) -> dict:
    if response is None:
        return {"peak_deviation_m": None, "overshoot_ratio": None, "settling_time_s": None}
    return {
        "peak_deviation_m": response["peak_deviation_m"],
        "overshoot_ratio": response.get("overshoot_ratio"),
        "settling_time_s": response.get("return_settling_time_s"),
    }


def check_disturbance(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        row = _pulse_row(_push(run, tr, _axis(c), c["band"]))
        settled = row["settling_time_s"]
        ok &= (row["overshoot_ratio"] or 0.0) < c["overshoot_max"]
        ok &= settled is not None and settled <= c["settling_max"]
        rows.append({"run": run.label, **row})
    return ok, {k: c[k] for k in ("overshoot_max", "settling_max", "band")}, rows


def _claimed_stiffness(run, axis: int) -> float:
    """The stiffness the scenario claims for a run: its `values: {stiffness}` if given, else
    the one it sets on the controller."""
    return float(run.values.get("stiffness", run.controller["stiffness"][axis]))


def check_stiffness(scenario, runs, traces):
    """Hooke's law from the simulator's side: the push it applied over K times the deflection
    of its measured tip from where the tip rested before the push. The controller's commanded
    force over K x is listed too, as a secondary column: at rest it is -K e by construction."""
    c = scenario.check
    axis = _axis(c)
    robot = load(runs[0].robot)
    rows, ok, products = [], True, []
    for run, tr in zip(runs, traces, strict=True):
        K = _claimed_stiffness(run, axis)
        response = _push(
            run, tr, axis, metrics.DEFAULT_BAND, c.get("steady", metrics.DEFAULT_STEADY)
        )
        response = response or {"force_n": math.nan}
        # The static deflection from where the tip rested before the push (None: not settled).
        deflection = response.get("static_deflection_m") or math.nan
        push = response["force_n"]
        ratio = metrics.hooke_ratio(push, deflection, K) if math.isfinite(deflection) else None
        steady = _window(tr, run.duration - c.get("steady", 0.5), run.duration)
        steady &= np.all(np.isfinite(tr.tau), axis=1)  # states answered before the stop
        commanded = float(
            np.mean(resisting_force(robot, tr.q[steady][::10], tr.tau[steady][::10])[:, axis])
        )
        ok &= ratio is not None and abs(ratio - 1) < c["tolerance"]
        products.append(K * abs(deflection))
        rows.append({
            "run": run.label, "stiffness_n_per_m": K, "push_n": push, "deflection_m": deflection,
            "push_over_k_deflection": ratio,
            "measured_stiffness_n_per_m": response.get("stiffness_n_per_m"),
            "controller_force_over_k_deflection": abs(commanded) / (K * abs(deflection)),
        })  # fmt: skip
    spread = max(products) / min(products) - 1
    ok &= spread < c["tolerance"]
    return ok, {"tolerance": c["tolerance"], "k_times_deflection_spread": spread}, rows


def check_damping(scenario, runs, traces):
    """The return from a push against the second-order prediction with the model's Lambda."""
    c = scenario.check
    axis, tol = _axis(c), float(c["tolerance"])
    robot = load(runs[0].robot)
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        response = _push(run, tr, axis, c["band"])
        measured = _pulse_row(response)
        theory = predicted_pulse(robot, run, tr, axis, c["band"])
        expected = theory["full"]["overshoot_ratio"]
        ok &= measured["overshoot_ratio"] is not None
        ok &= abs((measured["overshoot_ratio"] or 0.0) - expected) <= tol
        zeta = (response or {}).get("damping_ratio")
        fit = (
            {
                "measured_damping_ratio": zeta,
                "measured_omega_n_rad_s": response["omega_n_rad_s"],
                "fit_damping_ratio": response["fit_damping_ratio"],
            }
            if zeta is not None
            else {"measured_damping_ratio_min": (response or {}).get("damping_ratio_min")}
        )
        rows.append({
            "run": run.label, "damping_ratio": float(run.controller["damping_ratio"]),
            "overshoot_ratio": measured["overshoot_ratio"], "predicted_overshoot_ratio": expected,
            "predicted_overshoot_ratio_axis_only": theory["axis"]["overshoot_ratio"],
            "mass_kg": theory["mass_kg"], "omega_n_rad_s": theory["omega_n_rad_s"],
            "peak_deviation_m": measured["peak_deviation_m"],
            "predicted_peak_deviation_m": theory["full"]["peak_deviation_m"], **fit,
        })  # fmt: skip
    overshoots = [
        r["overshoot_ratio"] or 0.0 for r in sorted(rows, key=lambda r: r["damping_ratio"])
    ]
    ok &= all(a > b for a, b in zip(overshoots, overshoots[1:], strict=False))
    return ok, {"tolerance": tol, "overshoot_falls_with_damping": ok}, rows


def check_selective(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        _, t_off = _push_times(run)[:2]
        responses = [
            _push(run, tr, k, c["band"]) or {"peak_deviation_m": math.nan} for k in range(3)
        ]
        peaks = np.array([r["peak_deviation_m"] for r in responses])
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


def _completion(run, tr: Trace, band: float) -> dict:
    """When the loops are done, on the simulator's tip: with waypoints, its arrival at the
    last of them (each counted once the one before was reached); else the last time it was
    farther than ``band`` from the line's end."""
    if not run.waypoints:
        final = tr.target[np.all(np.isfinite(tr.target), axis=1)][-1]  # the line's end
        return {"completion_time_s": metrics.completion_time(tr.time, tr.tip, final, band)}
    offsets = np.array(run.waypoints["offsets"], dtype=float)
    goals = tr.tip[0] + np.tile(offsets, (int(run.waypoints.get("loops", 1)), 1))
    arrivals = metrics.arrival_times(tr.time, tr.tip, goals, band)
    # The loops start when the first goal is commanded (over DDS the conductor may reach the
    # controller some time into the run): the first target away from the start.
    away = np.linalg.norm(tr.target - tr.tip[0], axis=1) > 1e-4
    t0 = float(tr.time[np.flatnonzero(away)[0]]) if away.any() else 0.0
    arrivals = [a - t0 for a in arrivals]
    done = len(arrivals) == len(goals)
    return {
        "completion_time_s": arrivals[-1] if done else None,
        "ends_reached": len(arrivals),
        "first_stroke_s": arrivals[0] if arrivals else None,
    }


def check_gain_sweep(scenario, runs, traces):
    """Completion time of the loops against the stiffness: it must fall as K grows (and, with
    `speedup_min`, the softest run take at least that many times as long as the stiffest)."""
    c = scenario.check
    rows = []
    for run, tr in zip(runs, traces, strict=True):
        rows.append({
            "run": run.label, "stiffness_n_per_m": float(run.controller["stiffness"][0]),
            **_completion(run, tr, c["band"]),
            "peak_velocity_noise_m_s": metrics.velocity_noise(
                tr.tip_velocity, int(c.get("smoothing", 50))
            ),
        })  # fmt: skip
    rows.sort(key=lambda r: r["stiffness_n_per_m"])
    times = [r["completion_time_s"] for r in rows]
    if None in times:
        return False, {"completion_time_decreasing": False, "all_loops_done": False}, rows
    ok = all(a > b for a, b in zip(times, times[1:], strict=False))
    limits = {"completion_time_decreasing": ok}
    if "speedup_min" in c:
        ratio = times[0] / times[-1]
        limits.update(speedup=ratio, speedup_min=c["speedup_min"])
        ok &= ratio >= c["speedup_min"]
    return ok, limits, rows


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


CHECKS = {
    "hold": check_hold,
    "tracking": check_tracking,
    "disturbance": check_disturbance,
    "stiffness": check_stiffness,
    "damping": check_damping,
    "selective": check_selective,
    "gain_sweep": check_gain_sweep,
    "obstacle": check_obstacle,
    "teleop": check_teleop,
    "teleop_delay": lambda *args: _teleop_delay().check_teleop_delay(*args),
}


def _teleop_delay():
    from dvrk_impedance.experiments import teleop_delay

    return teleop_delay


def evaluate(scenario, traces: list[Trace]) -> dict:
    """Verdict and numbers of a scenario from its runs' traces (in `scenario.runs` order)."""
    passed, limits, rows = CHECKS[scenario.check["kind"]](scenario, scenario.runs, traces)
    return {
        "scenario": scenario.name,
        "title": scenario.title,
        "passed": bool(passed),
        "criteria": limits,
        "runs": rows,
        "paper": getattr(scenario, "paper", ""),
    }
