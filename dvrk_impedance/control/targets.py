"""Targets of the control laws: desired Cartesian and joint motion (base frame, SI units)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CartesianTarget", "JointTarget"]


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
