"""A scenario's runs, measured: the recorded signals of each run (`trace`) and the pass
criteria of each check kind (`evaluate`). Pure: no ROS. The numbers come from
:mod:`dvrk_impedance.experiments.metrics`; the physical claims are judged on what the simulator
applied and measured (its recorded pushes, its measured_cp), the controller's own view being
at most a secondary column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dvrk_impedance.bags import read_bag
from dvrk_impedance.experiments import metrics
from dvrk_impedance.model.robot import load
from dvrk_impedance.topics import desired_pose


@dataclass
class Trace:
    """A run's recorded signals on the state's time base (header stamps, simulated seconds)."""

    t: np.ndarray  # (N,) [s]
    q: np.ndarray  # (N, n) [rad]
    tau: np.ndarray  # (N, n) commanded [N m]
    tip: np.ndarray  # (N, 3) measured tip position [m], base frame
    target: np.ndarray  # (N, 3) desired tip position (setpoint_cp answering the same state)
    push: np.ndarray  # (N, 3) force the simulator applied at the tip [N]
    contact: np.ndarray  # (N, 3) contact force the scene puts on the tip [N]
    tip_velocity: np.ndarray  # (N, 3) [m/s]
    objects: dict  # name -> (N, 3) positions
    peer: Trace | None = None  # teleop: the PSM's trace on the same stamps
    feedback: np.ndarray | None = None  # teleop: (N, 3) feedback force sent to this arm [N]

    @property
    def error(self) -> np.ndarray:
        return self.tip - self.target

    @property
    def time(self) -> np.ndarray:
        """Time since the first state [s]."""
        return self.t - self.t[0]


def _at(stamps_from, values, stamps_to, fill=np.nan):
    """Values at exactly the given stamps (matched to the microsecond; of several samples
    with one stamp, the last)."""
    out = np.full((len(stamps_to), values.shape[1]), fill)
    keys = np.rint(np.asarray(stamps_from) * 1e6).astype(np.int64)
    if keys.size == 0:
        return out
    unique, first_reversed = np.unique(keys[::-1], return_index=True)
    last = keys.size - 1 - first_reversed
    wanted = np.rint(np.asarray(stamps_to) * 1e6).astype(np.int64)
    k = np.minimum(np.searchsorted(unique, wanted), unique.size - 1)
    found = unique[k] == wanted
    out[found] = values[last[k[found]]]
    return out


def _applied_push(bag, ns: str, t: np.ndarray) -> np.ndarray:
    """(N, 3) push the simulator applied at each state, from its recorded applied_wrench."""
    topic = f"{ns}/sim/applied_wrench"
    if not (bag.topics.get(topic) and bag.topics[topic].count):
        return np.zeros((len(t), 3))
    w = bag.topic(topic)
    # Applied at its stamp when stamped ahead (scheduled), else when it arrived (log time).
    applied = np.maximum(w.stamp, w.t)
    order = np.argsort(applied, kind="stable")
    applied, force = applied[order], w.force[order]
    k = np.searchsorted(applied, t, side="right") - 1
    return np.where((k >= 0)[:, None], force[np.maximum(k, 0)], 0.0)


def trace(bag_path, arm: str) -> Trace:
    bag = read_bag(bag_path)
    ns = f"/{arm}"
    js = bag.topic(f"{ns}/measured_js")
    t = js.stamp
    cp = bag.topic(f"{ns}/measured_cp")
    tip = _at(cp.stamp, cp.position, t)
    target = np.full_like(tip, np.nan)
    sp_topic = desired_pose(bag.topics, arm)
    if sp_topic and bag.topics[sp_topic].count:
        sp = bag.topic(sp_topic)
        target = _at(sp.stamp, sp.position, t)
    tau = np.full_like(js.position, np.nan)  # a servo_cp-driven arm (a PSM) has no servo_jf
    if bag.topics.get(f"{ns}/servo_jf") and bag.topics[f"{ns}/servo_jf"].count:
        jf = bag.topic(f"{ns}/servo_jf")
        tau = _at(jf.stamp, jf.effort, t)
    cf = bag.topic(f"{ns}/spatial/measured_cf")
    contact = _at(cf.stamp, cf.force, t, fill=0.0)
    cv = bag.topic(f"{ns}/measured_cv")
    velocity = _at(cv.stamp, cv.linear, t)
    objects = {}
    for topic in bag.topics:
        if topic.startswith("/sim/") and topic.endswith("/measured_cp"):
            obj = bag.topic(topic)
            objects[topic.split("/")[2]] = _at(obj.stamp, obj.position, t)
    push = _applied_push(bag, ns, t)
    return Trace(t, js.position, tau, tip, target, push, contact, velocity, objects)


def trace_run(run, bag_path) -> Trace:
    """A run's trace; a teleop run's has its PSM's (`peer`) and the MTM's feedback force."""
    tr = trace(bag_path, run.arm)
    if run.teleop is None:
        return tr
    from dvrk_impedance.model.robot import default_arm
    from dvrk_impedance.topics import controller_servo_cf

    tr.peer = trace(bag_path, default_arm(run.teleop.get("psm", "psm")))
    w = read_bag(bag_path).topic(controller_servo_cf(run.arm))
    tr.feedback = _at(w.stamp, w.force, tr.t, fill=0.0)
    return tr


def resisting_force(robot, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(N, 3) force [N] the controller commands at the tip: F = J^T+ (tau - g), per sample."""
    out = np.zeros((len(q), 3))
    for k in range(len(q)):
        J = robot.jacobian(q[k])
        F = np.linalg.lstsq(J.T, tau[k] - robot.gravity(q[k]), rcond=None)[0]
        out[k] = F[:3]
    return out


def task_inertia(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Lambda, D_joints) at q from the Pinocchio model: the task inertia
    Lambda = (J M^-1 J^T)^-1 [kg; kg m^2] and the task damping the joints' own viscous damping
    B adds, Jbar^T B Jbar with Jbar = M^-1 J^T Lambda the dynamically consistent inverse."""
    J = robot.jacobian(q)
    MinvJT = np.linalg.solve(robot.mass_matrix(q), J.T)
    Lambda = np.linalg.inv(J @ MinvJT)
    Jbar = MinvJT @ Lambda
    return Lambda, Jbar.T @ np.diag(robot.damping) @ Jbar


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


def _pulse(run, tr: Trace, axis: int, band: float) -> dict:
    t_on, t_off = _push_times(run)[:2]
    return metrics.pulse_response(tr.time, tr.error[:, axis], t_on, t_off, band=band)


def check_disturbance(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        row = _pulse(run, tr, _axis(c), c["band"])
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
        t_on = _push_times(run)[0]
        before = _window(tr, t_on - metrics.PRE_EVENT_WINDOW, t_on) & (tr.time < t_on)
        steady = _window(tr, run.duration - c.get("steady", 0.5), run.duration)
        steady &= np.all(np.isfinite(tr.tau), axis=1)  # states answered before the stop
        deflection = float(np.mean(tr.tip[steady, axis]) - np.mean(tr.tip[before, axis]))
        push = float(np.mean(tr.push[steady, axis]))
        ratio = metrics.hooke_ratio(push, deflection, K)
        commanded = float(
            np.mean(resisting_force(robot, tr.q[steady][::10], tr.tau[steady][::10])[:, axis])
        )
        ok &= ratio is not None and abs(ratio - 1) < c["tolerance"]
        products.append(K * abs(deflection))
        rows.append({
            "run": run.label, "stiffness_n_per_m": K, "push_n": push, "deflection_m": deflection,
            "push_over_k_deflection": ratio,
            "controller_force_over_k_deflection": abs(commanded) / (K * abs(deflection)),
        })  # fmt: skip
    spread = max(products) / min(products) - 1
    ok &= spread < c["tolerance"]
    return ok, {"tolerance": c["tolerance"], "k_times_deflection_spread": spread}, rows


def predicted_response(robot, run, tr: Trace, axis: int) -> dict:
    """The response of a linear arm to the run's pushes: Lambda e'' + D e' + K e = F, Lambda
    the Pinocchio task inertia at the first state, D the controller's diagonal design
    2 zeta sqrt(Lambda_ii K_ii) plus what the joints' viscous damping adds. Returns the time
    base, e on ``axis`` for the full 6-D model and for that axis alone (m = Lambda_ii and the
    controller's damping only: exactly zeta), and m."""
    Lambda, D_joints = task_inertia(robot, tr.q[0])
    K = np.array(run.controller["stiffness"], dtype=float)
    zeta = float(run.controller.get("damping_ratio", 1.0))
    D = 2 * zeta * np.sqrt(np.diag(Lambda) * K)
    pushes = [
        (float(e["at"]), (list(e["push"]) + [0.0] * 6)[:6]) for e in run.events if "push" in e
    ]
    t = np.arange(len(tr.t)) * float(np.median(np.diff(tr.t)))  # the states' even grid
    full = metrics.second_order_response(Lambda, np.diag(D) + D_joints, np.diag(K), pushes, t)
    i = axis
    one = [(at, f[i : i + 1]) for at, f in pushes]
    single = metrics.second_order_response(
        Lambda[i : i + 1, i : i + 1], np.diag(D[i : i + 1]), np.diag(K[i : i + 1]), one, t
    )
    return {
        "t": t,
        "full": full[:, i],
        "axis": single[:, 0],
        "mass_kg": float(Lambda[i, i]),
        "omega_n_rad_s": math.sqrt(K[i] / Lambda[i, i]),
    }


def predicted_pulse(robot, run, tr: Trace, axis: int, band: float) -> dict:
    """What :func:`metrics.pulse_response` measures on :func:`predicted_response`."""
    theory = predicted_response(robot, run, tr, axis)
    t_on, t_off = _push_times(run)[:2]
    return {
        "mass_kg": theory["mass_kg"],
        "omega_n_rad_s": theory["omega_n_rad_s"],
        "full": metrics.pulse_response(theory["t"], theory["full"], t_on, t_off, band=band),
        "axis": metrics.pulse_response(theory["t"], theory["axis"], t_on, t_off, band=band),
    }


def check_damping(scenario, runs, traces):
    """The return from a push against the second-order prediction with the model's Lambda."""
    c = scenario.check
    axis, tol = _axis(c), float(c["tolerance"])
    robot = load(runs[0].robot)
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        measured = _pulse(run, tr, axis, c["band"])
        theory = predicted_pulse(robot, run, tr, axis, c["band"])
        expected = theory["full"]["overshoot_ratio"]
        ok &= abs(measured["overshoot_ratio"] - expected) <= tol
        rows.append({
            "run": run.label, "damping_ratio": float(run.controller["damping_ratio"]),
            "overshoot_ratio": measured["overshoot_ratio"], "predicted_overshoot_ratio": expected,
            "predicted_overshoot_ratio_axis_only": theory["axis"]["overshoot_ratio"],
            "mass_kg": theory["mass_kg"], "omega_n_rad_s": theory["omega_n_rad_s"],
            "peak_deviation_m": measured["peak_deviation_m"],
            "predicted_peak_deviation_m": theory["full"]["peak_deviation_m"],
        })  # fmt: skip
    overshoots = [r["overshoot_ratio"] for r in sorted(rows, key=lambda r: r["damping_ratio"])]
    ok &= all(a > b for a, b in zip(overshoots, overshoots[1:], strict=False))
    return ok, {"tolerance": tol, "overshoot_falls_with_damping": ok}, rows


def check_selective(scenario, runs, traces):
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        t_on, t_off = _push_times(run)[:2]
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


def check_teleop(scenario, runs, traces):
    """The two-arm contact scenario (experiments.teleop_check)."""
    from dvrk_impedance.experiments.teleop_check import check_teleop as check

    return check(scenario, runs, traces)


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
}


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
