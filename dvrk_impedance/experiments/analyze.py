"""dvrk-analyze BAG [--json] [--plot DIR]: summary and control metrics of a recorded run.

Inputs are the topics of one arm namespace ``/<arm>`` loaded by :func:`.bags.read_bag`:

- ``/<arm>/measured_cp`` (PoseStamped): actual tip position ``y(t)``, m;
- ``/<arm>/controller/setpoint_cp`` (PoseStamped; else the arm's ``/<arm>/setpoint_cp``):
  desired tip position ``d(t)``, m;
- optional ``/<arm>/spatial/measured_cf`` or ``/<arm>/sim/applied_wrench`` (WrenchStamped): the
  external force on the tip, N; ``/<arm>/measured_cv`` (TwistStamped) and ``/<arm>/servo_jf``
  (JointState efforts) for the plots.

All times are header stamps (simulation time), s, reported relative to the first
``measured_cp`` stamp. The desired position is linearly interpolated onto the measured stamps
(no extrapolation: measured samples outside the setpoint's time span are dropped). The metric
definitions are those of :mod:`dvrk_impedance.experiments.metrics`; every result is a plain,
JSON-serialisable dict (floats, ints, strings, None).

Bad input (missing, empty, truncated-before-data, non-MCAP file, or no topics to analyse)
prints one ``dvrk-analyze: error: ...`` line on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from dvrk_impedance.bags import FAST_TYPES, Bag, BagError, read_bag
from dvrk_impedance.errors import EXIT_BAD_INPUT
from dvrk_impedance.experiments import metrics
from dvrk_impedance.topics import desired_pose

POSE = "geometry_msgs/msg/PoseStamped"
WRENCH = "geometry_msgs/msg/WrenchStamped"


class AnalysisError(BagError):
    """The bag lacks what an analysis needs (names the file and the missing topics)."""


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


def find_arms(bag: Bag) -> list[str]:
    """Arm namespaces (without '/') having both measured_cp and setpoint_cp, sorted."""
    arms = []
    for name in bag.topics:
        if name.endswith("/measured_cp"):
            ns = name[: -len("/measured_cp")]
            if ns.count("/") == 1 and desired_pose(bag.topics, ns[1:]):
                arms.append(ns[1:])
    return sorted(arms)


def sorted_by_stamp(data: Any, key: str) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(data.stamp, kind="stable")
    return data.stamp[order], data[key][order]


def has_wrenches(bag: Bag, name: str) -> bool:
    info = bag.topics.get(name)
    return info is not None and info.count > 0 and info.msg_type == WRENCH


def _force_source(bag: Bag, arm: str) -> str | None:
    for suffix in ("spatial/measured_cf", "sim/applied_wrench"):
        if has_wrenches(bag, f"/{arm}/{suffix}"):
            return f"/{arm}/{suffix}"
    return None


def _aligned(bag: Bag, arm: str):
    """(t, y, e, t_setpoint, p_setpoint) of one arm: measured stamps inside the setpoint's
    span relative to the first measured stamp, tip (N, 3), error y - d (N, 3), and the setpoints
    sorted by stamp on the same time base."""
    cp_name = f"/{arm}/measured_cp"
    sp_name = desired_pose(bag.topics, arm) or f"/{arm}/controller/setpoint_cp"
    missing = [n for n in (cp_name, sp_name) if n not in bag.topics or not bag.topics[n].count]
    if missing:
        raise AnalysisError(f"{bag.path}: no messages on {', '.join(missing)}")
    for name in (cp_name, sp_name):
        if bag.topics[name].msg_type != POSE:
            raise AnalysisError(f"{bag.path}: {name} is {bag.topics[name].msg_type}, not {POSE}")
    t_m, p_m = sorted_by_stamp(bag.topic(cp_name), "position")
    t_s, p_s = sorted_by_stamp(bag.topic(sp_name), "position")
    mask, desired = metrics.interpolate_setpoint(t_m, t_s, p_s)
    if mask.sum() < 2:
        raise AnalysisError(
            f"{bag.path}: {cp_name} and {sp_name} stamps do not overlap in time "
            f"(measured {t_m[0]:.3f}..{t_m[-1]:.3f} s, setpoint {t_s[0]:.3f}..{t_s[-1]:.3f} s)"
        )
    t0 = float(t_m[0])
    return t_m[mask] - t0, p_m[mask], p_m[mask] - desired, t_s - t0, p_s


def _forces(bag: Bag, arm: str, t: np.ndarray, force_min: float):
    """(force topic or None, force (N, 3) at t (NaN without one), (push onset, release))."""
    t0 = float(sorted_by_stamp(bag.topic(f"/{arm}/measured_cp"), "position")[0][0])
    force_name = _force_source(bag, arm)
    force = np.full((len(t), 3), np.nan)
    if force_name is None:
        return None, force, (math.nan, math.nan)
    t_f, f = sorted_by_stamp(bag.topic(force_name), "force")
    t_f = t_f - t0
    force = np.column_stack([np.interp(t, t_f, f[:, k]) for k in range(3)])
    push_name = f"/{arm}/sim/applied_wrench"  # the cause gives the cleanest onset
    if has_wrenches(bag, push_name):
        t_f, f = sorted_by_stamp(bag.topic(push_name), "force")
        t_f = t_f - t0
    return force_name, force, metrics.push_window(t_f, f, force_min)


def _axis_metrics(t, y, e, force, t_event, window) -> dict[str, Any]:
    """One axis: tracking error, the step response from t_event (if any), the steady state."""
    entry: dict[str, Any] = {
        "rms_error_m": float(np.sqrt(np.mean(e**2))),
        "max_error_m": float(np.max(np.abs(e))),
    }
    t_end, fraction = window["t_end"], window["steady_fraction"]
    if t_event is not None:
        entry.update(
            metrics.step_response(
                t, y, t_event, t_end=t_end, band=window["band"], steady_fraction=fraction
            )
        )
        w_start, w_end = t_event, entry["window_end_s"]
    else:
        w_start, w_end = float(t[0]), float(t[-1]) if t_end is None else t_end
    steady = (t >= w_end - fraction * (w_end - w_start)) & (t <= w_end)
    if not steady.any():
        steady = np.ones_like(t, dtype=bool)
    deflection = float(e[steady].mean())
    steady_force = float(force[steady].mean())
    entry["steady_deflection_m"] = deflection
    entry["steady_force_n"] = steady_force
    ratio = (
        metrics.hooke_ratio(steady_force, deflection, 1.0) if math.isfinite(steady_force) else None
    )
    entry["stiffness_n_per_m"] = ratio
    return entry


def arm_metrics(
    bag: Bag,
    arm: str,
    *,
    band: float = metrics.DEFAULT_BAND,
    step_min: float = metrics.DEFAULT_STEP_MIN,
    force_min: float = metrics.DEFAULT_FORCE_MIN,
    steady_fraction: float = metrics.DEFAULT_STEADY_FRACTION,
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
    t, y, error, t_sp, p_sp = _aligned(bag, arm)
    force_name, force, push = _forces(bag, arm, t, force_min)
    window = {"band": band, "steady_fraction": steady_fraction, "t_end": t_end}
    axes: dict[str, Any] = {}
    for k, axis in enumerate(metrics.AXES):
        step_t = metrics.first_step(t_sp, p_sp[:, k], step_min)
        if t_event is not None:
            event, ev_t, ev_end = "given", float(t_event), t_end
        elif step_t is not None:
            event, ev_t, ev_end = "setpoint_step", step_t, t_end
        elif not math.isnan(push[0]):
            event, ev_t, ev_end = "push", push[0], push[1] if t_end is None else t_end
        else:
            event, ev_t, ev_end = None, None, t_end
        entry = _axis_metrics(
            t, y[:, k], error[:, k], force[:, k], ev_t, {**window, "t_end": ev_end}
        )
        entry["event"] = event
        if force_name is None:
            entry["steady_force_n"] = entry["stiffness_n_per_m"] = None
        elif entry["steady_force_n"] is not None and abs(entry["steady_force_n"]) < force_min:
            entry["stiffness_n_per_m"] = None
        axes[axis] = entry

    return {
        "arm": arm,
        "samples": len(t),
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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dvrk-analyze",
        description="Summary and impedance-control metrics (per axis) of a recorded MCAP bag.",
    )
    parser.add_argument("bag", help="bag file (.mcap) or rosbag2 directory")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    parser.add_argument("--arm", help="arm namespace, e.g. MTMR (default: every arm found)")
    parser.add_argument(
        "--band",
        type=float,
        default=metrics.DEFAULT_BAND * 1e3,
        help="settling band half-width, mm (default %(default)s)",
    )
    parser.add_argument(
        "--force-min",
        type=float,
        default=metrics.DEFAULT_FORCE_MIN,
        help="force magnitude marking a push, N (default %(default)s)",
    )
    parser.add_argument(
        "--steady-fraction",
        type=float,
        default=metrics.DEFAULT_STEADY_FRACTION,
        help="last fraction of the response window taken as steady state (default %(default)s)",
    )
    return parser


def _fmt(value: float | None, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value * scale:.{digits}f}"


def format_summary(summary: dict[str, Any]) -> str:
    """Human-readable text of :func:`summarize`'s result: file, duration, topics and rates."""
    state = "complete" if summary["complete"] else "TRUNCATED (read up to the last whole chunk)"
    lines = [
        f"bag:      {summary['path']} ({summary['size_bytes'] / 1e6:.2f} MB, {state})",
        f"duration: {summary['duration_s']:.3f} s, {summary['message_count']} messages",
        "topics:",
    ]
    width = max((len(name) for name in summary["topics"]), default=10)
    for name, info in summary["topics"].items():
        rate = _fmt(info["rate_hz"], digits=1)
        sim_rate = _fmt(info["stamp_rate_hz"], digits=1)
        lines.append(
            f"  {name:<{width}}  {info['type']:<30} {info['count']:>8} msgs"
            f"  {rate:>8} Hz (sim {sim_rate} Hz)"
        )
    return "\n".join(lines)


def format_report(result: dict[str, Any]) -> str:
    """Human-readable text of :func:`analyze`'s result."""
    lines = [format_summary(result["summary"])]
    for arm, found in result["arms"].items():
        params = found["params"]
        lines += [
            "",
            f"arm {arm}: {found['samples']} matched samples over {found['duration_s']:.3f} s,"
            f" band {params['band_m'] * 1e3:.2f} mm, force from {found['force_topic'] or '-'}",
            "  axis  event                rms[mm]  max[mm]  settle[s]  overshoot[%]    zeta"
            "  deflect[mm]  force[N]   K[N/m]",
        ]
        for axis, m in found["axes"].items():
            event = m["event"] or "-"
            if m["event"]:
                event += f"@{m['event_time_s']:.3f}"
            lines.append(
                f"  {axis:<4}  {event:<19} {_fmt(m['rms_error_m'], 1e3):>8} "
                f"{_fmt(m['max_error_m'], 1e3):>8} {_fmt(m.get('settling_time_s')):>10} "
                f"{_fmt(m.get('overshoot_pct'), digits=1):>13} "
                f"{_fmt(m.get('damping_ratio')):>6} {_fmt(m['steady_deflection_m'], 1e3):>12} "
                f"{_fmt(m['steady_force_n']):>9} {_fmt(m['stiffness_n_per_m'], digits=1):>8}"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        bag = read_bag(args.bag)
        result = analyze(
            bag,
            args.arm,
            band=args.band * 1e-3,
            force_min=args.force_min,
            steady_fraction=args.steady_fraction,
        )
        if args.plot:
            from dvrk_impedance.experiments.plots import analysis_plots

            written = analysis_plots(bag, args.plot, args.arm)
        else:
            written = []
    except BagError as exc:  # AnalysisError included: one line, no traceback
        print(f"dvrk-analyze: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"dvrk-analyze: error: {exc.filename or args.bag}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    result["plots"] = written
    if args.json:
        print(json.dumps(result, indent=2, allow_nan=False))
    else:
        print(format_report(result))
        for path in written:
            print(f"plot: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
