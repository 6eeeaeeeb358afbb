"""dvrk-analyze BAG [--json] [--plot DIR]: what happened in a recorded run.

The summary of the file (topics, counts, rates, complete or cut short) and, for each arm
``/<arm>`` (a namespace with ``measured_cp`` or ``measured_js``), the report of
:func:`.events.arm_report` on the arm's :func:`.trace.read_trace`: its tracking error, its
events (pushes, setpoint steps and ramps, contacts, or a hold), each with the model used and
its numbers, and each metric the bag's topics do not allow, with the reason. These are the
functions the scenario checks call: for a scenario's bag, dvrk-analyze prints the numbers of
its check. Times are relative to the arm's first state, s; every result is a plain,
JSON-serialisable dict (floats, ints, strings, None).

Bad input (missing, empty, non-MCAP or cut-short file, no arm in it, an ``--arm`` not in it)
prints one ``dvrk-analyze: error: ...`` line on stderr naming what is missing and exits with
status 2.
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
from dvrk_impedance.experiments.events import arm_report
from dvrk_impedance.experiments.plots import analysis_plots
from dvrk_impedance.experiments.trace import TraceError, find_arms, read_trace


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


def analyze(bag: Bag, arm: str | None = None, **params: Any) -> dict[str, Any]:
    """Summary plus :func:`.events.arm_report` of ``arm`` (default: every arm found).

    :param params: ``band`` [m], ``step_min`` [m], ``force_min`` [N], ``steady`` [s],
        ``smoothing`` [samples]; None or absent: the defaults of :data:`.events.DEFAULTS`.
    :raises TraceError: no arm in the bag, or ``arm`` not in it (names what is missing).
    """
    arms = [arm] if arm else find_arms(bag)
    if not arms:
        have = ", ".join(sorted(bag.topics)) or "none"
        raise TraceError(
            f"{bag.path}: no arm to analyse: no /<arm>/measured_cp (nor measured_js) topic with "
            f"messages (topics: {have}){_reindex_hint(bag)}"
        )
    reports = {}
    for name in arms:
        try:
            reports[name] = {"arm": name, **arm_report(read_trace(bag, name), **params)}
        except TraceError as exc:
            raise TraceError(f"{exc}{_reindex_hint(bag)}") from None
    return _finite({"summary": summarize(bag), "arms": reports})


def _reindex_hint(bag: Bag) -> str:
    if not bag.truncated:
        return ""
    return f"; the bag is cut short: `dvrk-reindex {bag.path}` recovers what it holds"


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
        description="Summary of a recorded MCAP bag and, per arm, its events (pushes, setpoint "
        "steps and ramps, contacts, holds), each measured with the model that fits it.",
    )
    parser.add_argument("bag", help="bag file (.mcap) or rosbag2 directory")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    parser.add_argument("--arm", help="arm namespace, e.g. MTMR (default: every arm found)")
    parser.add_argument(
        "--truncated-ok",
        action="store_true",
        help="analyse a bag cut short (its complete chunks) instead of refusing it",
    )
    options = (
        ("--band", metrics.DEFAULT_BAND * 1e3, "settling band half-width, mm"),
        ("--force-min", metrics.DEFAULT_FORCE_MIN, "force magnitude marking a push, N"),
        ("--steady", metrics.DEFAULT_STEADY, "end of a push's hold averaged as steady, s"),
        ("--step-min", metrics.DEFAULT_STEP_MIN * 1e3, "smallest setpoint jump that is a step, mm"),
        ("--smoothing", metrics.DEFAULT_SMOOTHING, "samples of velocity noise's moving average"),
    )
    for flag, default, text in options:
        parser.add_argument(flag, type=type(default), default=default,
                            help=f"{text} (default %(default)s)")  # fmt: skip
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


PUSH_HEADER = (
    "    axis  response        force[N]  peak[mm]  static[mm]  K[N/m]  overshoot[%]"
    "  settle[s]  zeta    wn[rad/s]"
)


def _zeta(m: dict) -> str:
    if m.get("damping_ratio") is not None:
        return _fmt(m["damping_ratio"])
    if m.get("damping_ratio_min") is not None:
        return f">={m['damping_ratio_min']:g}"
    return "-"


def _push_lines(event: dict) -> list[str]:
    off = event["t_off_s"]
    held = f"released at {off:.3f} s" if off is not None else "held to the end"
    lines = [f"  push at {event['t_on_s']:.3f} s, {held}, force from {event['force_topic']}:",
             PUSH_HEADER]  # fmt: skip
    for axis, m in event["axes"].items():
        overshoot = m.get("overshoot_ratio", m.get("step_overshoot_ratio"))
        settle = m.get("return_settling_time_s", m.get("settling_time_s"))
        lines.append(
            f"    {axis:<4}  {m['kind']:<15} {_fmt(m['force_n']):>8} "
            f"{_fmt(m['peak_deviation_m'], 1e3):>9} {_fmt(m.get('static_deflection_m'), 1e3):>11} "
            f"{_fmt(m.get('stiffness_n_per_m'), digits=1):>7} "
            f"{_fmt(overshoot, 100, 2):>13} {_fmt(settle):>10}  {_zeta(m):<6} "
            f"{_fmt(m.get('omega_n_rad_s'), digits=2):>9}"
        )
        lines.append(f"          model: {m['model']}")
    return lines


def _event_lines(event: dict) -> list[str]:
    kind = event["event"]
    if kind == "push":
        return _push_lines(event)
    if kind == "setpoint steps":
        return [
            f"  setpoint steps: {event['count']} from {event['steps'][0]['t_s']:.3f} s, "
            f"{event['arrivals']} reached; first arrival "
            f"{_fmt(event['first_arrival_s'])} s, completion {_fmt(event['completion_time_s'])} s"
        ]
    if kind == "setpoint ramp":
        return [
            f"  setpoint ramp {event['t_start_s']:.3f}..{event['t_end_s']:.3f} s: tracking rms "
            f"{_fmt(event['rms_error_m'], 1e3)} mm, max {_fmt(event['max_error_m'], 1e3)} mm; "
            f"completion {_fmt(event['completion_time_s'])} s"
        ]
    if kind == "contact":
        return [
            f"  contact from {event['t_on_s']:.3f} s: peak {_fmt(event['peak_force_n'])} N "
            f"({event['force_topic']})"
        ]
    return [f"  hold: joints drift up to {_fmt(event['joint_drift_rad'], digits=6)} rad"]


def format_report(result: dict[str, Any]) -> str:
    """Human-readable text of :func:`analyze`'s result."""
    lines = [format_summary(result["summary"])]
    for arm, found in result["arms"].items():
        band = found["params"]["band"]
        source = found["force_source"]
        lines += [
            "",
            f"arm {arm}: {found['samples']} states over {found['duration_s']:.3f} s, band "
            f"{band * 1e3:.2f} mm, force from {source['topic'] or '-'} ({source['what']})",
        ]
        tracking = found["tracking"]
        if tracking:
            lines.append(
                f"  tracking |e|: rms {_fmt(tracking['rms_error_m'], 1e3)} mm, max "
                f"{_fmt(tracking['max_error_m'], 1e3)} mm"
            )
        if found["velocity_noise_m_s"] is not None:
            lines.append(f"  velocity noise: {_fmt(found['velocity_noise_m_s'], 1e3)} mm/s peak")
        for name, moved in found["objects_moved_m"].items():
            lines.append(f"  object {name}: moved {_fmt(moved, 1e3)} mm")
        for event in found["events"]:
            lines += _event_lines(event)
        for metric, why in found["unavailable"].items():
            lines.append(f"  not computed: {metric}: {why}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        bag = read_bag(args.bag)
        if bag.truncated and not args.truncated_ok:
            raise BagError(
                f"{bag.path}: cut short (no summary or footer: the recording stopped before it "
                f"was closed; its complete chunks hold {bag.message_count} messages); "
                f"`dvrk-reindex {bag.path}` rewrites it whole, or pass --truncated-ok"
            )
        result = analyze(
            bag, args.arm, band=args.band * 1e-3, force_min=args.force_min, steady=args.steady,
            step_min=args.step_min * 1e-3, smoothing=args.smoothing,
        )  # fmt: skip
        written = analysis_plots(bag, args.plot, args.arm) if args.plot else []
    except BagError as exc:  # TraceError included: one line, no traceback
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
