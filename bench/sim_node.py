"""Benchmark of the simulator: raw World physics, lockstep throughput, realtime pacing.

    .venv/bin/python bench/sim_node.py                 # all three, MTM (+ KUKA for physics)
    .venv/bin/python bench/sim_node.py --only physics  # or lockstep / realtime

(a) World.step() rate, one process pinned to one core, MTM and KUKA (target >= 40,000 /s for
the MTM); (b) lockstep: dvrk-sim plus a gravity-compensation responder in another process,
simulated seconds per wall second (target >= 2x); (c) realtime at 1 kHz: achieved rate and the
measured_js inter-arrival jitter at a subscriber, with the sim's own period stats (target mean
>= 995 Hz). Every ROS run gets its own ROS_DOMAIN_ID; processes are stopped with SIGINT.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dvrk_impedance.experiments.runner import executable  # noqa: E402

PHYSICS_TARGET = 40_000.0  # [steps/s] MTM
LOCKSTEP_TARGET = 2.0  # [simulated s / wall s]
REALTIME_TARGET = 995.0  # [Hz]


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """SIGINT the process group, wait; SIGKILL only if it hangs (leaves /dev/shm files)."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


# --- (a) physics --------------------------------------------------------------------------


def bench_physics(seconds: float = 2.0) -> dict[str, float]:
    from dvrk_impedance.model.robot import load
    from sim_bridge.world import World

    pinned = hasattr(os, "sched_setaffinity")
    if pinned:  # one core, and given back afterwards (the ROS runs' processes inherit it)
        cores = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(cores)})
    try:
        return _physics_rates(load, World, seconds)
    finally:
        if pinned:
            os.sched_setaffinity(0, cores)


def _physics_rates(load, World, seconds: float) -> dict[str, float]:
    rates = {}
    for name in ("mtm", "kuka"):
        robot = load(name)
        world = World(robot)
        tau = 0.5 * robot.gravity(robot.home)  # the arm falls: limits, real motion
        world.set_effort(tau)
        for _ in range(1000):
            world.step()
        best = 0.0
        for _ in range(3):  # best of 3: the machine is shared
            world.reset()
            world.set_effort(tau)
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds / 3:
                for _ in range(1000):
                    world.step()
                n += 1000
            best = max(best, n / (time.perf_counter() - t0))
        rates[name] = best
    return rates


# --- responder (a separate process) -------------------------------------------------------


def respond(arm: str, robot_name: str, policy: str, duration: float, warmup: float) -> None:
    """Answer every measured_js with servo_jf (gravity or zero), same stamp; print stats."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from dvrk_impedance.model.robot import load

    robot = load(robot_name)
    zero = np.zeros(len(robot.joint_names))
    rclpy.init()
    node = rclpy.create_node("bench_responder")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, f"/{arm}/servo_jf", qos)
    out = JointState()
    samples: list[tuple[float, int]] = []  # (wall, stamp ns)

    def on_state(msg):
        q = np.frombuffer(msg.position, dtype=float)
        tau = robot.gravity(q) if policy == "gravity" else zero
        out.header.stamp = msg.header.stamp
        out.name = msg.name
        out.effort = tau.tolist()
        pub.publish(out)
        stamp = msg.header.stamp
        samples.append((time.perf_counter(), stamp.sec * 1_000_000_000 + stamp.nanosec))

    node.create_subscription(JointState, f"/{arm}/measured_js", on_state, qos)
    executor = EventsExecutor()
    executor.add_node(node)
    start = time.perf_counter()
    while not samples and time.perf_counter() - start < 30:
        executor.spin_once(timeout_sec=0.1)
    first = time.perf_counter()
    while time.perf_counter() - first < warmup + duration:
        executor.spin_once(timeout_sec=0.1)
    wall = np.array([s[0] for s in samples])
    stamps = np.array([s[1] for s in samples], dtype=float) * 1e-9
    keep = wall >= first + warmup
    wall, stamps = wall[keep], stamps[keep]
    dt = np.diff(wall)
    print(
        json.dumps(
            {
                "messages": int(wall.size),
                "wall": float(wall[-1] - wall[0]),
                "simulated": float(stamps[-1] - stamps[0]),
                "rate": float((wall.size - 1) / (wall[-1] - wall[0])),
                "p50_ms": float(np.percentile(dt, 50) * 1e3),
                "p99_ms": float(np.percentile(dt, 99) * 1e3),
                "max_ms": float(dt.max() * 1e3),
                "gaps": int(np.count_nonzero(np.diff(stamps) > 1.5e-3)),
            }
        ),
        flush=True,
    )
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def run_with_responder(mode: str, duration: float, domain: int) -> tuple[dict, str]:
    """dvrk-sim (MTM, `mode`) + responder process; returns the responder's stats, sim log."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    log = tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False)
    sim = subprocess.Popen(
        [*executable("dvrk-sim"), "--ros-args", "-p", "robot:=mtm", "-p", f"mode:={mode}"]
        + ["-p", "start_enabled:=true"],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    responder = subprocess.Popen(
        [sys.executable, __file__, "--respond", "gravity", "--duration", str(duration)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, _ = responder.communicate(timeout=duration + 60)
        stats = json.loads(out.strip().splitlines()[-1])
    finally:
        stop(responder)
        stop(sim)
        log.seek(0)
        text = log.read()
        log.close()
        os.unlink(log.name)
    return stats, text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("physics", "lockstep", "realtime"))
    parser.add_argument("--duration", type=float, default=8.0, help="measured wall seconds")
    parser.add_argument("--respond", choices=("gravity", "zero"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.respond:
        respond("MTMR", "mtm", args.respond, args.duration, warmup=1.0)
        return 0
    domain = os.getpid() % 100 + 1
    if args.only in (None, "physics"):
        rates = bench_physics()
        print("(a) World.step() physics rate, one core (control period = physics_dt = 1 ms):")
        for name, rate in rates.items():
            target = f"  {rate / PHYSICS_TARGET:.2f}x target {PHYSICS_TARGET:,.0f}/s"
            print(f"    {name:5s} {rate:10,.0f} steps/s" + (target if name == "mtm" else ""))
    if args.only in (None, "lockstep"):
        stats, _ = run_with_responder("lockstep", args.duration, domain)
        speed = stats["simulated"] / stats["wall"]
        print("(b) lockstep, MTM, gravity responder in another process:")
        print(
            f"    {stats['rate']:,.0f} steps/s = {speed:.2f}x real time "
            f"({speed / LOCKSTEP_TARGET:.2f}x target {LOCKSTEP_TARGET}x); "
            f"round trip p50 {stats['p50_ms']:.3f} ms p99 {stats['p99_ms']:.3f} ms"
        )
    if args.only in (None, "realtime"):
        stats, log = run_with_responder("realtime", args.duration, (domain + 1) % 100 + 1)
        # Published rate from the stamps (immune to what a slow subscriber drops); received
        # rate and inter-arrival jitter as the responder saw them.
        published = stats["simulated"] / stats["wall"] * 1000.0
        print("(c) realtime 1 kHz, MTM, gravity responder (measured_js at the responder):")
        print(
            f"    published {published:.1f} Hz ({published / REALTIME_TARGET:.3f}x target "
            f"{REALTIME_TARGET:.0f} Hz), received {stats['rate']:.1f} Hz "
            f"({stats['gaps']} gaps); inter-arrival p50 {stats['p50_ms']:.3f} ms "
            f"p99 {stats['p99_ms']:.3f} ms max {stats['max_ms']:.3f} ms"
        )
        own = [line for line in log.splitlines() if "realtime:" in line]
        if own:
            print("    sim's own loop: " + own[-1].split("realtime: ", 1)[1])
    return 0


if __name__ == "__main__":
    sys.exit(main())
