"""Target generators: continuity, derivatives, extents, loops and speeds."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from dvrk_impedance.control.targets import CartesianTarget
from dvrk_impedance.control.trajectory import Circle, Hold, Line, SmoothProfile


def start_pose():
    oM = np.eye(4)
    oM[:3, :3] = pin.exp3(np.array([0.3, -0.2, 0.5]))
    oM[:3, 3] = [0.4, -0.1, 0.6]
    return oM


def sample(traj, dt=1e-3, margin=0.05):
    """Times and stacked p (N,3), v (N,6), a (N,6), R (N,3,3) from t = -margin to the end."""
    ts = np.arange(-margin, traj.duration + margin, dt)
    tg = [traj(t) for t in ts]
    assert all(isinstance(x, CartesianTarget) for x in tg)
    p = np.array([x.oMd[:3, 3] for x in tg])
    v = np.array([x.v_d for x in tg])
    a = np.array([x.a_d for x in tg])
    R = np.array([x.oMd[:3, :3] for x in tg])
    return ts, p, v, a, R


def line():
    return Line(start_pose(), direction=[1.0, 1.0, 0.0], extent=0.05, speed=0.04, loops=3)


def circle():
    return Circle.through(start_pose(), radius=0.03, normal=[0, 0, 1], speed=0.05, loops=2)


TRAJS = {"line": line, "circle": circle}


@pytest.mark.parametrize("kind", TRAJS)
def test_pose_and_velocity_continuous(kind):
    traj = TRAJS[kind]()
    dt = 5e-4
    _, p, v, a, R = sample(traj, dt)
    v_max = np.max(np.linalg.norm(v[:, :3], axis=1))
    a_max = np.max(np.linalg.norm(a[:, :3], axis=1))
    # Steps bounded by the derivative bound times dt: no jumps anywhere, also at leg ends.
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) <= v_max * dt * 1.001
    assert np.max(np.linalg.norm(np.diff(v[:, :3], axis=0), axis=1)) <= a_max * dt * 1.001
    assert a_max < 1.0  # bounded acceleration (0.5 m/s^2 ramps, + v^2/r on the circle)
    # Orientation held; angular parts zero; starts and ends at rest at the start pose.
    np.testing.assert_allclose(R, np.broadcast_to(start_pose()[:3, :3], R.shape), atol=1e-15)
    assert not np.any(v[:, 3:]) and not np.any(a[:, 3:])
    np.testing.assert_allclose(p[0], start_pose()[:3, 3], atol=1e-12)
    np.testing.assert_allclose(p[-1], start_pose()[:3, 3], atol=1e-9)
    assert np.all(v[[0, -1]] == 0.0)


@pytest.mark.parametrize("kind", TRAJS)
def test_derivatives_match_finite_differences(kind):
    traj = TRAJS[kind]()
    h = 1e-5
    for t in np.linspace(0.0, traj.duration, 397):
        lo, mid, hi = traj(t - h), traj(t), traj(t + h)
        v_fd = (hi.oMd[:3, 3] - lo.oMd[:3, 3]) / (2 * h)
        a_fd = (hi.v_d[:3] - lo.v_d[:3]) / (2 * h)
        np.testing.assert_allclose(mid.v_d[:3], v_fd, atol=1e-6)
        if 0.0 < t < traj.duration:  # a_d is one-sided at the very ends
            np.testing.assert_allclose(mid.a_d[:3], a_fd, atol=5e-3)


def test_line_reaches_extent_and_returns_each_loop():
    traj = line()
    d = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    ts, p, v, _, _ = sample(traj, 1e-3)
    s = (p - start_pose()[:3, 3]) @ d
    np.testing.assert_allclose(p - start_pose()[:3, 3], np.outer(s, d), atol=1e-12)  # on the line
    assert np.min(s) > -1e-12 and np.max(s) == pytest.approx(0.05, abs=1e-12)
    far = np.flatnonzero(np.diff((s > 0.05 - 1e-6).astype(int)) == 1)
    home = np.flatnonzero(np.diff((s < 1e-6).astype(int)) == 1)
    assert len(far) == 3 and len(home) == 3  # 3 out-and-back loops
    assert traj.duration == pytest.approx(6 * traj.leg_duration)


@pytest.mark.parametrize("kind", TRAJS)
def test_cruise_speed_matches(kind):
    traj = TRAJS[kind]()
    _, _, v, _, _ = sample(traj, 1e-3)
    speed = np.linalg.norm(v[:, :3], axis=1)
    assert np.max(speed) == pytest.approx(traj.speed, rel=1e-12)
    cruising = np.isclose(speed, traj.speed, rtol=1e-9)
    assert cruising.mean() > 0.5  # most of the move is at the commanded speed


def test_circle_geometry_and_loops():
    traj = Circle(
        centre=[0.1, 0.2, 0.3], radius=0.04, normal=[0, 1, 1], speed=0.06, loops=2,
        start_direction=[1, 0, 0],
    )  # fmt: skip
    ts, p, v, a, _ = sample(traj, 5e-4)
    r = p - traj.centre
    n = np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 0.04, rtol=1e-12)
    np.testing.assert_allclose(r @ n, 0.0, atol=1e-15)
    np.testing.assert_allclose(r[0], [0.04, 0, 0], atol=1e-15)
    # Total angle swept: 2 turns, counter-clockwise about the normal.
    ang = np.unwrap(np.arctan2(r @ traj.w, r @ traj.u))
    assert ang[-1] - ang[0] == pytest.approx(4 * math.pi, abs=1e-9)
    assert np.all(np.diff(ang) >= -1e-12)
    # Centripetal acceleration at cruise: v^2 / r toward the centre.
    k = int(np.argmin(np.abs(ts - traj.duration / 2)))
    np.testing.assert_allclose(a[k, :3], -(0.06**2 / 0.04) * r[k] / 0.04, rtol=1e-9)
    assert traj.duration > 2 * 2 * math.pi * 0.04 / 0.06


def test_short_move_bounded_acceleration():
    """Too short to reach the speed: no cruise, peak speed lowered, accel still bounded."""
    prof = SmoothProfile(length=0.002, speed=0.1, accel=0.5)
    ts = np.linspace(0, prof.duration, 2001)
    s, sd, sdd = np.array([prof(t) for t in ts]).T
    assert prof.peak_speed < 0.1 and np.max(sd) == pytest.approx(prof.peak_speed)
    assert np.max(np.abs(sdd)) <= 0.5 * (1 + 1e-9)
    assert s[-1] == pytest.approx(0.002) and sd[-1] == pytest.approx(0.0, abs=1e-15)
    long = SmoothProfile(length=1.0, speed=0.1, accel=0.5)
    assert np.max(np.abs([long(t)[2] for t in np.linspace(0, long.duration, 5001)])) <= 0.5


def test_hold_and_validation():
    hold = Hold(start_pose(), duration=2.0)
    assert hold.duration == 2.0
    for t in (-1.0, 0.0, 1.0, 5.0):
        tg = hold(t)
        np.testing.assert_array_equal(tg.oMd, start_pose())
        assert not tg.v_d.any() and not tg.a_d.any()
    assert math.isinf(Hold(start_pose()).duration)
    with pytest.raises(ValueError, match="speed"):
        Line(start_pose(), [1, 0, 0], 0.05, -0.01)
    with pytest.raises(ValueError, match="direction"):
        Line(start_pose(), [0, 0, 0], 0.05, 0.01)
    with pytest.raises(ValueError, match="loops"):
        Line(start_pose(), [1, 0, 0], 0.05, 0.01, loops=1.5)
    with pytest.raises(ValueError, match="radius"):
        Circle([0, 0, 0], float("nan"), [0, 0, 1], 0.01)
    with pytest.raises(ValueError, match="start_direction"):
        Circle([0, 0, 0], 0.1, [0, 0, 1], 0.01, start_direction=[0, 0, 2])
