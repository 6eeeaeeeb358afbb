"""The controller's pure core: parameter changes are all-or-nothing, bounded and documented;
in the MuJoCo world it holds, complies, and fails its checks when the law is broken."""

from pathlib import Path

import numpy as np
import pytest

from dvrk_impedance.control.core import PARAMETERS, Controller
from dvrk_impedance.control.impedance import CartesianImpedance
from dvrk_impedance.model.robot import load
from dvrk_impedance.parameter_spec import markdown_table
from sim_bridge.world import World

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
    # The Python reference: its law's last task force is visible (the compiled path is held
    # to it period by period in test_compiled).
    c = Controller(mtm, {"mode": "impedance", "engine": "python"})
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


def _step_overshoot(robot, design: str) -> float:
    """Overshoot along a 3-axis target step (fraction of the step, from the world's tip) after
    `design` was switched to live, 0.2 s into a hold (critical damping, the default)."""
    world, c = World(load("mtm")), Controller(robot, {"mode": "impedance"})

    def period():
        q, v, _ = world.measured_js()
        world.set_effort(c.update(world.time, q, v))
        assert world.step(), world.instability
        return world.measured_cp()[:3, 3]

    for _ in range(200):
        period()
    c.configure({"damping_design": design})
    step = np.array([0.01, -0.01, 0.01])  # [m]
    oMd = c.target.oMd.copy()
    oMd[:3, 3] += step
    c.servo_cp(oMd)
    to_go = np.array([(oMd[:3, 3] - period()) @ step for _ in range(1000)]) / (step @ step)
    return max(0.0, -to_go.min())


def test_modal_damping_design_is_a_live_choice(mtm):
    """Switched to live, the modal design damps each mode of (Lambda, K) critically: a 3-axis
    target step does not overshoot; the diagonal design (the default), blind to Lambda's
    coupling, leaves a mode underdamped and overshoots (0.47% here)."""
    assert Controller(mtm, {"mode": "impedance"}).laws["impedance"].damping_design == "diagonal"
    overshoot = {design: _step_overshoot(mtm, design) for design in ("diagonal", "modal")}
    assert overshoot["modal"] < 5e-4 and overshoot["diagonal"] > 3e-3, overshoot


def test_the_readme_table_is_the_generated_one():
    """README's controller parameter table is `python -m dvrk_impedance.control.parameters
    --markdown`, units and bounds included: regenerate it when the table changes."""
    table = markdown_table(PARAMETERS, ("kuka",))
    assert table in (ROOT / "README.md").read_text(), "README table out of date"


def test_gains_have_upper_bounds(mtm):
    c = Controller(mtm, {"mode": "impedance"})
    before = dict(c.params)
    for bad, reason in (
        ({"stiffness": [1e300, 200.0, 200.0, 0.2, 0.2, 0.2]}, "stiffness[0]: expected <= 100000"),
        ({"damping_ratio": 1e6}, "damping_ratio: expected <= 10"),
        ({"joint_stiffness": [1e9] * 7}, "joint_stiffness[0]: expected <= 100000"),
        ({"trajectory_speed": 50.0}, "trajectory_speed: expected <= 2 m/s"),
    ):
        with pytest.raises(ValueError) as err:
            c.configure(bad)
        assert reason in str(err.value) and "upper bound" in str(err.value)
        assert c.params == before
    with pytest.raises(ValueError, match="stiffness"):
        Controller(mtm, {"stiffness": [1e300] * 6})


# --------------------------------------------------------------------------------------------
# The core stepping the MuJoCo world in process: what the arm does, read from the world
# --------------------------------------------------------------------------------------------

PUSH = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # [N] along y at the tip


def run_in_world(controller, T, push_until=None):
    """Tip displacement (steps, 3) [m] from its start, from the world's state, under the
    controller at 1 kHz; PUSH applied from t = 0 until push_until [s]."""
    world = World(load("mtm"))
    x0 = world.measured_cp()[:3, 3].copy()
    tips = np.empty((int(round(T / world.control_period)), 3))
    if push_until is not None:
        world.set_applied_wrench(PUSH)
    for k in range(len(tips)):
        if push_until is not None and world.time >= push_until:
            world.set_applied_wrench(np.zeros(6))
            push_until = None
        q, v, _ = world.measured_js()
        world.set_effort(controller.update(world.time, q, v))
        assert world.step(), world.instability
        tips[k] = world.measured_cp()[:3, 3] - x0
    return tips


def check_hold(controller):
    """Impedance hold, no push: the tip stays within 0.05 mm for 1 s."""
    tips = run_in_world(controller, 1.0)
    sag = np.max(np.linalg.norm(tips, axis=1))
    assert sag < 5e-5, f"the hold sags {sag * 1e3:.2f} mm"


def check_push(controller):
    """1 N along y for 1 s deflects the tip by F / K (5%); released, it returns critically
    damped: no overshoot past the start beyond 5% of the deflection, back within 10% in 0.5 s."""
    K = controller.params["stiffness"][1]
    tips = run_in_world(controller, 1.5, push_until=1.0)
    deflection = tips[999, 1]
    assert abs(deflection - PUSH[1] / K) < 0.05 * PUSH[1] / K, f"deflection {deflection} m"
    after = tips[1000:, 1]
    assert after.min() > -0.05 * deflection, f"overshoot {-after.min() / deflection:.0%}"
    assert abs(after[-1]) < 0.1 * deflection, f"still {after[-1] / deflection:.0%} away"


def impedance(robot, engine="python"):
    """The impedance controller; the sabotage tests below patch the Python reference."""
    return Controller(robot, {"mode": "impedance", "engine": engine})


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_impedance_holds_and_complies_in_the_world(engine):
    check_hold(impedance(load("mtm"), engine))
    check_push(impedance(load("mtm"), engine))


def test_a_wrong_gravity_model_makes_the_hold_sag(monkeypatch):
    """Gravity enters once, from the gravity model: with g(q) halved (C v and M left true)
    nothing else puts it back, and the tip sinks, as measured by the world."""
    robot = load("mtm")
    true_compute = robot.compute

    def half_gravity(q, v):
        terms = true_compute(q, v)
        terms.g = 0.5 * terms.g
        return terms

    monkeypatch.setattr(robot, "compute", half_gravity)
    tips = run_in_world(impedance(robot), 1.0)
    assert np.linalg.norm(tips[-1]) > 1e-3, tips[-1]  # ~3.8 mm; the true model: < 0.05 mm
    assert tips[-1, 2] < -1e-3  # down: the missing half of g(q) no longer holds it up
    with pytest.raises(AssertionError, match="sags"):
        check_hold(impedance(robot))


def test_a_flipped_stiffness_fails_the_push_check(monkeypatch):
    refresh = CartesianImpedance._refresh

    def flipped(self):
        refresh(self)
        self._stiffness = -self._stiffness
        self._W_stiffness *= -1.0

    monkeypatch.setattr(CartesianImpedance, "_refresh", flipped)
    with pytest.raises(AssertionError, match="deflection"):
        check_push(impedance(load("mtm")))


def test_dropping_the_damping_fails_the_push_check(monkeypatch):
    refresh = CartesianImpedance._refresh

    def undamped(self):
        refresh(self)
        self._c_ratio = np.zeros(6)  # D_ii = sqrt(Lambda_ii c): no task damping

    monkeypatch.setattr(CartesianImpedance, "_refresh", undamped)
    with pytest.raises(AssertionError, match="deflection|overshoot"):  # rings: not settled
        check_push(impedance(load("mtm")))


def test_waypoints_not_in_triples_are_refused_naming_them(mtm):
    c = Controller(mtm, {"mode": "impedance"})
    before = dict(c.params)
    with pytest.raises(
        ValueError, match=r"waypoints: expected \[dx, dy, dz\] triples \[m\], got 4"
    ):
        c.configure({"waypoints": [0.05, 0.0, 0.0, 0.01]})
    assert c.params == before and c.waypoints is None
