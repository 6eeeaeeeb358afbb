"""What happened to an arm in a recorded run: its events (pushes, setpoint steps and ramps,
contacts, or nothing: a hold), each measured with the model that fits it. dvrk-analyze prints
this; the scenario checks call the same functions on the same trace (pure: no ROS).

- a **push** (from the force the simulator applied, ``sim/applied_wrench``, else the arm's
  ``spatial/measured_cf``), on each axis that carries it: a pulse's free return (overshoot,
  settling, damping ratio and natural frequency of the second-order model through its first
  swing and of a least-squares fit of all of it, log decrement where it rings) or a
  sustained push's static deflection and stiffness K = F / deflection
  (:func:`.metrics.push_response`);
- a **setpoint step** (the desired position jumps): the step response on its axis (overshoot,
  the damping ratio it implies, settling), the arrival within the band, and the arrivals'
  completion time over a series of steps;
- a **setpoint ramp** (the desired position moves): tracking error, completion time;
- a **contact** (``spatial/measured_cf`` when the push comes from the simulator): onset, peak;
- a **hold** (none of these): the joints' drift.

Times are relative to the trace's first state, s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dvrk_impedance.experiments import metrics
from dvrk_impedance.experiments.trace import Trace

DEFAULTS = {
    "band": metrics.DEFAULT_BAND,
    "step_min": metrics.DEFAULT_STEP_MIN,
    "force_min": metrics.DEFAULT_FORCE_MIN,
    "steady": metrics.DEFAULT_STEADY,
    "smoothing": metrics.DEFAULT_SMOOTHING,
}
RAMP_MIN = 1e-3  # m/s: a desired position moving faster than this is a ramp
AXIS_SHARE = 0.1  # an axis carries a push when its force is at least this share of the push's


def _scene_contact(tr: Trace) -> bool:
    """measured_cf is a contact with the scene (not a push): the simulator applied the pushes,
    or the bag records scene objects."""
    return bool(tr.sources.get("contact") and (tr.sources.get("push") or tr.objects))


def push_force(tr: Trace) -> tuple[np.ndarray, str | None, str]:
    """(force (N, 3) [N], its topic or None, what it is): what the simulator applied when the
    bag has it, else the arm's measured_cf (unless that is a contact with a simulated scene)."""
    if tr.sources.get("push"):
        return tr.push, tr.sources["push"], "applied by the simulator"
    if tr.sources.get("contact") and not _scene_contact(tr):
        return tr.contact, tr.sources["contact"], "estimated by the arm"
    return tr.push, None, "none"


def pushes(tr: Trace, force: np.ndarray, force_min: float) -> list[tuple[float, Any, float]]:
    """(onset, release or None, end of its window: the next onset or the end) of each push."""
    found = metrics.push_events(tr.time, force, force_min)
    ends = [on for on, _ in found[1:]] + [float(tr.time[-1])] * bool(found)
    return [(on, off, end) for (on, off), end in zip(found, ends, strict=True)]


def push_on_axis(tr: Trace, force: np.ndarray, push, axis: int, band: float, steady: float):
    """:func:`.metrics.push_response` of the tracking error on ``axis`` for one of
    :func:`pushes`."""
    t_on, t_off, t_end = push
    return metrics.push_response(
        tr.time, tr.error[:, axis], t_on, t_off, force=force[:, axis], t_end=t_end, band=band,
        steady=steady,
    )  # fmt: skip


def _model(response: dict) -> str:
    if response["kind"] == "sustained push":
        if not response["settled"]:
            return "held to the end, not settled: no static deflection"
        return "static deflection: K = F / deflection" + (
            "; then its release" if "overshoot_ratio" in response else ""
        )
    if response.get("damping_ratio") is not None:
        rings = response.get("damping_ratio_log_decrement") is not None
        return "free response after release: second-order model through its first swing" + (
            "; log decrement" if rings else ""
        )
    bound = response.get("damping_ratio_min", metrics.NO_OVERSHOOT_ZETA)
    return f"free response after release: no overshoot (damping ratio {bound} or more)"


def push_events(tr: Trace, p: dict) -> list[dict]:
    force, topic, _ = push_force(tr)
    out = []
    for push in pushes(tr, force, p["force_min"]):
        t_on, t_off, _ = push
        held = (tr.time >= t_on) & (tr.time < (t_off if t_off is not None else np.inf))
        mean = np.nanmean(force[held], axis=0)
        axes = {}
        for k, axis in enumerate(metrics.AXES):
            if abs(mean[k]) >= AXIS_SHARE * np.linalg.norm(mean):
                response = push_on_axis(tr, force, push, k, p["band"], p["steady"])
                axes[axis] = {**response, "model": _model(response)}
        out.append({
            "event": "push", "t_on_s": t_on, "t_off_s": t_off, "force_n": mean.tolist(),
            "force_topic": topic, "axes": axes,
        })  # fmt: skip
    return out


def step_events(tr: Trace, p: dict) -> list[dict]:
    """One entry for the desired position's jumps: each step's time, size and arrival, and
    the completion of the series (the last arrival after the first step)."""
    steps = metrics.setpoint_steps(tr.time, tr.target, p["step_min"])
    finite = np.flatnonzero(np.all(np.isfinite(tr.target), axis=1))
    # A first setpoint away from where the arm starts is a step from the start.
    if len(finite) and np.linalg.norm(tr.target[finite[0]] - tr.tip[0]) >= p["step_min"]:
        steps.insert(0, int(finite[0]))
    if not steps:
        return []
    goals = tr.target[steps]
    first = steps[0]
    arrivals = metrics.arrival_times(tr.time[first:], tr.tip[first:], goals, p["band"])
    t0 = float(tr.time[first])
    rows = []
    ends = [float(tr.time[k]) for k in steps[1:]] + [float(tr.time[-1])]
    for i, k in enumerate(steps):
        jump = tr.target[k] - (tr.tip[0] if k == finite[0] else tr.target[k - 1])
        axis = int(np.argmax(np.abs(jump)))
        response = metrics.step_response(
            tr.time, tr.tip[:, axis], float(tr.time[k]), t_end=ends[i], band=p["band"],
            steady_fraction=metrics.DEFAULT_STEADY_FRACTION,
        )  # fmt: skip
        rows.append({
            "t_s": float(tr.time[k]), "size_m": float(np.linalg.norm(jump)),
            "axis": metrics.AXES[axis],
            "arrival_s": arrivals[i] - float(tr.time[k]) if i < len(arrivals) else None,
            **{key: v for key, v in response.items() if key not in ("event_time_s",)},
        })  # fmt: skip
    return [{
        "event": "setpoint steps",
        "model": "step response on the step's axis (overshoot, damping from it, settling); "
        "arrival within the band of each new setpoint",
        "count": len(steps), "steps": rows, "arrivals": len(arrivals),
        "first_arrival_s": arrivals[0] - t0 if arrivals else None,
        "completion_time_s": arrivals[-1] - t0 if len(arrivals) == len(steps) else None,
    }]  # fmt: skip


def ramp_events(tr: Trace, p: dict) -> list[dict]:
    """The span over which the desired position moves (jumps left out): tracking error over it
    and the completion time (the tip within the band of the ramp's end from then on)."""
    finite = np.all(np.isfinite(tr.target), axis=1)
    t, target = tr.time[finite], tr.target[finite]
    if len(t) < 3:
        return []
    moved, dt = np.linalg.norm(np.diff(target, axis=0), axis=1), np.diff(t)
    # A state recorded twice (a lockstep simulator's first, sent again until answered) is
    # no motion, not 0 / 0.
    speed = np.divide(moved, dt, out=np.zeros_like(moved), where=dt > 0)
    jump = moved >= p["step_min"]
    moving = np.flatnonzero((speed > RAMP_MIN) & ~jump)
    if len(moving) < 2:
        return []
    t_start, t_stop = float(t[moving[0]]), float(t[moving[-1] + 1])
    during = (tr.time >= t_start) & (tr.time <= t_stop)
    return [{
        "event": "setpoint ramp", "model": "tracking error", "t_start_s": t_start,
        "t_end_s": t_stop, **metrics.tracking_error(tr.error[during]),
        "completion_time_s": metrics.completion_time(tr.time, tr.tip, target[-1], p["band"]),
    }]  # fmt: skip


def contact_events(tr: Trace, p: dict) -> list[dict]:
    """Contact on the tip (measured_cf) above force_min, when measured_cf is the scene's."""
    if not _scene_contact(tr):
        return []
    magnitude = np.linalg.norm(tr.contact, axis=1)
    touching = np.flatnonzero(magnitude > p["force_min"])
    if not len(touching):
        return []
    return [{
        "event": "contact", "model": "force on the tip", "t_on_s": float(tr.time[touching[0]]),
        "peak_force_n": float(magnitude.max()), "force_topic": tr.sources["contact"],
    }]  # fmt: skip


def joint_drift(tr: Trace) -> float | None:
    """max |q - q0| over the run and the joints, rad (m for a prismatic joint)."""
    return float(np.max(np.abs(tr.q - tr.q[0]))) if tr.q.size else None


def _tracking(error: np.ndarray) -> dict[str, Any]:
    """:func:`.metrics.tracking_error` of |e| and of each axis' e."""
    axes = {a: metrics.tracking_error(error[:, k : k + 1]) for k, a in enumerate(metrics.AXES)}
    return {**metrics.tracking_error(error), "axes": axes}


def arm_report(tr: Trace, **params: Any) -> dict[str, Any]:
    """Every metric the trace's signals allow, and for each one they do not, why.

    :param params: ``band`` [m], ``step_min`` [m], ``force_min`` [N], ``steady`` [s],
        ``smoothing`` [samples] (see ``DEFAULTS``).
    """
    p = {**DEFAULTS, **{k: v for k, v in params.items() if v is not None}}
    _, topic, what = push_force(tr)
    has_target = tr.sources.get("target") is not None
    events = push_events(tr, p) + contact_events(tr, p)
    if has_target:
        events += step_events(tr, p) + ramp_events(tr, p)
    unavailable: dict[str, str] = {}
    if not events and tr.q.size:
        events.append({"event": "hold", "model": "drift from the first state",
                       "joint_drift_rad": joint_drift(tr)})  # fmt: skip
    # The target at the tip's samples (interpolated within its span): none where they never
    # overlap in time (a short bag's setpoint_cp stamped after its last measured_cp).
    tracked = has_target and bool(np.isfinite(tr.error).all(axis=1).any())
    if not has_target:
        unavailable["tracking"] = "no setpoint_cp (controller/ or the arm's) in the bag"
    elif not tracked:
        unavailable["tracking"] = (
            f"{tr.sources['target']} and the measured tip never overlap in time"
        )
    if topic is None:
        unavailable["pushes"] = (
            "no sim/applied_wrench in the bag (its measured_cf is the scene's contact)"
            if _scene_contact(tr)
            else "no sim/applied_wrench nor spatial/measured_cf in the bag"
        )
    axes = [a for e in events if e["event"] == "push" for a in e["axes"].values()]
    no_push = unavailable.get("pushes", "no push in the bag")
    if not any(a.get("stiffness_n_per_m") is not None for a in axes):
        unavailable["stiffness"] = "no push held until the arm settled" if axes else no_push
    if not any("overshoot_ratio" in a for a in axes):
        unavailable["damping_ratio"] = (
            "no push released in the bag (no free response)" if axes else no_push
        )
    if tr.sources.get("q") is None:
        unavailable["joint_drift"] = "no measured_js in the bag"
    noise = None
    if tr.sources.get("tip_velocity") and len(tr.t) > 2 * p["smoothing"] + 1:
        noise = metrics.velocity_noise(tr.tip_velocity, int(p["smoothing"]))
    else:
        unavailable["velocity_noise"] = "no measured_cv in the bag (or too short)"
    return {
        "samples": len(tr.t),
        "duration_s": float(tr.time[-1]),
        "force_source": {"topic": topic, "what": what},
        "params": p,
        "tracking": _tracking(tr.error) if tracked else None,
        "velocity_noise_m_s": noise,
        "objects_moved_m": {
            name: float(np.nanmax(np.linalg.norm(pos - pos[0], axis=1)))
            for name, pos in tr.objects.items()
        },
        "events": events,
        "unavailable": unavailable,
    }
