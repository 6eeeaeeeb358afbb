"""Every claim of the original work, rerun: each shipped scenario (shortened where its file
says `quick`) runs the simulator and the controller as processes over DDS and must pass its
own criteria. The checks themselves are shown able to fail on traces that break the claim."""

import subprocess

import numpy as np
import pytest
from conftest import new_domain

from dvrk_impedance.experiments import scenarios
from dvrk_impedance.experiments.runner import executable, run_scenario

NAMES = [p.stem for p in scenarios.scenario_paths()]


def test_every_claim_has_a_scenario():
    assert set(NAMES) == {
        "gravity_hold", "line_following", "disturbance_mtm", "stiffness_sweep",
        "selective_stiffness", "gain_sweep", "obstacle",
    }  # fmt: skip


@pytest.mark.parametrize("name", NAMES)
def test_scenario_passes(name, tmp_path):
    scenario = scenarios.plan(name, quick=True)
    result = run_scenario(
        scenario, tmp_path, domains=new_domain, bags_dir=tmp_path / "bags", log=lambda _: None
    )
    assert result["passed"], result
    assert (tmp_path / scenario.name / f"{scenario.name}.png").stat().st_size > 10_000
    assert len(result["bags"]) == len(scenario.runs)


def synthetic(t, error, push=None):
    n = len(t)
    zero = np.zeros((n, 3))
    return scenarios.Trace(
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
    passed, _, rows = scenarios.check_disturbance(scenario, [run], [synthetic(t, error)])
    assert not passed and rows[0]["overshoot_ratio"] > 0.05
    # The same return without the oscillation passes.
    y = np.where(t < 1.0, 0, np.where(t < 1.2, 0.003 * (t - 1.0) / 0.2, 0.003 * np.exp(-8 * after)))
    passed, _, _ = scenarios.check_disturbance(
        scenario, [run], [synthetic(t, np.column_stack([0 * t, y, 0 * t]))]
    )
    assert passed


def test_tracking_check_fails_a_lagging_arm():
    scenario = scenarios.plan("line_following", quick=True)
    t = np.arange(0, 2, 1e-3)
    lag = np.column_stack([0.006 * np.sin(t), 0 * t, 0 * t])
    passed, _, rows = scenarios.check_tracking(scenario, scenario.runs[:1], [synthetic(t, lag)])
    assert not passed and rows[0]["max_error_m"] > 0.005


def test_bad_scenario_file_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nrobot: mtm\nduration: 1.0\ncheck: {kind: magic}\n")
    with pytest.raises(scenarios.ScenarioError, match="check.kind must be one of"):
        scenarios.plan(bad)
    out = subprocess.run(
        [*executable("dvrk-run"), str(bad)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and "check.kind" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run(
        [*executable("dvrk-run"), "no_such"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and "no such scenario" in out.stderr
