"""dvrk-analyze BAG [--json] [--plot DIR]: summary and control metrics of a recorded run.

Bad input (missing, empty, truncated-before-data, non-MCAP file, or no topics to analyse)
prints one ``dvrk-analyze: error: ...`` line on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from dvrk_impedance.bags import BagError, read_bag
from dvrk_impedance.errors import EXIT_BAD_INPUT
from dvrk_impedance.experiments import metrics as analysis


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
        default=analysis.DEFAULT_BAND * 1e3,
        help="settling band half-width, mm (default %(default)s)",
    )
    parser.add_argument(
        "--force-min",
        type=float,
        default=analysis.DEFAULT_FORCE_MIN,
        help="force magnitude marking a push, N (default %(default)s)",
    )
    parser.add_argument(
        "--steady-fraction",
        type=float,
        default=analysis.DEFAULT_STEADY_FRACTION,
        help="last fraction of the response window taken as steady state (default %(default)s)",
    )
    return parser


def _fmt(value: float | None, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value * scale:.{digits}f}"


def format_report(result: dict[str, Any]) -> str:
    """Human-readable text of :func:`analysis.analyze`'s result."""
    summary = result["summary"]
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
    for arm, metrics in result["arms"].items():
        params = metrics["params"]
        lines += [
            "",
            f"arm {arm}: {metrics['samples']} matched samples over {metrics['duration_s']:.3f} s,"
            f" band {params['band_m'] * 1e3:.2f} mm, force from {metrics['force_topic'] or '-'}",
            "  axis  event                rms[mm]  max[mm]  settle[s]  overshoot[%]    zeta"
            "  deflect[mm]  force[N]   K[N/m]",
        ]
        for axis, m in metrics["axes"].items():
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
        result = analysis.analyze(
            bag,
            args.arm,
            band=args.band * 1e-3,
            force_min=args.force_min,
            steady_fraction=args.steady_fraction,
        )
        plots = analysis.plot(bag, args.plot, args.arm) if args.plot else []
    except BagError as exc:  # AnalysisError included: one line, no traceback
        print(f"dvrk-analyze: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"dvrk-analyze: error: {exc.filename or args.bag}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    result["plots"] = plots
    if args.json:
        print(json.dumps(result, indent=2, allow_nan=False))
    else:
        print(format_report(result))
        for path in plots:
            print(f"plot: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
