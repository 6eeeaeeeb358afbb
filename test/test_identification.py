"""Gravity identification (dvrk-identify): the regressor against Pinocchio's own gravity, the
overlay in both engines and its refusals, bags refused for what they lack, a fit from a bag
against the true arm's gravity, the dVRK's gc-MTMx.json both ways, and the scenario's proof on
a simulated arm (MuJoCo) whose masses the controller's model does not know."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import AMBF_ROBOTS

from dvrk_impedance.bags import BagWriter
from dvrk_impedance.bags.cdr import Template
from dvrk_impedance.calibration import cli, dvrk_gc, fit, loading, proof, samples
from dvrk_impedance.calibration.regressor import GravityRegressor, base_parameters, limits_box
from dvrk_impedance.control.core import SPECS, Controller
from dvrk_impedance.model import load, mujoco_model, overlay
from dvrk_impedance.model.mechanism import DescriptionError

TRUE_MTM = """overlay: 1
bodies:
  forearm: {mass: 1.053, com: [-0.3625, 0.0, -0.09]}
  wrist_platform_link: {mass: 0.147, com: [0.0, -0.02, -0.03]}
  wrist_pitch_link: {mass: 0.0858, com: [-0.001, 0.02, -0.02]}
  back_link: {mass: 1.3, com: [0.184404, 0.0, 0.02]}
"""


def random_q(robot, count, seed):
    return np.random.default_rng(seed).uniform(*limits_box(robot), size=(count, robot.nv))


def write_bag(path, names, Q, TAU, *, hold=1.0, rate=100.0, topic="/MTMR/measured_js"):
    """A bag of an arm held at each row of Q for `hold` s with effort TAU, jumping between
    them (as a recorded excitation looks once the moves are cut out)."""
    n = len(names)
    v = SimpleNamespace
    effort = [] if TAU is None else [0.0] * n
    msg = v(header=v(stamp=v(sec=0, nanosec=0), frame_id=""), name=list(names),
            position=[0.0] * n, velocity=[0.0] * n, effort=effort)  # fmt: skip
    template = Template(msg, "sensor_msgs/msg/JointState")
    t_ns, step = 0, round(1e9 / rate)
    with BagWriter(path) as bag:
        bag.add_topic(topic, "sensor_msgs/msg/JointState")
        for k, q in enumerate(Q):
            for _ in range(round(hold * rate)):
                runs = (q, np.zeros(n)) if TAU is None else (q, np.zeros(n), TAU[k])
                bag.write(topic, template.fill(t_ns, *runs), t_ns)
                t_ns += step
            # a move to the next pose: one fast sample
            runs = (q, np.full(n, 5.0)) if TAU is None else (q, np.full(n, 5.0), TAU[k])
            bag.write(topic, template.fill(t_ns, *runs), t_ns)
            t_ns += step
    return path


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


@pytest.fixture
def true_overlay(tmp_path):
    path = tmp_path / "true.yaml"
    path.write_text(TRUE_MTM)
    return path


# --- regressor --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["mtm", "kuka", "psm"])
def test_regressor_times_nominal_parameters_is_pinocchios_gravity(name):
    """Y(q) phi_nominal (per ADF body, through the parallelogram's coupling) against Pinocchio's
    computeGeneralizedGravity on the robot's own model (mimic joints for the MTM's loop)."""
    robot = load(name)
    Y = GravityRegressor(robot)
    for q in random_q(robot, 5, 3):
        expected = robot.gravity(q) + robot.spring_torque(q)
        assert np.allclose(Y(q) @ Y.phi_nominal, expected, atol=1e-12)


@pytest.mark.parametrize("name", ["mtm", "kuka", "psm"])
def test_base_parameter_count_is_the_regressors_numerical_rank(name):
    """Pivoted QR's count against the SVD's (numpy's matrix_rank) of the same stacked
    regressor; columns only rounding makes nonzero (a vertical axis's link) count for neither."""
    robot = load(name)
    Y = GravityRegressor(robot)
    W = Y.stack(random_q(robot, 30, 7))
    assert base_parameters(W).rank == np.linalg.matrix_rank(W)
    assert Y.structural_rank()[0] == np.linalg.matrix_rank(W)


def test_regressor_through_a_loop_solved_each_call():
    """AMBF's own MTM file: its rounded pivots make the loop non-affine (S solved per call)."""
    path = AMBF_ROBOTS / "blender-mtm.yaml"
    if not path.is_file():
        pytest.skip(f"AMBF's MTM file not found at {path} (set DVRK_SHARED)")
    robot = load(path, gravity=(0.0, 0.0, -9.81))  # the file's gravity is zero
    assert robot.closure.P is None
    Y = GravityRegressor(robot)
    for q in random_q(robot, 3, 4):
        assert np.allclose(Y(q) @ Y.phi_nominal, robot.gravity(q), atol=1e-9)


# --- overlay ------------------------------------------------------------------------------------


def test_overlay_changes_both_engines(mtm, true_overlay):
    true = load("mtm", overlay=true_overlay)
    forearm = true.description.bodies["forearm"]
    assert forearm.mass == 1.053 and np.allclose(forearm.com, [-0.3625, 0.0, -0.09])
    assert np.allclose(
        true.description.bodies["upper_arm"].com, mtm.description.bodies["upper_arm"].com
    )
    m = mujoco_model.build(true.description).compile()
    assert np.isclose(m.body("forearm").mass[0], 1.053)
    q = mtm.home + 0.3
    assert not np.allclose(true.gravity(q), mtm.gravity(q), atol=1e-3)


@pytest.mark.parametrize(
    "text, block, why",
    [
        ("bodies:\n  elbow_thing: {mass: 1.0}\n", "bodies: elbow_thing", "unknown link"),
        ("bodies:\n  forearm: {mass: 0.0}\n", "bodies: forearm: 'mass'", "must be > 0"),
        ("bodies:\n  forearm: {mass: -1}\n", "bodies: forearm: 'mass'", "must be > 0"),
        ("bodies:\n  forearm: {com: [0, 1]}\n", "bodies: forearm: 'com'", "3 finite numbers"),
        ("bodies:\n  forearm: {masss: 1}\n", "bodies: forearm: 'masss'", "unknown key"),
        ("bodies: {}\n", "top level: 'bodies'", "mapping of body names"),
    ],
)
def test_bad_overlay_is_refused_at_load_with_file_and_key(tmp_path, text, block, why):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(DescriptionError) as info:
        load("mtm", overlay=path)
    message = str(info.value)
    assert message.startswith(f"{path}: {block}") and why in message, message


# --- bags refused -------------------------------------------------------------------------------


def test_bags_without_efforts_or_joints_are_refused_and_nothing_is_written(mtm, tmp_path, capsys):
    Q = random_q(mtm, 10, 1)
    no_effort = write_bag(tmp_path / "no_effort.mcap", mtm.joint_names, Q, None)
    other = write_bag(tmp_path / "other.mcap", [f"j{k}" for k in range(7)], Q, Q)
    out = tmp_path / "overlay.yaml"
    for bag, said in ((no_effort, "has no efforts"), (other, "lacks the robot's joints")):
        assert cli.main([str(bag), "--robot", "mtm", "--out", str(out)]) == 2
        assert said in capsys.readouterr().err
        assert not out.exists()
    assert cli.main([str(no_effort), "--robot", "kuka"]) == 2
    assert "no topic /KUKA/measured_js" in capsys.readouterr().err


def test_too_few_configurations_say_how_many_more(mtm, true_overlay, tmp_path, capsys):
    true = load("mtm", overlay=true_overlay)
    fewest = GravityRegressor(mtm).structural_rank()[1]
    Q = random_q(mtm, fewest - 1, 2)
    bag = write_bag(tmp_path / "few.mcap", mtm.joint_names, Q, [true.gravity(q) for q in Q])
    out = tmp_path / "overlay.yaml"
    assert cli.main([str(bag), "--robot", "mtm", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    said = f"{fewest - 1} distinct quasi-static configurations identify"
    assert said in err and "rank deficient" in err and "record at least 1 more" in err, err
    assert not out.exists()


# --- the fit ------------------------------------------------------------------------------------


def test_fit_from_a_bag_recovers_the_true_arms_gravity(mtm, true_overlay, tmp_path, capsys):
    """Efforts of a bag from the true arm's gravity (Pinocchio on the overlaid description);
    the fit sees only the bag and the nominal description."""
    true = load("mtm", overlay=true_overlay)
    Q = random_q(mtm, 12, 5)
    bag = write_bag(tmp_path / "arm.mcap", mtm.joint_names, Q, [true.gravity(q) for q in Q])
    out = tmp_path / "identified.yaml"
    assert cli.main([str(bag), "--robot", "mtm", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "12 distinct quasi-static configurations" in said and "condition number" in said
    identified = load("mtm", overlay=out)
    held = random_q(mtm, 20, 9)
    g_true = np.array([true.gravity(q) for q in held])
    g_id = np.array([identified.gravity(q) for q in held])
    g_nom = np.array([mtm.gravity(q) for q in held])
    rms = np.sqrt(np.mean(g_true**2))
    assert np.sqrt(np.mean((g_nom - g_true) ** 2)) / rms > 0.1  # the nominal model is far off
    assert np.sqrt(np.mean((g_id - g_true) ** 2)) / rms < 1e-6
    for entry in overlay.read(out).values():
        assert entry["mass"] > 0


def test_residual_report_is_before_and_after(mtm, true_overlay, tmp_path):
    true = load("mtm", overlay=true_overlay)
    Q = random_q(mtm, 10, 6)
    bag = write_bag(tmp_path / "arm.mcap", mtm.joint_names, Q, [true.gravity(q) for q in Q])
    found = samples.quasi_static(bag, "/MTMR/measured_js", mtm.joint_names)
    ident = fit.identify(mtm, found)
    measured = np.array([true.gravity(q) for q in found.q])
    nominal = np.array([mtm.gravity(q) for q in found.q])
    assert np.allclose(ident.rms_before, np.sqrt(np.mean((measured - nominal) ** 2, axis=0)))
    assert np.all(ident.rms_after[1:3] < 1e-6 * ident.rms_before[1:3])


# --- the dVRK's gc file ---------------------------------------------------------------------------


def test_dvrk_gc_regressor_holds_our_mtms_gravity_exactly(mtm):
    """The dVRK's lumped regressor (derived for the real MTM) fits the gravity of our MTM's
    description (written from the DH table) to rounding: the two kinematics agree."""
    Q = random_q(mtm, 60, 8)
    G = np.array([mtm.gravity(q) for q in Q])
    _, rms = dvrk_gc.fit(Q, G)
    assert np.all(rms < 1e-12 * np.sqrt(np.mean(G**2)))


def test_dvrk_gc_file_round_trip_drives_the_controller(mtm, true_overlay, tmp_path, capsys):
    true = load("mtm", overlay=true_overlay)
    Q = random_q(mtm, 30, 10)
    bag = write_bag(tmp_path / "arm.mcap", mtm.joint_names, Q, [true.gravity(q) for q in Q])
    gc = tmp_path / "gc-MTMR-12345.json"
    args = [str(bag), "--robot", "mtm", "--format", "dvrk-gc", "--out", str(gc)]
    assert cli.main(args) == 0
    model = dvrk_gc.read(gc)
    assert model.version == 2 and model.pos.shape == (40,)
    robot = loading.load("mtm", str(gc))
    params = {"robot": "mtm", "mode": "gravity", "overlay": str(gc), "max_torque_rate": 0.0}
    if "engine" in SPECS:  # the compiled periods take g from the description, not the gc file
        params["engine"] = "python"
    controller = Controller(robot, params)
    for q in random_q(mtm, 5, 11):
        assert np.allclose(controller.update(0.0, q, np.zeros(7)), true.gravity(q), atol=1e-9)
    # the direction blend: positive and negative parameters by the sign of the velocity
    model.neg = model.pos + 1.0
    v = np.array([0.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0])
    a = model.weight(v)
    assert a[1] == 1.0 and a[2] == 0.0 and a[0] == 0.5


def test_dvrk_gc_version_1_file_and_bad_files(tmp_path):
    theta = [0.01 * k for k in range(40)]
    gc = {"gc_dynamic_params_pos": theta, "gc_dynamic_params_neg": theta,
          "beta_vel_amplitude": [1.0] * 6, "safe_upper_torque_limit": [9.0] * 6,
          "safe_lower_torque_limit": [-9.0] * 6}  # fmt: skip
    v1 = tmp_path / "gc-v1.json"
    v1.write_text(json.dumps({"version": "1.0", "GC_controller": gc}))
    model = dvrk_gc.read(v1)
    q = np.full(7, 0.2)
    assert np.allclose(model.gravity(q)[:6], dvrk_gc.regressor(q) @ np.array(theta))
    bad = tmp_path / "gc-bad.json"
    bad.write_text('{"version": "2.0", "GC_controller": {"gc_dynamic_params_pos": [1, 2]}}')
    with pytest.raises(ValueError, match="gc_dynamic_params_pos': expected 40 numbers"):
        dvrk_gc.read(bad)
    with pytest.raises(DescriptionError, match="the MTM's"):
        loading.load("kuka", str(v1))


# --- the proof on the simulated arm ---------------------------------------------------------


def test_gravity_hold_drift_tells_a_wrong_model(mtm, true_overlay):
    """The drift measure itself: the true arm held by its own model stays, by the nominal
    model it falls."""
    true = load("mtm", overlay=true_overlay)
    q0 = random_q(mtm, 1, 12)[0]
    assert proof.hold_drift(true, true, q0, 1.0, "mtm") < 1e-5
    assert proof.hold_drift(true, mtm, q0, 1.0, "mtm") > 1e-2


def test_identify_gravity_scenario_passes(tmp_path):
    """The KUKA's scenario, shortened (its joints settle fastest): a bag recorded on the
    simulated true arm (move_jp, held until settled), identified, the hold rerun with the
    identified overlay. The MTM's runs with `dvrk-identify --scenario identify_gravity_mtm`."""
    result = proof.run("identify_gravity_kuka", tmp_path, quick=True, log=lambda _: None)
    assert result["passed"], result
    ident, hold = result["runs"]
    assert ident["g_rms_error"] <= 0.01 and ident["g_rms_error_nominal"] > 0.05
    assert hold["max_drift_identified_rad"] <= 1e-4 and hold["min_drift_ratio"] >= 100
    figure = tmp_path / "identify_gravity_kuka" / "identify_gravity_kuka.png"
    assert figure.stat().st_size > 10_000


def test_every_identification_scenario_is_valid():
    names = [p.stem for p in proof.scenario_paths()]
    assert names == ["identify_gravity_kuka", "identify_gravity_mtm", "identify_gravity_psm"]
    for name in names:
        for quick in (False, True):
            sc = proof.read(name, quick=quick)
            load(sc["robot"], overlay=None)
            assert sc["excitation"]["count"] <= 300
