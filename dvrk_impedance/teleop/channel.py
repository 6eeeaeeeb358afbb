"""A transport's one-way delay, for the teleoperation's two directions (MTM -> PSM position
commands, PSM -> MTM feedback): what is sent at t arrives at t + delay. Pure: no ROS; times
are seconds of the caller's clock (the node's monotonic clock, or a lockstep's simulated
time), so a run in lockstep is deterministic."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

MAX_DELAY = 2.0  # [s] longer is no teleoperation (and a refused parameter)


def check_delay(value, name: str = "delay") -> float:
    """value [s] as a float; ValueError naming `name` when negative, non-finite or longer
    than MAX_DELAY."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number of seconds, got {value!r}")
    if not math.isfinite(value) or value < 0 or value > MAX_DELAY:
        raise ValueError(f"{name}: expected a one-way delay in [0, {MAX_DELAY:g}] s, got {value!r}")
    return float(value)


class DelayLine:
    """One direction: `send(t, x)`, then `receive(t)` gives the newest x sent at or before
    t - delay (None until one has arrived); what arrived stays until something newer does."""

    def __init__(self, delay: float, name: str = "delay"):
        self.delay = check_delay(delay, name)
        self._queue: deque = deque()
        self.last = None

    def send(self, t: float, payload) -> None:
        self._queue.append((t + self.delay, payload))

    def receive(self, t: float):
        # A tolerance for the lockstep's sums of periods (t + delay not exactly representable).
        while self._queue and self._queue[0][0] <= t + 1e-9:
            self.last = self._queue.popleft()[1]
        return self.last

    def clear(self) -> None:
        """Forget what is on its way and what arrived (the PSM stopped: no stale command
        may move it afterwards)."""
        self._queue.clear()
        self.last = None


class StampedPairs:
    """One port's energy over a transport, per sample by the stamps: what was sent the arm
    (`sent`: stamp, (3,)), and what the arm measured (`measured`: stamp, (3,)), paired with
    what it had been sent by then. For the MTM: the forces sent, the tip positions measured
    (each motion since the previous sample, under the force sent last before that sample);
    for the PSM: the positions commanded, the contact forces measured (each force against the
    command's motion since the previous force sample). Samples wait in `measured` until
    `pairs` takes them (a stalled caller loses none); a stalled measurement stream yields
    nothing until its next sample. Stamps: one clock on both sides [ns]."""

    def __init__(self, maxlen: int = 1000):
        self._sent: deque = deque(maxlen=maxlen)
        self._measured: list = []
        self._last: tuple | None = None  # (stamp, the value paired with it)

    def clear(self) -> None:
        self._sent.clear()
        self._measured.clear()
        self._last = None

    def sent(self, stamp: int, x) -> None:
        self._sent.append((stamp, np.array(x, dtype=float)))

    def measured(self, stamp: int, y) -> None:
        self._measured.append((stamp, np.array(y, dtype=float)))

    def _at(self, stamp: int):
        """The last value sent at or before stamp (None before the first)."""
        sent = self._sent
        while len(sent) > 1 and sent[1][0] <= stamp:
            sent.popleft()  # the oldest stays: it holds until the next
        return sent[0][1] if sent and sent[0][0] <= stamp else None

    def motions(self):
        """MTM: [(force (3,) [N], its tip's motion dx (3,) [m])] since the last call; a force
        is zero before one was sent."""
        out = []
        for stamp, p in self._measured:
            last = self._last
            if last is not None and stamp <= last[0]:
                continue  # not newer than the last one counted
            if last is not None:
                f = self._at(last[0])
                out.append((np.zeros(3) if f is None else f, p - last[1]))
            self._last = (stamp, p)
        self._measured.clear()
        return out

    def forces(self):
        """PSM: [(contact force (3,) [N], the command's motion dp (3,) [m])] since the last
        call; a force measured before any command is skipped."""
        out = []
        for stamp, f in self._measured:
            if self._last is not None and stamp <= self._last[0]:
                continue
            p = self._at(stamp)
            if p is None:
                continue
            if self._last is not None:
                out.append((f, p - self._last[1]))
            self._last = (stamp, p)
        self._measured.clear()
        return out


class TeleopChannel:
    """Both directions of the MTM-PSM channel, delayed by `delay` [s] each way (the feedback
    by `feedback_delay` more), made passive by `passivity.MasterPassivity` at the MTM's end
    and `passivity.SlavePassivity` at the PSM's (`passivity` False: delayed only, for
    comparison). The energy each end takes in travels with its signal, per axis of the MTM's
    base (`registration` (3, 3), MTM base -> PSM base, turns the PSM's vectors onto them).
    `contact_damping` [N s/m]: the MTM's damper in contact (`passivity.MasterPassivity`),
    for a loop that is late: the caller's to judge (over DDS always, in lockstep with a
    delay).

    Per period, in this order: `send_command` (the MTM's end), `command` (the PSM's end),
    `observe_psm` (the PSM command's motion against the contact force, per force sample),
    `send_feedback` (the PSM's end), `observe` (the MTM's motion under the force it had, per
    sample), `feedback` (the MTM's end)."""

    def __init__(
        self, *, delay: float = 0.0, feedback_delay: float = 0.0, passivity: bool = True,
        max_damping: float, max_force: float, power_scale: float, registration=None,
        contact_damping: float = 0.0,
    ):  # fmt: skip
        from dvrk_impedance.teleop.passivity import MasterPassivity, SlavePassivity

        self.to_psm = DelayLine(delay, "delay")
        self.to_mtm = DelayLine(check_delay(delay) + check_delay(feedback_delay, "feedback_delay"))
        self.passivity = bool(passivity)
        self.mtm_end = MasterPassivity(
            max_damping=max_damping, max_force=max_force, contact_damping=contact_damping
        )
        self.sent = np.zeros(3)
        self.psm_end = SlavePassivity(power_scale=power_scale, registration=registration)

    def reset(self) -> None:
        """Following (re)starts or stops: nothing on its way, no energy counted."""
        self.to_psm.clear()
        self.to_mtm.clear()
        self.mtm_end.reset()
        self.psm_end.reset()

    def send_command(self, t: float, T_psm) -> None:
        """T_psm (4, 4): the PSM goal the mapping computed from the MTM, PSM base."""
        self.to_psm.send(t, (np.array(T_psm, dtype=float), self.mtm_end.port.e_in.copy()))

    def command(self, t: float, f_e, dt: float):
        """(4, 4) the PSM servo_cp due now (None before the first arrives); f_e (3,) [N] the
        PSM's measured contact force, PSM base; dt [s] since the last call."""
        got = self.to_psm.receive(t)
        if got is None:
            return None
        T, e_in_mtm = got
        if not self.passivity:
            return T
        T = T.copy()
        T[:3, 3] = self.psm_end.position(T[:3, 3], f_e, e_in_mtm, dt)
        return T

    def send_feedback(self, t: float, f_fb) -> None:
        """f_fb (3,) [N]: the feedback force the mapping computed, MTM base."""
        self.to_mtm.send(t, (np.array(f_fb, dtype=float), self.psm_end.port.e_in.copy()))

    def observe_psm(self, f_e, dp) -> None:
        """The PSM's command (as `command` gave it) moved dp (3,) [m] (PSM base) up to a
        contact force sample f_e (3,) [N]: the PSM port's energy
        (`passivity.SlavePassivity.observe`)."""
        if self.passivity:
            self.psm_end.observe(f_e, dp)

    def observe(self, f, dx) -> None:
        """The MTM's tip moved dx (3,) [m] (MTM base) while the force f (3,) [N] it was sent
        acted on it: the MTM port's energy (`passivity.MasterPassivity.observe`)."""
        if self.passivity:
            self.mtm_end.observe(f, dx)

    def feedback(self, t: float, v_m, dt: float, *, v_age: float = 0.0) -> np.ndarray:
        """(3,) the force for the MTM now [N] (zero before the first arrives); v_m (3,) [m/s]
        the MTM tip's measured velocity, MTM base, v_age [s] old; dt [s] until the next.
        `sent`: the channel's part of it (without the contact damper), for `observe`."""
        got = self.to_mtm.receive(t)
        if got is None:
            self.sent = np.zeros(3)
            return self.sent
        f, e_in_psm = got
        if not self.passivity:
            self.sent = f
            return f
        total = self.mtm_end.force(f, v_m, e_in_psm, dt, v_age=v_age)
        self.sent = self.mtm_end.sent  # what `observe` must pair with the motion
        return total

    @property
    def observed(self) -> tuple[float, float]:
        """[J] the two ends' observed energies (MTM's, PSM's): >= 0 while passive."""
        return self.mtm_end.observed, self.psm_end.observed
