"""Benchmark of AMBF's step throttling over DDS: toggles per second through the AMBF-style client.

    .venv/bin/python bench/ambf.py [--toggles 5000] [--skip 1]

dvrk-sim (MTM, realtime mode, `interfaces: [crtk, ambf]`) in its own process; this process is
the World client: each `update()` waits for World/State to show its steps before the next one.
Target: 10,000 toggles in at most 60 s (>= 167 toggles/s). Own ROS_DOMAIN_ID; SIGINT at the end.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dvrk_impedance.experiments.runner import executable  # noqa: E402
from dvrk_impedance.ros.common import simulation_environment  # noqa: E402

TARGET = 10_000 / 60.0  # [toggles/s]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--toggles", type=int, default=5000)
    parser.add_argument("--skip", type=int, default=1, help="n_skip_steps")
    args = parser.parse_args()
    domain = 90 + os.getpid() % 10
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.update(simulation_environment())
    log = Path(tempfile.mkdtemp()) / "sim.log"
    sim = subprocess.Popen(
        [*executable("dvrk-sim"), "--ros-args", "-p", "interfaces:=[crtk, ambf]"],
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    from ambf_client import Client

    client = Client("bench_ambf")
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                client.connect(timeout=1.0)
                break
            except TimeoutError:
                if sim.poll() is not None or time.monotonic() > deadline:
                    print(log.read_text())
                    return 1
        world = client.get_obj_handle("World")
        world.set_num_step_skips(args.skip)
        world.enable_throttling(True)
        time.sleep(0.3)
        step = world.get_sim_step()
        start = time.perf_counter()
        trips = []
        for _ in range(args.toggles):
            t0 = time.perf_counter()
            world.update()
            step = world.wait_for_step(step + args.skip, timeout=5.0)
            trips.append(time.perf_counter() - t0)
        elapsed = time.perf_counter() - start
        p50, p90, p99 = (sorted(trips)[int(f * (len(trips) - 1))] * 1e3 for f in (0.5, 0.9, 0.99))
        rate = args.toggles / elapsed
        print(
            f"step throttling, n_skip_steps {args.skip}: {args.toggles} toggles in {elapsed:.2f} s"
            f" = {rate:.0f} toggles/s ({elapsed / args.toggles * 1e3:.2f} ms round trip), "
            f"{rate * args.skip:.0f} steps/s; target {TARGET:.0f} toggles/s, ratio "
            f"{rate / TARGET:.2f}; 10,000 toggles take {10_000 / rate:.1f} s; round trip p50 "
            f"{p50:.2f} ms, p90 {p90:.2f} ms, p99 {p99:.2f} ms"
        )
    finally:
        client.clean_up()
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGINT)
            sim.wait(15)
    return 0


if __name__ == "__main__":
    sys.exit(main())
