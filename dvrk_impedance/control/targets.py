"""Targets of the control laws: desired Cartesian and joint motion (base frame, SI units)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CartesianTarget", "JointTarget", "Waypoints"]


@dataclass
class CartesianTarget:
    """Desired end-effector motion in the base frame.

    oMd: (4, 4) desired pose. v_d: (6,) desired twist [m/s; rad/s]. a_d: (6,) desired
    acceleration [m/s^2; rad/s^2] (classical, i.e. d/dt of v_d), both base-frame axes.
    """

    oMd: np.ndarray
    v_d: np.ndarray = field(default_factory=lambda: np.zeros(6))
    a_d: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self):
        self.oMd = np.asarray(self.oMd, dtype=float)
        self.v_d = np.asarray(self.v_d, dtype=float)
        self.a_d = np.asarray(self.a_d, dtype=float)
        if self.oMd.shape != (4, 4) or self.v_d.shape != (6,) or self.a_d.shape != (6,):
            raise ValueError(
                "CartesianTarget: expected oMd (4, 4), v_d (6,), a_d (6,), got "
                f"{self.oMd.shape}, {self.v_d.shape}, {self.a_d.shape}"
            )


@dataclass
class JointTarget:
    """Desired joint motion. q_d (n,) [rad], v_d (n,) [rad/s], a_d (n,) [rad/s^2]."""

    q_d: np.ndarray
    v_d: np.ndarray | None = None
    a_d: np.ndarray | None = None

    def __post_init__(self):
        self.q_d = np.asarray(self.q_d, dtype=float)
        self.v_d = np.zeros_like(self.q_d) if self.v_d is None else np.asarray(self.v_d, float)
        self.a_d = np.zeros_like(self.q_d) if self.a_d is None else np.asarray(self.a_d, float)
        if not (self.q_d.ndim == 1 and self.q_d.shape == self.v_d.shape == self.a_d.shape):
            raise ValueError(
                "JointTarget: expected q_d, v_d, a_d of equal shape (n,), got "
                f"{self.q_d.shape}, {self.v_d.shape}, {self.a_d.shape}"
            )


class Waypoints:
    """The original work's loops: the target at one waypoint (offsets (k, 3) [m] from the
    tip's position at the first period, its orientation kept) until the tip is within `band`
    [m] of it, then at the next, `loops` times through the list, from time `delay` [s] on.
    Where the tip is decides the turn, in the controller's own period (the tip of the state
    it answered; the new target holds from the next period), never a clock outside the loop."""

    def __init__(self, offsets, band: float, loops: int = 1, delay: float = 0.0):
        self.offsets = np.asarray(offsets, dtype=float).reshape(-1, 3)
        self.band, self.delay = float(band), float(delay)
        self.left = int(loops) * len(self.offsets)
        self.oMstart: np.ndarray | None = None
        self.goal: np.ndarray | None = None
        self.k = 0

    def advance(self, t: float, oMtip: np.ndarray) -> np.ndarray | None:
        """The new desired pose (4, 4) when the target turns at time t [s] with the tip at
        oMtip (4, 4); None while it holds."""
        if self.oMstart is None:
            self.oMstart = np.array(oMtip, dtype=float)
        if self.left == 0 or t < self.delay:
            return None
        if self.goal is not None:
            if np.linalg.norm(oMtip[:3, 3] - self.goal) > self.band:
                return None
            self.left -= 1
            if self.left == 0:
                return None
        self.goal = self.oMstart[:3, 3] + self.offsets[self.k % len(self.offsets)]
        self.k += 1
        oMd = self.oMstart.copy()
        oMd[:3, 3] = self.goal
        return oMd
