"""Gains and the output stage of every law: gain validation and filtering, torque limits.

Pure numpy. `validate_gain` checks a gain vector; `GainFilter` smooths a gain change;
`TorqueLimits` is the output stage (rate limit, then `EffortClamp`) every law ends with.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["EffortClamp", "GainFilter", "TorqueLimits", "TorqueRateLimiter", "validate_gain"]


def validate_gain(name, value, size, *, allow_scalar=False, positive=False):
    """Check a gain vector and return it as a new float array of shape (size,).

    value: sequence of ``size`` numbers (or one number if ``allow_scalar``, broadcast).
    Finite and >= 0 (> 0 if ``positive``). Raises ValueError naming the gain, the value
    received and what was expected.
    """
    what = "> 0" if positive else ">= 0"
    expected = f"{size} finite values {what}" + (" (or one scalar)" if allow_scalar else "")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"gain {name}: expected {expected}, got {value!r}") from None
    if arr.ndim == 0 and allow_scalar:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ValueError(f"gain {name}: expected {expected}, got shape {arr.shape} value {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"gain {name}: expected {expected}, got non-finite {value!r}")
    if np.any(arr <= 0.0) if positive else np.any(arr < 0.0):
        raise ValueError(f"gain {name}: expected {expected}, got {value!r}")
    return arr


class GainFilter:
    """First-order low-pass on a gain vector: dy/dt = (target - y) / time_constant.

    Used so a stiffness change (say 200 -> 800 N/m) reaches the applied law as a smooth
    exponential instead of a torque step. Discretised exactly (alpha = 1 - exp(-dt/T)), so
    the response does not depend on the loop rate. time_constant [s] <= 0 means no filtering.
    ``settled`` lets the hot path skip the update once the value has converged.
    """

    def __init__(self, value, time_constant=0.0):
        self.value = np.array(value, dtype=float)
        self.target = self.value.copy()
        self.time_constant = float(time_constant)
        self.settled = True

    def set_target(self, target):
        """New (already validated) target; jumps at once if time_constant <= 0."""
        self.target = np.array(target, dtype=float)
        if self.time_constant <= 0.0 or self.target.shape != self.value.shape:
            self.snap(self.target)
        else:
            self.settled = False

    def snap(self, value):
        """Set value and target to ``value`` with no transition."""
        self.value = np.array(value, dtype=float)
        self.target = self.value.copy()
        self.settled = True

    def update(self, dt):
        """Advance by dt [s]; returns the applied value (updated in place)."""
        if self.settled:
            return self.value
        alpha = -math.expm1(-dt / self.time_constant)
        self.value += alpha * (self.target - self.value)
        gap = np.max(np.abs(self.target - self.value))
        if gap <= 1e-9 * (1.0 + np.max(np.abs(self.target))):
            self.value[:] = self.target
            self.settled = True
        return self.value


class EffortClamp:
    """Per-joint saturation |tau_i| <= effort_limits_i [N m] (inf = no limit)."""

    def __init__(self, effort_limits):
        lim = np.array(effort_limits, dtype=float).reshape(-1)
        if np.any(np.isnan(lim)) or np.any(lim < 0.0):
            raise ValueError(f"effort_limits: expected values >= 0 (inf ok), got {lim}")
        self.high = lim
        self.low = -lim

    def __call__(self, tau):
        """Clamp tau (n,) [N m] in place and return it."""
        np.minimum(tau, self.high, out=tau)
        np.maximum(tau, self.low, out=tau)
        return tau


class TorqueRateLimiter:
    """Bound the per-joint torque change to max_rate [N m/s] between consecutive commands.

    max_rate: (n,) or scalar. The first command after construction / ``reset()`` passes
    through unless an initial torque is given (``reset(tau0)``), since an unknown previous
    torque would otherwise ramp up gravity compensation from zero and let the arm sag.
    """

    def __init__(self, max_rate, n):
        self.max_rate = validate_gain("max_torque_rate", max_rate, n, allow_scalar=True)
        self.prev = None

    def reset(self, tau=None):
        self.prev = None if tau is None else np.array(tau, dtype=float)

    def __call__(self, tau, dt):
        """Limit tau (n,) [N m] in place given the period dt [s]; returns it."""
        if self.prev is not None:
            step = self.max_rate * dt
            np.clip(tau, self.prev - step, self.prev + step, out=tau)
        return tau

    def commit(self, tau):
        """Remember the torque actually sent (after any later clamp)."""
        if self.prev is None:
            self.prev = tau.copy()
        else:
            self.prev[:] = tau


class TorqueLimits:
    """Output stage applied by every law: rate limit (optional), then effort clamp.

    The clamp runs last so the effort bound always holds; since the previous output is inside
    the clamp box, clamping never increases the step, so the rate bound holds too.
    """

    def __init__(self, effort_limits, max_torque_rate=None):
        self.clamp = EffortClamp(effort_limits)
        self._high, self._low = self.clamp.high, self.clamp.low
        n = self.clamp.high.shape[0]
        self.rate = None if max_torque_rate is None else TorqueRateLimiter(max_torque_rate, n)

    def reset(self, tau=None):
        if self.rate is not None:
            self.rate.reset(tau)

    def apply(self, tau, dt):
        """tau (n,) [N m] -> limited tau (same array).

        Raises FloatingPointError on a non-finite torque (NaN survives min/max clamping and
        fmin/fmax would turn it into full torque): the caller must go to a safe state.
        """
        rate = self.rate
        if rate is not None:
            rate(tau, dt)
        np.minimum(tau, self._high, out=tau)  # self.clamp(tau), without its call
        np.maximum(tau, self._low, out=tau)
        if not math.isfinite(tau.dot(tau)):
            raise FloatingPointError(f"non-finite joint torque {tau} (non-finite state/target?)")
        if rate is not None:
            rate.commit(tau)
        return tau
