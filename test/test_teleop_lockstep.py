"""Teleoperation in lockstep (experiments.teleop_inprocess): an MTM World under the impedance
controller core drives a PSM World through the teleop core and the PSM simulator's own
servo_cp loop, one clock, deterministic.

Compared: the PSM's measured tip against scale x R_reg x the MTM's measured tip (two
simulators' own measurements); the PSM's measured contact force against the feedback force
the MTM controller received; each tip's measured velocity (kinetic energy)."""

from __future__ import annotations

import copy
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from analysis_agreement import assert_analysis_agrees

from dvrk_impedance.experiments import checks, runner, scenarios
from dvrk_impedance.experiments.teleop_check import teleop_figures
from dvrk_impedance.experiments.teleop_inprocess import TeleopRun, TeleopSpec, run_teleop
from dvrk_impedance.model.robot import config_dir
from dvrk_impedance.teleop import DVRK_REGISTRATION, TeleopState

SCENARIO = config_dir() / "scenarios" / "teleop_contact.yaml"
DIRECTION = np.array([0.6, 0.0, -0.8])  # MTM base: x flips under the registration, z does not
STROKE = 0.05  # [m] of the MTM


def _doc(**teleop) -> dict:
    """A free-space teleop run: the MTM's target STROKE along DIRECTION, then held."""
    doc = yaml.safe_load(SCENARIO.read_text())
    doc.pop("quick")
    doc["duration"] = 2.6
    doc["controller"].update(
        trajectory_direction=DIRECTION.tolist(), trajectory_extent=STROKE, trajectory_speed=0.05
    )
    doc["events"] = [{"at": 0.3 + 1.1, "set": {"trajectory": "hold"}}]  # the way out's end
    doc["teleop"] = {"psm": "psm", **teleop}  # no scene: nothing to touch
    return doc


def _run(tmp_path, doc, name="run"):
    scenario = scenarios.plan_document(doc, path=SCENARIO)
    bag = tmp_path / f"{name}.mcap"
    run_teleop(scenario.runs[0], bag)
    return scenario, checks.trace_run(scenario.runs[0], bag), bag


def test_psm_moves_scale_times_the_mtm_through_the_registration(tmp_path):
    _, tr, _ = _run(tmp_path, _doc())
    mtm = tr.tip[-1] - tr.tip[0]
    psm = tr.peer.tip[-1] - tr.peer.tip[0]
    assert np.linalg.norm(mtm) > 0.048, f"the MTM moved only {mtm}"
    expected = 0.2 * np.array(DVRK_REGISTRATION) @ mtm
    error = np.linalg.norm(psm - expected)
    print(f"MTM {mtm * 1e3} mm, PSM {psm * 1e3} mm, error {error * 1e3:.4f} mm")
    assert error < 0.5e-3
    assert np.linalg.norm(tr.peer.tip_velocity[-100:], axis=1).max() < 1e-3  # settled


def test_the_teleop_period_is_dvrk_teleops(tmp_path):
    """period: the teleop every 10 control periods, as dvrk-teleop's timer over DDS: the
    PSM's servo_cp at 100 Hz in the bag, and the PSM still follows at the scale."""
    scenario = scenarios.plan_document(_doc(period=0.01), path=SCENARIO)
    bag = tmp_path / "run.mcap"
    counts = run_teleop(scenario.runs[0], bag)
    following = counts["/PSM1/servo_cp"] * 0.01  # [s] commanded
    assert 1.5 < following <= scenario.runs[0].duration, counts
    tr = checks.trace_run(scenario.runs[0], bag)
    expected = 0.2 * np.array(DVRK_REGISTRATION) @ (tr.tip[-1] - tr.tip[0])
    assert np.linalg.norm(tr.peer.tip[-1] - tr.peer.tip[0] - expected) < 0.5e-3


def test_clutch_freezes_the_psm_and_release_does_not_jump(tmp_path):
    _, tr, _ = _run(tmp_path, _doc(clutch=[[0.2, 2.0]]))
    mtm = np.linalg.norm(tr.tip - tr.tip[0], axis=1)
    psm = np.linalg.norm(tr.peer.tip - tr.peer.tip[0], axis=1)
    assert mtm.max() > 0.048  # the MTM moved its stroke while clutched
    print(f"PSM moved at most {psm.max() * 1e3:.4f} mm while the MTM moved {mtm.max() * 1e3} mm")
    assert psm.max() < 0.2e-3  # frozen, and re-anchored on release (no jump to the MTM)


def test_non_finite_feedback_is_dropped_and_reported():
    scenario = scenarios.plan(SCENARIO, quick=True)
    run = TeleopRun(scenario.runs[0], TeleopSpec.from_dict(scenario.runs[0].teleop))
    run.teleop.state = TeleopState.FOLLOWING
    still = np.zeros(3)  # the MTM at rest: the passivity layer has nothing to damp
    good = run._feedback(0.0, np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0]), still)
    np.testing.assert_allclose(good[:3], [0.0, 0.0, 0.2 * 10.0])
    kept = run._feedback(0.001, np.array([np.nan, 0.0, 1.0, 0.0, 0.0, 0.0]), still)
    np.testing.assert_array_equal(kept, good)  # the last finite one stays
    assert run.dropped == 1 and "non-finite" in run.errors[-1]


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("colour", 1, "teleop.colour: unknown key"),
        ("scale", 0, "teleop.scale: must be > 0"),
        ("registration", [1, 0, 0, 0, 1, 0, 0, 0, -1], "teleop.registration"),
        ("scene", "nowhere.yaml", "teleop.scene: no such scene file"),
        ("clutch", [[2.0, 1.0]], "teleop.clutch[0]"),
        ("period", 0.5, "teleop.period: expected [0, 0.1] s"),
    ],
)
def test_bad_teleop_block_names_the_key(key, value, message):
    doc = yaml.safe_load(SCENARIO.read_text())
    doc["teleop"][key] = value
    with pytest.raises(scenarios.ScenarioError, match=message.replace("[", r"\[")):
        scenarios.plan_document(doc, path=SCENARIO)


@pytest.fixture(scope="module")
def contact(tmp_path_factory):
    """The contact scenario (quick), run as dvrk-run runs it."""
    out = tmp_path_factory.mktemp("teleop_contact")
    scenario = scenarios.plan(SCENARIO, quick=True)
    result = runner.run_scenario(
        scenario, out, bags_dir=out, log=print, engine="inprocess", keyframes=False
    )
    return scenario, result, checks.trace_run(scenario.runs[0], result["bags"][0])


def test_contact_scenario_passes(contact):
    scenario, result, _ = contact
    print(json.dumps(result["runs"], indent=1))
    assert result["passed"], result["runs"]
    assert_analysis_agrees(scenario, result)  # dvrk-analyze of its bag: the check's numbers
    row = result["runs"][0]
    assert row["peak_contact_n"] > 3.0 and row["peak_feedback_n"] > 0.6


def test_coupled_loop_is_stable_after_contact(contact):
    """(b): after the contact, the tips' kinetic energy decays: no window of it grows."""
    _, _, tr = contact
    figures = teleop_figures(tr, contact_min=0.5, settle=0.5)
    t = tr.time
    energy = 0.5 * np.sum(tr.tip_velocity**2, axis=1) + 0.5 * np.sum(tr.peer.tip_velocity**2, 1)
    held = t >= 2.38  # the hand stopped: from here only the coupled loop moves the arms
    windows = np.array_split(energy[held], 8)
    peaks = np.array([w.max() for w in windows])
    print("energy peaks per window [J/kg]:", peaks)
    assert peaks[-1] < 1e-3 * figures["energy_peak_after_contact"]
    assert np.all(peaks[1:] <= 1.05 * peaks[:-1] + 1e-12), "a growing oscillation"


def test_one_bag_holds_both_arms_and_one_analysis_reports_both(contact):
    _, result, _ = contact
    report = subprocess.run(
        [*runner.executable("dvrk-analyze"), result["bags"][0], "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert report.returncode == 0, report.stderr
    arms = json.loads(report.stdout)["arms"]
    assert set(arms) == {"MTMR", "PSM1"}, report.stdout[:2000]


def test_feedback_delay_as_over_dds_destabilises_the_loop(tmp_path):
    """The check fails where the loop is unstable: the same scenario with the feedback 0.3 s
    late (what the loaded DDS run saw) and the passivity layer off does not settle."""
    doc = yaml.safe_load(SCENARIO.read_text())
    doc = copy.deepcopy(doc)
    doc["teleop"].update(feedback_delay=0.3, passivity=False)
    scenario, tr, _ = _run(tmp_path, doc, "delayed")
    result = checks.evaluate(scenario, [tr])
    print(json.dumps(result["runs"], indent=1))
    assert not result["passed"]


def test_dvrk_run_accepts_the_scenario(tmp_path):
    assert Path(SCENARIO).is_file()
    scenario = scenarios.plan("teleop_contact")
    assert scenario.runs[0].teleop["scene"].endswith("psm_box.yaml")


def test_controller_servo_cf_adds_the_wrench_through_the_jacobian():
    """The feedback path on the MTM: the same state, with and without a servo_cf wrench, differ
    by J^T w (the Jacobian from the model, not from the controller)."""
    from dvrk_impedance.control.core import Controller
    from dvrk_impedance.model.robot import load

    robot = load("mtm")
    q, v = robot.home, np.zeros(robot.nv)
    w = np.array([0.5, -1.0, 2.0, 0.0, 0.0, 0.0])
    plain, pushed = (Controller(robot, {"mode": "impedance"}) for _ in range(2))
    pushed.servo_cf(w)
    delta = pushed.update(0.0, q, v) - plain.update(0.0, q, v)
    np.testing.assert_allclose(delta, robot.jacobian(q).T @ w, atol=1e-9)
    with pytest.raises(ValueError, match="servo_cf"):
        pushed.servo_cf([np.nan] * 6)
