"""dvrk-identify on a 200-configuration bag: wall time of the command, start to exit.

    .venv/bin/python bench/identify.py [--configurations 200] [--robot mtm] [--repeats 3]

Target: <= 5 s (issue 22). The bag is what an excitation records at the dVRK's 100 Hz state
rate: each configuration held 2.5 s, then a 1 s move to the next (the moving samples are what
the quasi-static filter has to throw away), efforts from a "true" arm (the nominal masses
+-30 %) so that the fit has work to do. Also: the same for `--format dvrk-gc`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

TARGET_S = 5.0
RATE = 100.0  # [Hz] the dVRK's ROS state rate
HOLD, MOVE = 2.5, 1.0  # [s]


def write_excitation_bag(path: Path, robot_name: str, count: int) -> int:
    """A recorded-like excitation bag of `count` configurations; returns its message count."""
    from dvrk_impedance.bags import BagWriter
    from dvrk_impedance.bags.cdr import Template
    from dvrk_impedance.calibration.excitation import configurations
    from dvrk_impedance.model import load, overlay
    from dvrk_impedance.model.robot import default_arm

    nominal = load(robot_name)
    bodies = {
        name: {"mass": body.mass * (1.3 if k % 2 else 0.7), "com": (body.com + 0.02).tolist()}
        for k, (name, body) in enumerate(nominal.description.bodies.items())
        if body.mass > 0 and name != nominal.description.root
    }
    true_path = path.with_suffix(".true.yaml")
    overlay.write(true_path, bodies, robot=robot_name)
    true = load(robot_name, overlay=true_path)
    Q = configurations(nominal, count, seed=0)
    n = nominal.nv
    v = SimpleNamespace
    msg = v(header=v(stamp=v(sec=0, nanosec=0), frame_id=""), name=list(nominal.joint_names),
            position=[0.0] * n, velocity=[0.0] * n, effort=[0.0] * n)  # fmt: skip
    template = Template(msg, "sensor_msgs/msg/JointState")
    topic = f"/{default_arm(robot_name)}/measured_js"
    step, t_ns, written = round(1e9 / RATE), 0, 0
    with BagWriter(path) as bag:
        bag.add_topic(topic, "sensor_msgs/msg/JointState")
        for k, q in enumerate(Q):
            g = true.gravity(q)
            for _ in range(round(HOLD * RATE)):
                bag.write(topic, template.fill(t_ns, q, np.zeros(n), g), t_ns)
                t_ns, written = t_ns + step, written + 1
            nxt = Q[(k + 1) % len(Q)]
            for s in np.linspace(0.0, 1.0, round(MOVE * RATE)):
                qs = q + s * (nxt - q)
                bag.write(topic, template.fill(t_ns, qs, (nxt - q) / MOVE, g), t_ns)
                t_ns, written = t_ns + step, written + 1
    return written


def time_command(args: list[str], repeats: int) -> tuple[float, str]:
    best, out = float("inf"), ""
    for _ in range(repeats):
        t0 = time.perf_counter()
        done = subprocess.run(args, capture_output=True, text=True, check=False)
        best = min(best, time.perf_counter() - t0)
        if done.returncode != 0:
            raise SystemExit(f"{' '.join(args)} failed:\n{done.stderr}")
        out = done.stdout
    return best, out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configurations", type=int, default=200)
    parser.add_argument("--robot", default="mtm")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "excitation.mcap"
        messages = write_excitation_bag(bag, args.robot, args.configurations)
        command = [sys.executable, "-m", "dvrk_impedance.calibration.cli", str(bag),
                   "--robot", args.robot, "--settle", "1.0"]  # fmt: skip
        print(f"bag: {args.configurations} configurations, {messages} joint states at {RATE:g} Hz")
        for label, extra in (
            ("overlay", ["--out", str(Path(tmp) / "identified.yaml")]),
            ("dvrk-gc", ["--format", "dvrk-gc", "--out", str(Path(tmp) / "gc.json")]),
        ):
            if label == "dvrk-gc" and args.robot != "mtm":
                continue
            seconds, out = time_command(command + extra, args.repeats)
            line = next((x for x in out.splitlines() if "distinct quasi-static" in x), "")
            print(f"dvrk-identify --format {label}: {seconds:.2f} s (best of {args.repeats}), "
                  f"target <= {TARGET_S:g} s, ratio {TARGET_S / seconds:.2f}")  # fmt: skip
            print(f"  {line.split(': ', 1)[-1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
