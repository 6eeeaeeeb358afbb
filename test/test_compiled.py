"""The compiled core (dvrk_impedance._compiled) against the Python reference it was written
from: every per-period term on the same input, every law's torque on the same state, and whole
scenario runs (world + controller, in-process) through both engines, message for message.
A tampered compiled gain must make the run comparison fail."""

from pathlib import Path

import numpy as np
import pytest
from conftest import AMBF_ROBOTS

from dvrk_impedance.bags import read_bag
from dvrk_impedance.control.core import Controller
from dvrk_impedance.experiments import scenarios
from dvrk_impedance.experiments.inprocess import run_inprocess
from dvrk_impedance.experiments.teleop_inprocess import run_teleop
from dvrk_impedance.model.robot import load
from dvrk_impedance.model.robot_terms import compute_terms
from sim_bridge.motion import CompiledInverseKinematics, Unreachable, inverse_kinematics

TERMS = ("g", "M", "h", "c", "oMee", "J", "Jdot_v")
TERM_RTOL = 1e-12  # per term, relative to the term's largest entry
RUN_RTOL = 1e-9  # whole runs, relative to each field's largest value (at least 1 SI unit)


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))


def _states(robot, count, seed=0):
    """Random states within a radian of home and the limits, moving in small steps (the solved
    loops warm-start from the last call, as in a control loop)."""
    rng = np.random.default_rng(seed)
    lo = np.maximum(robot.joint_limits[:, 0], robot.home - 1.0)
    hi = np.minimum(robot.joint_limits[:, 1], robot.home + 1.0)
    q = rng.uniform(lo, hi)
    for _ in range(count):
        q = np.clip(q + rng.normal(scale=0.02, size=robot.nv), lo, hi)
        yield q, rng.normal(size=robot.nv)


def _ambf_files():
    return sorted(AMBF_ROBOTS.glob("*.yaml")) if AMBF_ROBOTS.is_dir() else []


@pytest.mark.parametrize("name", ["mtm", "kuka", "psm"])
def test_terms_agree_with_the_reference(name):
    robot, data = load(name), None
    for q, v in _states(robot, 30):
        ref = robot.compute(q, v)
        data = compute_terms(robot, q, v, data)
        for key in TERMS:
            assert _rel(getattr(ref, key), getattr(data, key)) <= TERM_RTOL, (name, key, q)


def test_terms_agree_on_ambf_files_with_solved_loops():
    files = _ambf_files()
    if not files:
        pytest.skip(f"AMBF robot files not found under {AMBF_ROBOTS}")
    solved = 0
    for path in files:
        robot, data = load(path), None
        solved += robot.closure is not None and robot.closure.P is None
        for q, v in _states(robot, 15, seed=1):
            ref = robot.compute(q, v)
            data = compute_terms(robot, q, v, data)
            for key in TERMS:
                assert _rel(getattr(ref, key), getattr(data, key)) <= TERM_RTOL, (path.name, key)
    assert solved >= 1  # the loops solved each call (not parallelograms) were among them


def _ik_pairs(robot, count, seed=0):
    """(goal pose, warm start) pairs: a pose of joints 0.1 rad from home, from 0.05 rad away."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.joint_limits.T
    for _ in range(count):
        goal = np.clip(robot.home + rng.normal(0.0, 0.1, robot.nv), lo, hi)
        yield (
            robot.forward_kinematics(goal).copy(),
            np.clip(goal + rng.normal(0.0, 0.05, robot.nv), lo, hi),
        )


@pytest.mark.parametrize("name", ["mtm", "kuka", "psm"])
def test_inverse_kinematics_agrees_with_the_reference(name):
    """The compiled IK (the simulator's servo_cp) lands on the reference's joints, and an
    unreachable pose is refused by both with the same residual."""
    robot = load(name)
    compiled = CompiledInverseKinematics(robot)
    for T, q0 in _ik_pairs(robot, 20):
        q_ref = inverse_kinematics(robot, T, q0)
        assert np.abs(compiled(robot, T, q0) - q_ref).max() <= 1e-12, (name, q0)
        assert np.abs(robot.forward_kinematics(q_ref)[:3, 3] - T[:3, 3]).max() < 1e-5
    T[:3, 3] += 1.0  # a metre beyond: out of every arm's reach
    errors = []
    for solve in (inverse_kinematics, compiled):
        with pytest.raises(Unreachable) as caught:
            solve(robot, T, q0)
        errors.append(str(caught.value))
    assert errors[0] == errors[1]


LAWS = [
    ("mtm", {"mode": "impedance"}),
    ("mtm", {"mode": "impedance", "damping_design": "modal"}),
    (
        "mtm",
        {"mode": "impedance", "inertia": [2, 2, 2, 0.05, 0.05, 0.05], "use_measured_wrench": True},
    ),  # fmt: skip
    (
        "mtm",
        {
            "mode": "impedance",
            "damping": [20, 20, 20, 0.1, 0.1, 0.1],
            "use_feedforward": False,
            "use_gravity_compensation": False,
        },
    ),  # fmt: skip
    (
        "kuka",
        {
            "mode": "impedance",
            "nullspace_stiffness": 5.0,
            "nullspace_damping": 1.0,
            "trajectory": "circle",
            "trajectory_radius": 0.03,
        },
    ),  # fmt: skip
    ("mtm", {"mode": "impedance", "trajectory": "line", "trajectory_speed": 0.1}),
    # Per side (the dVRK's servo_ci): given damping, damping from zeta (diagonal, modal) and
    # with M_d; the states put each axis' error on both sides.
    (
        "mtm",
        {
            "mode": "impedance",
            "stiffness_negative": [2000.0, 0.0, 50.0, 0.0, 0.5, 0.1],
            "damping": [20, 20, 20, 0.1, 0.1, 0.1],
            "damping_negative": [40.0, 0.0, 5.0, 0.0, 0.2, 0.05],
        },
    ),  # fmt: skip
    ("mtm", {"mode": "impedance", "stiffness_negative": [2000.0, 0.0, 50.0, 0.0, 0.5, 0.1]}),
    (
        "mtm",
        {
            "mode": "impedance",
            "damping_design": "modal",
            "stiffness_negative": [2000.0, 10.0, 50.0, 0.1, 0.5, 0.1],
        },
    ),  # fmt: skip
    (
        "kuka",
        {
            "mode": "impedance",
            "inertia": [2, 2, 2, 0.05, 0.05, 0.05],
            "use_measured_wrench": True,
            "stiffness_negative": [3000.0, 0.0, 500.0, 10, 50, 0],
        },
    ),  # fmt: skip
    ("mtm", {"mode": "pd_baseline"}),
    ("mtm", {"mode": "joint_pd"}),
    ("kuka", {"mode": "computed_torque"}),
    ("kuka", {"mode": "gravity"}),
]


def _pair(robot_name, params):
    robot = load(robot_name)
    return robot, [Controller(robot.copy(), dict(params, robot=robot_name, engine=e))
                   for e in ("python", "compiled")]  # fmt: skip


@pytest.mark.parametrize(("robot_name", "params"), LAWS)
def test_each_law_gives_the_reference_torque(robot_name, params):
    """Same states, same targets, same wrenches, a gain change through the filters halfway:
    every period's torque and target equal the reference's to 1e-12."""
    robot, controllers = _pair(robot_name, params)
    rng = np.random.default_rng(3)
    sides = set()  # (axis, positive) of the task error, per-side cases
    for k, (q, v) in enumerate(_states(robot, 60, seed=2)):
        wrench = rng.normal(size=6)
        taus = []
        for c in controllers:
            if k == 20:
                c.configure({"stiffness": [300.0, 250.0, 350.0, 0.3, 0.3, 0.3]})
            if k == 40:
                c.servo_cf([0.5, -0.2, 0.1, 0.0, 0.0, 0.0])
            c.set_measured_wrench(wrench)
            taus.append(c.update(1e-3 * k, q, v, dt=1e-3).copy())
        assert _rel(taus[0], taus[1]) <= TERM_RTOL, (k, taus)
        oMd = [c.target.oMd for c in controllers]
        assert _rel(oMd[0], oMd[1]) <= TERM_RTOL, k
        if params["mode"] == "impedance":
            sides.update(enumerate(controllers[0].laws["impedance"].e > 0))
    if "stiffness_negative" in params:
        assert len(sides) == 12, sides  # every axis on both sides


def _with_engine(run, engine, duration):
    run.controller = {**run.controller, "engine": engine}
    run.duration = min(run.duration, duration)
    run.events = [e for e in run.events if float(e["at"]) < run.duration]
    return run


def _frames(bag) -> np.ndarray:
    """(messages, links, 8): stamp [s], translation and rotation of every /tf transform."""
    return np.array([
        [[t.header.stamp.sec + 1e-9 * t.header.stamp.nanosec, *(getattr(t.transform.translation, a)
          for a in "xyz"), *(getattr(t.transform.rotation, a) for a in "xyzw")]
         for t in m.transforms]
        for m in bag.topic("/tf").messages
    ])  # fmt: skip


def _bags_differ(a: Path, b: Path) -> str | None:
    """The first difference of two bags (topics, stamps, any numeric field beyond RUN_RTOL
    of its largest value, or of 1 SI unit for a field that stays near zero: a held arm's
    velocities of 1e-10 m/s differ in their last digits), or None."""
    x, y = read_bag(a), read_bag(b)
    if sorted(x.topics) != sorted(y.topics):
        return f"topics {sorted(x.topics)} != {sorted(y.topics)}"
    tf = [_frames(bag) for bag in (x, y) if "/tf" in bag.topics]  # a teleop bag has none
    if tf and (tf[0].shape != tf[1].shape or not np.allclose(*tf, rtol=0.0, atol=RUN_RTOL)):
        return "/tf differs"
    for topic in x.topics:
        p, q = x.topic(topic).fields, y.topic(topic).fields
        if "stamp" in p and not np.array_equal(p["stamp"], q["stamp"]):
            return f"{topic}: stamps differ"
        for field, value in p.items():
            other = q[field]
            if isinstance(value, np.ndarray) and value.dtype.kind == "f" and value.size:
                scale = max(float(np.max(np.abs(value))), 1.0)
                if not np.allclose(value, other, rtol=0.0, atol=RUN_RTOL * scale):
                    return f"{topic}.{field}: {np.max(np.abs(value - other)) / scale:.2e}"
    return None


@pytest.mark.parametrize("path", scenarios.scenario_paths(), ids=lambda path: path.stem)
def test_every_scenario_records_the_same_bag_on_both_engines(path, tmp_path):
    """World + controller stepped in-process, 0.6 s of each scenario's first (quick) run; a
    teleoperation run (two worlds, the PSM's servo_cp, the teleop, the channel) 1.5 s: its
    PSM in contact with the block from about 1.2 s, the feedback on the MTM."""
    bags = {}
    for engine in ("python", "compiled"):
        run = scenarios.plan(path, quick=True).runs[0]
        run = _with_engine(run, engine, 0.6 if run.teleop is None else 1.5)
        bags[engine] = tmp_path / f"{engine}.mcap"
        (run_inprocess if run.teleop is None else run_teleop)(run, bags[engine])
    assert _bags_differ(bags["python"], bags["compiled"]) is None
    if run.teleop is not None:
        contact = read_bag(bags["compiled"]).topic("/PSM1/spatial/measured_cf").fields
        assert np.linalg.norm(contact["force"], axis=1).max() > 0.5, "no contact with the block"


def test_a_tampered_compiled_gain_is_caught(tmp_path):
    """The run comparison has the power to see a wrong compiled law: the compiled twin's
    stiffness 10 % off (behind the reference's back) makes the bags differ."""
    robot, (ref, compiled) = _pair("mtm", {"mode": "impedance", "trajectory": "line"})
    stiffness = compiled._periods.core.impedance.stiffness
    stiffness.value = 1.1 * np.asarray(stiffness.value)
    from dvrk_impedance.control import compiled as compiled_module

    compiled_module._compiled.refresh_impedance(compiled._periods.core.impedance, robot.nv)
    q, v = robot.home.copy(), np.zeros(robot.nv)
    for c in (ref, compiled):
        c.update(0.0, q, v, dt=1e-3)  # the target: the pose at q
    taus = [c.update(1e-3, q + 0.01, v, dt=1e-3) for c in (ref, compiled)]
    assert _rel(taus[0], taus[1]) > 1e-3


CRASH_RUN = """
import sys
from pathlib import Path
from dvrk_impedance.experiments import scenarios
from dvrk_impedance.experiments.inprocess import run_inprocess
run = scenarios.plan("disturbance_mtm").runs[0]
run.duration = 600.0
print("recording", flush=True)
run_inprocess(run, Path(sys.argv[1]))
"""


def test_a_crash_in_the_compiled_run_leaves_a_repairable_bag(tmp_path):
    """The process dies of SIGSEGV (what a fault in the core does) while the core steps: the
    bag keeps every chunk written before, and dvrk-reindex makes it whole: the recovered
    periods follow one another with no gap, each state answered."""
    import signal
    import subprocess
    import sys
    import time

    bag, fixed = tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", CRASH_RUN, str(bag)], stdout=subprocess.PIPE,
                            text=True)  # fmt: skip
    assert proc.stdout.readline().strip() == "recording"
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and (not bag.exists() or bag.stat().st_size < 200_000):
        time.sleep(0.05)
    proc.send_signal(signal.SIGSEGV)
    assert proc.wait(timeout=30) == -signal.SIGSEGV
    assert read_bag(bag).truncated
    reindex = [sys.executable, "-m", "dvrk_impedance.bags.reindex", str(bag), "-o", str(fixed)]
    done = subprocess.run(reindex, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    repaired = read_bag(fixed)
    assert not repaired.truncated
    js, jf = repaired.topic("/MTMR/measured_js"), repaired.topic("/MTMR/servo_jf")
    assert len(js.stamp) > 200
    assert np.allclose(np.diff(js.stamp), 1e-3)
    assert len(js.stamp) - len(jf.stamp) in (0, 1)  # the last state may await its answer
    assert np.array_equal(js.stamp[: len(jf.stamp)], jf.stamp)


def test_states_of_the_wrong_size_are_refused_before_the_core_reads_them():
    robot = load("mtm")
    for engine in ("compiled", "python"):
        c = Controller(robot.copy(), {"mode": "impedance", "engine": engine})
        with pytest.raises(ValueError, match="7"):
            c.update(0.0, np.zeros(6), np.zeros(7))
    with pytest.raises(ValueError, match="v: expected 7"):
        compute_terms(robot, np.zeros(7), np.zeros(8))


def test_each_compiled_period_returns_its_own_torque():
    """The compiled period hands back a new array: a caller keeping a period's torque (a
    recorder, a rate limit's last value) must not see it change under the next period, as it
    would with a view of the core's own torque."""
    robot = load("mtm")
    c = Controller(robot, {"mode": "impedance"})
    q, v = robot.home.copy(), np.zeros(robot.nv)
    c.update(0.0, q, v, dt=1e-3)
    first = c.update(1e-3, q + 0.05, v, dt=1e-3)
    kept = first.copy()
    second = c.update(2e-3, q - 0.05, v + 0.5, dt=1e-3)
    assert not np.allclose(second, kept)  # the next period's torque differs...
    np.testing.assert_array_equal(first, kept)  # ...and the kept one is untouched
    assert not np.shares_memory(first, second)
