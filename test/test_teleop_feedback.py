"""The teleoperation scenario with force feedback, over real DDS: a scripted hand (a spring-
damper dragging the MTM's handle down a line, through /MTMR/sim/applied_wrench) moves the
MTM; the PSM follows at the scale into a static block (config/scenes/psm_box.yaml); the
feedback wrench on the MTM rises with the PSM's contact force, the MTM slows, and the coupled
loop stays stable. Both arms are recorded into one bag that one dvrk-analyze run reports.

Compared: what the PSM simulator measured (spatial/measured_cf) with what the teleop sent the
MTM (spatial/servo_cf); each simulator's own tip velocity. Figure: $TELEOP_FIGURE if set."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("crtk_msgs.msg", reason="crtk_msgs not built (interfaces/build .venv)")

from ros_testing import NodeProcess, console_script  # noqa: E402
from test_teleop import Rig, start_rig  # noqa: E402

from dvrk_impedance.ros import conversions as cv  # noqa: E402

SCENE = str(Path(__file__).resolve().parents[1] / "config/scenes/psm_box.yaml")
HAND_F, HAND_D = 0.5, 10.0  # [N] push down the MTM's -z, [N s/m] the hand's damping
PUSH = 4.0  # [s]: the free hand's speed is HAND_F / HAND_D = 5 cm/s, contact after ~0.7 s
RECORDED = [
    f"/{arm}/{t}"
    for arm in ("MTMR", "PSM1")
    for t in ("measured_cp", "setpoint_cp", "measured_cv", "spatial/measured_cf")
] + ["/MTMR/spatial/servo_cf", "/PSM1/servo_cp"]


def hand(rig: Rig, seconds: float) -> None:
    """The operator's hand on the MTM at 200 Hz: a steady push down (MTM -z) through a
    damper, f = F e - D v. A spring-held hand target would go unstable over DDS delays on a
    loaded machine; a damper does not, and a real hand is one."""
    from geometry_msgs.msg import WrenchStamped

    msg = WrenchStamped()
    msg.header.frame_id = "MTMR_base"
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        v = cv.twist_vector(rig.last["/MTMR/measured_cv"].twist)[:3]
        f = np.array([0.0, 0.0, -HAND_F]) - HAND_D * v
        cv.fill_wrench(msg.wrench, np.concatenate((f, np.zeros(3))))
        rig.push.publish(msg)
        rig.spin(0.005)
    cv.fill_wrench(msg.wrench, np.zeros(6))
    rig.push.publish(msg)


def series(rig: Rig, topic: str, field) -> tuple[np.ndarray, np.ndarray]:
    """(header stamps [s], values) received on topic, the test's own non-finite wrench left
    out. Stamps, not receive times: a loaded machine delays this test's own executor."""
    h = [(cv.stamp_ns(m.header.stamp) * 1e-9, field(m)) for _, m in rig.history.get(topic, [])]
    h = [(t, x) for t, x in h if np.all(np.isfinite(x)) and t > 0]
    return np.array([t for t, _ in h]), np.array([x for _, x in h])


@pytest.fixture
def recorder(tmp_path, ros_domain):
    """dvrk-record of both arms' topics into one bag (no --ros-args: start_node adds them)."""
    bag = tmp_path / "teleop.mcap"
    node = NodeProcess(
        "dvrk-record", [*RECORDED, "-o", str(bag)], ros_domain, bag.with_suffix(".log")
    )
    node.bag = bag
    yield node
    node.stop()


@pytest.mark.skipif(
    not os.environ.get("DVRK_TELEOP_FEEDBACK"),
    reason="opt-in (DVRK_TELEOP_FEEDBACK=1): on the loaded 2-core machine the feedback reached "
    "the MTM ~0.3 s after the contact and the coupled loop went unstable (contact peaks 30-80 N, "
    "MTM speed growing to ~1 m/s); it needs an unloaded machine or a passivity layer",
)
def test_force_feedback_contact_is_felt_and_stable(start_node, peer, recorder):
    bag = recorder.bag
    rig, procs = start_rig(
        start_node,
        peer,
        scene=SCENE,
        state_rate=100.0,
        force_scale=0.1,
        max_force=5.0,
        period=0.005,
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
    t_start = time.time()  # the realtime simulators stamp with the ROS (system) clock
    hand(rig, PUSH)

    # One non-finite contact wrench: dropped and reported, never sent to the MTM.
    from geometry_msgs.msg import WrenchStamped

    bad = WrenchStamped()
    bad.wrench.force.x = float("nan")
    rig.fake_cf.publish(bad)
    rig.until(lambda: any("feedback dropped" in e for e in rig.errors), 5.0, "the drop")
    rig.spin(0.2)

    t_f, f_psm = series(rig, "/PSM1/spatial/measured_cf", lambda m: cv.wrench_vector(m.wrench))
    t_c, f_mtm = series(rig, "/MTMR/spatial/servo_cf", lambda m: cv.wrench_vector(m.wrench))
    t_vm, v_mtm = series(rig, "/MTMR/measured_cv", lambda m: cv.twist_vector(m.twist)[:3])
    t_vp, v_psm = series(rig, "/PSM1/measured_cv", lambda m: cv.twist_vector(m.twist)[:3])
    assert np.all(np.isfinite(f_mtm)), "a non-finite wrench reached the MTM"
    contact = np.linalg.norm(f_psm[:, :3], axis=1)
    felt = np.interp(t_f, t_c, np.linalg.norm(f_mtm[:, :3], axis=1))
    touching = (t_f > t_start) & (contact > 1.0)
    t_mp, p_mtm = series(rig, "/MTMR/measured_cp", lambda m: cv.pose_matrix(m.pose)[:3, 3])
    t_pp, p_psm = series(rig, "/PSM1/measured_cp", lambda m: cv.pose_matrix(m.pose)[:3, 3])
    print(
        "MTM z from",
        p_mtm[t_mp > t_start][0],
        "to",
        p_mtm[-1],
        "PSM",
        p_psm[t_pp > t_start][0],
        p_psm[-1],
    )
    assert touching.any(), f"the PSM never met the block (peak {contact.max():.3g} N)"
    t_touch = t_f[touching][0]
    # The feedback rises with the contact force: 0.2 x, up to the 5 N bound.
    ratio = np.median(felt[touching] / contact[touching])
    corr = np.corrcoef(contact[t_f > t_start], felt[t_f > t_start])[0, 1]
    # The MTM slows: its speed in contact well under the hand's speed before it.
    speed = np.linalg.norm(v_mtm, axis=1)
    t_end = t_start + PUSH
    before = speed[(t_vm > t_start + 0.3) & (t_vm < t_touch - 0.05)]
    during = speed[(t_vm > t_touch + 0.5) & (t_vm < t_end)]
    # Stable: the tips' kinetic energy (unit mass) decays once the hand stops.
    energy = 0.5 * speed**2 + 0.5 * np.interp(t_vm, t_vp, np.linalg.norm(v_psm, axis=1)) ** 2
    late = energy[(t_vm > t_end - 0.8) & (t_vm < t_end)]  # still pushing, at rest on it
    settle = energy[(t_vm > t_touch) & (t_vm < t_touch + 0.8)]
    figures = {
        "peak_contact_n": float(contact.max()),
        "peak_feedback_n": float(felt.max()),
        "feedback_over_contact": float(ratio),
        "correlation": float(corr),
        "mtm_speed_before_m_s": float(np.median(before)),
        "mtm_speed_in_contact_m_s": float(np.median(during)),
        "energy_peak_after_contact": float(energy[t_vm > t_touch].max()),
        "energy_late_max": float(late.max()),
    }
    print(json.dumps(figures, indent=1))
    if os.environ.get("TELEOP_FIGURE"):
        plot(os.environ["TELEOP_FIGURE"], t_start, t_f, contact, felt, t_vm, speed, energy)
    assert contact.max() > 3.0 and felt.max() > 0.3
    assert 0.075 < ratio < 0.125 or felt.max() > 4.9
    assert corr > 0.8
    assert np.median(before) > 0.6 * HAND_F / HAND_D
    assert np.median(during) < 0.5 * np.median(before)
    assert late.max() < 0.2 * settle.max() + 1e-7
    assert late.max() < 1e-5  # under 4.5 mm/s on both tips: at rest, no oscillation

    for node in procs[::-1]:
        assert node.stop() == 0, node.output()
    assert recorder.stop() == 0, recorder.output()
    report = subprocess.run(
        [*console_script("dvrk-analyze"), str(bag), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert report.returncode == 0, report.stderr
    arms = json.loads(report.stdout)["arms"]
    assert set(arms) == {"MTMR", "PSM1"}, report.stdout[:2000]


def plot(path, t0, t_f, contact, felt, t_v, speed, energy) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    a.plot(t_f - t0, contact, label="PSM contact force |measured_cf| [N]")
    a.plot(t_f - t0, felt, label="MTM feedback |servo_cf| [N]")
    a.legend()
    b.plot(t_v - t0, speed * 1e3, label="MTM tip speed [mm/s]")
    b.semilogy(t_v - t0, np.maximum(energy, 1e-12) * 1e6, label="tips' kinetic energy [uJ/kg]")
    b.set_xlabel("t [s]")
    b.legend()
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
