"""Force feedback: the PSM's contact wrench onto the MTM, and the gripper onto the jaw."""

from __future__ import annotations

import numpy as np


class NonFinite(ValueError):
    """A wrench with NaN or infinite values: dropped, the message says which."""


def feedback_wrench(
    cf_psm: np.ndarray, R_reg: np.ndarray, *, scale: float, max_force: float
) -> np.ndarray:
    """(6,) spatial wrench for the MTM [N; N m], MTM base axes, at its tip.

    cf_psm: (6,) the wrench the scene applies on the PSM tip, PSM base axes (the sim's
    spatial/measured_cf; on a real PSM an estimate from joint efforts). The operator feels
    the same push, rotated into the MTM base (p_psm = R_reg p_mtm, so a PSM vector is
    R_reg^T times it on the MTM), scaled, its norm bounded by max_force [N]. Forces only:
    the dVRK feeds back no torques (the MTM wrist would fight the operator's fingers).
    Raises NonFinite for non-finite input.
    """
    cf = np.asarray(cf_psm, dtype=float)
    if cf.shape != (6,):
        raise NonFinite(f"wrench must have 6 values, got {cf.size}")
    if not np.all(np.isfinite(cf)):
        raise NonFinite(f"non-finite PSM wrench {cf.tolist()}")
    f = scale * (R_reg.T @ cf[:3])
    norm = float(np.linalg.norm(f))
    if norm > max_force:
        f *= max_force / norm
    return np.concatenate((f, np.zeros(3)))


def jaw_from_gripper(gripper: float, *, jaw_limits: tuple[float, float]) -> float:
    """PSM jaw angle [rad] for an MTM gripper angle [rad]: one to one (the dVRK's default
    mapping), held within the jaw's limits."""
    lo, hi = jaw_limits
    return float(np.clip(gripper, lo, hi))


def jaw_command(
    previous: float, gripper: float, measured: float, *, jaw_limits, max_step: float,
    max_lead: float,
) -> float:  # fmt: skip
    """The next jaw/servo_jp [rad]: from `previous` toward `jaw_from_gripper(gripper)` by at
    most `max_step`, and never more than `max_lead` from the `measured` jaw. A jump would be a
    tracking fault on the PSM (a snap on a real jaw); the lead bound makes a PSM that runs
    slow (a loaded simulator, a stall) slow the jaw down instead of faulting."""
    goal = jaw_from_gripper(gripper, jaw_limits=jaw_limits)
    step = min(max(goal - previous, -max_step), max_step)
    return min(max(previous + step, measured - max_lead), measured + max_lead)
