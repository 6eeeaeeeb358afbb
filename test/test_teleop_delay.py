"""The delayed teleoperation study in lockstep (config/scenarios/teleop_delay.yaml, quick):
the contact scenario with 150 ms each way, the passivity layer on and off, against the
undelayed run. Judged (experiments.teleop_delay) on what the arms measured: the PSM's contact
force, the MTM's tip speed against its commanded speed, the channel's energy at its two ports
(the feedback force the MTM got against its velocity, the PSM's contact force against its
setpoint's rate), the tips' kinetic energy."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from dvrk_impedance.experiments import runner, scenarios
from dvrk_impedance.model.robot import config_dir

SCENARIO = config_dir() / "scenarios" / "teleop_delay.yaml"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("teleop_delay")
    scenario = scenarios.plan(SCENARIO, quick=True)
    result = runner.run_scenario(
        scenario, out, bags_dir=out, log=print, engine="inprocess", keyframes=False
    )
    print(json.dumps(result["runs"], indent=1))
    return {row["run"]: row for row in result["runs"]}, result


def test_with_the_layer_150_ms_settles_within_the_bounds(study):
    rows, result = study
    assert result["passed"], result["runs"]
    on = rows["delay150ms_on"]
    assert on["stable"]
    assert on["peak_ratio"] <= 1.5 and on["speed_ratio"] <= 1.5
    assert on["energy_min_j"] >= -1e-3 and on["energy_decay"] <= 0.01


def test_without_the_layer_150_ms_goes_unstable(study):
    rows, _ = study
    off = rows["delay150ms_off"]
    assert not off["stable"]
    # The delay made energy: the channel gave the arms far more than it was given.
    assert off["energy_min_j"] < -10e-3 and off["energy_decay"] > 0.1


def test_the_figure_has_the_three_panels(study):
    _, result = study
    from PIL import Image

    assert Image.open(result["figure"]).size[1] > 600  # three stacked panels


@pytest.mark.parametrize(
    "value, message",
    [(-0.1, "teleop.delay: expected a one-way delay in [0, 2] s"), (2.5, "teleop.delay"),
     (math.nan, "teleop.delay: expected float"), (True, "teleop.delay: expected float")],
)  # fmt: skip
def test_a_bad_delay_is_refused_naming_it(value, message):
    doc = yaml.safe_load(SCENARIO.read_text())
    doc["runs"][1]["teleop"]["delay"] = value  # a run's, as each run sets its own
    with pytest.raises(scenarios.ScenarioError, match=message.replace("[", r"\[")):
        scenarios.plan_document(doc, path=SCENARIO)
