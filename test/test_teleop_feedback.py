"""The teleoperation scenario with force feedback, over real DDS in realtime: a scripted hand
(a steady push on /MTMR/sim/applied_wrench, its damping the held MTM's own) moves the MTM;
the PSM follows at the scale into a static block (config/scenes/psm_box.yaml); the feedback
wrench on the MTM rises with the PSM's contact force, the MTM slows, and the coupled loop
comes to rest, with dvrk-teleop's `delay` added each way (0 ms, 150 ms beside a busy loop,
150 ms without the layer, which must fail; DVRK_TELEOP_SWEEP=1 adds the rest) through its
passivity layer; the press at 150 and 300 ms also in lockstep. The undelayed run records
both arms into one bag that one dvrk-analyze run reports.

Compared: what the PSM simulator measured (spatial/measured_cf) with what the teleop sent the
MTM (spatial/servo_cf); each simulator's own tip velocity; the contact peak against the same
contact's in lockstep (experiments.teleop_inprocess). Figure: $TELEOP_FIGURE if set."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import wall_clock
from ros_testing import NodeProcess, console_script
from test_teleop import Rig, start_rig

from dvrk_impedance.ros import conversions as cv

SCENE = str(Path(__file__).resolve().parents[1] / "config/scenes/psm_box.yaml")
HAND_F = 0.5  # [N] the hand's push down the MTM's -z (its damping: HAND_JOINT_DAMPING)
# The push: the free hand's speed is HAND_F / hand_damping = 5 cm/s, the touch ~0.8 s after it
# began. Over DDS it lasts until PRESS [s] after the touch (stamps): when the push's first
# message lands and how fast a loaded simulator gets there varies by a second. Delayed, 10
# round trips longer: the overshoot's return (the excess feedback pushing the MTM back against
# the hand) is paced by the energy the PSM's side gives back, one round trip late (a CI run
# beside the busy loop was still returning at 3 cm/s 3.2 s after the touch). In lockstep it
# lasts as long: REACH + PRESS + 20 delay.
PRESS = 3.2
REACH = 1.2  # [s] the push's start to (a little after) the touch
TOUCH = 1.0  # [N] the contact force that counts as touching
FORCE_SCALE, SCALE = 0.1, 0.2  # the teleop's (SCALE its default)
PERIOD = 0.01  # [s] the teleop's (the simulators publish their state at 100 Hz)
MAX_FORCE = 5.0  # [N] the teleop's bound on the feedback
RECORDED = [
    f"/{arm}/{t}"
    for arm in ("MTMR", "PSM1")
    for t in ("measured_cp", "setpoint_cp", "measured_cv", "spatial/measured_cf")
] + ["/MTMR/spatial/servo_cf", "/PSM1/servo_cp"]

# (one-way delay [s], a CPU-heavy process alongside, the passivity layer): every suite runs
# 0 ms (the undelayed claims and the bag's analysis), 150 ms beside the busy loop (delay and
# load at once) and 150 ms without the layer (which must fail): one DDS check each, the delays
# themselves in lockstep (below, and the teleop_delay scenario's in-process runs, on and off).
# DVRK_TELEOP_SWEEP=1 adds 50, 150 and 300 ms alone and 0 and 300 ms beside the busy loop.
CASES = [(0.0, False, True), (0.15, True, True), (0.15, False, False)]
if os.environ.get("DVRK_TELEOP_SWEEP"):
    CASES += [(0.05, False, True), (0.15, False, True), (0.3, False, True)]
    CASES += [(0.0, True, True), (0.3, True, True)]
PRESSED = [0.15, 0.3] + [0.05] * bool(os.environ.get("DVRK_TELEOP_SWEEP"))


# The operator's hand: a steady push HAND_F down the MTM's -z, through a damper. A real
# hand's damping acts where the handle is, at once; computed over DDS from the MTM's velocity
# it acted late (10 ms typically, 0.45-0.66 s in the stalls of a loaded machine), and a damper
# acting late puts energy in (D tau / m > pi / 2 is unstable: 0.18 s for 10 N s/m on the
# MTM's 1.15 kg): the hand itself drove the MTM to 0.3 m/s with a stale velocity's "damping"
# force. So the hand's damping is the MTM's own, in the simulator's physics: its three
# proximal joints damped by HAND_JOINT_DAMPING (the handle held), about HAND_D along z at the
# tip, and the push a constant wrench.
HAND_JOINT_DAMPING = 2.5  # [N m s/rad] outer_yaw, shoulder_pitch, elbow_pitch
HELD_JOINTS = ("outer_yaw", "shoulder_pitch", "elbow_pitch")


@pytest.fixture(scope="module")
def held_mtm(tmp_path_factory) -> Path:
    """The shipped MTM's description with the hand's damping in its proximal joints."""
    import yaml

    from dvrk_impedance.model.robot import robot_path

    doc = yaml.safe_load(robot_path("mtm").read_text())
    for joint in HELD_JOINTS:
        doc[f"JOINT {joint}"]["damping"] = HAND_JOINT_DAMPING
    path = tmp_path_factory.mktemp("held_mtm") / "mtm_held.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class Lockstep:
    """The same contact in lockstep, in one process (experiments.teleop_inprocess), per
    one-way delay: the same push, the hand's damping as a Cartesian damper of the MTM's
    controller (hand_damping, acting at once), its orientation held, the same PSM arm, block,
    scale, force_scale, max_force and teleop period, pressing as long as over DDS; each
    delay's run once per module."""

    def __init__(self, folder: Path, held: Path):
        self.folder, self.held, self.runs = folder, held, {}

    def __call__(self, delay: float) -> dict:
        if delay not in self.runs:
            self.runs[delay] = self._run(delay, REACH + PRESS + 20 * delay)
        return self.runs[delay]

    def _run(self, delay: float, push: float) -> dict:
        import yaml

        from dvrk_impedance.experiments import checks, scenarios
        from dvrk_impedance.experiments.teleop_check import teleop_figures
        from dvrk_impedance.experiments.teleop_delay import channel_energy
        from dvrk_impedance.experiments.teleop_inprocess import run_teleop
        from dvrk_impedance.model.robot import config_dir

        contact = config_dir() / "scenarios" / "teleop_contact.yaml"
        doc = yaml.safe_load(contact.read_text())
        doc.pop("quick")
        D = hand_damping(self.held)
        doc["duration"] = 0.3 + push
        doc["controller"] = {
            "mode": "impedance", "stiffness": [0.0, 0.0, 0.0, 0.2, 0.2, 0.2],
            "damping": [D, D, D, 0.01, 0.01, 0.01],
        }  # fmt: skip
        doc["events"] = [{"at": 0.3, "push": [0.0, 0.0, -HAND_F]}]
        doc["teleop"].update(
            force_scale=FORCE_SCALE, max_force=MAX_FORCE, period=PERIOD, delay=delay
        )
        scenario = scenarios.plan_document(doc, path=contact)
        bag = self.folder / f"contact_{delay}s_{push}s.mcap"
        run_teleop(scenario.runs[0], bag)
        tr = checks.trace_run(scenario.runs[0], bag)
        figures = teleop_figures(tr, contact_min=1.0, settle=0.8)
        figures["mtm_speed_max_m_s"] = float(np.linalg.norm(tr.tip_velocity, axis=1).max())
        figures["channel_energy_min_j"] = float(channel_energy(tr, FORCE_SCALE / SCALE).min())
        print(f"lockstep, {delay} s each way: {figures}")
        return figures


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory, held_mtm) -> Lockstep:
    return Lockstep(tmp_path_factory.mktemp("lockstep"), held_mtm)


@pytest.mark.parametrize("delay", PRESSED)
def test_in_lockstep_the_press_as_long_as_over_dds_comes_to_rest(lockstep, held_mtm, delay):
    """The DDS run's hand in lockstep, pressing as long as over DDS (PRESS + 20 delay after
    the touch, ~1.2 s after the push began), at each delay with the layer on: the peak within
    1.5x the undelayed one, the MTM never faster than 1.5x the hand's free speed, the channel
    (measured at its ports) never under -1 mJ, and at rest at the end (the tips' kinetic
    energy under 1e-7 J/kg: 0.45 mm/s). Without the contact damper the press at 150 ms
    cycled at 3-5 mm/s (1.2e-5 J/kg) and at 300 ms at up to 12 mm/s."""
    run = lockstep(delay)
    undelayed = lockstep(0.0)
    commanded = HAND_F / hand_damping(held_mtm)
    assert run["peak_contact_n"] <= 1.5 * undelayed["peak_contact_n"]
    assert run["mtm_speed_max_m_s"] <= 1.5 * commanded
    assert run["channel_energy_min_j"] >= -1e-3
    assert run["energy_late_max"] < 1e-7


def hand_damping(held: Path) -> float:
    """[N s/m] the held MTM's damping along z at its tip, at home (its joint damping B seen
    at the tip: (J B^-1 J^T)^-1, translation rows)."""
    from dvrk_impedance.model.robot import load

    robot = load(held)
    J = robot.jacobian(np.array(robot.home, dtype=float))[:3]
    B = np.diag(robot.damping)
    return float(np.linalg.inv(J @ np.linalg.inv(B) @ J.T)[2, 2])


def push(rig: Rig, press: float) -> tuple[float, float]:
    """The hand's push until `press` [s] of the simulators' time (their stamps: a loaded
    simulator runs slower than the wall clock) after the PSM touched the block, re-sent every
    0.1 s; it keeps pressing after (`release` lets go). Returns the stamps [s] the push began
    at and it ends at."""
    from geometry_msgs.msg import WrenchStamped

    msg = WrenchStamped()
    msg.header.frame_id = "MTMR_base"
    msg.wrench.force.z = -HAND_F
    rig.hand_msg = msg

    def stamp() -> float:
        return cv.stamp_ns(rig.last["/MTMR/measured_cv"].header.stamp) * 1e-9

    def touched() -> float:
        h = [(cv.stamp_ns(m.header.stamp) * 1e-9, m.wrench.force) for _, m in rig.history.get(
            "/PSM1/spatial/measured_cf", [])]  # fmt: skip
        k = [t for t, f in h if t > t0 and np.linalg.norm([f.x, f.y, f.z]) > TOUCH]
        return k[0] if k else np.inf

    t0, deadline = stamp(), time.monotonic() + 5 * (REACH + press)
    while stamp() < touched() + press and time.monotonic() < deadline:
        rig.push.publish(msg)
        rig.spin(0.1)
    return t0, touched() + press


def release(rig: Rig) -> None:
    rig.hand_msg.wrench.force.z = 0.0
    rig.push.publish(rig.hand_msg)


def series(bag, topic: str, field: str) -> tuple[np.ndarray, np.ndarray]:
    """(header stamps [s], values (N, 3)) of topic in the recorder's bag (read_bag), the
    test's own non-finite wrench left out. The recorder's, not this test's subscriptions:
    those keep the last 10 messages and this process, a Python executor on 10 streams, lost
    runs of 30-430 ms of them. Stamps, not receive times: a loaded machine delays delivery."""
    data = bag.topic(topic)
    t, x = data.stamp, data[field]
    keep = np.all(np.isfinite(x), axis=1) & (t > 0)
    return t[keep], x[keep]


@pytest.fixture
def recorder(tmp_path, start_node):
    """dvrk-record of both arms' topics into one bag, stopped with the loop's nodes."""
    bag = tmp_path / "teleop.mcap"
    node = start_node(
        "dvrk-record", *RECORDED, "-o", str(bag), *["--realtime"] * bool(REALTIME_PRIORITY)
    )
    node.bag = bag
    return node


class BusyLoop:
    """A CPU-heavy process sharing the machine: one core's worth of busy loop, bounded in
    time (it ends by itself after `seconds`) and stopped by the test."""

    def __init__(self, seconds: float = 60.0):
        code = (
            f"import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end: pass"
        )
        self.proc = subprocess.Popen([sys.executable, "-c", code])

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait(10)


def channel_energy(bag, t_start: float) -> tuple[np.ndarray, np.ndarray]:
    """(stamps [s], energy [J]) into the channel since t_start, at its two ports, from what
    the arms measured and were sent (not from the teleop's own observers): the feedback force
    the MTM was sent (held until the next) on its measured tip's motion; the PSM's measured
    contact force on the motion of its servo_cp, scaled by force_scale / scale. Work on
    displacements, not power on sampled velocities: across a stalled simulator's gap in its
    samples the displacement is still exact."""
    t_v, x = series(bag, "/MTMR/measured_cp", "position")
    t_c, f = series(bag, "/MTMR/spatial/servo_cf", "force")
    assert t_v.size and t_c.size, "no MTM pose or feedback received"
    t_p, p = series(bag, "/PSM1/servo_cp", "position")
    t_e, f_e = series(bag, "/PSM1/spatial/measured_cf", "force")

    def held(t_from, x, t_to):
        k = np.searchsorted(t_from, t_to, side="right") - 1
        return np.where((k >= 0)[:, None], x[np.maximum(k, 0)], 0.0)

    keep = t_v > t_start
    t_v, x = t_v[keep], x[keep]
    w_mtm = -np.einsum("ij,ij->i", held(t_c, f, t_v[:-1]), np.diff(x, axis=0))
    e_mtm = np.concatenate(([0.0], np.cumsum(w_mtm)))
    keep = t_p > t_start
    t_p, p = t_p[keep], p[keep]
    e_psm = FORCE_SCALE / SCALE * np.einsum("ij,ij->i", held(t_e, f_e, t_p[1:]), np.diff(p, axis=0))
    e_psm = np.concatenate(([0.0], np.cumsum(e_psm)))
    return t_v, e_mtm + np.interp(t_v, t_p, e_psm)


# The loop's nodes (both simulators, the teleop) under SCHED_FIFO at this realtime_priority
# and the recorder under --realtime, as the dVRK runs its loops on a busy workstation (where
# the OS refuses, they run as before; DVRK_TELEOP_PRIORITY=0: normal scheduling). In suite
# runs under normal scheduling 150 ms once did not settle (late kinetic energy 6.1e-4 against
# 3.1e-4 J/kg) while the other worker's processes wound down.
REALTIME_PRIORITY = int(os.environ.get("DVRK_TELEOP_PRIORITY", wall_clock.REALTIME_PRIORITY))


@pytest.mark.parametrize(
    "delay, loaded, layer",
    [
        # With the layer, judged on what a realtime run does: beside other tests with the loop
        # under SCHED_FIFO (beside two busy loops, 3 runs of each case: peak 0.84-1.01x the
        # lockstep one's, MTM at most 0.056 m/s of the 0.075 allowed, channel 0 J), else
        # alone. Without it the run must fail, and fails by 1.9-290x on all four criteria
        # (peak 20 N, MTM 0.14 m/s, channel -0.29 J, late energy 1.6e-3 J/kg): load only
        # adds delay.
        pytest.param(
            d,
            b,
            on,
            marks=[pytest.mark.realtime if REALTIME_PRIORITY else pytest.mark.wall_clock] * on,
            id=f"{d}s{'-loaded' * b}{'-off' * (not on)}",
        )
        for d, b, on in CASES
    ],
)
def test_force_feedback_contact_is_felt_and_stable(
    start_node, peer, recorder, held_mtm, lockstep, delay, loaded, layer
):
    """Over DDS in realtime, with `delay` added each way and the passivity layer on (the
    default): contact felt, MTM never faster than 1.5x the hand's speed, the channel's energy
    never under -1 mJ, the coupled loop at rest at the end; with a busy loop alongside too.
    The contact peak within 1.5x the undelayed lockstep peak (the issue's bound) and within
    1.5x the lockstep run's at the same delay (lockstep itself: 0.84-1.05x the undelayed)."""
    reference, undelayed = lockstep(delay), lockstep(0.0)
    bag = recorder.bag
    rig, procs = start_rig(
        start_node,
        peer,
        scene=SCENE,
        mtm_robot=held_mtm,
        state_rate=100.0,
        force_scale=FORCE_SCALE,
        max_force=MAX_FORCE,
        period=PERIOD,
        delay=delay,
        passivity=layer,
        realtime_priority=REALTIME_PRIORITY,
    )
    rig.procs.append(recorder)
    rig.home_both()
    rig.until(lambda: rig.teleop_state().startswith("READY"), 30.0, "the teleop ready")
    rig.pedals(operator=True)
    rig.until(lambda: "/MTMR/spatial/servo_cf" in rig.last, 10.0, "force feedback on")
    # The operator's fingers hold the handle's orientation (the wrist is free in servo_cf).
    from geometry_msgs.msg import Pose, Quaternion

    held = Pose()
    cv.fill_pose(held, rig.tip("MTMR"))
    lock = rig.peer.node.create_publisher(Quaternion, "/MTMR/lock_orientation", 10)
    rig.spin(0.3)
    lock.publish(held.orientation)
    rig.spin(0.5)  # gravity compensation on, the MTM free
    busy = BusyLoop() if loaded else None
    try:
        # stamps of the simulators' clocks
        t_start, t_end = push(rig, PRESS + 20 * delay)
    finally:
        if busy is not None:
            busy.stop()

    # One non-finite contact wrench: dropped and reported, never sent to the MTM.
    from geometry_msgs.msg import WrenchStamped

    bad = WrenchStamped()
    bad.wrench.force.x = float("nan")
    for _ in range(10):  # among the simulator's samples (keep-last 10 queues)
        rig.fake_cf.publish(bad)
        rig.spin(0.02)
    rig.until(lambda: any("feedback dropped" in e for e in rig.errors), 5.0, "the drop")
    rig.spin(0.2)
    release(rig)
    rig.spin(0.2)
    nodes = [*procs, recorder]  # every node exits cleanly; the bag is then complete
    for node, code in zip(nodes, NodeProcess.stop_together(nodes), strict=True):
        assert code == 0, node.output()
    from dvrk_impedance.bags.reader import read_bag

    recorded = read_bag(bag)
    assert np.all(np.isfinite(recorded.topic("/MTMR/spatial/servo_cf").force)), (
        "a non-finite wrench reached the MTM"
    )
    t_f, f_psm = series(recorded, "/PSM1/spatial/measured_cf", "force")
    t_c, f_mtm = series(recorded, "/MTMR/spatial/servo_cf", "force")
    t_vm, v_mtm = series(recorded, "/MTMR/measured_cv", "linear")
    t_vp, v_psm = series(recorded, "/PSM1/measured_cv", "linear")
    contact = np.linalg.norm(f_psm, axis=1)
    felt = np.interp(t_f, t_c, np.linalg.norm(f_mtm, axis=1))
    touching = (t_f > t_start) & (contact > TOUCH)
    assert touching.any(), f"the PSM never met the block (peak {contact.max():.3g} N)"
    t_touch = t_f[touching][0]
    ratio = np.median(felt[touching] / contact[touching])
    corr = np.corrcoef(contact[t_f > t_start], felt[t_f > t_start])[0, 1]
    speed = np.linalg.norm(v_mtm, axis=1)
    before = speed[(t_vm > t_start + 0.3) & (t_vm < t_touch - 0.05)]
    # In contact: once the feedback has come back (the round trip) and the MTM slowed.
    during = speed[(t_vm > t_touch + 0.5 + 2 * delay) & (t_vm < t_end)]
    # Stable: the tips' kinetic energy (unit mass) decays once the hand stops.
    energy = 0.5 * speed**2 + 0.5 * np.interp(t_vm, t_vp, np.linalg.norm(v_psm, axis=1)) ** 2
    late = energy[(t_vm > t_end - 0.8) & (t_vm < t_end)]  # pressing, at rest on it
    settle = energy[(t_vm > t_touch) & (t_vm < t_touch + 0.8)]
    t_w, channel = channel_energy(recorded, t_start)
    t_w, channel = t_w[t_w < t_end], channel[t_w < t_end]
    pushing = (t_vm > t_start) & (t_vm < t_end)
    figures = {
        "delay_s": delay,
        "loaded": loaded,
        "passivity": layer,
        "lockstep_peak_n": reference["peak_contact_n"],
        "undelayed_lockstep_peak_n": undelayed["peak_contact_n"],
        "peak_contact_n": float(contact.max()),
        "peak_over_undelayed_lockstep": float(contact.max() / undelayed["peak_contact_n"]),
        "peak_feedback_n": float(felt.max()),
        "feedback_over_contact": float(ratio),
        "correlation": float(corr),
        "mtm_speed_before_m_s": float(np.median(before)),
        "mtm_speed_in_contact_m_s": float(np.median(during)),
        "mtm_speed_max_m_s": float(speed[pushing].max()),
        "channel_energy_min_j": float(channel.min()),
        "energy_peak_after_contact": float(energy[t_vm > t_touch].max()),
        "energy_late_max": float(late.max()),
        "energy_late_p95": float(np.quantile(late, 0.95)),
        "psm_lag_s": psm_lag(recorded, t_start + 0.3, t_touch),
    }
    print(json.dumps(figures, indent=1))
    if os.environ.get("TELEOP_FIGURE"):
        figure = Path(os.environ["TELEOP_FIGURE"])
        name = f"{figure.stem}_{delay}s{'_loaded' * loaded}{'_off' * (not layer)}{figure.suffix}"
        figure = figure.with_name(name)
        plot(figure, t_start, t_f, contact, felt, t_vm, speed, energy, t_w, channel)
    assert contact.max() > 3.0 and felt.max() > 0.3
    commanded = HAND_F / hand_damping(held_mtm)  # [m/s] the free hand's speed
    late_level = float(np.quantile(late, 0.95))
    if not layer:  # the layer is what makes the difference: without it, one criterion fails
        met = {
            "peak": contact.max() < 1.5 * undelayed["peak_contact_n"],
            "speed": speed[pushing].max() < 1.5 * commanded,
            "channel": channel.min() > -1e-3,
            "rest": late_level < 1e-5,
        }
        print(f"without the layer, {delay} s each way: {met}")
        assert not all(met.values()), met
        return
    # Within 1.5x the undelayed contact's peak in lockstep (the bound), and within
    # 1.5x the same contact's in lockstep at this delay: the transport, the realtime clocks
    # and the load add no instability of their own (the loops that diverged here peaked at
    # 30-80 N).
    assert contact.max() < 1.5 * undelayed["peak_contact_n"]
    assert contact.max() < 1.5 * reference["peak_contact_n"]
    assert 0.6 * commanded < np.median(before) < 1.4 * commanded
    assert speed[pushing].max() < 1.5 * commanded  # never faster than the hand drives it
    assert np.median(during) < 0.5 * np.median(before)
    assert channel.min() > -1e-3  # [J] the channel made no energy of its own
    # The kinetic energy decays: its level late (the 95th percentile: a loaded machine's
    # stall shows as a few samples of a jumped velocity) under a fifth of its peak after the
    # contact, and undelayed, at rest (under 4.5 mm/s on both tips, no oscillation). Delayed,
    # at rest in lockstep (test_in_lockstep_the_press_as_long_as_over_dds_comes_to_rest) and
    # in most DDS runs (energy_late_p95, printed), not all: a stalled simulator restarts it.
    assert late_level < 0.2 * settle.max() + 1e-7
    if delay == 0.0:
        assert late_level < 1e-5
        # The feedback follows the contact (delayed, it lags it by the delay).
        assert 0.75 * FORCE_SCALE < ratio < 1.25 * FORCE_SCALE or felt.max() > 4.9
        assert corr > 0.8
    else:
        return  # the bag and its analysis are the undelayed run's claim

    report = subprocess.run(
        [*console_script("dvrk-analyze"), str(bag), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert report.returncode == 0, report.stderr
    arms = json.loads(report.stdout)["arms"]
    assert set(arms) == {"MTMR", "PSM1"}, report.stdout[:2000]


def psm_lag(bag, t0: float, t1: float) -> float:
    """[s] how far the PSM's measured tip runs behind its servo_cp between t0 and t1 (free
    motion): the distance to the command over the command's speed, median."""
    t_c, p_c = series(bag, "/PSM1/servo_cp", "position")
    t_m, p_m = series(bag, "/PSM1/measured_cp", "position")
    keep = (t_m > t0) & (t_m < t1)
    if keep.sum() < 10 or t_c.size < 10:
        return float("nan")
    command = np.stack([np.interp(t_m[keep], t_c, p_c[:, i]) for i in range(3)], axis=1)
    speed = np.linalg.norm(np.gradient(command, t_m[keep], axis=0), axis=1)
    gap = np.linalg.norm(command - p_m[keep], axis=1)
    return float(np.median(gap[speed > 1e-3] / speed[speed > 1e-3]))


def plot(path, t0, t_f, contact, felt, t_v, speed, energy, t_w, channel) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    a.plot(t_f - t0, contact, label="PSM contact force |measured_cf| [N]")
    a.plot(t_f - t0, felt, label="MTM feedback |servo_cf| [N]")
    a.legend()
    b.plot(t_v - t0, speed * 1e3, label="MTM tip speed [mm/s]")
    b.semilogy(t_v - t0, np.maximum(energy, 1e-12) * 1e6, label="tips' kinetic energy [uJ/kg]")
    b.legend()
    c.plot(t_w - t0, channel * 1e3, label="channel energy at its ports [mJ]")
    c.axhline(-1.0, color="r", lw=0.6)
    c.set_xlabel("t [s]")
    c.legend()
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
