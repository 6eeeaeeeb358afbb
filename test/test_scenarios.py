"""Every claim of the original work, rerun: each shipped scenario (shortened where its file
says `quick`) runs the simulator and the controller (as processes over DDS, or in one process)
and must pass its own criteria. The checks themselves are shown able to fail: on traces that
break the claim, and on real runs of a controller that differs from the one claimed (10 %
stiffer, less damped, no damping, its gravity model 10 % off)."""

import copy
import json
import os
import subprocess

import numpy as np
import pytest
from analysis_agreement import assert_analysis_agrees
from conftest import new_domain
from ros_testing import run_at_once

from dvrk_impedance.experiments import checks, scenarios
from dvrk_impedance.experiments.runner import executable, run_scenario

NAMES = [p.stem for p in scenarios.scenario_paths()]


def test_every_claim_has_a_scenario():
    assert set(NAMES) == {
        "gravity_hold", "line_following", "disturbance_mtm", "stiffness_sweep",
        "selective_stiffness", "gain_sweep", "gain_sweep_timed", "obstacle", "damping_mtm",
        "teleop_contact", "teleop_delay",
    }  # fmt: skip


# Run over DDS (the nodes as processes): the rest run in-process, the same World and controller
# core in one process, whose bags equal the DDS engine's message for message (test_engines:
# one run of each family, the hold and the selective stiffness among them).
OVER_DDS = ["disturbance_mtm"]


@pytest.mark.parametrize("name", OVER_DDS)
def test_scenario_passes_over_dds(name, tmp_path):
    scenario = scenarios.plan(name, quick=True)
    result = run_scenario(
        scenario, tmp_path, domains=new_domain, bags_dir=tmp_path / "bags", log=lambda _: None,
        engine="dds", keyframes=name == "disturbance_mtm",  # rendered once (software GL: seconds)
    )  # fmt: skip
    assert result["passed"], result
    assert (tmp_path / scenario.name / f"{scenario.name}.png").stat().st_size > 10_000
    assert len(result["bags"]) == len(scenario.runs)
    assert_analysis_agrees(scenario, result)  # dvrk-analyze of its bags: the check's numbers


def test_other_scenarios_pass_in_process_on_dask_workers(tmp_path):
    """The rest (but the teleoperation scenarios: test_teleop_lockstep, test_teleop_delay)
    through dvrk-run as a user runs them: in-process, every run a task on a LocalCluster of 2
    workers, each scenario evaluated after its runs."""
    names = sorted(set(NAMES) - set(OVER_DDS) - {"teleop_contact", "teleop_delay"})
    out = subprocess.run(
        [*executable("dvrk-run"), *names, "--quick", "--engine", "inprocess", "--workers", "2",
         "--no-keyframes", "--out", str(tmp_path / "out"), "--bags", str(tmp_path / "bags")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    said = out.stdout[-3000:] + out.stderr[-3000:]
    runs = sum(len(scenarios.plan(n, quick=True).runs) for n in names)
    assert f"{len(names)} scenarios, {runs} runs, on a LocalCluster of 2 workers" in out.stdout
    failed = []
    for name in names:
        result = json.loads((tmp_path / "out" / name / "result.json").read_text())
        if not result["passed"]:
            failed.append(name)
        assert len(result["bags"]) == len(result["runs"]) and "keyframes" not in result, name
        assert (tmp_path / "out" / name / f"{name}.png").stat().st_size > 10_000, name
        assert f"PASS  {name}:" in out.stdout or name in failed, said
        assert_analysis_agrees(scenarios.plan(name, quick=True), result)
    assert not failed and out.returncode == 0, f"failed: {failed}\n{said}"


def synthetic(t, error, push=None):
    n = len(t)
    zero = np.zeros((n, 3))
    return checks.Trace(
        t=t, q=np.zeros((n, 7)), tau=np.zeros((n, 7)), tip=error, target=zero,
        push=zero if push is None else push, contact=zero, tip_velocity=zero, objects={},
    )  # fmt: skip


def test_disturbance_check_fails_an_underdamped_return():
    scenario = scenarios.plan("disturbance_mtm")
    run = scenario.runs[0]
    t = np.arange(0, run.duration, 1e-3)
    after = np.clip(t - 1.2, 0, None)
    y = np.where(
        t < 1.0,
        0,
        np.where(t < 1.2, 0.003 * (t - 1.0) / 0.2, 0.003 * np.exp(-2 * after) * np.cos(12 * after)),
    )
    error = np.column_stack([0 * t, y, 0 * t])
    passed, _, rows = checks.check_disturbance(scenario, [run], [synthetic(t, error)])
    assert not passed and rows[0]["overshoot_ratio"] > 0.05
    # The same return without the oscillation passes.
    y = np.where(t < 1.0, 0, np.where(t < 1.2, 0.003 * (t - 1.0) / 0.2, 0.003 * np.exp(-8 * after)))
    passed, _, _ = checks.check_disturbance(
        scenario, [run], [synthetic(t, np.column_stack([0 * t, y, 0 * t]))]
    )
    assert passed


def test_tracking_check_fails_a_lagging_arm():
    scenario = scenarios.plan("line_following", quick=True)
    t = np.arange(0, 2, 1e-3)
    lag = np.column_stack([0.006 * np.sin(t), 0 * t, 0 * t])
    passed, _, rows = checks.check_tracking(scenario, scenario.runs[:1], [synthetic(t, lag)])
    assert not passed and rows[0]["max_error_m"] > 0.005


def test_bad_scenario_file_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nrobot: mtm\nduration: 1.0\ncheck: {kind: magic}\n")
    with pytest.raises(scenarios.ScenarioError, match="check.kind: must be one of"):
        scenarios.plan(bad)
    out = subprocess.run(
        [*executable("dvrk-run"), str(bad)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and "check.kind" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run(
        [*executable("dvrk-run"), "no_such"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and "no such scenario" in out.stderr


# --- real runs that break a claim must fail its check ----------------------------------------


def _single(name: str, label: str, **controller) -> scenarios.Scenario:
    """One run of a shipped scenario (quick), its controller changed after planning."""
    scenario = copy.deepcopy(scenarios.plan(name, quick=True))
    run = next(r for r in scenario.runs if r.label == label)
    run.controller.update(controller)
    scenario.runs = [run]
    return scenario


def _run(scenario, tmp_path, engine="inprocess"):
    return run_scenario(
        scenario, tmp_path, domains=new_domain, bags_dir=tmp_path / "bags", log=lambda _: None,
        engine=engine, keyframes=False,
    )  # fmt: skip


def test_hooke_check_fails_a_controller_10_percent_stiffer_than_claimed(tmp_path):
    # The scenario claims K = 100 N/m along y; the controller runs 110 N/m. The controller's
    # own force over K x still reads 1.1 (it is K_true e / K_claimed e), but the point is the
    # primary figure: the simulator's push over the claimed K times the simulator's deflection.
    scenario = _single("stiffness_sweep", "K100", stiffness=[400.0, 110.0, 400.0, 0.2, 0.2, 0.2])
    scenario.runs[0].values["stiffness"] = 100.0
    result = _run(scenario, tmp_path)
    row = result["runs"][0]
    assert not result["passed"], result
    assert row["push_over_k_deflection"] == pytest.approx(1.1, abs=0.03)
    assert row["push_n"] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("zeta", [0.8, 0.0])
def test_disturbance_check_fails_an_underdamped_controller(zeta, tmp_path):
    # zeta 0.8: the bound on the return's overshoot lies between what zeta 0.8 and 1.0 give;
    # zeta 0: the damping term dropped.
    result = _run(_single("disturbance_mtm", "disturbance_mtm", damping_ratio=zeta), tmp_path)
    assert not result["passed"], result
    assert result["runs"][0]["overshoot_ratio"] > result["criteria"]["overshoot_max"]


def test_hold_check_fails_a_controller_with_gravity_scaled(tmp_path):
    # The controller's model of the MTM with gravity 10 % weak; the simulator's is the real one.
    from dvrk_impedance.model.robot import robot_path

    text = robot_path("mtm").read_text()
    assert "gravity: {x: 0.0, y: 0.0, z: -9.81}" in text
    weak = tmp_path / "mtm_weak_gravity.yaml"
    weak.write_text(text.replace("z: -9.81}", "z: -8.829}"))
    scenario = _single("gravity_hold", "mtm_q0", robot=str(weak), arm="MTMR")
    result = _run(scenario, tmp_path, engine="dds")  # the controller's model is not the world's
    assert not result["passed"] and result["runs"][0]["max_drift_rad"] > 0.001, result


def test_stiffness_check_fails_a_deflection_against_the_push():
    # A flipped stiffness sign: the tip moves against the push (were it stable at all).
    scenario = scenarios.plan("stiffness_sweep", quick=True)
    scenario.runs = scenario.runs[:1]
    run = scenario.runs[0]
    t = np.arange(0, run.duration, 1e-3)
    tip = np.zeros((len(t), 3))
    tip[t >= 0.6, 1] = -0.01  # 1 N / 100 N/m, the wrong way
    push = np.zeros((len(t), 3))
    push[t >= 0.5, 1] = 1.0
    tr = synthetic(t, tip, push)
    passed, _, rows = checks.check_stiffness(scenario, scenario.runs, [tr])
    assert not passed and rows[0]["push_over_k_deflection"] == pytest.approx(-1.0)
    tip[:, 1] *= -1  # the right way: passes
    passed, _, rows = checks.check_stiffness(scenario, scenario.runs, [synthetic(t, tip, push)])
    assert passed and rows[0]["push_over_k_deflection"] == pytest.approx(1.0)


# --- scenario files validated before anything starts -----------------------------------------

GOOD = """name: bad
robot: mtm
duration: 2.0
controller: {mode: impedance, stiffness: [400.0, 400.0, 400.0, 0.2, 0.2, 0.2]}
events:
  - {at: 0.5, push: [0.0, 2.0, 0.0]}
  - {at: 0.7, push: [0.0, 0.0, 0.0]}
check: {kind: disturbance, axis: y, overshoot_max: 0.05, settling_max: 1.0, band: 0.0005}
"""

BAD = {
    "duration missing": (GOOD.replace("duration: 2.0\n", ""), "duration: expected a positive"),
    "duration text": (GOOD.replace("duration: 2.0", "duration: two"), "duration: expected a pos"),
    "duration negative": (GOOD.replace("duration: 2.0", "duration: -1"), "duration: expected"),
    "axis": (GOOD.replace("axis: y", "axis: w"), r"check\.axis: expected x, y or z"),
    "check key missing": (GOOD.replace("band: 0.0005", "bnd: 0.0005"), r"check\.band: missing"),
    "push of 4": (GOOD.replace("[0.0, 2.0, 0.0]", "[0.0, 2.0, 0.0, 1.0]"), r"events\[0\]\.push"),
    "push of text": (GOOD.replace("[0.0, 2.0, 0.0]", "strong"), r"events\[0\]\.push"),
    "event late": (GOOD.replace("at: 0.7", "at: 7.0"), r"events\[1\]\.at: expected a time"),
    "unknown parameter": (GOOD.replace("mode: impedance", "mod: impedance"), r"controller\.mod:"),
    "parameter type": (GOOD.replace("stiffness: [4", "stiffness: soft, x: [4"), "controller"),
    "parameter value": (GOOD.replace("[400.0, 400.0, 400.0, 0.2", "[-4.0, 400.0, 400.0, 0.2"),
                        r"controller: .*stiffness"),
    "mode value": (GOOD.replace("mode: impedance", "mode: wobbly"), "controller: mode"),
    "set unknown": (
        GOOD.replace("check:", "  - {at: 1.0, set: {stifness: 1.0}}\ncheck:"),
        r"events\[2\]\.set\.stifness: not a controller parameter",
    ),
    "unknown top key": (GOOD + "durration: 3\n", "durration: unknown key"),
    "robot": (GOOD.replace("robot: mtm", "robot: no_such_arm"), "robot: cannot load"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_names_file_and_key(case, tmp_path):
    text, problem = BAD[case]
    good = tmp_path / "good.yaml"
    good.write_text(GOOD)
    assert scenarios.plan(good).runs[0].duration == 2.0  # the file it breaks is fine
    path = tmp_path / f"{case.replace(' ', '_')}.yaml"
    path.write_text(text)
    with pytest.raises(scenarios.ScenarioError, match=problem) as info:
        scenarios.plan(path)
    assert str(info.value).startswith(f"{path}: ")


def test_bad_run_variant_names_the_run(tmp_path):
    path = tmp_path / "runs.yaml"
    path.write_text(GOOD + "runs:\n  - {label: a}\n  - {label: b, duration: 0}\n")
    with pytest.raises(scenarios.ScenarioError, match=r"runs\[1\] \(b\)\.duration"):
        scenarios.plan(path)


def test_every_shipped_scenario_is_valid():
    for path in scenarios.scenario_paths():
        for quick in (False, True):
            assert scenarios.plan(path, quick=quick).runs


# --- ROS domains -----------------------------------------------------------------------------


def test_domains_start_at_the_users_id_and_stay_valid(monkeypatch):
    from dvrk_impedance.experiments.runner import VALID_DOMAINS, Domains

    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert Domains().take(3) == [42, 43, 44]
    assert Domains(100).take(4) == [100, 101, 215, 216]
    assert Domains(232).take(2) == [232, 0]
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert Domains()() == 0
    assert all(d in VALID_DOMAINS for d in Domains(7).take(500))


def test_dvrk_run_refuses_an_invalid_domain_without_remapping_it():
    values = ("184", "-1", "seven")
    runs = run_at_once(
        [[*executable("dvrk-run"), "disturbance_mtm"]] * len(values),
        envs=[{**os.environ, "ROS_DOMAIN_ID": value} for value in values],
    )
    for value, out in zip(values, runs, strict=True):
        assert out.returncode == 2, out.stdout + out.stderr
        assert f"ROS_DOMAIN_ID {value!r}" in out.stderr or f"ROS_DOMAIN_ID {value} " in out.stderr
        assert "Traceback" not in out.stderr and "run 1/1" not in out.stdout
