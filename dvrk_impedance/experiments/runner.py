"""dvrk-run SCENARIO [--all] [--out DIR] [--quick]: rerun one of the original work's claims.

For each run of the scenario: the simulator and the controller start as separate processes on
a ROS domain of their own, in lockstep, the simulator recording the run to bags/; this process
fires the scenario's timed events (pushes on /<arm>/sim/applied_wrench, gain changes through
the controller's SetParameters service) on simulated time, then stops both. The bags are
analysed (`dvrk_impedance.experiments.scenarios`), the verdict printed with its numbers,
and a figure written. `--all` runs every shipped scenario and writes RESULTS.md with the table
and figures.

    dvrk-run disturbance_mtm            # a shipped scenario by name
    dvrk-run my_scenario.yaml --out out
    dvrk-run --all --out docs/results
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import yaml

from dvrk_impedance.bags import read_bag
from dvrk_impedance.control.core import SPECS
from dvrk_impedance.errors import EXIT_BAD_INPUT, EXIT_FAILED
from dvrk_impedance.experiments import metrics as analysis
from dvrk_impedance.experiments import scenarios
from dvrk_impedance.experiments.analyze import format_report

MODULES = {
    "dvrk-sim": "sim_bridge.sim_node",
    "dvrk-controller": "dvrk_impedance.ros.controller_node",
    "dvrk-record": "dvrk_impedance.ros.record",
    "dvrk-replay": "dvrk_impedance.ros.replay",
    "dvrk-gains": "dvrk_impedance.ros.gains",
    "dvrk-analyze": "dvrk_impedance.experiments.analyze",
    "dvrk-run": "dvrk_impedance.experiments.runner",
    "dvrk-teleop": "dvrk_impedance.ros.teleop_node",
    "dvrk-teleop-sim": "dvrk_impedance.ros.teleop_sim",
}


def executable(name: str) -> list[str]:
    """Command line of one of the package's executables: the console script next to this
    Python (bin/, or lib/dvrk_impedance/ as colcon installs it), on PATH, else `python -m`."""
    for candidate in (
        Path(sys.prefix) / "bin" / name,
        Path(sys.prefix) / "lib" / "dvrk_impedance" / name,
        shutil.which(name),
    ):
        if candidate and Path(candidate).exists():
            return [str(candidate)]
    return [sys.executable, "-m", MODULES[name]]


def typed(name: str, value):
    """A controller parameter value of the type its table entry declares (ints for doubles
    would be refused by rclpy)."""
    default = SPECS[name].default
    if isinstance(default, bool):
        return bool(value)
    if isinstance(default, float):
        return float(value)
    if isinstance(default, list):
        return [float(v) for v in value]
    return value


def _params_file(path: Path, params: dict) -> Path:
    unknown = sorted(set(params) - set(SPECS))
    if unknown:
        raise scenarios.ScenarioError(f"unknown controller parameters {unknown}")
    values = {k: typed(k, v) for k, v in params.items() if not (isinstance(v, list) and not v)}
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}, sort_keys=False))
    return path


class Process:
    """A node in its own process group, stopped with SIGINT (never SIGKILL first: a killed
    node leaves its shared-memory files behind)."""

    def __init__(self, name, args, env, log: Path):
        self.name, self.log = name, log
        self.proc = subprocess.Popen(
            [*executable(name), *args], env=env, stdout=log.open("w"), stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout=20.0) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        return self.proc.returncode


class Conductor:
    """This process's node on the run's domain: follows /clock, fires the gain changes (the
    pushes are the simulator's, laid out in its wrench_schedule)."""

    def __init__(self, domain: int, run: scenarios.Run):
        import rclpy
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self.rclpy, self.run = rclpy, run
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("dvrk_run", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.t = -1.0
        # Best effort, depth 1: a reader that lags must never hold the lockstep back.
        self.node.create_subscription(
            Clock,
            "/clock",
            self._clock,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        self.set_client = self.node.create_client(SetParameters, "/dvrk_controller/set_parameters")
        self._SetParameters = SetParameters
        self.pending = []
        self.refused = []

    def _clock(self, msg):
        self.t = msg.clock.sec + msg.clock.nanosec * 1e-9

    def fire(self, event: dict) -> None:
        if "set" in event:
            from rclpy.parameter import Parameter

            params = [
                Parameter(k, value=typed(k, v)).to_parameter_msg() for k, v in event["set"].items()
            ]
            self.pending.append(
                self.set_client.call_async(self._SetParameters.Request(parameters=params))
            )

    def conduct(self, processes, timeout: float) -> None:
        """Spin until the run's duration of simulated time, firing events as it passes."""
        events = [e for e in self.run.events if "set" in e]  # pushes: the sim's wrench_schedule
        deadline = time.monotonic() + timeout
        while self.t < self.run.duration:
            if time.monotonic() > deadline:
                raise TimeoutError(f"run {self.run.label}: simulated time stuck at {self.t:.3f} s")
            for p in processes:
                if not p.alive():
                    raise RuntimeError(f"{p.name} exited early:\n{p.log.read_text()[-2000:]}")
            while events and self.t >= events[0]["at"]:
                self.fire(events.pop(0))
            self.executor.spin_once(timeout_sec=0.02)
        for future in self.pending:
            self.executor.spin_until_future_complete(future, timeout_sec=5.0)
            for result in future.result().results if future.done() else []:
                if not result.successful:
                    self.refused.append(result.reason)

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def default_domains():
    """A source of ROS domains for consecutive runs, one each (a domain reused right after a
    run reaches its stale shared-memory samples), starting at ROS_DOMAIN_ID."""
    start = int(os.environ.get("ROS_DOMAIN_ID", os.getpid() % 90 + 1))
    counter = iter(range(10**6))
    return lambda: (start + next(counter) - 1) % 100 + 1


def run_scenario(
    scenario: scenarios.Scenario,
    out: Path,
    *,
    domains=None,
    bags_dir: Path | None = None,
    log=print,
) -> dict:
    """Run every run of a scenario, evaluate it, write its figure; returns the result dict."""
    domains = domains or default_domains()
    bags_dir = bags_dir or Path("bags")
    bags_dir.mkdir(parents=True, exist_ok=True)
    work = out / scenario.name
    work.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now().strftime("%Y%m%d_%H%M%S")
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    bags = []
    t_start = time.monotonic()
    for k, run in enumerate(scenario.runs):
        domain = domains()
        bag = (bags_dir / f"{scenario.name}_{run.label}_{stamp}.mcap").resolve()
        env_run = dict(env, ROS_DOMAIN_ID=str(domain))
        sim_args = [
            "--ros-args",
            "-p",
            f"robot:={run.robot}",
            "-p",
            "mode:=lockstep",
            "-p",
            "start_enabled:=true",  # a servo_jf controller drives it from the first state
            "-p",
            f"record:={bag}",
        ]
        if run.scene:
            sim_args += ["-p", f"scene:={run.scene}"]
        pushes = [e for e in run.events if "push" in e]
        if pushes:  # laid out before the start: they land on their exact step
            schedule = [x for e in pushes for x in [e["at"], *(list(e["push"]) + [0.0] * 6)[:6]]]
            sim_args += ["-p", f"wrench_schedule:={[float(x) for x in schedule]}"]
        if run.initial_joint_positions:
            sim_args += [
                "-p",
                f"initial_joint_positions:={[float(x) for x in run.initial_joint_positions]}",
            ]
        params = _params_file(work / f"{run.label}_controller.yaml", run.controller)
        ctl_args = ["--ros-args", "--params-file", str(params), "-p", "use_sim_time:=true"]
        log(f"  run {k + 1}/{len(scenario.runs)} {run.label}: {run.duration:g} s simulated")
        conductor = Conductor(domain, run)
        sim = Process("dvrk-sim", sim_args, env_run, work / f"{run.label}_sim.log")
        ctl = Process("dvrk-controller", ctl_args, env_run, work / f"{run.label}_controller.log")
        try:
            conductor.conduct((sim, ctl), timeout=120 + 20 * run.duration)
        finally:
            conductor.close()
            codes = ctl.stop(), sim.stop()
        if conductor.refused:
            raise scenarios.ScenarioError(
                f"run {run.label}: the controller refused {conductor.refused}"
            )
        if codes != (0, 0):
            raise RuntimeError(f"run {run.label}: controller and simulator exited with {codes}")
        bags.append(bag)
    traces = [scenarios.trace(bag, run.arm) for run, bag in zip(scenario.runs, bags, strict=True)]
    result = scenarios.evaluate(scenario, traces)
    result["bags"] = [str(b) for b in bags]
    result["wall_time_s"] = time.monotonic() - t_start
    result["figure"] = str(scenarios.figure(scenario, traces, work / f"{scenario.name}.png"))
    if len(bags) == 1:  # a single run gets the bag's summary and analysis plots too
        bag = read_bag(bags[0])
        # The bag's summary (topics, counts, rates): the scenario's check, not dvrk-analyze's
        # generic step metrics, is what judges its events.
        report = format_report(analysis.analyze(bag, scenario.runs[0].arm))
        result["summary"] = report.split("\narm ")[0].rstrip()
        result["plots"] = analysis.plot(bag, work / scenario.runs[0].label, scenario.runs[0].arm)
    (work / "result.json").write_text(json.dumps(result, indent=2))
    return result


def _number(value):
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_number(v) for v in value) + "]"
    return str(value)


def verdict(result: dict) -> str:
    lines = [result["summary"], ""] if result.get("summary") else []
    lines.append(
        f"{'PASS' if result['passed'] else 'FAIL'}  {result['scenario']}: {result['title']}"
    )
    lines.append(
        "  criteria: " + ", ".join(f"{k} {_number(v)}" for k, v in result["criteria"].items())
    )
    for row in result["runs"]:
        lines.append("  " + ", ".join(f"{k} {_number(v)}" for k, v in row.items()))
    lines.append(f"  figure: {result['figure']}")
    if result.get("plots"):
        lines.append(f"  plots: {', '.join(result['plots'])}")
    return "\n".join(lines)


def results_table(results: list[dict], out: Path) -> Path:
    lines = [
        "| scenario | claim | verdict | measured | figure |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in results:
        measured = "; ".join(
            ", ".join(f"{k} {_number(v)}" for k, v in row.items() if k != "run")
            for row in r["runs"][:4]
        )
        if len(r["runs"]) > 4:
            measured += f"; ... ({len(r['runs'])} runs)"
        figure = (
            Path(r["figure"]).relative_to(out.resolve())
            if Path(r["figure"]).is_absolute()
            else r["figure"]
        )
        verdict = "pass" if r["passed"] else "FAIL"
        row = [r["scenario"], r["title"], verdict, measured, f"![{r['scenario']}]({figure})"]
        lines.append("| " + " | ".join(row) + " |")
    path = out / "RESULTS.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="dvrk-run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("scenario", nargs="?", help="scenario name (config/scenarios) or YAML file")
    parser.add_argument("--all", action="store_true", help="every shipped scenario, and RESULTS.md")
    parser.add_argument(
        "--out", default="out", help="folder for figures and results (default out/)"
    )
    parser.add_argument(
        "--bags", default="bags", help="folder for the recorded runs (default bags/)"
    )
    parser.add_argument("--quick", action="store_true", help="the shortened runs of the test suite")
    args = parser.parse_args(argv)
    if not args.all and not args.scenario:
        parser.error("give a SCENARIO or --all")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    try:
        names = [p for p in scenarios.scenario_paths()] if args.all else [args.scenario]
        plans = [scenarios.plan(n, quick=args.quick) for n in names]
    except scenarios.ScenarioError as exc:
        print(f"dvrk-run: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    results = []
    domains = default_domains()
    for scenario in plans:
        print(f"{scenario.name}: {scenario.title} ({len(scenario.runs)} runs)")
        try:
            result = run_scenario(scenario, out, domains=domains, bags_dir=Path(args.bags))
        except (scenarios.ScenarioError, RuntimeError, TimeoutError) as exc:
            print(f"dvrk-run: {scenario.name}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT if isinstance(exc, scenarios.ScenarioError) else EXIT_FAILED
        results.append(result)
        print(verdict(result))
        for bag in result["bags"][:1]:
            print(f"  recorded: {bag}")
    if args.all:
        print(f"results: {results_table(results, out)}")
    return 0 if all(r["passed"] for r in results) else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
