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
then keeps the side's output within what came in: a series damper on the MTM's force that
only scales it down (f = lam f_fb, lam in [0, 1], its damping alpha <= max_damping [N s/m];
`MasterPassivity` says why), a parallel one on the PSM's command (its position moved back
along f_e, at most as fast as the command moves). Both observers at or above zero make the
whole channel passive: E_in_m + E_in_s - E_out_m - E_out_s >= 0.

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
        self.add_work(power * dt)

    def add_work(self, work: float) -> None:
        """work [J] into the channel (negative: out of it)."""
        if work >= 0.0:
            self.e_in += work
        else:
            self.e_out -= work


class MasterPassivity:
    """The force-feedback path at the MTM: observer and a series damper that only takes force
    away when its velocity is late.

    The observer counts the work of the force the MTM actually had on the motion it actually
    made (`observe`: per sample of its tip, by the samples' stamps), not a velocity times the
    caller's period: late or missed periods of a loaded machine then lose no energy, and a
    simulator running slower than the wall clock (its velocities per simulated second) counts
    none twice. The controller (`force`) is the series damper f = f_fb - alpha v_m, given
    the arm's velocity now (v_age 0: lockstep). Over DDS the MTM's velocity is 5-50 ms old
    when the damper acts, and a damper acting that late on a 1 kg handle is itself a source
    of energy (stable only while alpha tau / m < pi / 2: 100 N s/m at 50 ms on 1.15 kg is
    4.3), so with any older velocity it is held to alpha <= (f_fb . v_m) / |v_m|^2,
    that is f = lam f_fb, lam in [0, 1]: scaling the channel's own force down can never give
    the MTM more than the channel's force would, whatever its velocity is by now, and what
    the MTM is given stays bounded by what came in (the observer at or above zero), but for
    what it gives within the velocity's age of a reversal (the late velocity still says
    "absorbing"): nothing measurable at 20-50 ms (test_passivity), 2.6x the bounce's energy
    at 100 ms against a 300 N/m wall. Pressing on, the MTM absorbs and keeps its force: cut
    whenever the budget is spent, the feedback vanished and the MTM sank into the block.

    max_damping [N s/m] bounds alpha; max_force [N] the whole force's norm (the feedback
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
        self.e_in_psm = 0.0  # [J] the PSM port's E_in, as last received
        self.observed = 0.0  # [J] W_m after the last period
        self.damping = 0.0  # [N s/m] the last alpha
        self.scale = 1.0  # the last lam
        self.deficit = 0.0  # [J] below zero, what the observer found generated

    def observe(self, f, dx) -> None:
        """The MTM's tip moved dx (3,) [m] (MTM base) under the feedback force f (3,) [N]."""
        self.port.add_work(-float(np.dot(f, dx)))
        self._update()

    def force(self, f_fb, v_m, e_in_psm: float, dt: float, *, v_age: float = 0.0) -> np.ndarray:
        """(3,) the force to send the MTM [N] for the channel's f_fb (3,) [N], the MTM tip's
        velocity v_m (3,) [m/s] measured v_age [s] ago, the PSM port's E_in as received
        (delayed) [J], for the next dt [s]."""
        f = np.array(f_fb, dtype=float)
        v = np.asarray(v_m, dtype=float)
        self.e_in_psm = float(e_in_psm)
        self._update()
        power = float(f @ v)  # [W] out of the channel if f went out unchanged
        vv = float(v @ v)
        W = self.observed - max(power, 0.0) * dt  # what W would be after this period
        self.scale, self.damping = 1.0, 0.0
        if W < 0.0 and vv > 0.0:
            if v_age <= 0.0:  # the arm's velocity now (lockstep): the series damper, bounded
                self.damping = min(-W / (vv * dt), self.max_damping)
                f -= self.damping * v
            elif power > 0.0:  # a late velocity: only take the channel's force away
                lam = max(self.observed, 0.0) / (power * dt)
                self.scale = max(lam, 1.0 - self.max_damping * vv / power)
                self.damping = (1.0 - self.scale) * power / vv
                f *= self.scale
        norm = float(np.linalg.norm(f))
        if norm > self.max_force:  # scaling down never raises the output
            f *= self.max_force / norm
        return f

    def _update(self) -> None:
        self.observed = self.e_in_psm - self.port.e_out
        self.deficit = max(-self.observed, 0.0)


class SlavePassivity:
    """The position-command path at the PSM: observer and parallel damper on the command.

    The observer (`observe`) counts each measured contact force on the command's motion
    since the previous force sample, per sample by the samples' stamps: a force stream that
    stalls (a loaded simulator was seen silent for 0.45 s) credits nothing until its next
    sample, where a held force would have been credited with all the command's motion
    meanwhile (the PSM long off the block: 0.09 J that never was, spent on the MTM).

    power_scale = force_scale / scale; drift_rate [m/s] the fastest the given-up offset is
    released while free; free_force [N] the contact force under which the tip counts free."""

    def __init__(self, *, power_scale: float, drift_rate: float = 0.01, free_force: float = 0.05):
        if not (np.isfinite(power_scale) and power_scale > 0):
            raise ValueError(f"power_scale must be > 0, got {power_scale}")
        self.k, self.drift_rate, self.free_force = float(power_scale), drift_rate, free_force
        self.reset()

    def reset(self) -> None:
        self.port = PortEnergy()
        self.e_in_mtm = 0.0  # [J] the MTM port's E_in, as last received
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
        self.e_in_mtm = float(e_in_mtm)
        self.observed = self.e_in_mtm - self.port.e_out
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
        return p + self.offset

    def observe(self, f_e, dp) -> None:
        """The PSM's command moved dp (3,) [m] (PSM base) while the contact force measured at
        the end of that motion was f_e (3,) [N]."""
        self.port.add_work(self.k * float(np.dot(f_e, dp)))
        self.observed = self.e_in_mtm - self.port.e_out
