"""dvrk-run SCENARIO ... | --all [--engine dds|inprocess|python] [--workers N | --scheduler A]:
rerun the original work's claims.

For each run of the scenario: the simulator and the controller start as separate processes on
a ROS domain of their own, in lockstep, the simulator recording the run to bags/; the pushes
are laid out in the simulator's wrench_schedule, this process fires the gain changes (the
controller's SetParameters service) on simulated time, then stops both. The bags are analysed
(`dvrk_impedance.experiments.checks`), the verdict printed with its numbers, and a figure
written. `--all` runs every shipped scenario and writes RESULTS.md with the table and figures.

ROS domains: a single run uses ROS_DOMAIN_ID as given (0 when unset). Runs in a row each need
a domain of their own (a domain reused right after a run reaches its stale shared-memory
samples): the first uses ROS_DOMAIN_ID, the next ones the following valid ids (Fast DDS on
Linux: 0..101 and 215..232), and `ROS domains: ...` says which. An invalid ROS_DOMAIN_ID is an
error, never mapped to another id.

`--workers N` (or `--scheduler ADDRESS`) runs every run as a task on Dask, a LocalCluster of N
one-thread workers (or an existing cluster), each scenario evaluated once its runs are done.

    dvrk-run disturbance_mtm            # a shipped scenario by name
    dvrk-run my_scenario.yaml --out out
    dvrk-run --all --out docs/results
    dvrk-run --all --engine inprocess --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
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
from dvrk_impedance.executables import executable
from dvrk_impedance.experiments import checks, plots, scenarios
from dvrk_impedance.experiments.analyze import format_summary, summarize
from dvrk_impedance.experiments.conductor import Conductor, typed
from dvrk_impedance.experiments.inprocess import run_inprocess
from dvrk_impedance.experiments.results import results_table, verdict
from dvrk_impedance.experiments.teleop_inprocess import run_teleop
from dvrk_impedance.ros.common import simulation_environment

ENGINES = ("dds", "inprocess", "python")


def _params_file(path: Path, params: dict) -> Path:
    unknown = sorted(set(params) - set(SPECS))
    if unknown:
        raise scenarios.ScenarioError(f"unknown controller parameters {unknown}")
    try:
        values = {k: typed(k, v) for k, v in params.items()}
    except ValueError as exc:
        raise scenarios.ScenarioError(f"controller parameters: {exc}") from None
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


# Fast DDS on Linux: domain ids whose ports fit (the others fail to create a participant).
VALID_DOMAINS = (*range(0, 102), *range(215, 233))


class DomainError(ValueError):
    """ROS_DOMAIN_ID is not a domain id the middleware can use."""


class Domains:
    """ROS domains for runs in a row, one each: the first is `start` (ROS_DOMAIN_ID, 0 when
    unset), the next ones the following valid ids, wrapping around the valid range."""

    def __init__(self, start: int | None = None):
        if start is None:
            text = os.environ.get("ROS_DOMAIN_ID", "").strip() or "0"
            if not text.isdigit():
                raise DomainError(f"ROS_DOMAIN_ID {text!r} is not a domain id (an integer)")
            start = int(text)
        if start not in VALID_DOMAINS:
            raise DomainError(
                f"ROS_DOMAIN_ID {start} is outside the ids Fast DDS can use on Linux "
                "(0..101, 215..232)"
            )
        self.start = start
        self._next = VALID_DOMAINS.index(start)

    def __call__(self) -> int:
        domain = VALID_DOMAINS[self._next % len(VALID_DOMAINS)]
        self._next += 1
        return domain

    def take(self, count: int) -> list[int]:
        return [self() for _ in range(count)]


def describe_domains(domains: list[int]) -> str:
    if len(domains) > 6:
        return f"{', '.join(map(str, domains[:3]))}, ..., {domains[-1]} ({len(domains)} runs)"
    return ", ".join(map(str, domains))


def _sim_args(run, bag: Path) -> list[str]:
    args = ["--ros-args", "-p", f"robot:={run.robot}", "-p", "mode:=lockstep"]
    args += ["-p", "start_enabled:=true"]  # a servo_jf controller drives it from the first state
    args += ["-p", f"record:={bag}"]
    if run.scene:
        args += ["-p", f"scene:={run.scene}"]
    pushes = [e for e in run.events if "push" in e]
    if pushes:  # laid out before the start: they land on their exact step
        schedule = [x for e in pushes for x in [e["at"], *(list(e["push"]) + [0.0] * 3)[:6]]]
        args += ["-p", f"wrench_schedule:={[float(x) for x in schedule]}"]
    if run.initial_joint_positions:
        q0 = [float(x) for x in run.initial_joint_positions]
        args += ["-p", f"initial_joint_positions:={q0}"]
    return args


def run_dds(run: scenarios.Run, bag: Path, work: Path, env: dict, domain: int) -> None:
    """One run as the nodes run it: simulator and controller processes over DDS, lockstep."""
    env_run = dict(env, ROS_DOMAIN_ID=str(domain))
    params = _params_file(work / f"{run.label}_controller.yaml", run.controller)
    ctl_args = ["--ros-args", "--params-file", str(params), "-p", "use_sim_time:=true"]
    conductor = Conductor(domain, run)
    sim = Process("dvrk-sim", _sim_args(run, bag), env_run, work / f"{run.label}_sim.log")
    ctl = Process("dvrk-controller", ctl_args, env_run, work / f"{run.label}_controller.log")
    try:
        conductor.conduct((sim, ctl), timeout=120 + 60 * run.duration)
    finally:
        conductor.close()
        codes = ctl.stop(), sim.stop()
    if conductor.refused:
        raise scenarios.ScenarioError(
            f"run {run.label}: the controller refused {conductor.refused}"
        )
    if codes != (0, 0):
        raise RuntimeError(f"run {run.label}: controller and simulator exited with {codes}")


def record_run(run, bag: Path, engine: str, work: Path, env: dict, domain) -> tuple[str, float]:
    """Record one run of a scenario to `bag` with `engine` (a teleoperation run: in-process);
    returns the bag's path and the wall time it took [s]."""
    t0 = time.monotonic()
    if engine == "python":  # the Python reference of the controller (and of the in-process loop)
        run.controller = {**run.controller, "engine": "python"}
    if run.teleop is not None:
        run_teleop(run, bag, typed=typed)
    elif engine in ("inprocess", "python"):
        run_inprocess(run, bag, typed=typed)
    else:
        run_dds(run, bag, work, env, domain)
    return str(bag), time.monotonic() - t0


def plan_runs(scenario, out: Path, bags_dir: Path, engine: str, domains):
    """(work folder, bag paths, ROS domains (DDS runs; [] otherwise)) of a scenario's runs."""
    if engine not in ENGINES:
        raise scenarios.ScenarioError(f"engine must be one of {ENGINES}, got {engine!r}")
    bags_dir.mkdir(parents=True, exist_ok=True)
    work = out / scenario.name
    work.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now().strftime("%Y%m%d_%H%M%S")
    bags = [(bags_dir / f"{scenario.name}_{run.label}_{stamp}.mcap").resolve()
            for run in scenario.runs]  # fmt: skip
    run_domains = []
    if engine == "dds" and not all(run.teleop for run in scenario.runs):
        domains = domains or Domains()
        run_domains = [domains() for _ in scenario.runs]
    return work, bags, run_domains


def run_scenario(
    scenario: scenarios.Scenario,
    out: Path,
    *,
    domains=None,
    bags_dir: Path | None = None,
    log=print,
    engine: str = "dds",
    keyframes: bool = True,
) -> dict:
    """Run every run of a scenario, evaluate it, write its figure; returns the result dict.

    domains: a callable giving each run's ROS domain (default: :class:`Domains` from
    ROS_DOMAIN_ID). engine: "dds" (the nodes as processes over DDS, in lockstep) or
    "inprocess" (the same world and controller core in this process, no DDS)."""
    work, bags, run_domains = plan_runs(scenario, out, bags_dir or Path("bags"), engine, domains)
    if run_domains:
        log(f"  ROS domains: {describe_domains(run_domains)}")
    env = simulation_environment()
    t_start = time.monotonic()
    for k, (run, bag) in enumerate(zip(scenario.runs, bags, strict=True)):
        log(f"  run {k + 1}/{len(scenario.runs)} {run.label}: {run.duration:g} s simulated")
        if run.teleop is not None and engine == "dds":
            # two lockstep simulators over DDS need one clock master
            log("    teleop: two arms on one clock, in-process (over DDS: dvrk-teleop-sim)")
        record_run(run, bag, engine, work, env, run_domains[k] if run_domains else None)
    return finish_scenario(
        scenario, bags, work, run_seconds=time.monotonic() - t_start, ros_domains=run_domains,
        log=log, keyframes=keyframes,
    )  # fmt: skip


def finish_scenario(
    scenario, bags, work: Path, *, run_seconds=0.0, ros_domains=(), log=print, keyframes=True
) -> dict:
    """Evaluate a scenario's recorded runs (`bags`, in run order), write its figure, its
    keyframes and result.json; returns the result dict. run_seconds: the wall time its runs
    took (``wall_time_s`` adds the evaluation's)."""
    t0 = time.monotonic()
    bags = [Path(b) for b in bags]
    loaded = [read_bag(b) for b in bags]  # read once: the checks, strips and plots share them
    traces = [checks.trace_run(run, bag) for run, bag in zip(scenario.runs, loaded, strict=True)]
    result = checks.evaluate(scenario, traces)
    result["bags"] = [str(b) for b in bags]
    result["ros_domains"] = list(ros_domains)
    figure = plots.scenario_figure(scenario, traces, work / f"{scenario.name}.png")
    result["figure"] = str(figure)
    if keyframes:
        from dvrk_impedance.viz.render import scenario_strips  # MuJoCo's GL only when drawing

        result["keyframes"] = scenario_strips(scenario.runs, loaded, work, log=log)
    if len(bags) == 1:  # a single run gets the bag's summary and analysis plots too
        bag = loaded[0]
        # The bag's summary (topics, counts, rates) only: the scenario's check, not
        # dvrk-analyze's generic step metrics, is what judges its events.
        result["summary"] = format_summary(summarize(bag))
        arm = scenario.runs[0].arm
        result["plots"] = plots.analysis_plots(bag, work / scenario.runs[0].label, arm)
    result["wall_time_s"] = run_seconds + time.monotonic() - t0
    (work / "result.json").write_text(json.dumps(result, indent=2))
    return result


def _finish_task(scenario, recorded, work, ros_domains, keyframes) -> dict:
    return finish_scenario(
        scenario, [bag for bag, _ in recorded], work,
        run_seconds=sum(seconds for _, seconds in recorded), ros_domains=ros_domains,
        log=lambda *_: None, keyframes=keyframes,
    )  # fmt: skip


def run_parallel(
    plans,
    out: Path,
    client,
    *,
    bags_dir: Path,
    engine: str,
    domains=None,
    keyframes=True,
    log=print,
) -> list[dict]:
    """Every run of every scenario in `plans` as a task on `client` (Dask), each scenario's
    evaluation a task after its runs; results in the order of `plans`. Progress and each
    verdict are logged as they come."""
    from dask.distributed import as_completed

    def cost(run) -> float:  # a teleoperation run steps two arms and its teleop in Python
        return run.duration * (10.0 if run.teleop is not None else 1.0)

    env, finishes, labels = simulation_environment(), [None] * len(plans), {}
    # The longest runs first, and the scenarios that take longest submitted first (idle
    # workers take the first tasks submitted before the others are queued): no long run
    # or evaluation is left alone at the end while the other workers idle.
    for s in sorted(range(len(plans)), key=lambda s: -sum(map(cost, plans[s].runs))):
        scenario = plans[s]
        work, bags, run_domains = plan_runs(scenario, out, bags_dir, engine, domains)
        if run_domains:
            log(f"  {scenario.name}: ROS domains: {describe_domains(run_domains)}")
        recorded = []
        for k, (run, bag) in enumerate(zip(scenario.runs, bags, strict=True)):
            domain = run_domains[k] if run_domains else None
            future = client.submit(
                record_run, run, bag, engine, work, env, domain, pure=False, priority=cost(run)
            )
            labels[future] = f"{scenario.name} {run.label}"
            recorded.append(future)
        finish = client.submit(
            _finish_task, scenario, recorded, work, run_domains, keyframes, pure=False,
            priority=-1,
        )  # fmt: skip
        labels[finish] = f"{scenario.name}: evaluated"
        finishes[s] = finish
    for done, future in enumerate(as_completed(list(labels)), 1):
        result = future.result()  # a run's error stops here, with its own type
        log(f"  [{done}/{len(labels)}] {labels[future]}")
        if future in finishes:
            log(verdict(result))
    return [future.result() for future in finishes]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="dvrk-run", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "scenario", nargs="*", help="scenario names (config/scenarios) or YAML files"
    )
    parser.add_argument("--all", action="store_true", help="every shipped scenario, and RESULTS.md")
    parser.add_argument(
        "--out", default="out", help="folder for figures and results (default out/)"
    )
    parser.add_argument(
        "--bags", default="bags", help="folder for the recorded runs (default bags/)"
    )
    parser.add_argument("--quick", action="store_true", help="the shortened runs of the test suite")
    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default="dds",
        help="dds: simulator and controller nodes over DDS (default); inprocess: one process, "
        "the compiled core; python: one process, the Python reference of the controller",
    )
    parser.add_argument(
        "--no-keyframes", dest="keyframes", action="store_false",
        help="skip the rendered keyframe strips (software GL: seconds per run)",
    )  # fmt: skip
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, default=1,
        help="runs in parallel on a Dask LocalCluster of this many workers (default 1: in turn, "
        "here)",
    )  # fmt: skip
    where.add_argument("--scheduler", help="runs in parallel on this existing Dask scheduler")
    args = parser.parse_args(argv)
    os.environ.update(simulation_environment())  # this process's own participant too
    if args.all == bool(args.scenario):
        parser.error("give SCENARIO names or --all")
    if args.workers < 1:
        parser.error(f"--workers: expected >= 1, got {args.workers}")
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    try:
        names = [p for p in scenarios.scenario_paths()] if args.all else args.scenario
        plans = [scenarios.plan(n, quick=args.quick) for n in names]
        domains = Domains()
    except (scenarios.ScenarioError, DomainError) as exc:
        print(f"dvrk-run: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.workers > 1 or args.scheduler:
        try:
            results = _main_parallel(plans, out, args, domains)
        except RUN_ERRORS as exc:
            print(f"dvrk-run: {exc}", file=sys.stderr)
            return _exit_code(exc)
    else:
        results = []
        for scenario in plans:
            print(f"{scenario.name}: {scenario.title} ({len(scenario.runs)} runs)")
            try:
                result = run_scenario(
                    scenario, out, domains=domains, bags_dir=Path(args.bags),
                    engine=args.engine, keyframes=args.keyframes,
                )  # fmt: skip
            except RUN_ERRORS as exc:
                print(f"dvrk-run: {scenario.name}: {exc}", file=sys.stderr)
                return _exit_code(exc)
            results.append(result)
            print(verdict(result))
            for bag in result["bags"][:1]:
                print(f"  recorded: {bag}")
    if args.all:
        print(f"results: {results_table(results, out, args.engine)}")
    return 0 if all(r["passed"] for r in results) else EXIT_FAILED


# What a run raises for a scenario that cannot run (2) or a run that failed (1).
RUN_ERRORS = (scenarios.ScenarioError, RuntimeError, TimeoutError)


def _exit_code(exc: Exception) -> int:
    return EXIT_BAD_INPUT if isinstance(exc, scenarios.ScenarioError) else EXIT_FAILED


def _main_parallel(plans, out: Path, args, domains) -> list[dict]:
    from dvrk_impedance.experiments.cluster import dask_client

    runs = sum(len(s.runs) for s in plans)
    where = args.scheduler or f"a LocalCluster of {args.workers} workers"
    print(f"{len(plans)} scenarios, {runs} runs, on {where}")
    with dask_client(args.workers, args.scheduler) as client:
        return run_parallel(
            plans, out, client, bags_dir=Path(args.bags).resolve(), engine=args.engine,
            domains=domains, keyframes=args.keyframes, log=print,
        )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
