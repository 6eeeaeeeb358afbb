"""dvrk-identify: an arm's gravity parameters from a bag of it held in many configurations.

    dvrk-identify BAG --robot mtm [--out overlay.yaml]        # inertial overlay (masses, coms)
    dvrk-identify BAG --robot mtm --format dvrk-gc --out gc-MTMR.json   # the dVRK's own file
    dvrk-identify --scenario identify_gravity_mtm [--quick]   # the proof on a simulated arm

Reads `/<arm>/measured_js` (or `setpoint_js` with --effort setpoint: the commanded effort, as
the dVRK's own calibration collects it), keeps the quasi-static configurations, fits, prints
per joint the residual torque RMS before and after, the samples and the regressor's condition
number, and writes the result only when the fit succeeds. Exit status 2 for bad input (the
bag, the robot, the options, too few configurations: nothing is written), 1 for a scenario
that fails its criteria.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# The fit's matrices are small (hundreds of rows, tens of columns): one BLAS thread does them
# in milliseconds where two, on a machine shared with the simulator, spin for a tenth of a
# second each (OpenBLAS). Before numpy loads; a caller's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dvrk_impedance.bags import BagError  # noqa: E402
from dvrk_impedance.calibration import dvrk_gc, fit, samples  # noqa: E402
from dvrk_impedance.errors import EXIT_BAD_INPUT, EXIT_FAILED  # noqa: E402
from dvrk_impedance.model import overlay  # noqa: E402
from dvrk_impedance.model.robot import DescriptionError, default_arm, load  # noqa: E402

FORMATS = ("overlay", "dvrk-gc")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dvrk-identify", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("bag", nargs="?", help="MCAP bag (or rosbag2 folder) of the arm")
    p.add_argument("--robot", default="mtm", help="mtm, kuka, psm or an ADF file (default mtm)")
    p.add_argument("--arm", default="", help="topic namespace (default: MTMR for mtm, ...)")
    p.add_argument(
        "--effort",
        choices=("measured", "setpoint"),
        default="measured",
        help="efforts of measured_js (default) or setpoint_js (commanded)",
    )
    p.add_argument(
        "--format",
        choices=FORMATS,
        default="overlay",
        help="overlay: masses and centres of mass (YAML); dvrk-gc: gc-MTMx.json",
    )
    p.add_argument("--out", help="file to write (overlay YAML or gc JSON); scenario: folder")
    p.add_argument(
        "--velocity-threshold",
        type=float,
        default=0.01,
        help="[rad/s] still below this on every joint (default 0.01)",
    )
    p.add_argument(
        "--settle",
        type=float,
        default=0.5,
        help="[s] still time skipped before a configuration counts (default 0.5)",
    )
    p.add_argument(
        "--trim", type=float, default=0.2, help="[s] left out before the next move (default 0.2)"
    )
    p.add_argument(
        "--com-box",
        type=float,
        default=0.05,
        help="[m] centres of mass stay this close to the nominal ones (default 0.05)",
    )
    p.add_argument("--scenario", help="run an identification scenario (identify_gravity_*)")
    p.add_argument("--quick", action="store_true", help="the scenario's shortened runs")
    return p


def identify_bag(args) -> int:
    for name in ("velocity_threshold", "settle", "trim", "com_box"):
        value = getattr(args, name)
        if not (np.isfinite(value) and value >= 0) or (name != "trim" and value == 0):
            option = "--" + name.replace("_", "-")
            print(
                f"dvrk-identify: {option}: expected a positive number, got {value}", file=sys.stderr
            )
            return EXIT_BAD_INPUT
    robot = load(args.robot)
    arm = args.arm or default_arm(args.robot, robot)
    topic = f"/{arm.strip('/')}/{'setpoint_js' if args.effort == 'setpoint' else 'measured_js'}"
    found = samples.quasi_static(
        args.bag, topic, robot.joint_names, velocity_threshold=args.velocity_threshold,
        settle=args.settle, trim=args.trim,
    )  # fmt: skip
    if args.format == "dvrk-gc":
        if robot.nv != 7 or tuple(robot.joint_names) != dvrk_gc.MTM_JOINTS:
            raise samples.IdentificationError(
                f"--format dvrk-gc is the MTM's model; {robot.name} has joints {robot.joint_names}"
            )
        theta, rms = dvrk_gc.fit(found.q, found.tau)
        before = np.sqrt(np.mean(found.tau[:, :6] ** 2, axis=0))
        print(f"{args.bag} {topic}: {found.messages} joint states, {len(found.q)} distinct "
              f"quasi-static configurations ({found.n_samples} samples averaged)")  # fmt: skip
        print(f"{'joint':<20} {'rms torque':>12} {'rms after':>12}  [N m]")
        for k, name in enumerate(robot.joint_names[:6]):
            print(f"{name:<20} {before[k]:>12.4g} {rms[k]:>12.4g}")
        if args.out:
            print(f"gc file: {dvrk_gc.write(args.out, theta, robot.effort_limits)}")
        return 0
    ident = fit.identify(robot, found, com_box=args.com_box)
    print(fit.report(ident, source=f"{args.bag} {topic}"))
    bodies = ident.bodies()
    print(f"{'body':<22} {'mass [kg]':>10}  com [m] (body frame)")
    for name, entry in bodies.items():
        com = ", ".join(f"{x:.5f}" for x in entry["com"])
        print(f"{name:<22} {entry['mass']:>10.5g}  [{com}]")
    if args.out:
        path = overlay.write(args.out, bodies, robot=args.robot, source=str(args.bag))
        print(f"overlay: {path}")
    return 0


def run_scenario(args) -> int:
    from dvrk_impedance.calibration import proof
    from dvrk_impedance.experiments.results import verdict

    print(f"{args.scenario}: identification scenario{' (quick)' if args.quick else ''}")
    result = proof.run(args.scenario, Path(args.out or "out"), quick=args.quick)
    print(verdict(result))
    print(f"  overlays: true {result['overlays']['true']}, identified "
          f"{result['overlays']['identified']}; bag: {result['bags'][0]}")  # fmt: skip
    return 0 if result["passed"] else EXIT_FAILED


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if bool(args.scenario) == bool(args.bag):
        parser.error("give a BAG or --scenario NAME")
    try:
        return run_scenario(args) if args.scenario else identify_bag(args)
    except (samples.IdentificationError, DescriptionError, BagError, ValueError) as exc:
        print(f"dvrk-identify: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RuntimeError as exc:
        print(f"dvrk-identify: {exc}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
