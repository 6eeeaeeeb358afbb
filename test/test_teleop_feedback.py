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

from ros_testing import console_script  # noqa: E402
from test_teleop import Rig, start_rig  # noqa: E402

from dvrk_impedance.ros import conversions as cv  # noqa: E402

SCENE = str(Path(__file__).resolve().parents[1] / "config/scenes/psm_box.yaml")
HAND_K, HAND_D = 100.0, 8.0  # [N/m], [N s/m] the scripted hand's grip
SPEED, TRAVEL, HOLD = 0.04, 0.08, 2.5  # [m/s], [m] down the MTM's -z, [s] held at the end
RECORDED = [
    f"/{arm}/{t}"
    for arm in ("MTMR", "PSM1")
    for t in ("measured_cp", "setpoint_cp", "measured_cv", "spatial/measured_cf")
] + ["/MTMR/spatial/servo_cf", "/PSM1/servo_cp"]


def hand(rig: Rig, seconds: float) -> list[tuple[float, float]]:
    """Drag the MTM tip toward a target moving down at SPEED for TRAVEL, then held, as a
    spring-damper at 200 Hz; returns (t, hand target z) samples."""
    from geometry_msgs.msg import WrenchStamped

    msg = WrenchStamped()
    msg.header.frame_id = "MTMR_base"
    x0 = rig.tip("MTMR")[:3, 3].copy()
    t0, out = time.monotonic(), []
    while (t := time.monotonic() - t0) < seconds:
        target = x0 + np.array([0.0, 0.0, -min(SPEED * t, TRAVEL)])
        x = rig.tip("MTMR")[:3, 3]
        v = cv.twist_vector(rig.last["/MTMR/measured_cv"].twist)[:3]
        f = HAND_K * (target - x) - HAND_D * v
        cv.fill_wrench(msg.wrench, np.concatenate((f, np.zeros(3))))
        rig.push.publish(msg)
        out.append((t0 + t, float(target[2])))
        rig.spin(0.005)
    cv.fill_wrench(msg.wrench, np.zeros(6))
    rig.push.publish(msg)
    return out


def series(rig: Rig, topic: str, field) -> tuple[np.ndarray, np.ndarray]:
    h = rig.history.get(topic, [])
    return np.array([t for t, _ in h]), np.array([field(m) for _, m in h])


def test_force_feedback_contact_is_felt_and_stable(start_node, peer, tmp_path):
    bag = tmp_path / "teleop.mcap"
    recorder = start_node("dvrk-record", *RECORDED, "-o", str(bag))
    rig, procs = start_rig(start_node, peer, scene=SCENE, force_scale=0.2, max_force=5.0)
    rig.procs.append(recorder)
    rig.home_both()
    rig.until(lambda: rig.teleop_state().startswith("READY"), 30.0, "the teleop ready")
    rig.pedals(operator=True)
    rig.until(lambda: "/MTMR/spatial/servo_cf" in rig.last, 10.0, "force feedback on")
    rig.spin(0.5)  # gravity compensation on, the MTM free
    t_start = time.monotonic()
    hand(rig, TRAVEL / SPEED + HOLD)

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
    assert touching.any(), f"the PSM never met the block (peak {contact.max():.3g} N)"
    t_touch = t_f[touching][0]
    # The feedback rises with the contact force: 0.2 x, up to the 5 N bound.
    ratio = np.median(felt[touching] / contact[touching])
    corr = np.corrcoef(contact[t_f > t_start], felt[t_f > t_start])[0, 1]
    # The MTM slows: its speed in contact well under the hand's speed before it.
    speed = np.linalg.norm(v_mtm, axis=1)
    t_end = t_start + TRAVEL / SPEED
    before = speed[(t_vm > t_start + 0.5) & (t_vm < t_touch - 0.1)]
    during = speed[(t_vm > t_touch + 0.3) & (t_vm < t_end)]
    # Stable: the tips' kinetic energy (unit mass) decays once the hand stops.
    energy = 0.5 * speed**2 + 0.5 * np.interp(t_vm, t_vp, np.linalg.norm(v_psm, axis=1)) ** 2
    late = energy[t_vm > t_end + HOLD - 0.8]
    settle = energy[(t_vm > t_end) & (t_vm < t_end + 0.8)]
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
    assert contact.max() > 3.0 and felt.max() > 0.5
    assert 0.15 < ratio < 0.25 or felt.max() > 4.9
    assert corr > 0.8
    assert np.median(before) > 0.6 * SPEED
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
