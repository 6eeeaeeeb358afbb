"""Summary and control metrics of a recorded impedance-control run (pure: no rclpy).

Inputs are the topics of one arm namespace ``/<arm>`` loaded by :func:`.bags.read_bag`:

- ``/<arm>/measured_cp`` (PoseStamped): actual tip position ``y(t)``, m;
- ``/<arm>/setpoint_cp`` (PoseStamped): desired tip position ``d(t)``, m;
- optional ``/<arm>/spatial/measured_cf`` or ``/<arm>/sim/applied_wrench`` (WrenchStamped): the
  external force on the tip, N; ``/<arm>/measured_cv`` (TwistStamped) and ``/<arm>/servo_jf``
  (JointState efforts) for the plots.

All times are header stamps (simulation time), s, reported relative to the first
``measured_cp`` stamp. The desired position is linearly interpolated onto the measured stamps
(no extrapolation: measured samples outside the setpoint's time span are dropped). The tracking
error is ``e(t) = y(t) - d(t)`` per Cartesian axis x, y, z.

Every result is a plain, JSON-serialisable dict (floats, ints, strings, None).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from dvrk_impedance.bags import FAST_TYPES, Bag, BagError

AXES = ("x", "y", "z")
POSE = "geometry_msgs/msg/PoseStamped"
WRENCH = "geometry_msgs/msg/WrenchStamped"

DEFAULT_BAND = 5e-4  # m, settling band half-width
DEFAULT_STEP_MIN = 1e-3  # m, smallest setpoint jump between two samples counted as a step
DEFAULT_FORCE_MIN = 0.2  # N, force magnitude that marks a push (onset / release at half)
DEFAULT_STEADY_FRACTION = 0.2  # last fraction of the response window taken as steady state
PRE_EVENT_WINDOW = 0.05  # s, averaging window for the value before an event
MIN_DEFLECTION = 1e-6  # m, below this the stiffness F/deflection is undefined
MIN_OVERSHOOT = 1e-3  # fraction: a smaller overshoot is noise (it would mean zeta > 0.91)


class AnalysisError(BagError):
    """The bag lacks what an analysis needs (names the file and the missing topics)."""


# --------------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------------


def _rate(times: np.ndarray) -> float | None:
    """Mean rate (count - 1) / span in Hz, None with fewer than 2 samples or zero span."""
    if len(times) < 2:
        return None
    span = float(times[-1] - times[0])
    return (len(times) - 1) / span if span > 0 else None


def summarize(bag: Bag) -> dict[str, Any]:
    """File-level facts: path, size, completeness, duration, per-topic type / count / rates.

    ``duration_s`` spans the first to last log (receive, wall-clock) time over all topics.
    Per topic, ``rate_hz`` is the mean receive rate and ``stamp_rate_hz`` the mean rate in
    header-stamp (simulation) time, where the type has a header.
    """
    topics: dict[str, Any] = {}
    for name, info in sorted(bag.topics.items()):
        entry: dict[str, Any] = {"type": info.msg_type, "count": info.count}
        entry["rate_hz"] = _rate(bag.log_times(name))
        entry["stamp_rate_hz"] = None
        if info.count and info.msg_type in FAST_TYPES:  # cheap to decode: has a header stamp
            entry["stamp_rate_hz"] = _rate(np.sort(bag.topic(name).stamp))
        topics[name] = entry
    return {
        "path": str(bag.path),
        "size_bytes": bag.size,
        "complete": bag.complete,
        "truncated": bag.truncated,
        "start_time_s": bag.start_time,
        "duration_s": bag.duration,
        "message_count": bag.message_count,
        "topics": topics,
    }


# --------------------------------------------------------------------------------------------
# Numeric cores (arrays in, floats out)
# --------------------------------------------------------------------------------------------


def interpolate_setpoint(
    t_measured: np.ndarray, t_setpoint: np.ndarray, p_setpoint: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Desired position at the measured stamps.

    :param t_measured: (N,) measured stamps, s, increasing.
    :param t_setpoint: (M,) setpoint stamps, s.
    :param p_setpoint: (M, 3) desired positions, m.
    :returns: (mask (N,) bool of measured samples inside the setpoint's span,
        d (K, 3) desired positions at ``t_measured[mask]``).
    """
    order = np.argsort(t_setpoint, kind="stable")
    ts, ps = t_setpoint[order], p_setpoint[order]
    mask = (t_measured >= ts[0]) & (t_measured <= ts[-1])
    tm = t_measured[mask]
    d = np.column_stack([np.interp(tm, ts, ps[:, k]) for k in range(ps.shape[1])])
    return mask, d


def damping_from_overshoot(overshoot: float) -> float | None:
    """Damping ratio of a 2nd-order system (no zeros) from its fractional step overshoot.

    ``zeta = -ln(Mp) / sqrt(pi^2 + ln(Mp)^2)`` for ``0 < Mp < 1``; None for ``Mp <= 0``
    (no overshoot: ``zeta >= 1``, not identifiable) and 0 for ``Mp >= 1``.
    """
    if overshoot <= 0.0:
        return None
    if overshoot >= 1.0:
        return 0.0
    log_mp = math.log(overshoot)
    return -log_mp / math.sqrt(math.pi**2 + log_mp**2)


def damping_from_log_decrement(peaks: list[float]) -> float | None:
    """Damping ratio from successive same-sign peak amplitudes ``x0, x1, ... xn`` (> 0).

    ``delta = ln(x0 / xn) / n``, ``zeta = delta / sqrt(4 pi^2 + delta^2)``; None for < 2 peaks.
    """
    if len(peaks) < 2 or peaks[0] <= 0 or peaks[-1] <= 0:
        return None
    delta = math.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    return delta / math.sqrt(4 * math.pi**2 + delta**2)


def _positive_lobe_peaks(t: np.ndarray, dev: np.ndarray, floor: float) -> list[float]:
    """Maximum of ``dev`` over each run where ``dev > 0`` whose maximum exceeds ``floor``."""
    peaks: list[float] = []
    positive = dev > 0
    edges = np.flatnonzero(np.diff(positive.astype(np.int8))) + 1
    bounds = np.concatenate(([0], edges, [len(dev)]))
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        if positive[start]:
            peak = float(dev[start:stop].max())
            if peak > floor:
                peaks.append(peak)
    return peaks


def step_response(
    t: np.ndarray,
    y: np.ndarray,
    t_event: float,
    *,
    t_end: float | None = None,
    band: float = DEFAULT_BAND,
    steady_fraction: float = DEFAULT_STEADY_FRACTION,
) -> dict[str, Any]:
    """Transient metrics of one axis after a step (setpoint jump or force onset).

    :param t: (N,) stamps, s, increasing. :param y: (N,) measured position on the axis, m.
    :param t_event: time of the step, s. :param t_end: end of the response window (default
        last sample). :param band: settling band half-width, m.

    Definitions, over the window ``t_event <= t <= t_end``:

    - ``initial_m`` y0: mean of y over the ``PRE_EVENT_WINDOW`` s before ``t_event`` (first
      window sample if there is none);
    - ``final_m`` yf: mean of y over the last ``steady_fraction`` of the window;
    - ``step_m`` A = yf - y0;
    - ``overshoot_pct`` = 100 * max(0, max_t sign(A) (y - yf)) / |A|, i.e. the peak excursion
      past the final value as a percentage of the step; None when |A| < band;
    - ``peak_time_s``: time of that peak after ``t_event``;
    - ``settling_time_s``: time after ``t_event`` of the first sample from which
      |y - yf| <= band holds to the end of the window (0 if always inside; None if the last
      sample is outside, i.e. not settled);
    - ``damping_ratio``: from the overshoot (:func:`damping_from_overshoot`), None without
      overshoot (below ``MIN_OVERSHOOT``);
    - ``damping_ratio_log_decrement``: from the successive peaks of sign(A)(y - yf) above
      ``band`` (:func:`damping_from_log_decrement`), None with fewer than 2 peaks.
    """
    t_end = float(t[-1]) if t_end is None else float(t_end)
    window = (t >= t_event) & (t <= t_end)
    result: dict[str, Any] = {
        "event_time_s": float(t_event),
        "window_end_s": t_end,
        "initial_m": None,
        "final_m": None,
        "step_m": None,
        "overshoot_pct": None,
        "peak_time_s": None,
        "settling_time_s": None,
        "damping_ratio": None,
        "damping_ratio_log_decrement": None,
    }
    if window.sum() < 3:
        return result
    tw, yw = t[window], y[window]
    before = (t < t_event) & (t >= t_event - PRE_EVENT_WINDOW)
    y0 = float(y[before].mean()) if before.any() else float(yw[0])
    steady = tw >= t_end - steady_fraction * (t_end - t_event)
    yf = float(yw[steady].mean())
    step = yf - y0
    result.update(initial_m=y0, final_m=yf, step_m=step)

    outside = np.abs(yw - yf) > band
    if not outside.any():
        result["settling_time_s"] = 0.0
    elif not outside[-1]:
        last_out = int(np.flatnonzero(outside)[-1])
        result["settling_time_s"] = float(tw[last_out + 1] - t_event)

    if abs(step) >= band:
        dev = np.sign(step) * (yw - yf)
        k = int(np.argmax(dev))
        overshoot = max(0.0, float(dev[k])) / abs(step)
        result["overshoot_pct"] = 100.0 * overshoot
        if overshoot >= MIN_OVERSHOOT:
            result["peak_time_s"] = float(tw[k] - t_event)
            result["damping_ratio"] = damping_from_overshoot(overshoot)
        peaks = _positive_lobe_peaks(tw, dev, band)
        result["damping_ratio_log_decrement"] = damping_from_log_decrement(peaks)
    return result


def _first_step(t_sp: np.ndarray, p_sp: np.ndarray, step_min: float) -> float | None:
    """Stamp of the sample after the largest jump between consecutive setpoints, if >= step_min."""
    if len(t_sp) < 2:
        return None
    jumps = np.abs(np.diff(p_sp))
    k = int(np.argmax(jumps))
    return float(t_sp[k + 1]) if jumps[k] >= step_min else None


def _push_window(t_f: np.ndarray, force: np.ndarray, force_min: float) -> tuple[float, float]:
    """(onset, release) stamps of a push: |F| first >= force_min, then first < force_min / 2.

    NaN onset when no push; release = last stamp when the push lasts to the end.
    """
    magnitude = np.linalg.norm(force, axis=1)
    on = np.flatnonzero(magnitude >= force_min)
    if len(on) == 0:
        return math.nan, math.nan
    onset = int(on[0])
    off = np.flatnonzero(magnitude[onset:] < force_min / 2)
    release = float(t_f[onset + off[0]]) if len(off) else float(t_f[-1])
    return float(t_f[onset]), release


# --------------------------------------------------------------------------------------------
# Per-arm metrics
# --------------------------------------------------------------------------------------------


def find_arms(bag: Bag) -> list[str]:
    """Arm namespaces (without '/') having both measured_cp and setpoint_cp, sorted."""
    arms = []
    for name in bag.topics:
        if name.endswith("/measured_cp"):
            ns = name[: -len("/measured_cp")]
            if f"{ns}/setpoint_cp" in bag.topics and ns.count("/") == 1:
                arms.append(ns[1:])
    return sorted(arms)


def _sorted_by_stamp(data: Any, key: str) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(data.stamp, kind="stable")
    return data.stamp[order], data[key][order]


def _has_wrenches(bag: Bag, name: str) -> bool:
    info = bag.topics.get(name)
    return info is not None and info.count > 0 and info.msg_type == WRENCH


def _force_source(bag: Bag, arm: str) -> str | None:
    for suffix in ("spatial/measured_cf", "sim/applied_wrench"):
        if _has_wrenches(bag, f"/{arm}/{suffix}"):
            return f"/{arm}/{suffix}"
    return None


def arm_metrics(
    bag: Bag,
    arm: str,
    *,
    band: float = DEFAULT_BAND,
    step_min: float = DEFAULT_STEP_MIN,
    force_min: float = DEFAULT_FORCE_MIN,
    steady_fraction: float = DEFAULT_STEADY_FRACTION,
    t_event: float | None = None,
    t_end: float | None = None,
) -> dict[str, Any]:
    """Control metrics of one arm per Cartesian axis, comparing measured_cp with setpoint_cp.

    Per axis (keys ``x``, ``y``, ``z``), besides the :func:`step_response` fields:

    - ``rms_error_m`` / ``max_error_m``: sqrt(mean(e^2)) and max |e| over all matched samples;
    - ``event``: what the transient metrics refer to: ``"setpoint_step"`` (largest jump of the
      desired position on this axis, if >= ``step_min``), else ``"push"`` (the external force
      magnitude first reaching ``force_min``; the window ends when it falls below half of it),
      else ``"given"`` (``t_event`` passed in, relative s), else None (no transient metrics);
    - ``steady_deflection_m`` δ = mean(e) over the steady window (the last ``steady_fraction``
      of the response window, or of the whole recording without an event);
    - ``steady_force_n`` F = mean external force on the axis over the same window, from
      ``spatial/measured_cf`` (else ``sim/applied_wrench``) interpolated onto measured stamps;
    - ``stiffness_n_per_m`` K = F / δ, positive when the arm yields along the push; None when
      |δ| < 1 µm or |F| < ``force_min``.

    Times (``event_time_s``, ``window_end_s``, ``t_event``, ``t_end``) are relative to the first
    measured_cp stamp.
    """
    cp_name, sp_name = f"/{arm}/measured_cp", f"/{arm}/setpoint_cp"
    missing = [n for n in (cp_name, sp_name) if n not in bag.topics or not bag.topics[n].count]
    if missing:
        raise AnalysisError(f"{bag.path}: no messages on {', '.join(missing)}")
    for name in (cp_name, sp_name):
        if bag.topics[name].msg_type != POSE:
            raise AnalysisError(f"{bag.path}: {name} is {bag.topics[name].msg_type}, not {POSE}")
    t_m, p_m = _sorted_by_stamp(bag.topic(cp_name), "position")
    t_s, p_s = _sorted_by_stamp(bag.topic(sp_name), "position")
    mask, desired = interpolate_setpoint(t_m, t_s, p_s)
    if mask.sum() < 2:
        raise AnalysisError(
            f"{bag.path}: {cp_name} and {sp_name} stamps do not overlap in time "
            f"(measured {t_m[0]:.3f}..{t_m[-1]:.3f} s, setpoint {t_s[0]:.3f}..{t_s[-1]:.3f} s)"
        )
    t0 = float(t_m[0])
    t, y = t_m[mask] - t0, p_m[mask]
    error = y - desired

    force_name = _force_source(bag, arm)
    force = np.full_like(y, np.nan)
    push = (math.nan, math.nan)
    if force_name is not None:
        t_f, f = _sorted_by_stamp(bag.topic(force_name), "force")
        t_f = t_f - t0
        force = np.column_stack([np.interp(t, t_f, f[:, k]) for k in range(3)])
        push_name = f"/{arm}/sim/applied_wrench"  # the cause gives the cleanest onset
        if _has_wrenches(bag, push_name):
            t_f, f = _sorted_by_stamp(bag.topic(push_name), "force")
            t_f = t_f - t0
        push = _push_window(t_f, f, force_min)

    t_sp_rel = np.sort(t_s) - t0
    axes: dict[str, Any] = {}
    for k, axis in enumerate(AXES):
        entry: dict[str, Any] = {
            "rms_error_m": float(np.sqrt(np.mean(error[:, k] ** 2))),
            "max_error_m": float(np.max(np.abs(error[:, k]))),
        }
        step_t = _first_step(t_sp_rel, p_s[np.argsort(t_s, kind="stable"), k], step_min)
        if t_event is not None:
            event, ev_t, ev_end = "given", float(t_event), t_end
        elif step_t is not None:
            event, ev_t, ev_end = "setpoint_step", step_t, t_end
        elif not math.isnan(push[0]):
            event, ev_t, ev_end = "push", push[0], push[1] if t_end is None else t_end
        else:
            event, ev_t, ev_end = None, None, t_end
        entry["event"] = event
        if ev_t is not None:
            entry.update(
                step_response(
                    t, y[:, k], ev_t, t_end=ev_end, band=band, steady_fraction=steady_fraction
                )
            )
            w_start, w_end = ev_t, entry["window_end_s"]
        else:
            w_start, w_end = float(t[0]), float(t[-1]) if t_end is None else t_end
        steady = (t >= w_end - steady_fraction * (w_end - w_start)) & (t <= w_end)
        if not steady.any():
            steady = np.ones_like(t, dtype=bool)
        deflection = float(error[steady, k].mean())
        steady_force = float(force[steady, k].mean()) if force_name else None
        entry["steady_deflection_m"] = deflection
        entry["steady_force_n"] = steady_force
        stiff = None
        if steady_force is not None and abs(deflection) >= MIN_DEFLECTION:
            if abs(steady_force) >= force_min:
                stiff = steady_force / deflection
        entry["stiffness_n_per_m"] = stiff
        axes[axis] = entry

    return {
        "arm": arm,
        "samples": int(mask.sum()),
        "duration_s": float(t[-1] - t[0]),
        "force_topic": force_name,
        "params": {
            "band_m": band,
            "step_min_m": step_min,
            "force_min_n": force_min,
            "steady_fraction": steady_fraction,
        },
        "axes": axes,
    }


def analyze(bag: Bag, arm: str | None = None, **params: Any) -> dict[str, Any]:
    """Summary plus :func:`arm_metrics` for ``arm`` (default: every arm found).

    :raises AnalysisError: no arm with both measured_cp and setpoint_cp, or ``arm`` lacking them.
    """
    arms = [arm] if arm else find_arms(bag)
    if not arms:
        have = ", ".join(sorted(bag.topics)) or "none"
        raise AnalysisError(
            f"{bag.path}: no /<arm>/measured_cp with /<arm>/setpoint_cp to analyse (topics: {have})"
        )
    return _finite(
        {
            "summary": summarize(bag),
            "arms": {name: arm_metrics(bag, name, **params) for name in arms},
        }
    )


def _finite(value: Any) -> Any:
    """Replace NaN / inf floats by None (strict JSON), recursively."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# --------------------------------------------------------------------------------------------
# Plots
# --------------------------------------------------------------------------------------------


def plot(bag: Bag, out_dir: str | Path, arm: str | None = None) -> list[str]:
    """Write PNG plots per arm into ``out_dir`` (created); returns their paths.

    ``<arm>_position.png``: desired vs actual x/y/z; ``<arm>_velocity.png``: measured_cv linear
    velocity (or the finite difference of measured_cp); ``<arm>_joint_torque.png``: servo_jf
    efforts; ``<arm>_force.png``: tip force (measured_cf and applied wrench). Time axis:
    stamps relative to the first measured_cp stamp, s.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    arms = [arm] if arm else find_arms(bag)

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(str(path))

    for name in arms:
        ns = f"/{name}"
        t_m, p_m = _sorted_by_stamp(bag.topic(f"{ns}/measured_cp"), "position")
        t0 = float(t_m[0])
        fig, axs = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
        sp = f"{ns}/setpoint_cp"
        t_s, p_s = _sorted_by_stamp(bag.topic(sp), "position") if sp in bag.topics else (None, None)
        for k, axis in enumerate(AXES):
            axs[k].plot(t_m - t0, p_m[:, k] * 1e3, label="measured_cp")
            if t_s is not None:
                axs[k].plot(t_s - t0, p_s[:, k] * 1e3, "--", label="setpoint_cp")
            axs[k].set_ylabel(f"{axis} [mm]")
            axs[k].grid(True)
        axs[0].legend(loc="best")
        axs[0].set_title(f"{name}: desired vs actual tip position")
        axs[-1].set_xlabel("time [s]")
        save(fig, f"{name}_position.png")

        fig, ax = plt.subplots(figsize=(8, 4))
        cv = f"{ns}/measured_cv"
        if cv in bag.topics and bag.topics[cv].count and "linear" in bag.topic(cv):
            t_v, v = _sorted_by_stamp(bag.topic(cv), "linear")
            source = "measured_cv"
        else:
            t_v, v = t_m, np.gradient(p_m, t_m, axis=0) if len(t_m) > 1 else p_m * 0
            source = "d/dt measured_cp"
        for k, axis in enumerate(AXES):
            ax.plot(t_v - t0, v[:, k] * 1e3, label=axis)
        ax.set(
            title=f"{name}: tip linear velocity ({source})",
            xlabel="time [s]",
            ylabel="velocity [mm/s]",
        )
        ax.grid(True)
        ax.legend(loc="best")
        save(fig, f"{name}_velocity.png")

        jf = f"{ns}/servo_jf"
        if jf in bag.topics and bag.topics[jf].count and "effort" in bag.topic(jf):
            data = bag.topic(jf)
            t_j, effort = _sorted_by_stamp(data, "effort")
            fig, ax = plt.subplots(figsize=(8, 4))
            for j in range(effort.shape[1]):
                label = data.names[j] if j < len(data.names) else f"joint {j}"
                ax.plot(t_j - t0, effort[:, j], label=label)
            ax.set(
                title=f"{name}: commanded joint torques (servo_jf)",
                xlabel="time [s]",
                ylabel="effort [N·m or N]",
            )
            ax.grid(True)
            ax.legend(loc="best", fontsize="small", ncol=2)
            save(fig, f"{name}_joint_torque.png")

        sources = [
            s
            for s in ("spatial/measured_cf", "sim/applied_wrench")
            if _has_wrenches(bag, f"{ns}/{s}")
        ]
        if sources:
            fig, ax = plt.subplots(figsize=(8, 4))
            for s, style in zip(sources, ("-", "--"), strict=False):
                t_f, f = _sorted_by_stamp(bag.topic(f"{ns}/{s}"), "force")
                for k, axis in enumerate(AXES):
                    ax.plot(t_f - t0, f[:, k], style, label=f"{s} {axis}")
            ax.set(title=f"{name}: tip force", xlabel="time [s]", ylabel="force [N]")
            ax.grid(True)
            ax.legend(loc="best", fontsize="small")
            save(fig, f"{name}_force.png")
    return written
