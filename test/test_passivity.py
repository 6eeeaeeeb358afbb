"""The teleoperation channel's delay and passivity layer (teleop.channel, teleop.passivity),
pure: a 1-D MTM (a mass) bounces off a wall through a delayed position-force channel.

Judged on the simulated physics, not on the layer's own observers: the mass's kinetic energy
after the bounce against before it (a passive channel cannot give back more than it got),
and the forces and damping the MTM was sent against their bounds."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from dvrk_impedance.teleop.channel import DelayLine, StampedPairs, TeleopChannel, check_delay
from dvrk_impedance.teleop.passivity import MasterPassivity

DT = 0.001  # [s]
MASS = 1.0  # [kg] the MTM's, moving along x only
K_WALL = 300.0  # [N/m] the PSM's servo against the block, seen at the MTM's scale
V0 = 0.05  # [m/s] toward the wall


def bounce(
    *, delay: float, passivity: bool, max_damping: float = 100.0, max_force: float = 5.0,
    v_late: float = 0.0, v_age: float | None = None,
):  # fmt: skip
    """The MTM coasts into the wall (at x = 0) and back; the PSM's position command is the
    MTM's (scale 1), its contact force a spring on the command's penetration (an ideal servo),
    fed back at scale 1. The channel sees the MTM's velocity v_late [s] late (over DDS), and is
    told it is v_age old (v_late unless given). Returns (speed after, forces sent (N, 3),
    damping per period)."""
    ch = TeleopChannel(
        delay=delay, passivity=passivity, max_damping=max_damping, max_force=max_force,
        power_scale=1.0,
    )  # fmt: skip
    x, v = -0.005, V0
    x_sd_last = None
    seen = deque([V0] * (round(v_late / DT) + 1), maxlen=round(v_late / DT) + 1)
    v_age = v_late if v_age is None else v_age
    f_e = np.zeros(3)
    sent, damping = [], []
    for k in range(4000):
        t = k * DT
        T = np.eye(4)
        T[0, 3] = x
        ch.send_command(t, T)
        T_psm = ch.command(t, f_e, DT)
        x_sd = -1.0 if T_psm is None else T_psm[0, 3]
        f_e = np.array([-K_WALL * max(x_sd, 0.0), 0.0, 0.0])  # the wall pushes back (-x)
        if T_psm is not None:
            if x_sd_last is not None:  # the command's motion, against the force it met
                ch.observe_psm(f_e, [x_sd - x_sd_last, 0.0, 0.0])
            x_sd_last = x_sd
        ch.send_feedback(t, f_e)
        seen.append(v)
        f = ch.feedback(t, np.array([seen[0], 0.0, 0.0]), DT, v_age=v_age)
        sent.append(f)
        damping.append(ch.mtm_end.damping)
        v += f[0] / MASS * DT  # semi-implicit Euler: itself energy-neutral on a spring
        x += v * DT
        ch.observe(f, [v * DT, 0.0, 0.0])  # the motion f made
        if x < -0.01 and v < 0:
            break
    return abs(v), np.array(sent), np.array(damping)


def test_undelayed_channel_is_a_spring_with_or_without_the_layer():
    for passivity in (False, True):
        v_after, _, _ = bounce(delay=0.0, passivity=passivity)
        assert v_after == pytest.approx(V0, rel=0.05), passivity


def test_delay_makes_the_bounce_gain_energy_and_the_layer_stops_it():
    for delay in (0.05, 0.15, 0.3):
        plain, _, _ = bounce(delay=delay, passivity=False)
        passive, forces, _ = bounce(delay=delay, passivity=True)
        print(f"delay {delay}: speed after {plain:.4f} m/s without, {passive:.4f} with the layer")
        assert plain > 1.2 * V0  # the delayed spring gave back energy it never got
        # Never more than it came in with: the observers count the work of the force on the
        # motion it made (measured 0.988..0.994 V0; counted on the velocity it answered
        # instead, v_k for a motion at v_k+1, it was 1.011 V0 at 50 ms).
        assert passive <= 1.001 * V0
        assert np.all(np.linalg.norm(forces, axis=1) <= 5.0 + 1e-9)


@pytest.mark.parametrize("delay", [0.05, 0.15])
def test_a_late_velocity_gets_no_more_than_the_channels_force(delay):
    """Over DDS the MTM's velocity is 5..50 ms old when the controller acts on it: it only
    scales the channel's force down, so told the velocity's age or not, the bounce gains
    nothing. A full damper on that late velocity (f_fb - alpha v_late, alpha free up to its
    bound) is itself an energy source: the reason it only scales."""
    for v_late in (0.02, 0.05):
        told, forces, _ = bounce(delay=delay, passivity=True, v_late=v_late)
        untold, _, _ = bounce(delay=delay, passivity=True, v_late=v_late, v_age=0.0)
        print(f"delay {delay}, velocity {v_late} s late: {told:.4f} m/s told, {untold:.4f} not")
        assert told <= 1.001 * V0 and untold <= 1.001 * V0, v_late
        assert np.all(np.linalg.norm(forces, axis=1) <= 5.0 + 1e-9)
    assert late_damper_bounce(alpha=100.0, v_late=0.05) > 1.2 * V0


def late_damper_bounce(*, alpha: float, v_late: float) -> float:
    """The free mass slowed by a damper alpha [N s/m] on its velocity v_late [s] old; its
    speed [m/s] at its largest after 1 s (it started at V0)."""
    n = round(v_late / DT) + 1
    seen, v, top = deque([V0] * n, maxlen=n), V0, 0.0
    for k in range(1000):
        seen.append(v)
        v += -alpha * seen[0] / MASS * DT
        if k > 500:
            top = max(top, abs(v))
    return top


def test_each_axis_spends_only_what_came_in_along_it():
    """Energy the PSM gave back along z (a press released) pays for no force along x: the
    MTM moving along x with the channel's force along x (putting energy out there) has that
    force scaled to what x's budget holds (none), z's force untouched; with the budget along
    x instead, x's force goes out whole."""
    end = MasterPassivity(max_damping=100.0, max_force=5.0)
    f_fb, v = np.array([1.0, 0.0, 2.0]), np.array([0.01, 0.0, 0.0])  # out along x: 10 mW
    f = end.force(f_fb, v, np.array([0.0, 0.0, 1e-3]), DT, v_age=0.01)
    assert f[0] == pytest.approx(0.0, abs=1e-12) and f[2] == pytest.approx(2.0)
    end.reset()
    f = end.force(f_fb, v, np.array([1e-3, 0.0, 0.0]), DT, v_age=0.01)
    np.testing.assert_allclose(f, f_fb)


def test_a_stalled_force_stream_credits_nothing_until_its_next_sample():
    """The PSM port: each contact force sample against the command's motion since the
    previous sample. Commands every 5 ms at 1 cm/s; force samples every 10 ms at 10 N, then
    none for 0.3 s (a stalled simulator; the PSM left the block meanwhile), then 0 N."""
    port = StampedPairs()
    ms = 1_000_000
    credited = 0.0
    for k in range(120):  # 0.6 s
        t = 5 * k * ms
        port.sent(t, [0.0, 0.0, 0.01 * t * 1e-9])
        if k % 2 == 0 and not 40 <= k < 100:  # the stream stalls from 0.2 s to 0.5 s
            port.measured(t, [0.0, 0.0, 10.0 if k < 40 else 0.0])
        credited += sum(float(f @ dp) for f, dp in port.forces())
    # 10 N on the command's 1.9 mm up to the stall, nothing for its 3.1 mm during it (a held
    # 10 N would have credited 31 mJ more: the energy that spun the MTM up over DDS).
    assert credited == pytest.approx(10.0 * 0.01 * 0.19, rel=1e-6)
    port.measured(600 * ms, [0.0, 0.0, 1.0])  # newer: counted
    port.measured(590 * ms, [0.0, 0.0, 1.0])  # older than the last counted: not again
    assert len(port.forces()) == 1


def test_the_mtm_port_counts_each_motion_under_the_force_it_had():
    port = StampedPairs()
    port.measured(0, [0.0, 0.0, 0.0])
    port.sent(5, [0.0, 0.0, 2.0])
    port.measured(10, [0.0, 0.0, 0.001])  # moved under no force yet (sent after the sample)
    port.measured(20, [0.0, 0.0, 0.003])  # under the 2 N sent at 5
    pairs = port.motions()
    work = [float(f @ dx) for f, dx in pairs]
    assert work == pytest.approx([0.0, 2.0 * 0.002])


def test_the_damper_is_bounded_and_so_is_the_force():
    _, forces, damping = bounce(delay=0.15, passivity=True, max_damping=20.0, max_force=2.0)
    assert damping.max() == pytest.approx(20.0)  # it wanted more, and got its bound
    assert np.linalg.norm(forces, axis=1).max() <= 2.0 + 1e-9
    with pytest.raises(ValueError, match="passivity_max_damping"):
        MasterPassivity(max_damping=-1.0, max_force=5.0)


def test_delay_line_delivers_at_the_delay_and_keeps_the_last():
    line = DelayLine(0.05)
    assert line.receive(0.0) is None
    for k in range(100):
        line.send(k * DT, k)
        got = line.receive(k * DT)
        assert got == (None if k < 50 else k - 50), k
    line.clear()
    assert line.receive(1.0) is None


@pytest.mark.parametrize("value", [-0.01, math.nan, math.inf, 2.5, True, "0.1"])
def test_bad_delay_is_refused_naming_it(value):
    with pytest.raises(ValueError, match="^teleop.delay: "):
        check_delay(value, "teleop.delay")
    with pytest.raises(ValueError, match="feedback_delay"):
        TeleopChannel(feedback_delay=-1.0, max_damping=1.0, max_force=1.0, power_scale=1.0)


def test_the_contact_damper_is_bounded_and_not_on_a_stale_velocity():
    """The MTM's contact damper: contact_damping on the velocity, its force at most the
    channel's (held by a stall it gives no more than the feedback could), none on a velocity
    older than MAX_VELOCITY_AGE, contact_damping at most passivity_max_damping."""
    end = MasterPassivity(max_damping=100.0, max_force=5.0, contact_damping=20.0)
    f_fb = np.array([0.0, 0.0, 1.0])
    budget = np.full(3, 1.0)  # [J] nothing for the PC to do
    f = end.force(f_fb, np.array([0.0, 0.0, -0.01]), budget, DT, v_age=0.01)
    np.testing.assert_allclose(f, [0.0, 0.0, 1.0 + 20.0 * 0.01])
    f = end.force(f_fb, np.array([0.0, 0.0, -0.2]), budget, DT, v_age=0.01)
    np.testing.assert_allclose(f, [0.0, 0.0, 2.0])  # 4 N wanted, the channel's 1 N
    f = end.force(f_fb, np.array([0.0, 0.0, -0.01]), budget, DT, v_age=0.1)
    np.testing.assert_allclose(f, f_fb)
    with pytest.raises(ValueError, match="passivity_contact_damping"):
        MasterPassivity(max_damping=10.0, max_force=5.0, contact_damping=20.0)
