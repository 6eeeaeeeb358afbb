"""dvrk-describe FILE [--mjcf OUT.xml]: a robot description as both engines see it."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dvrk_impedance.model import mujoco_model
from dvrk_impedance.model.robot import DescriptionError, load


def describe(robot) -> str:
    d = robot.description
    lines = [
        f"{d.path}",
        f"  namespace {d.namespace or '-'}, gravity {np.round(d.gravity, 4).tolist()} m/s^2",
    ]
    lines.append(f"  bodies ({len(d.bodies)}), base '{d.root}', end effector on '{d.ee_body}':")
    for b in d.bodies.values():
        state = "static" if b.mass == 0 else f"{b.mass:.4g} kg"
        lines.append(f"    {b.name:<24} {state:>10}  inertia: {b.inertia_source}")
    for name in d.ignored_bodies:
        lines.append(f"    {name:<24} {'':>10}  not connected to the robot: ignored")
    lines.append(f"  joints ({len(d.joints) + len(d.loops)}):")
    for j in d.joints + d.loops:
        lo, hi = j.limits
        limits = f"[{lo:.4g}, {hi:.4g}]" if np.isfinite(lo) else "unlimited"
        effort = f"{j.effort_limit:.4g} N m" if np.isfinite(j.effort_limit) else "no effort limit"
        note = (
            f", axis aligned by {np.degrees(j.axis_correction):.2f} deg"
            if j.axis_correction
            else ""
        )
        if j.demoted:
            note += ", not passive in the file but determined by the loops"
        if j.gap > 1e-6:
            note += f", pivots {j.gap * 1e3:.2f} mm apart at the zero pose: closed by solving"
        if j.role == "redundant":
            note += ", closed by the other loops already: left out"
        if j.stiffness:
            note += f", spring {j.stiffness:.4g} to {j.equilibrium:.4g}"
        lines.append(
            f"    {j.name:<28} {j.role:<9} {j.declared_type or j.type:<9} {j.parent} -> {j.child}, "
            f"{limits}, {effort}{note}"
        )
    moving = sum(b.mass for b in d.bodies.values())
    lines.append(f"  total moving mass {moving:.4g} kg")
    coupling = (
        "none (serial)"
        if robot._serial
        else ("affine (parallelogram)" if robot._P is not None else "solved each call")
    )
    lines.append(f"  loops {len(d.loops)}, passive-joint coupling: {coupling}")
    g = robot.gravity(robot.home)
    lines.append(f"  gravity torques at home {np.round(robot.home, 4).tolist()}:")
    for name, tau in zip(robot.joint_names, g, strict=True):
        lines.append(f"    {name:<28} {tau:+.4f} N m")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="dvrk-describe", description=__doc__)
    parser.add_argument("file", help="ADF YAML file, or a shipped robot: mtm, kuka")
    parser.add_argument("--mjcf", metavar="OUT.xml", help="also write the MuJoCo model as MJCF")
    parser.add_argument(
        "--gravity", type=float, nargs=3, metavar=("X", "Y", "Z"), help="override gravity [m/s^2]"
    )
    args = parser.parse_args(argv)
    try:
        robot = load(args.file, gravity=args.gravity)
    except DescriptionError as exc:
        print(f"dvrk-describe: {exc}", file=sys.stderr)
        return 2
    print(describe(robot))
    if args.mjcf:
        spec = mujoco_model.build(robot.description)
        spec.compile()
        with open(args.mjcf, "w") as f:
            f.write(spec.to_xml())
        print(f"  MJCF written to {args.mjcf}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
