"""The teleop's pure core: registration, scaling, clutch, alignment, readiness, stale streams
and the force feedback mapping, driven with poses as the arms would report them."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dvrk_impedance.teleop import (
    DVRK_REGISTRATION,
    NonFinite,
    Settings,
    Teleop,
    TeleopState,
    feedback_wrench,
    jaw_command,
    jaw_from_gripper,
    registration_matrix,
)
from dvrk_impedance.teleop.core import ALIGN_SETTLE


def pose(p, R=None) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    T[:3, :3] = np.eye(3) if R is None else R
    return T


@pytest.fixture
def teleop():
    """A pair with both arms ENABLED and homed, fresh poses, the MTM aligned with the PSM."""
    t = Teleop(Settings())
    R_reg = t.s.registration
    R_psm = pin.rpy.rpyToMatrix(0.3, -0.2, 0.1)
    for arm in (t.mtm, t.psm):
        arm.state, arm.is_homed = "ENABLED", True
    t.psm.pose = pose([0.01, 0.02, -0.12], R_psm)
    t.mtm.pose = pose([0.1, -0.3, -0.1], R_reg.T @ R_psm)  # aligned
    t.insertion = 0.12
    t.now = 0.0
    return t


def tick(t: Teleop, dt: float = 0.002):
    t.now += dt
    t.mtm.pose_time = t.psm.pose_time = t.now
    return t.update(t.now)


def test_default_registration_is_the_dvrk_half_turn_and_bad_ones_are_refused():
    R = registration_matrix(np.ravel(DVRK_REGISTRATION))
    assert np.allclose(R @ [1, 0, 0], [-1, 0, 0]) and np.allclose(R @ [0, 0, 1], [0, 0, 1])
    with pytest.raises(ValueError, match="9 finite"):
        registration_matrix([1, 0, 0])
    with pytest.raises(ValueError, match="not a rotation"):
        registration_matrix(np.diag([1.0, 1.0, -1.0]).ravel())
    with pytest.raises(ValueError, match="scale"):
        Teleop(Settings(scale=-0.2))


def test_follows_increments_scaled_through_the_registration(teleop):
    t = teleop
    assert tick(t).changed and t.state is TeleopState.READY
    t.operator_present = True
    tick(t)
    assert t.state is TeleopState.FOLLOWING
    p_mtm0, p_psm0 = t.mtm.pose[:3, 3].copy(), t.psm.pose[:3, 3].copy()
    d = np.array([0.05, -0.02, 0.01])
    t.mtm.pose = pose(p_mtm0 + d, t.mtm.pose[:3, :3])
    cmd = tick(t)
    expected = p_psm0 + 0.2 * (t.s.registration @ d)
    assert np.allclose(cmd.psm_servo_cp[:3, 3], expected, atol=1e-12)
    # Orientation absolute: an MTM wrist turn is the PSM's turn, in PSM base axes.
    turn = pin.rpy.rpyToMatrix(0.0, 0.0, 0.4)
    t.mtm.pose[:3, :3] = turn @ t.mtm.pose[:3, :3]
    R_cmd = tick(t).psm_servo_cp[:3, :3]
    R_expected = t.s.registration @ turn @ t.s.registration.T @ t.psm.pose[:3, :3]
    assert np.linalg.norm(pin.log3(R_cmd.T @ R_expected)) < 1e-9


def test_clutch_freezes_the_psm_and_reanchors_on_release(teleop):
    t = teleop
    t.operator_present = True
    tick(t), tick(t)
    p0 = t.mtm.pose[:3, 3].copy()
    t.mtm.pose[:3, 3] = p0 + [0.01, 0, 0]
    before = tick(t).psm_servo_cp.copy()
    t.clutch = True
    assert tick(t).psm_servo_cp is None and t.state is TeleopState.CLUTCHED
    t.mtm.pose[:3, 3] = p0 + [0.09, 0.03, 0]  # repositioned while clutched
    assert tick(t).psm_servo_cp is None
    t.clutch = False
    after = tick(t).psm_servo_cp
    assert t.state is TeleopState.FOLLOWING
    assert np.allclose(after[:3, 3], before[:3, 3], atol=1e-12)  # no jump
    t.mtm.pose[:3, 3] += [0.0, 0.0, 0.02]
    assert np.allclose(tick(t).psm_servo_cp[:3, 3], before[:3, 3] + [0, 0, 0.004])


def test_waits_for_arms_insertion_and_alignment_saying_why(teleop):
    t = teleop
    t.psm.state = "DISABLED"
    tick(t)
    assert t.state is TeleopState.WAITING and "PSM1 is DISABLED" in t.reason
    t.psm.state, t.mtm.is_homed = "ENABLED", False
    tick(t)
    assert "MTMR is not homed" in t.reason
    t.mtm.is_homed, t.insertion = True, 0.02
    tick(t)
    assert "not inserted past the remote centre" in t.reason and "0.0200" in t.reason
    t.insertion = 0.12
    R_psm = t.psm.pose[:3, :3]
    t.mtm.pose[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.3, 0.0) @ t.mtm.pose[:3, :3]  # 17 deg off
    cmd = tick(t)
    assert t.state is TeleopState.ALIGNING and "17.2 deg" in t.reason
    goal = cmd.mtm_align  # the MTM where it is, turned onto the PSM's orientation
    assert np.allclose(goal[:3, 3], t.mtm.pose[:3, 3])
    assert np.allclose(t.s.registration @ goal[:3, :3], R_psm)
    t.operator_present = True
    assert tick(t).mtm_align is None and t.state is TeleopState.ALIGNING  # sent once
    # Within the tolerance mid-turn (the move still running) is not aligned yet: the rest of
    # the turn would exceed an offset taken there.
    t.mtm.is_busy = True
    t.mtm.pose = goal.copy()
    t.mtm.pose[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.06, 0.0) @ goal[:3, :3]  # 3.4 deg short
    for _ in range(int(2 * ALIGN_SETTLE / 0.002)):
        assert tick(t).mtm_align is None and t.state is TeleopState.ALIGNING
    t.mtm.is_busy = False
    t.mtm.pose = goal
    tick(t)
    assert t.state is TeleopState.READY
    assert t.orientation_error() < 1e-9  # the offset absorbed nothing of the turn
    tick(t)
    assert t.state is TeleopState.FOLLOWING


def test_alignment_move_ended_short_is_sent_again_from_where_it_stopped(teleop):
    t = teleop
    t.mtm.pose[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.3, 0.0) @ t.mtm.pose[:3, :3]
    first = tick(t).mtm_align
    assert first is not None
    short = first.copy()
    short[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.15, 0.0) @ first[:3, :3]  # 8.6 deg short
    t.mtm.pose = short
    while t.now < ALIGN_SETTLE:
        assert tick(t).mtm_align is None
    judged = tick(t)
    assert "ended short" in t.reason and judged.mtm_align is None
    again = tick(t).mtm_align
    assert again is not None and np.allclose(again[:3, :3], first[:3, :3])


def test_stale_stream_stops_the_psm_and_says_which(teleop):
    t = teleop
    t.operator_present = True
    tick(t), tick(t)
    t.now += 0.05
    t.psm.pose_time = t.now  # the MTM falls silent
    cmd = t.update(t.now + 0.3)  # stale_timeout 0.25 s
    assert cmd.psm_hold and cmd.psm_servo_cp is None and t.state is TeleopState.STALE
    assert "MTMR measured_cp stale" in t.reason
    assert not t.update(t.now + 0.4).psm_hold  # once
    tick(t)  # fresh again: re-aligned and re-anchored, no jump
    assert t.state is TeleopState.READY


def test_feedback_rotates_scales_bounds_and_drops_non_finite():
    R = registration_matrix(np.ravel(DVRK_REGISTRATION))
    w = feedback_wrench([1.0, 2.0, -3.0, 0.1, 0.1, 0.1], R, scale=0.5, max_force=10.0)
    assert np.allclose(w, [-0.5, -1.0, -1.5, 0, 0, 0])
    w = feedback_wrench([30.0, 0, 40.0, 0, 0, 0], R, scale=1.0, max_force=5.0)
    assert np.allclose(w[:3], [-3.0, 0.0, 4.0])
    with pytest.raises(NonFinite, match="non-finite"):
        feedback_wrench([np.nan, 0, 0, 0, 0, 0], R, scale=1.0, max_force=5.0)
    assert jaw_from_gripper(1.5, jaw_limits=(-0.35, 1.2)) == 1.2


def test_jaw_command_is_rate_bounded_and_never_leads_the_measured_jaw_too_far():
    limits, step, lead = (0.0, 1.0), 0.004, 0.15
    # A jaw that follows its command: the command ramps to the gripper at `step` a period.
    cmd, n = 0.0, 0
    while cmd != 0.5 and n < 1000:  # bounded: a command that never arrives fails, not hangs
        cmd = jaw_command(cmd, 0.5, cmd, jaw_limits=limits, max_step=step, max_lead=lead)
        n += 1
    assert n == 125
    # A jaw that does not move (a stalled PSM): the command stops `lead` ahead of it, and
    # goes on once the jaw does.
    cmd = 0.0
    for _ in range(200):
        cmd = jaw_command(cmd, 0.5, 0.1, jaw_limits=limits, max_step=step, max_lead=lead)
    assert abs(cmd - 0.25) < 1e-12
    assert jaw_command(cmd, 0.5, 0.2, jaw_limits=limits, max_step=step, max_lead=lead) > cmd
    # Past the jaw's limits the gripper's angle is held at them.
    assert jaw_command(0.998, 1.5, 0.998, jaw_limits=limits, max_step=step, max_lead=lead) == 1.0
