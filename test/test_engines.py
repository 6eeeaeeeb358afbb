"""The in-process engine against the DDS engine: the same scenario run both ways records the
same bag, message for message (keyed by stamp), positions and efforts bit-identical; and a
sweep on Dask runs its points in parallel and gives the same table twice."""

import numpy as np
import pytest
from conftest import new_domain
from world_bags import record

from dvrk_impedance.bags import read_bag
from dvrk_impedance.experiments import checks, scenarios, sweep
from dvrk_impedance.experiments.runner import run_scenario
from dvrk_impedance.experiments.trace import read_trace
from dvrk_impedance.model.robot import load


def _short_disturbance(duration=1.6):
    scenario = scenarios.plan("disturbance_mtm")
    scenario.runs[0].duration = duration
    return scenario


def _by_stamp(bag, topic, fields):
    """stamp -> tuple of the fields' rows, the first message of each stamp (a lockstep
    simulator may publish its first state again until a controller answers it)."""
    data = bag.topic(topic)
    out = {}
    for k, stamp in enumerate(np.round(data.stamp * 1e9).astype(np.int64)):
        out.setdefault(int(stamp), tuple(getattr(data, f)[k] for f in fields))
    return out


def _one_run(name, label, duration):
    """Scenario `name` reduced to its run `label`, `duration` [s] long."""
    scenario = scenarios.plan(name, quick=True)
    scenario.runs = [r for r in scenario.runs if r.label == label]
    scenario.runs[0].duration = duration
    return scenario


# One DDS equivalence check per scenario family (the scenarios themselves run in-process in
# test_scenarios, but disturbance_mtm over DDS): a push and its return, a hold of the KUKA,
# a push against selective stiffness, the target turned by the tip (gain_sweep's waypoints:
# both ends reached at K 140 N/m within the 1.6 s, decided in the controller's period).
FAMILIES = {
    "disturbance": ("disturbance_mtm", "disturbance_mtm", 1.6),
    "hold": ("gravity_hold", "kuka_q1", 1.2),
    "stiffness": ("selective_stiffness", "selective_stiffness", 3.0),  # its check's windows
    "waypoints": ("gain_sweep", "K140", 1.6),
}


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_inprocess_bag_equals_dds_bag(family, tmp_path):
    scenario = _one_run(*FAMILIES[family])
    ns = f"/{scenario.runs[0].arm}"
    results = {}
    for engine in ("dds", "inprocess"):
        results[engine] = run_scenario(
            scenario, tmp_path / engine, domains=new_domain, bags_dir=tmp_path / engine,
            log=lambda _: None, engine=engine, keyframes=False,
        )  # fmt: skip
    dds, inproc = (read_bag(results[e]["bags"][0]) for e in ("dds", "inprocess"))
    for topic, info in inproc.topics.items():
        assert topic in dds.topics and dds.topics[topic].msg_type == info.msg_type, topic
    end = round(scenario.runs[0].duration * 1e9)
    for topic, fields in {
        f"{ns}/measured_js": ("position", "velocity", "effort"),
        f"{ns}/servo_jf": ("effort",),
        f"{ns}/measured_cp": ("position", "orientation"),
        f"{ns}/controller/setpoint_cp": ("position", "orientation"),
    }.items():
        a, b = _by_stamp(dds, topic, fields), _by_stamp(inproc, topic, fields)
        stamps = sorted(s for s in b if s <= end)
        assert len(stamps) > 1000 and all(s in a for s in stamps), topic
        for s in stamps:
            for x, y in zip(a[s], b[s], strict=True):
                assert np.array_equal(x, y), f"{topic} at {s * 1e-9:.3f} s: {x} != {y}"
    # A push the simulator applied is recorded alike: same stamps, same wrench.
    if (
        inproc.topics.get(f"{ns}/sim/applied_wrench")
        and inproc.topics[f"{ns}/sim/applied_wrench"].count
    ):
        pa, pb = (bag.topic(f"{ns}/sim/applied_wrench") for bag in (dds, inproc))
        assert np.array_equal(pa.stamp, pb.stamp) and np.array_equal(pa.force, pb.force)
    assert results["dds"]["runs"] == results["inprocess"]["runs"]


def test_a_verdict_sees_the_simulated_span_only(tmp_path):
    """The DDS engine's simulator records until it is stopped (conductor.TAIL past the run's
    end, and what it steps meanwhile): a run's trace, what its checks judge, ends at the run's
    duration."""
    path = tmp_path / "longer.mcap"
    record(path, load("mtm"), arm="MTMR", duration=1.2, move_until=0.5)
    run = _short_disturbance(duration=1.0).runs[0]
    full, judged = read_trace(path, "MTMR"), checks.trace_run(run, path)
    assert round(full.t[-1], 6) == 1.2 and len(full.t) == 1201
    assert round(judged.t[-1], 6) == 1.0 and len(judged.t) == 1001
    np.testing.assert_array_equal(judged.q, full.q[:1001])


def test_sweep_runs_points_in_parallel_and_repeats(tmp_path, monkeypatch):
    path = tmp_path / "tiny.yaml"
    path.write_text(
        "name: tiny\nscenario: disturbance_mtm\n"
        "grid:\n  controller.damping_ratio: [0.6, 1.0]\n  duration: [1.6]\n"
        "metrics: [overshoot_ratio, settling_time_s]\n"
    )
    plan = sweep.load_sweep(str(path))
    tables = []
    # One LocalCluster of 2 workers for both repeats (its start-up is most of a sweep this
    # small): the second runs on workers the first has used, so state a worker keeps from one
    # point to the next would show as a different table.
    from dask.distributed import LocalCluster

    from dvrk_impedance.experiments.cluster import SINGLE_THREAD_ENV

    for name, value in SINGLE_THREAD_ENV.items():  # as dask_client sets up its own
        monkeypatch.setenv(name, value)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        for k in range(2):
            out = tmp_path / f"out{k}"
            results = sweep.run_sweep(
                plan, out, scheduler=cluster.scheduler_address, engine="inprocess", progress=False
            )
            md, _ = sweep.write_table(plan, results, out)
            assert sweep.write_figure(plan, results, out).stat().st_size > 10_000
            tables.append(md.read_text())
            overshoot = [r["metrics"]["overshoot_ratio"] for r in results]
            # Less damping, more overshoot: the sweep measures what it varies.
            assert overshoot[0] > 0.02 > overshoot[1]
    assert tables[0] == tables[1]


def test_sweep_file_errors_name_the_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(
        "scenario: disturbance_mtm\ngrid:\n  controller.damping_ratio: []\nmetrics: [x]\n"
    )
    try:
        sweep.load_sweep(str(path))
    except scenarios.ScenarioError as exc:
        assert "grid.controller.damping_ratio" in str(exc) and str(path) in str(exc)
    else:
        raise AssertionError("an empty grid list was accepted")
