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

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PortEnergy:
    """Energy through one port of the channel [J] per axis of the MTM's base (3,), both
    directions, summed since the start."""

    e_in: np.ndarray = field(default_factory=lambda: np.zeros(3))  # into the channel
    e_out: np.ndarray = field(default_factory=lambda: np.zeros(3))  # out of it (to the arm)

    def add_work(self, work) -> None:
        """work (3,) [J] into the channel per axis (negative: out of it)."""
        w = np.asarray(work, dtype=float)
        self.e_in = self.e_in + np.maximum(w, 0.0)
        self.e_out = self.e_out - np.minimum(w, 0.0)


class MasterPassivity:
    """The force-feedback path at the MTM: observer and a series damper that only takes force
    away when its velocity is late.

    The observer counts the work of the force the MTM actually had on the motion it actually
    made (`observe`: per sample of its tip, by the samples' stamps), not a velocity times the
    caller's period: late or missed periods of a loaded machine then lose no energy, and a
    simulator running slower than the wall clock (its velocities per simulated second) counts
    none twice. The controller (`force`) is a series damper f = f_fb - alpha v_m held to
    alpha <= (f_fb . v_m) / |v_m|^2, that is f = lam f_fb, lam in [0, 1], whatever the
    velocity's age: over DDS the MTM's velocity is 5-50 ms old when the damper acts, and a
    full damper acting that late on a 1 kg handle is itself a source of energy (stable only
    while alpha tau / m < pi / 2: 100 N s/m at 50 ms on 1.15 kg is 4.3); in lockstep (its
    velocity now) the full damper, 100 N s/m on top of the contact damper below, rang with
    the teleop's 10 ms hold (3 cm/s at 150 ms). Scaling the channel's own force down can never give
    the MTM more than the channel's force would, whatever its velocity is by now, and what
    the MTM is given stays bounded by what came in (the observer at or above zero), but for
    what it gives within the velocity's age of a reversal (the late velocity still says
    "absorbing"): nothing measurable at 20-50 ms (test_passivity), 2.6x the bounce's energy
    at 100 ms against a 300 N/m wall. Pressing on, the MTM absorbs and keeps its force: cut
    whenever the budget is spent, the feedback vanished and the MTM sank into the block.

    Per axis of the MTM's base (alpha, lam (3,)): one budget for all three let the energy
    the press stored along the tool pay for a sideways oscillation (the block's friction fed
    back late onto a handle free sideways: 1.3 cm/s and growing 5 s into a press at 150 ms,
    in lockstep); each axis now spends only what came in along it.

    In contact, delayed, a damper outside the channel (`contact_damping` [N s/m], on the
    MTM's own velocity, fully on from CONTACT_ON of feedback): passivity keeps the delayed
    press bounded but not at rest; the feedback spring k_fb fed back a round trip tau late is
    a negative damping k_fb tau (78 N/m x 0.3 s = 23 N s/m at 150 ms in the DDS test) that
    the hand's own (10 N s/m) does not cover, so the observers hovered at zero and the PCs
    cut and gave back the force each cycle: a 1.5-3 s relaxation cycle, 3-12 mm/s. Outside
    the channel: the observer counts only the channel's force (`sent`), so what the damper
    dissipates is no credit the PSM could spend. On a late velocity a damper is stable while
    alpha tau / m < pi / 2 (20 N s/m, 1.15 kg: up to 90 ms), so it is left out when the
    velocity is older than MAX_VELOCITY_AGE, and its force is at most the channel's.

    max_damping [N s/m] bounds each alpha and contact_damping; max_force [N] the whole
    force's norm (the feedback bound: the MTM's torques never exceed what the feedback alone
    could command)."""

    CONTACT_ON = 0.1  # [N] of the channel's force: the contact damper fully on
    MAX_VELOCITY_AGE = 0.05  # [s]

    def __init__(self, *, max_damping: float, max_force: float, contact_damping: float = 0.0):
        if not (np.isfinite(max_damping) and max_damping >= 0):
            raise ValueError(f"passivity_max_damping must be >= 0 [N s/m], got {max_damping}")
        if not (np.isfinite(max_force) and max_force > 0):
            raise ValueError(f"max_force must be > 0 [N], got {max_force}")
        if not (np.isfinite(contact_damping) and 0 <= contact_damping <= max_damping):
            raise ValueError(
                f"passivity_contact_damping must be in [0, passivity_max_damping = "
                f"{max_damping:g}] [N s/m], got {contact_damping}"
            )
        self.max_damping, self.max_force = float(max_damping), float(max_force)
        self.contact_damping = float(contact_damping)
        self.reset()

    def reset(self) -> None:
        self.port = PortEnergy()
        self.e_in_psm = np.zeros(3)  # [J] the PSM port's E_in per axis, as last received
        self.axes = np.zeros(3)  # [J] W_m per axis after the last period
        self.damping = 0.0  # [N s/m] the last alpha, its largest axis
        self.scale = 1.0  # the last lam, its smallest axis
        self.sent = np.zeros(3)  # [N] the channel's part of the last force (the observer's)

    @property
    def observed(self) -> float:
        """[J] W_m, the axes' sum."""
        return float(self.axes.sum())

    def observe(self, f, dx) -> None:
        """The MTM's tip moved dx (3,) [m] (MTM base) under the feedback force f (3,) [N]."""
        self.port.add_work(-np.asarray(f, dtype=float) * np.asarray(dx, dtype=float))
        self._update()

    def force(self, f_fb, v_m, e_in_psm, dt: float, *, v_age: float = 0.0) -> np.ndarray:
        """(3,) the force to send the MTM [N] for the channel's f_fb (3,) [N], the MTM tip's
        velocity v_m (3,) [m/s] measured v_age [s] ago, the PSM port's E_in per axis (3,) as
        received (delayed) [J], for the next dt [s]."""
        f = np.array(f_fb, dtype=float)
        v = np.asarray(v_m, dtype=float)
        self.e_in_psm = np.asarray(e_in_psm, dtype=float)
        self._update()
        power = f * v  # [W] out of the channel per axis if f went out unchanged
        vv = v * v
        W = self.axes - np.maximum(power, 0.0) * dt  # what W would be after this period
        act = (W < 0.0) & (vv > 0.0) & (power > 0.0)
        self.damping, self.scale = 0.0, 1.0
        if act.any():  # an axis would put out more than came in: damp it
            alpha, lam = np.zeros(3), np.ones(3)
            p = power[act]
            lam[act] = np.maximum(
                np.maximum(self.axes[act], 0.0) / (p * dt), 1.0 - self.max_damping * vv[act] / p
            )
            alpha[act] = (1.0 - lam[act]) * p / vv[act]
            f *= lam
            self.damping, self.scale = float(alpha.max()), float(lam.min())
        if self.contact_damping > 0.0 and v_age <= self.MAX_VELOCITY_AGE:
            cap = float(np.linalg.norm(f_fb))
            d = -min(cap / self.CONTACT_ON, 1.0) * self.contact_damping * v
            # Never more than the channel's own force: held by a stall (the MTM keeps its last
            # servo_cf until the next, 1 N at 5 cm/s unbounded) it gives no more than the
            # feedback could.
            norm = float(np.linalg.norm(d))
            if norm > cap:
                d *= cap / norm
            total = f + d
        else:
            total = f.copy()  # `sent` is f, scaled apart from it below
        norm = float(np.linalg.norm(total))
        if norm > self.max_force:  # scaling down never raises the output
            total *= self.max_force / norm
            f *= self.max_force / norm
        self.sent = f
        return total

    def _update(self) -> None:
        self.axes = self.e_in_psm - self.port.e_out


class SlavePassivity:
    """The position-command path at the PSM: observer and parallel damper on the command.

    The observer (`observe`) counts each measured contact force on the command's motion
    since the previous force sample, per sample by the samples' stamps: a force stream that
    stalls (a loaded simulator was seen silent for 0.45 s) credits nothing until its next
    sample, where a held force would have been credited with all the command's motion
    meanwhile (the PSM long off the block: 0.09 J that never was, spent on the MTM).
    Per axis of the MTM's base (the PSM's vectors turned by R_reg^T: the same axes as
    `MasterPassivity`'s, so each axis's energy meets its own).

    power_scale = force_scale / scale; registration (3, 3) MTM base -> PSM base (identity
    if None); drift_rate [m/s] the fastest the given-up offset is released while free;
    free_force [N] the contact force under which the tip counts free."""

    def __init__(
        self, *, power_scale: float, registration=None, drift_rate: float = 0.01,
        free_force: float = 0.05,
    ):  # fmt: skip
        if not (np.isfinite(power_scale) and power_scale > 0):
            raise ValueError(f"power_scale must be > 0, got {power_scale}")
        self.k, self.drift_rate, self.free_force = float(power_scale), drift_rate, free_force
        self.R = np.eye(3) if registration is None else np.asarray(registration, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.port = PortEnergy()
        self.e_in_mtm = np.zeros(3)  # [J] the MTM port's E_in per axis, as last received
        self.axes = np.zeros(3)  # [J] W_s per axis after the last period
        self.offset = np.zeros(3)  # [m] added to the command (what the controller gave up)
        self.previous: np.ndarray | None = None  # (3,) the last command as received
        self.damping = 0.0  # [m/(N s)] the last beta, its largest axis

    @property
    def observed(self) -> float:
        """[J] W_s, the axes' sum."""
        return float(self.axes.sum())

    def position(self, p_cmd, f_e, e_in_mtm, dt: float) -> np.ndarray:
        """(3,) the PSM tip position to command [m] for the channel's p_cmd (3,) [m], the
        measured contact force f_e (3,) [N] (PSM base), the MTM port's E_in per axis (3,) as
        received (delayed) [J], over dt [s]."""
        p = np.asarray(p_cmd, dtype=float)
        f = np.asarray(f_e, dtype=float)
        self.e_in_mtm = np.asarray(e_in_mtm, dtype=float)
        self.axes = self.e_in_mtm - self.port.e_out
        v_cmd = np.zeros(3) if self.previous is None else (p - self.previous) / dt
        self.previous = p.copy()
        v = v_cmd.copy()
        if float(f @ f) < self.free_force**2 and self.offset.any():  # free: give it back
            gap = float(np.linalg.norm(self.offset))
            v -= min(self.drift_rate, gap / dt) * self.offset / gap
        fm, vm = self.R.T @ f, self.R.T @ v  # MTM axes
        ff = fm * fm
        W = self.axes - np.maximum(-self.k * fm * vm, 0.0) * dt
        act = (W < 0.0) & (ff > 0.0)
        self.damping = 0.0
        if act.any():  # an axis would put out more than came in
            beta = np.zeros(3)
            # Moved back along f_e, at most as fast as the command moves (never a jump).
            beta[act] = np.minimum(-W[act] / (self.k * ff[act] * dt), np.abs(vm[act] / fm[act]))
            self.damping = float(beta.max())
            vm = vm + beta * fm
        v = self.R @ vm
        self.offset += (v - v_cmd) * dt
        return p + self.offset

    def observe(self, f_e, dp) -> None:
        """The PSM's command moved dp (3,) [m] (PSM base) while the contact force measured at
        the end of that motion was f_e (3,) [N]."""
        fm, dm = self.R.T @ np.asarray(f_e, dtype=float), self.R.T @ np.asarray(dp, dtype=float)
        self.port.add_work(self.k * fm * dm)
        self.axes = self.e_in_mtm - self.port.e_out
