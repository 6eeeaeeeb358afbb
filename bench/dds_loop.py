"""The DDS control loop with the real controller: lockstep factor and realtime under load.

    .venv/bin/python bench/dds_loop.py                        # both
    .venv/bin/python bench/dds_loop.py --only lockstep        # or realtime
    .venv/bin/python bench/dds_loop.py --only realtime --seconds 60 --record loop
    .venv/bin/python bench/dds_loop.py --only realtime --priority 50 --burn 2   # a busy machine

(a) lockstep: `dvrk-sim` (MTM, lockstep) and `dvrk-controller` (impedance, the MTM's shipped
gains) as separate processes: simulated seconds per wall second, from the simulator's own rate
lines (target >= 3x), in rounds of the compiled engine and the Python reference (`engine:=python`
in both nodes), the median of each and their ratio.
(b) realtime at 1 kHz: simulator, controller and `dvrk-record` all running, `--seconds` long
(the issue's figure is 60 s). From the bag: the rate the controller answers at (servo_jf per
second of the recorder's clock, target >= 995 Hz), the simulator's watchdog trips (its
/<arm>/error, target 0), the measured_js inter-arrival p99 at the recorder (target <= 2 ms),
and what the recorder lost (target 0): the controller stamps each servo_jf with the stamp of
the measured_js it answers, so a servo_jf in the bag whose measured_js is not is a state the
recorder lost, and the simulator's own count of servo_jf received against the bag's says
what it lost of those. `--record loop` records the loop's topics, `--record all` the arm's
whole namespace (every topic the simulator has, which it then publishes each step).
`--priority N` runs both nodes with realtime_priority N (SCHED_FIFO, as the dVRK's loop runs);
`--burn N` starts N CPU-bound processes beside the realtime run (a busy workstation).
Every run gets its own ROS_DOMAIN_ID; processes are stopped with SIGINT.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from sim_node import stop  # noqa: E402

from dvrk_impedance.experiments.runner import executable  # noqa: E402

# A CPU-bound process per --burn: the loop's own load test (a busy workstation).
BURN = [sys.executable, "-c", "while True: pass"]
LOCKSTEP_TARGET = 3.0  # [simulated s / wall s]
RATE_TARGET = 995.0  # [Hz]
P99_TARGET = 2.0  # [ms]
ARM = "MTMR"
LOOP_TOPICS = [
    f"/{ARM}/{t}" for t in ("measured_js", "servo_jf", "error", "controller/setpoint_cp")
]


def line(name: str, value: float, target: float, unit: str, higher_is_better=True) -> None:
    if higher_is_better:
        ratio, sense = (value / target if target else float("inf")), ">="
    else:
        ratio, sense = (target / value if value else float("inf")), "<="
    print(f"  {name:<40} {value:10.2f} {unit:<5} target {sense} {target:g}  ratio {ratio:.2f}")


def start(name: str, argv: list[str], env: dict, log_dir: Path):
    import subprocess

    log = open(log_dir / f"{name}.log", "w+")  # noqa: SIM115 - closed with the process
    proc = subprocess.Popen(
        argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )
    return proc, log


def nodes(
    mode: str,
    rate: float = 1000.0,
    record: Path | None = None,
    priority: int = 0,
    engine: str = "compiled",
) -> dict[str, list[str]]:
    sim = [*executable("dvrk-sim"), "--ros-args", "-p", "robot:=mtm", "-p", f"mode:={mode}"]
    sim += ["-p", "start_enabled:=true", "-p", f"engine:={engine}"]
    if rate != 1000.0:  # the dVRK's own loop runs at 1.5 kHz
        sim += ["-p", f"control_period:={1.0 / rate!r}", "-p", f"physics_dt:={1.0 / rate!r}"]
    if record is not None:  # the simulator's own recording: no recorder process on the cores
        sim += ["-p", f"record:={record}"]
    controller = [*executable("dvrk-controller"), "--ros-args", "-p", "robot:=mtm"]
    controller += ["-p", "mode:=impedance", "-p", f"engine:={engine}"]
    if priority:  # SCHED_FIFO, as the dVRK runs its loop
        sim += ["-p", f"realtime_priority:={priority}"]
        controller += ["-p", f"realtime_priority:={priority}"]
    return {"sim": sim, "controller": controller}


def sim_rates(text: str) -> list[float]:
    """The simulator's logged real-time factors, in order."""
    return [float(x) for x in re.findall(r"\(([\d.]+)x real time\)", text)]


def bench_lockstep(
    seconds: float, domain: int, rate: float = 1000.0, engine: str = "compiled"
) -> float:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    with tempfile.TemporaryDirectory() as tmp:
        loop = nodes("lockstep", rate, engine=engine)
        procs = [start(n, a, env, Path(tmp)) for n, a in loop.items()]
        try:
            time.sleep(seconds + 6.0)  # start-up, then the 5 s log periods
        finally:
            for proc, _ in reversed(procs):
                stop(proc)
        log = procs[0][1]
        log.seek(0)
        rates = sim_rates(log.read())
        for _, f in procs:
            f.close()
    if len(rates) < 2:
        raise SystemExit(f"lockstep: the simulator logged {len(rates)} rate lines: too short a run")
    return float(np.median(rates[1:]))  # the first window holds the start-up


def bench_realtime(
    seconds: float, domain: int, record: str, rate: float = 1000.0, priority: int = 0, burn: int = 0
) -> dict:
    from dvrk_impedance.bags import read_bag

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "realtime.mcap"
        procs = []
        if record != "sim":
            rec = [*executable("dvrk-record"), "-o", str(bag)]
            rec += ["--namespace", f"/{ARM}"] if record == "all" else LOOP_TOPICS
            procs = [start("record", rec, env, Path(tmp))]
            time.sleep(2.0)  # the recorder listens before the loop starts
        loop = nodes("realtime", rate, bag if record == "sim" else None, priority)
        procs += [start(n, a, env, Path(tmp)) for n, a in loop.items()]
        burners = [start(f"burn{k}", BURN, env, Path(tmp)) for k in range(burn)]
        try:
            time.sleep(seconds + 5.0)
        finally:
            for proc, log in burners:
                proc.kill()
                proc.wait()
                log.close()
            for proc, _ in reversed(procs):
                stop(proc, timeout=30.0)
        texts = {}
        names = ("sim", "controller") if record == "sim" else ("record", "sim", "controller")
        for name, (_, f) in zip(names, procs, strict=True):
            f.seek(0)
            texts[name] = f.read()
            f.close()
        data = read_bag(bag, [f"/{ARM}/measured_js", f"/{ARM}/servo_jf", f"/{ARM}/error"])
        js, jf = data.topic(f"/{ARM}/measured_js"), data.topic(f"/{ARM}/servo_jf")
        errors = []
        if f"/{ARM}/error" in data:
            topic = data.topic(f"/{ARM}/error")
            errors = [(t, m.data) for t, m in zip(topic.t, topic.messages, strict=True)]
        js_stamps, jf_stamps = set(js.stamp.tolist()), jf.stamp.tolist()
        js_wall = js.stamp
        js_t, jf_t = js.t, jf.t
    # The window: the last `seconds` of the run, once the controller answers.
    t_end = jf_t[-1]
    t0 = max(jf_t[0], t_end - seconds)
    keep_js, keep_jf = js_t >= t0, jf_t >= t0
    window = t_end - t0
    answered = int(np.count_nonzero(keep_jf))
    gaps = np.diff(js_t[keep_js]) * 1e3
    lost_js = sum(1 for s, k in zip(jf_stamps, keep_jf, strict=True) if k and s not in js_stamps)
    received = re.findall(r"servo_jf received (\d+)", texts["sim"])
    # Within the window: the controller is stopped first at the end, and the watchdog then
    # trips 30 ms after its last servo_jf, as it should (not a stall of the loop).
    trips = [e for t, e in errors if "watchdog" in e and t0 <= t <= t_end]
    after = sum("watchdog" in e for t, e in errors if t > t_end)
    print(f"  watchdog trips after the controller stopped (the watchdog's job): {after}")
    if record == "sim":  # log times simulated, stamps the wall clock: who went silent
        for t, e in errors:
            if "watchdog" in e and t0 <= t <= t_end:
                print(f"  trip at {t:.3f} s: {trip_cause(js_t, js_wall, t)}")
    return {
        "window": window,
        "answer_rate": answered / window,
        "p99_ms": float(np.percentile(gaps, 99)),
        "max_ms": float(gaps.max()),
        "trips": len(trips),
        "lost_measured_js": lost_js,
        "servo_jf_bag": int(jf_t.size),
        "servo_jf_sim": int(received[-1]) if received else None,
        "sim_log": [s for s in texts["sim"].splitlines() if "realtime:" in s][-1:],
    }


def trip_cause(js_t, js_wall, t: float, timeout: float = 0.030) -> str:
    """What the simulator's own record shows before a watchdog trip at simulated time t: the
    wall-clock span (stamps) of the states it published in the last `timeout` of simulated
    time (under `timeout`: it ran faster than real time there, catching up after falling
    behind; about `timeout`: on time, and the controller's answers stopped) and the largest
    wall-clock gap between its states in the last 0.2 s simulated."""
    k = (js_t > t - timeout) & (js_t <= t)
    if np.count_nonzero(k) < 2:
        return "no states recorded before it"
    span = float(js_wall[k][-1] - js_wall[k][0])
    gap = float(np.diff(js_wall[(js_t > t - 0.2) & (js_t <= t)]).max())
    return (
        f"the last {timeout * 1e3:.0f} ms simulated took {span * 1e3:.1f} ms of wall clock, "
        f"largest gap {gap * 1e3:.1f} ms"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("lockstep", "realtime"))
    parser.add_argument("--seconds", type=float, default=20.0, help="measured wall seconds")
    parser.add_argument(
        "--record",
        choices=("sim", "loop", "all"),
        default="sim",
        help="sim: the simulator's own recording (record:=; default); loop / "
        "all: a dvrk-record process of the loop's topics / the arm's namespace",
    )
    parser.add_argument(
        "--rate", type=float, default=1000.0, help="control rate [Hz] (1500: the dVRK's)"
    )
    parser.add_argument(
        "--priority", type=int, default=0,
        help="realtime_priority of both nodes (SCHED_FIFO; 0: normal scheduling)",
    )  # fmt: skip
    parser.add_argument(
        "--burn", type=int, default=0, help="CPU-bound processes beside the realtime run"
    )
    parser.add_argument(
        "--rounds", type=int, default=5, help="lockstep: rounds of both engines (median)"
    )
    args = parser.parse_args()
    domain = os.getpid() % 100  # this and the next: valid Fast DDS ids (0..101)
    print(f"dds loop, MTM impedance, load average {os.getloadavg()[0]:.2f} at start")
    if args.only in (None, "lockstep"):
        print(
            f"(a) lockstep: dvrk-sim + dvrk-controller, {args.rounds} rounds, each the "
            "compiled engine then the Python reference (engine:=python in both nodes)"
        )
        factors = {"compiled": [], "python": []}
        for k in range(args.rounds):
            for engine, got in factors.items():
                got.append(bench_lockstep(args.seconds, domain, args.rate, engine))
                print(f"  round {k + 1} {engine:<8} {got[-1]:.2f}x  load {os.getloadavg()[0]:.2f}")
        compiled, python = (float(np.median(f)) for f in factors.values())
        line("simulated s per wall s (median)", compiled, LOCKSTEP_TARGET, "x")
        print(f"  the Python reference {python:.2f}x; compiled / reference {compiled / python:.2f}")
    if args.only in (None, "realtime"):
        how = (
            "the simulator's recording" if args.record == "sim" else f"dvrk-record ({args.record})"
        )
        extra = f", realtime_priority {args.priority}" if args.priority else ""
        extra += f", {args.burn} busy loop(s) beside it" if args.burn else ""
        print(f"(b) realtime at {args.rate:g} Hz: dvrk-sim + dvrk-controller, {how}{extra}")
        r = bench_realtime(
            args.seconds, domain + 1, args.record, args.rate, args.priority, args.burn
        )
        target = RATE_TARGET * args.rate / 1000.0 if args.rate != 1500.0 else 1490.0
        line(f"controller answers over {r['window']:.1f} s", r["answer_rate"], target, "Hz")
        line("measured_js inter-arrival p99", r["p99_ms"], P99_TARGET, "ms", False)
        for name, key in (
            ("watchdog trips", "trips"),
            ("measured_js lost by the recorder", "lost_measured_js"),
        ):
            print(f"  {name:<40} {r[key]:10d}        target 0")
        sim_count = r["servo_jf_sim"]
        print(
            f"  servo_jf: simulator received {sim_count}, bag holds {r['servo_jf_bag']} "
            f"(the recorder starts first; max inter-arrival {r['max_ms']:.1f} ms)"
        )
        for s in r["sim_log"]:
            print("  sim: " + s.split("realtime: ", 1)[1])
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
