"""Cartesian target generators: pure functions of time, no ROS.

Each generator is an object with ``duration`` [s] and ``__call__(t) -> CartesianTarget``
giving the desired pose oMd (4, 4), twist v_d (6,) [m/s; rad/s] and acceleration a_d (6,)
[m/s^2; rad/s^2], all in the base frame, [linear; angular]. Orientation is held constant, so
the angular parts are zero. Before t = 0 the start is held, after ``duration`` the end.

Moves start and stop at rest with a smooth speed ramp (smoothstep velocity blend: the
acceleration is continuous and bounded by ``accel``), and cruise at exactly ``speed``.
"""

from __future__ import annotations

import math

import numpy as np

from dvrk_impedance.control.targets import CartesianTarget

__all__ = ["Circle", "Hold", "Line", "SmoothProfile"]


def _positive(name, value):
    value = float(value)
    if not (value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
    return value


def _pose(oM, name="start"):
    oM = np.array(oM, dtype=float)
    if oM.shape != (4, 4) or not np.all(np.isfinite(oM)):
        raise ValueError(f"{name}: expected a finite (4, 4) homogeneous pose, got {oM!r}")
    return oM


def _unit(name, vec):
    vec = np.array(vec, dtype=float).reshape(-1)
    norm = float(np.linalg.norm(vec)) if vec.shape == (3,) else 0.0
    if not (norm > 1e-12 and math.isfinite(norm)):
        raise ValueError(f"{name}: expected a non-zero finite 3-vector, got {vec!r}")
    return vec / norm


def _loops(loops):
    if int(loops) != loops or loops < 1:
        raise ValueError(f"loops: expected an integer >= 1, got {loops!r}")
    return int(loops)


class SmoothProfile:
    """Rest-to-rest 1-D motion over ``length`` [m]: ramp up, cruise at ``speed``, ramp down.

    The ramps blend the velocity with smoothstep, v = V (3u^2 - 2u^3), u = t / T_b, so the
    acceleration 6 V u (1 - u) / T_b is continuous, zero at the ends and peaks at
    1.5 V / T_b = ``accel`` [m/s^2]. If the length is too short to reach ``speed``, the
    profile peaks at the highest speed that fits (``peak_speed``) with no cruise.
    """

    def __init__(self, length, speed, accel):
        self.length = _positive("length", length)
        speed = _positive("speed", speed)
        self.accel = _positive("accel", accel)
        # Each ramp covers V T_b / 2 with T_b = 1.5 V / accel.
        speed = min(speed, math.sqrt(self.length * self.accel / 1.5))
        self.peak_speed = speed
        self.t_blend = 1.5 * speed / self.accel
        self.t_cruise = (self.length - speed * self.t_blend) / speed
        self.duration = 2.0 * self.t_blend + max(self.t_cruise, 0.0)

    def _ramp(self, t):
        u = min(max(t / self.t_blend, 0.0), 1.0)
        V, Tb = self.peak_speed, self.t_blend
        return V * Tb * (u**3 - 0.5 * u**4), V * (3 * u * u - 2 * u**3), V / Tb * 6 * u * (1 - u)

    def __call__(self, t):
        """(s [m], s_dot [m/s], s_ddot [m/s^2]) at time t [s], clamped to [0, duration]."""
        if t <= self.t_blend:
            return self._ramp(t)
        if t >= self.duration - self.t_blend:
            s, sd, sdd = self._ramp(self.duration - t)
            return self.length - s, sd, -sdd
        V = self.peak_speed
        return 0.5 * V * self.t_blend + V * (t - self.t_blend), V, 0.0


def _target(R, p, v, a):
    oMd = np.eye(4)
    oMd[:3, :3] = R
    oMd[:3, 3] = p
    v_d = np.zeros(6)
    v_d[:3] = v
    a_d = np.zeros(6)
    a_d[:3] = a
    return CartesianTarget(oMd, v_d, a_d)


class Hold:
    """Hold a pose: oMd (4, 4) in the base frame, zero velocity and acceleration.

    duration [s]: how long the hold is meant to last (inf: until replaced).
    """

    def __init__(self, oMd, duration=math.inf):
        self.oMd = _pose(oMd, "oMd")
        duration = float(duration)
        if not duration >= 0.0:
            raise ValueError(f"duration: expected >= 0 [s], got {duration!r}")
        self.duration = duration

    def __call__(self, t):
        return CartesianTarget(self.oMd.copy())


class Line:
    """Back and forth along a straight line from ``start``, orientation held.

    start: (4, 4) pose in the base frame (the target begins and ends there). direction: (3,)
    base-frame direction (normalised). extent [m]: distance to the far end. speed [m/s]:
    cruise speed. loops: number of out-and-back cycles. accel [m/s^2]: peak acceleration of
    the start/stop ramps (every leg starts and ends at rest).
    """

    def __init__(self, start, direction, extent, speed, loops=1, accel=0.5):
        self.start = _pose(start)
        self.direction = _unit("direction", direction)
        self.extent = _positive("extent", extent)
        self.speed = _positive("speed", speed)
        self.loops = _loops(loops)
        self.profile = SmoothProfile(self.extent, self.speed, accel)
        self.leg_duration = self.profile.duration
        self.duration = 2 * self.loops * self.leg_duration

    def __call__(self, t):
        t = min(max(float(t), 0.0), self.duration)
        leg = min(int(t // self.leg_duration), 2 * self.loops - 1)
        s, sd, sdd = self.profile(t - leg * self.leg_duration)
        if leg % 2:  # way back
            s, sd, sdd = self.extent - s, -sd, -sdd
        d = self.direction
        return _target(self.start[:3, :3], self.start[:3, 3] + s * d, sd * d, sdd * d)


class Circle:
    """Circle of ``radius`` [m] about ``centre`` (3,) in the plane normal to ``normal`` (3,).

    The target moves counter-clockwise about ``normal`` starting from the point
    centre + radius * ``start_direction`` (projected into the plane; default: any in-plane
    direction), at cruise ``speed`` [m/s] for ``loops`` full turns, starting and stopping at
    rest with peak tangential ramp acceleration ``accel`` [m/s^2]. Orientation: ``rotation``
    (3, 3), held. Use :meth:`through` to start on the current pose.
    """

    def __init__(
        self,
        centre,
        radius,
        normal,
        speed,
        loops=1,
        accel=0.5,
        rotation=None,
        start_direction=None,
    ):
        self.centre = np.array(centre, dtype=float).reshape(3)
        self.radius = _positive("radius", radius)
        self.normal = n = _unit("normal", normal)
        self.speed = _positive("speed", speed)
        self.loops = _loops(loops)
        self.rotation = np.eye(3) if rotation is None else np.array(rotation, dtype=float)
        if self.rotation.shape != (3, 3):
            raise ValueError(f"rotation: expected (3, 3), got {self.rotation.shape}")
        if start_direction is None:  # any in-plane direction: the axis least aligned with n
            start_direction = np.eye(3)[int(np.argmin(np.abs(n)))]
        u = np.asarray(start_direction, dtype=float) - np.dot(start_direction, n) * n
        self.u = _unit("start_direction (in the circle's plane)", u)
        self.w = np.cross(n, self.u)  # u x w = n: counter-clockwise about n
        self.profile = SmoothProfile(2 * math.pi * self.radius * self.loops, self.speed, accel)
        self.duration = self.profile.duration

    @classmethod
    def through(cls, start, radius, normal, speed, loops=1, accel=0.5, toward=None):
        """Circle that starts (and ends) at the pose ``start`` (4, 4), holding its rotation.

        toward: (3,) in-plane direction from the start point to the centre (default: any).
        """
        start = _pose(start)
        n = _unit("normal", normal)
        if toward is None:
            toward = np.eye(3)[int(np.argmin(np.abs(n)))]
        t = np.asarray(toward, dtype=float) - np.dot(toward, n) * n
        t = _unit("toward (in the circle's plane)", t)
        centre = start[:3, 3] + float(radius) * t
        return cls(centre, radius, n, speed, loops, accel, start[:3, :3], start_direction=-t)

    def __call__(self, t):
        t = min(max(float(t), 0.0), self.duration)
        s, sd, sdd = self.profile(t)
        r = self.radius
        c, sn = math.cos(s / r), math.sin(s / r)
        radial = c * self.u + sn * self.w
        tangent = -sn * self.u + c * self.w
        p = self.centre + r * radial
        return _target(self.rotation, p, sd * tangent, sdd * tangent - (sd * sd / r) * radial)
