"""The teleoperation channel made passive: time-domain passivity observers and controllers
(Ryu and Hannaford 2002; with delay, Ryu, Artigas and Preusche 2010). Pure: no ROS.

Why time-domain passivity, not wave variables: the dVRK's architecture is position-force
(the PSM gets a position command, the MTM a force), and TDPA keeps it as it is: it measures
the energy that flows through the channel and only acts (a variable damper) when the channel
has put out more than was put in, so the mapping, the scale and the feedback force stay exact
while the loop is passive. Wave variables would replace both signals by wave impedances and
filter the force at every delay, also where nothing goes wrong, and need a velocity command
on the PSM.

The two-port: at the MTM, the channel outputs the feedback force f_fb (3,) [N] and takes the
MTM tip's velocity v_m (3,) [m/s] (MTM base); the power into the channel there is
P_m = -f_fb . v_m. At the PSM it outputs the commanded tip velocity v_sd (3,) [m/s] (the rate
of its servo_cp) and takes the contact force the scene exerts on the tip f_e (3,) [N] (PSM
base); the power into the channel there is P_s = k f_e . v_sd, k = force_scale / scale, the
PSM's power expressed at the MTM's scale (ideal, undelayed, the two cancel: a lossless
channel). Each port sums the energy that came in (E_in) and went out (E_out) and sends its
E_in with its signal to the other side. A side's observed energy, W = E_in(other side,
delayed) - E_out(this side) [J], negative means the delay generated energy; its controller
then dissipates exactly that much this period: a series damper on the MTM's force
(f = f_fb - alpha v_m, alpha <= max_damping [N s/m]), a parallel one on the PSM's command (its
position moved back along f_e, at most as fast as the command moves). Both observers at or
above zero make the whole channel passive: E_in_m + E_in_s - E_out_m - E_out_s >= 0.

The PSM's command offset (the position the controller gave up) is released back, at
`drift_rate`, only while the tip is free (|f_e| under `free_force`): there moving the command
exchanges no energy with the scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PortEnergy:
    """Energy through one port of the channel [J], both directions, summed since the start."""

    e_in: float = 0.0  # into the channel
    e_out: float = 0.0  # out of it (to the arm)

    def add(self, power: float, dt: float) -> None:
        """power [W] into the channel over dt [s]."""
        if power >= 0.0:
            self.e_in += power * dt
        else:
            self.e_out -= power * dt


class MasterPassivity:
    """The force-feedback path at the MTM: observer and series damper.

    max_damping [N s/m] bounds the damper; max_force [N] the whole force's norm (the feedback
    bound: the MTM's torques never exceed what the feedback alone could command)."""

    def __init__(self, *, max_damping: float, max_force: float):
        if not (np.isfinite(max_damping) and max_damping >= 0):
            raise ValueError(f"passivity_max_damping must be >= 0 [N s/m], got {max_damping}")
        if not (np.isfinite(max_force) and max_force > 0):
            raise ValueError(f"max_force must be > 0 [N], got {max_force}")
        self.max_damping, self.max_force = float(max_damping), float(max_force)
        self.reset()

    def reset(self) -> None:
        self.port = PortEnergy()
        self.observed = 0.0  # [J] W_m after the last period
        self.damping = 0.0  # [N s/m] the last alpha
        self.deficit = 0.0  # [J] what the bounded damper could not take this period

    def force(self, f_fb, v_m, e_in_psm: float, dt: float) -> np.ndarray:
        """(3,) the force to send the MTM [N] for the channel's f_fb (3,) [N], the MTM tip's
        velocity v_m (3,) [m/s], the PSM port's E_in as received (delayed) [J], over dt [s]."""
        f = np.array(f_fb, dtype=float)
        v = np.asarray(v_m, dtype=float)
        # What W would be if f went out unchanged this period.
        W = e_in_psm - self.port.e_out - max(float(f @ v), 0.0) * dt
        vv = float(v @ v)
        self.damping = 0.0
        if W < 0.0 and vv > 0.0:
            self.damping = min(-W / (vv * dt), self.max_damping)
            f -= self.damping * v
        norm = float(np.linalg.norm(f))
        if norm > self.max_force:  # scaling down never raises the output
            f *= self.max_force / norm
        self.port.add(-float(f @ v), dt)
        self.observed = e_in_psm - self.port.e_out
        self.deficit = max(-self.observed, 0.0)
        return f


class SlavePassivity:
    """The position-command path at the PSM: observer and parallel damper on the command.

    power_scale = force_scale / scale; drift_rate [m/s] the fastest the given-up offset is
    released while free; free_force [N] the contact force under which the tip counts free."""

    def __init__(self, *, power_scale: float, drift_rate: float = 0.01, free_force: float = 0.05):
        if not (np.isfinite(power_scale) and power_scale > 0):
            raise ValueError(f"power_scale must be > 0, got {power_scale}")
        self.k, self.drift_rate, self.free_force = float(power_scale), drift_rate, free_force
        self.reset()

    def reset(self) -> None:
        self.port = PortEnergy()
        self.observed = 0.0  # [J] W_s after the last period
        self.offset = np.zeros(3)  # [m] added to the command (what the controller gave up)
        self.previous: np.ndarray | None = None  # (3,) the last command as received
        self.damping = 0.0  # [m/(N s)] the last beta

    def position(self, p_cmd, f_e, e_in_mtm: float, dt: float) -> np.ndarray:
        """(3,) the PSM tip position to command [m] for the channel's p_cmd (3,) [m], the
        measured contact force f_e (3,) [N] (PSM base), the MTM port's E_in as received
        (delayed) [J], over dt [s]."""
        p = np.asarray(p_cmd, dtype=float)
        f = np.asarray(f_e, dtype=float)
        v_cmd = np.zeros(3) if self.previous is None else (p - self.previous) / dt
        self.previous = p.copy()
        v = v_cmd.copy()
        ff = float(f @ f)
        gap = float(np.linalg.norm(self.offset))
        if ff < self.free_force**2 and gap > 0.0:  # free: give the position back
            v -= min(self.drift_rate, gap / dt) * self.offset / gap
        W = e_in_mtm - self.port.e_out - max(-self.k * float(f @ v), 0.0) * dt
        self.damping = 0.0
        if W < 0.0 and ff > 0.0:
            # Moved back along f_e, at most as fast as the command moves (never a jump).
            beta = -W / (self.k * ff * dt)
            self.damping = min(beta, float(np.linalg.norm(v)) / np.sqrt(ff))
            v += self.damping * f
        self.offset += (v - v_cmd) * dt
        self.port.add(self.k * float(f @ v), dt)
        self.observed = e_in_mtm - self.port.e_out
        return p + self.offset
