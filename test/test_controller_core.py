"""The controller's pure core: parameter changes are all-or-nothing, and documented."""

from pathlib import Path

import numpy as np
import pytest

from dvrk_impedance.control.core import PARAMETERS, Controller
from dvrk_impedance.model.robot import load

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


def test_rejected_change_changes_nothing(mtm):
    c = Controller(mtm, {"mode": "impedance"})
    before = dict(c.params)
    for bad in (
        {"stiffness": [100.0, 100.0, -1.0, 0.2, 0.2, 0.2]},
        {"stiffness": [100.0] * 5},
        {"damping_ratio": float("nan")},
        {"mode": "telepathy"},
        {"damping_design": "critical"},
        {"stiffness": [300.0] * 3 + [0.2] * 3, "trajectory_loops": 0},  # one bad spoils all
        {"robot": "kuka"},  # read-only
        {"no_such": 1.0},
    ):
        with pytest.raises(ValueError):
            c.configure(bad)
        assert c.params == before
    assert np.allclose(c.laws["impedance"].gains()["stiffness"], before["stiffness"])


def test_mode_switch_is_rate_limited(mtm):
    c = Controller(mtm, {"mode": "gravity", "max_torque_rate": 10.0})
    q, v = mtm.home + 0.1, np.zeros(7)
    for k in range(5):
        tau0 = c.update(k * 1e-3, q, v)
    c.configure({"mode": "joint_pd"})
    tau1 = c.update(5e-3, q + 0.2, v)  # a large joint error asks for a large torque step
    assert np.max(np.abs(tau1 - tau0)) <= 10.0 * 1e-3 + 1e-12


def test_every_parameter_is_documented_in_the_readme():
    readme = (ROOT / "README.md").read_text()
    missing = [p.name for p in PARAMETERS if f"`{p.name}`" not in readme]
    assert not missing, missing


def test_servo_cp_moves_the_target_and_bad_poses_are_refused(mtm):
    c = Controller(mtm, {"mode": "impedance"})
    q, v = mtm.home, np.zeros(7)
    c.update(0.0, q, v)
    oMd = c.target.oMd.copy()
    oMd[1, 3] += 0.01  # 1 cm along y
    c.servo_cp(oMd)
    c.update(1e-3, q, v)
    assert np.allclose(c.target.oMd, oMd)
    # The law pulls toward it: the task force along y is K * 1 cm.
    assert np.isclose(c.laws["impedance"].F[1], c.params["stiffness"][1] * 0.01, rtol=1e-6)
    with pytest.raises(ValueError, match="servo_cp"):
        c.servo_cp(np.full((4, 4), np.nan))
    assert np.allclose(c.target.oMd, oMd)


def test_modal_damping_design_is_a_live_choice(mtm):
    c = Controller(mtm, {"mode": "impedance"})
    assert c.laws["impedance"].damping_design == "diagonal"
    c.configure({"damping_design": "modal"})
    law = c.laws["impedance"]
    assert law.damping_design == "modal"
    c.update(0.0, mtm.home, np.zeros(7))
    assert law.damping.shape == (6, 6)  # a full damping matrix, one per mode of Lambda
