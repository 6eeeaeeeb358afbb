"""experiments.metrics, experiments.analyze and the dvrk-analyze CLI on synthetic bags with
known answers."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from dvrk_impedance.bags import BagWriter, read_bag
from dvrk_impedance.experiments import analyze, metrics, plots, theory, trace

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
# the installed entry point (bin/, or lib/dvrk_impedance/ as colcon / setup.cfg put it), else
# the same main() through python -m
_SCRIPTS = [
    folder / "dvrk-analyze"
    for folder in (Path(sys.executable).parent, Path(sys.prefix) / "lib" / "dvrk_impedance")
    if (folder / "dvrk-analyze").exists()
]
ANALYZE = (
    [str(_SCRIPTS[0])] if _SCRIPTS else [sys.executable, "-m", "dvrk_impedance.experiments.analyze"]
)

# The synthetic run: 1 kHz, 3 s, simulation stamps from 100 s; log time = stamp + 1e9 s.
RATE = 1000
N = 3 * RATE
STAMP0 = 100.0
ZETA, OMEGA_N = 0.3, 30.0  # x: 2nd-order response to a 10 mm setpoint step at t = 0.5 s
STEP, T_STEP = 0.010, 0.5
FORCE, STIFFNESS, TAU, T_PUSH = 1.0, 500.0, 0.05, 1.0  # y: 1 N push at t = 1 s onto 500 N/m
Z0 = 0.05  # z: held still


def second_order_step(tau: np.ndarray) -> np.ndarray:
    """Unit step response of x'' + 2 zeta wn x' + wn^2 x = wn^2 (tau >= 0)."""
    wd = OMEGA_N * math.sqrt(1 - ZETA**2)
    decay = np.exp(-ZETA * OMEGA_N * tau)
    return 1 - decay * (np.cos(wd * tau) + ZETA / math.sqrt(1 - ZETA**2) * np.sin(wd * tau))


def synthetic_signals():
    t = np.arange(N) / RATE
    desired = np.zeros((N, 3))
    desired[:, 0] = np.where(t >= T_STEP, STEP, 0.0)
    desired[:, 2] = Z0
    measured = desired.copy()
    measured[:, 0] = np.where(t >= T_STEP, STEP * second_order_step(t - T_STEP), 0.0)
    deflection = FORCE / STIFFNESS
    measured[:, 1] = np.where(t >= T_PUSH, deflection * (1 - np.exp(-(t - T_PUSH) / TAU)), 0.0)
    force = np.zeros((N, 3))
    force[:, 1] = np.where(t >= T_PUSH, FORCE, 0.0)
    return t, desired, measured, force


def _stamp(t: float):
    ns = round((STAMP0 + t) * 1e9)
    sec, nanosec = divmod(ns, 10**9)
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="world"
    )
    return header, ns


def _vector(cls: str, v):
    return T[cls](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def pose_cdr(t, p):
    header, _ = _stamp(t)
    cls = T["geometry_msgs/msg/PoseStamped"]
    pose = T["geometry_msgs/msg/Pose"](
        position=_vector("geometry_msgs/msg/Point", p),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return bytes(TS.serialize_cdr(cls(header=header, pose=pose), cls.__msgtype__))


def wrench_cdr(t, f):
    header, _ = _stamp(t)
    cls = T["geometry_msgs/msg/WrenchStamped"]
    wrench = T["geometry_msgs/msg/Wrench"](
        force=_vector("geometry_msgs/msg/Vector3", f),
        torque=_vector("geometry_msgs/msg/Vector3", (0, 0, 0)),
    )
    return bytes(TS.serialize_cdr(cls(header=header, wrench=wrench), cls.__msgtype__))


def twist_cdr(t, v):
    header, _ = _stamp(t)
    cls = T["geometry_msgs/msg/TwistStamped"]
    twist = T["geometry_msgs/msg/Twist"](
        linear=_vector("geometry_msgs/msg/Vector3", v),
        angular=_vector("geometry_msgs/msg/Vector3", (0, 0, 0)),
    )
    return bytes(TS.serialize_cdr(cls(header=header, twist=twist), cls.__msgtype__))


def effort_cdr(t, effort):
    header, _ = _stamp(t)
    cls = T["sensor_msgs/msg/JointState"]
    msg = cls(
        header=header,
        name=[f"joint_{j}" for j in range(len(effort))],
        position=np.zeros(0),
        velocity=np.zeros(0),
        effort=np.asarray(effort, dtype=np.float64),
    )
    return bytes(TS.serialize_cdr(msg, cls.__msgtype__))


def write_run(path: Path, arm: str = "MTMR") -> None:
    t, desired, measured, force = synthetic_signals()
    velocity = np.gradient(measured, t, axis=0)
    ns = f"/{arm}"
    with BagWriter(path) as bag:
        bag.add_topic(f"{ns}/measured_cp", "geometry_msgs/msg/PoseStamped")
        bag.add_topic(f"{ns}/setpoint_cp", "geometry_msgs/msg/PoseStamped")
        bag.add_topic(f"{ns}/spatial/measured_cf", "geometry_msgs/msg/WrenchStamped")
        bag.add_topic(f"{ns}/measured_cv", "geometry_msgs/msg/TwistStamped")
        bag.add_topic(f"{ns}/servo_jf", "sensor_msgs/msg/JointState")
        for i in range(N):
            log = _stamp(t[i])[1] + 10**18
            bag.write(f"{ns}/measured_cp", pose_cdr(t[i], measured[i]), log)
            bag.write(f"{ns}/setpoint_cp", pose_cdr(t[i], desired[i]), log + 1)
            bag.write(f"{ns}/spatial/measured_cf", wrench_cdr(t[i], force[i]), log + 2)
            if i % 10 == 0:
                bag.write(f"{ns}/measured_cv", twist_cdr(t[i], velocity[i]), log + 3)
                bag.write(f"{ns}/servo_jf", effort_cdr(t[i], [0.1 * i, -0.2, 0.0]), log + 4)


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("analysis") / "run.mcap"
    write_run(path)
    return path


@pytest.fixture(scope="module")
def result(run_bag):
    return analyze.analyze(read_bag(run_bag))


# ------------------------------------------------------------------------------------------
# Numbers computed by hand
# ------------------------------------------------------------------------------------------


def test_summary_counts_and_rates(result):
    summary = result["summary"]
    assert summary["complete"] and not summary["truncated"]
    assert summary["message_count"] == 3 * N + 2 * N // 10
    topics = summary["topics"]
    assert topics["/MTMR/measured_cp"]["count"] == N
    assert topics["/MTMR/measured_cp"]["type"] == "geometry_msgs/msg/PoseStamped"
    assert topics["/MTMR/measured_cp"]["rate_hz"] == pytest.approx(1000.0, rel=1e-6)
    assert topics["/MTMR/measured_cp"]["stamp_rate_hz"] == pytest.approx(1000.0, rel=1e-6)
    assert topics["/MTMR/servo_jf"]["rate_hz"] == pytest.approx(100.0, rel=1e-6)
    assert summary["duration_s"] == pytest.approx((N - 1) / RATE + 4e-9, abs=1e-8)
    json.dumps(result, allow_nan=False)  # plain JSON


def _event(result, kind):
    return next(e for e in result["arms"]["MTMR"]["events"] if e["event"] == kind)


def test_step_response_overshoot_damping_settling(result):
    steps = _event(result, "setpoint steps")
    assert steps["count"] == 1 and "step response" in steps["model"]
    x = steps["steps"][0]
    assert x["axis"] == "x" and x["t_s"] == pytest.approx(T_STEP, abs=1e-9)
    overshoot = math.exp(-math.pi * ZETA / math.sqrt(1 - ZETA**2))  # 0.3723 for zeta 0.3
    assert x["overshoot_pct"] == pytest.approx(100 * overshoot, abs=0.01)
    assert x["damping_ratio"] == pytest.approx(ZETA, abs=1e-4)
    assert x["damping_ratio_log_decrement"] == pytest.approx(ZETA, abs=1e-3)
    assert x["peak_time_s"] == pytest.approx(math.pi / (OMEGA_N * math.sqrt(1 - ZETA**2)), abs=1e-3)
    assert x["step_m"] == pytest.approx(STEP, abs=1e-9)
    # settling: first sample after the last one outside +-0.5 mm of the final value
    t, desired, measured, _f = synthetic_signals()
    last_outside = max(i for i in range(N) if t[i] >= T_STEP and abs(measured[i, 0] - STEP) > 5e-4)
    assert x["settling_time_s"] == pytest.approx(t[last_outside + 1] - T_STEP, abs=1e-9)
    first_in = min(i for i in range(N) if t[i] >= T_STEP and abs(measured[i, 0] - STEP) <= 5e-4)
    assert x["arrival_s"] == pytest.approx(t[first_in] - T_STEP, abs=1e-9)
    # tracking error over all samples, here on identical stamps
    error = measured[:, 0] - desired[:, 0]
    tracking = result["arms"]["MTMR"]["tracking"]["axes"]["x"]
    assert tracking["rms_error_m"] == pytest.approx(math.sqrt(sum(e * e for e in error) / N))
    assert tracking["max_error_m"] == pytest.approx(STEP, rel=1e-12)  # at the step instant


def test_constant_push_gives_deflection_force_and_stiffness(result):
    arm = result["arms"]["MTMR"]
    assert arm["force_source"]["topic"] == "/MTMR/spatial/measured_cf"  # no applied wrench
    push = _event(result, "push")
    assert push["t_on_s"] == pytest.approx(T_PUSH, abs=1e-9) and push["t_off_s"] is None
    assert list(push["axes"]) == ["y"]  # the axis the push is along
    y = push["axes"]["y"]
    assert y["kind"] == "sustained push" and y["model"].startswith("static deflection")
    assert y["static_deflection_m"] == pytest.approx(FORCE / STIFFNESS, rel=1e-9)
    assert y["force_n"] == pytest.approx(FORCE, rel=1e-12)
    assert y["stiffness_n_per_m"] == pytest.approx(STIFFNESS, rel=1e-9)
    assert y["step_overshoot_ratio"] == pytest.approx(0.0, abs=1e-9)  # first order
    # |y - yf| = d e^(-t/tau) <= 0.5 mm from t = tau ln(d / 0.5 mm), rounded up to a sample
    expected = math.ceil(TAU * math.log((FORCE / STIFFNESS) / 5e-4) * RATE) / RATE
    assert y["settling_time_s"] == pytest.approx(expected, abs=1.01 / RATE)
    z = arm["tracking"]["axes"]["z"]
    assert z["rms_error_m"] == 0.0 and z["max_error_m"] == 0.0
    # what the poses-only bag cannot give, and why
    assert "measured_js" in arm["unavailable"]["joint_drift"]
    assert "released" in arm["unavailable"]["damping_ratio"]


def test_stamps_matched_else_interpolated_inside_the_span():
    t_measured = np.arange(1001) / 1000
    t_setpoint = np.arange(10, 91) / 100  # 100 Hz, shorter span: 0.1 .. 0.9 s
    ramp = np.column_stack([t_setpoint, 2 * t_setpoint, np.zeros_like(t_setpoint)])
    desired = trace.at_stamps(t_setpoint, ramp, t_measured)
    inside = (t_measured >= 0.1 - 1e-12) & (t_measured <= 0.9 + 1e-12)
    assert np.all(np.isnan(desired[~inside])) and not np.any(np.isnan(desired[inside]))
    np.testing.assert_allclose(desired[inside, 0], t_measured[inside], atol=1e-12)
    np.testing.assert_allclose(desired[inside, 1], 2 * t_measured[inside], atol=1e-12)
    # of two samples with one stamp, the last
    twice = trace.at_stamps(np.array([0.0, 0.5, 0.5, 1.0]), np.array([0.0, 1.0, 3.0, 4.0]),
                            np.array([0.5]))  # fmt: skip
    assert twice[0, 0] == 3.0


def test_damping_ratio_formulas():
    mp = math.exp(-math.pi * 0.5 / math.sqrt(0.75))
    assert metrics.damping_from_overshoot(mp) == pytest.approx(0.5, abs=1e-12)
    assert metrics.damping_from_overshoot(0.0) is None
    delta = 2 * math.pi * 0.1 / math.sqrt(1 - 0.01)  # zeta 0.1
    peaks = [1.0, math.exp(-delta), math.exp(-2 * delta)]
    assert metrics.damping_from_log_decrement(peaks) == pytest.approx(0.1, abs=1e-12)
    assert metrics.damping_from_log_decrement([1.0]) is None


def test_step_response_not_settled_reports_none():
    t = np.arange(0, 1, 0.001)
    y = np.where(t >= 0.2, 0.01 * (t - 0.2), 0.0)  # still drifting at 10 mm/s at the end
    response = metrics.step_response(t, y, 0.2, band=5e-4)
    assert response["settling_time_s"] is None


def test_a_setpoint_that_never_overlaps_the_tip_leaves_tracking_unavailable(tmp_path):
    """A short bag whose setpoint_cp is stamped after its last measured_cp (one seen from
    dvrk-teleop-sim, 2 s after homing): the report says why there is no tracking error."""
    path = tmp_path / "apart.mcap"
    with BagWriter(path) as bag:
        for topic in ("/PSM1/measured_cp", "/PSM1/setpoint_cp"):
            bag.add_topic(topic, "geometry_msgs/msg/PoseStamped")
        for i in range(50):
            t = 0.01 * i
            bag.write("/PSM1/measured_cp", pose_cdr(t, (0.0, 0.0, -0.1)), _stamp(t)[1])
            bag.write("/PSM1/setpoint_cp", pose_cdr(t + 0.6, (0.0, 0.0, -0.1)), _stamp(t)[1] + 1)
    arm = analyze.analyze(read_bag(path))["arms"]["PSM1"]
    assert arm["tracking"] is None
    assert arm["unavailable"]["tracking"] == (
        "/PSM1/setpoint_cp and the measured tip never overlap in time"
    )


def test_plots_are_written(run_bag, tmp_path):
    paths = plots.analysis_plots(read_bag(run_bag), tmp_path / "plots")
    names = sorted(Path(p).name for p in paths)
    assert names == [
        "MTMR_force.png",
        "MTMR_joint_torque.png",
        "MTMR_position.png",
        "MTMR_velocity.png",
    ]
    for p in paths:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and Path(p).stat().st_size > 5000


# ------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------


def run_cli(*args):
    return subprocess.run([*ANALYZE, *map(str, args)], capture_output=True, text=True, timeout=60)


def test_cli_json_and_plots(run_bag, tmp_path):
    out = run_cli(run_bag, "--json", "--plot", tmp_path)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    push = next(e for e in data["arms"]["MTMR"]["events"] if e["event"] == "push")
    assert push["axes"]["y"]["stiffness_n_per_m"] == pytest.approx(STIFFNESS)
    assert len(data["plots"]) == 4 and all(Path(p).exists() for p in data["plots"])
    text = run_cli(run_bag)
    assert text.returncode == 0, text.stderr
    assert "arm MTMR" in text.stdout and "/MTMR/measured_cp" in text.stdout
    assert "500.0" in text.stdout  # stiffness column


def test_cli_bad_input_one_line_no_traceback(run_bag, tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    header_cut = tmp_path / "header_cut.mcap"
    header_cut.write_bytes(run_bag.read_bytes()[:20])
    text = tmp_path / "notes.mcap"
    text.write_text("not a bag\n")
    no_topics = tmp_path / "clock_only.mcap"
    with BagWriter(no_topics) as bag:
        bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        bag.write("/clock", b"\x00\x01\x00\x00" + bytes(8), 1)
    cases = {
        tmp_path / "missing.mcap": "no such file",
        empty: "empty file",
        header_cut: "truncated",
        text: "not an MCAP file",
        no_topics: "measured_cp",
    }
    for path, problem in cases.items():
        out = run_cli(path, "--json")
        assert out.returncode != 0, path
        assert "Traceback" not in out.stderr
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1, out.stderr
        assert str(path) in lines[0] and problem in lines[0], lines[0]
        assert out.stdout == ""


# ------------------------------------------------------------------------------------------
# Metrics the scenario checks share
# ------------------------------------------------------------------------------------------


def test_second_order_response_matches_the_closed_form():
    # 1-D: m x'' + d x' + k x = F from t = 0.1 s: x = F/k * step(t - 0.1) with zeta, omega_n.
    m, k, F = 0.5, 450.0, 2.0
    t = np.arange(0, 1, 1e-3)
    d = 2 * ZETA * math.sqrt(m * k)
    x = theory.second_order_response(
        np.array([[m]]), np.array([[d]]), np.array([[k]]), [(0.1, np.array([F]))], t
    )[:, 0]
    omega = math.sqrt(k / m)
    wd = omega * math.sqrt(1 - ZETA**2)
    tau = np.clip(t - 0.1, 0, None)
    decay = np.exp(-ZETA * omega * tau)
    exact = (
        F / k * (1 - decay * (np.cos(wd * tau) + ZETA / math.sqrt(1 - ZETA**2) * np.sin(wd * tau)))
    )
    np.testing.assert_allclose(x, exact, atol=1e-9 * F / k * 1e3)
    # 2-D with coupling: the static deflection is K^-1 F whatever the inertia.
    L = np.array([[0.4, 0.1], [0.1, 0.3]])
    K = np.diag([100.0, 400.0])
    t = np.arange(0, 5, 1e-3)
    x = theory.second_order_response(L, 2 * np.sqrt(L * K), K, [(0.0, np.array([1.0, 1.0]))], t)
    np.testing.assert_allclose(x[-1], [0.01, 0.0025], rtol=1e-6)


def test_pulse_response_definitions():
    # pushed to 4 mm, released at 0.7 s, back through the path by 20 ms later, then a 1 mm
    # swing the other way that decays with 50 ms
    t = np.arange(0, 2, 1e-3)
    back = np.interp(t, [0.7, 0.72], [0.004, -0.001])
    swing = -0.001 * np.exp(-(t - 0.72) / 0.05)
    dev = np.where(t < 0.5, 0.0, np.where(t < 0.7, 0.004, np.where(t < 0.72, back, swing)))
    r = metrics.push_response(t, dev, 0.5, 0.7, band=5e-4)
    # held at 4 mm for the last half of its 0.2 s: settled, a sustained push (no force given)
    assert r["kind"] == "sustained push" and r["static_deflection_m"] == pytest.approx(0.004)
    assert r["stiffness_n_per_m"] is None
    assert r["peak_deviation_m"] == pytest.approx(0.004)
    assert r["overshoot_ratio"] == pytest.approx(0.001 / 0.004, rel=1e-6)
    # |dev| <= 0.5 mm once exp(-(t - 0.72) / 0.05) <= 1/2
    assert r["return_settling_time_s"] == pytest.approx(0.02 + 0.05 * math.log(2), abs=1.01e-3)
    flipped = metrics.push_response(t, -dev, 0.5, 0.7)
    assert flipped["overshoot_ratio"] == r["overshoot_ratio"]
    never = metrics.push_response(t, np.where(t < 0.5, 0.0, 0.004), 0.5, 0.7, band=5e-4)
    assert never["return_settling_time_s"] is None and never["overshoot_ratio"] == 0.0
    assert never["damping_ratio"] is None and never["damping_ratio_min"] == 0.9


def test_hooke_ratio_and_completion_time():
    assert metrics.hooke_ratio(1.0, 0.01, 100.0) == pytest.approx(1.0)
    assert metrics.hooke_ratio(1.0, 0.01 / 1.1, 100.0) == pytest.approx(1.1)
    assert metrics.hooke_ratio(1.0, 1e-9, 100.0) is None
    t = np.arange(0, 3, 1e-3)
    tip = np.column_stack([np.minimum(t, 1.0) * 0.05, 0 * t, 0 * t])  # reaches 50 mm at 1 s
    end = np.array([0.05, 0.0, 0.0])
    assert metrics.completion_time(t, tip, end, 5e-4) == pytest.approx(0.99, abs=1.01e-3)
    s = 0.025 * (1 - np.cos(2 * np.pi * t / 1.5))  # strokes 0 -> 50 mm -> 0, 1.5 s a loop
    stroke = np.column_stack([s, 0 * t, 0 * t])
    goals = np.array([[0.05, 0, 0], [0.0, 0, 0], [0.05, 0, 0], [0.0, 0, 0], [0.05, 0, 0]])
    arrivals = metrics.arrival_times(t, stroke, goals, 5e-4)
    assert len(arrivals) == 4  # the third stroke out is not done by the end
    early = 1.5 * math.acos(1 - 2 * 5e-4 / 0.05) / (2 * math.pi)  # in the band before the end
    assert arrivals == pytest.approx(
        [0.75 - early, 1.5 - early, 2.25 - early, 3 - early], abs=1.01e-3
    )
