"""The simulator's two loops: lockstep (stepped by the answers of an effort controller) and
realtime (paced by absolute wall-clock deadlines, so sleep overshoot never accumulates), and
the rate meter both report through."""

from __future__ import annotations

import time

import numpy as np

RATE_PUBLISH_PERIOD = 1.0  # [s, wall]
RATE_LOG_PERIOD = 5.0  # [s, wall]
FIRST_ANSWER_RETRY = 0.05  # [s, wall] lockstep: re-publish the first state until answered
MAX_LAG_PERIODS = 100  # realtime: further behind than this, drop the backlog instead of bursting


# --- loops --------------------------------------------------------------------------


def run_lockstep(sim, executor) -> None:
    """While a servo_jf stream drives the arm: publish, wait for the answer (spinning the
    executor), step. Otherwise (disabled, homing, the arm's own position, Cartesian or move
    command) the simulator steps by itself at real time x real_time_factor. Until stop."""
    rate = RateMeter(sim)
    pacer = Pacer(sim.world.control_period / sim.real_time_factor, rate)
    peers = False
    k = 0
    while not sim.stop.is_set():
        if not sim.core.effort_driven:
            sim.awaiting_ns = None
            if k % sim.state_every == 0:
                sim.publish_state()
            k += 1
            deadline = pacer.next_deadline()
            while (remaining := deadline - time.perf_counter()) > 0 and not sim.stop.is_set():
                executor.spin_once(timeout_sec=min(remaining, 0.1))
            sim.advance()
            rate.tick()
            continue
        if not peers:
            _wait_for_peers(sim, executor)
            peers = True
        _lockstep_step(sim, executor, rate)
        pacer.restart()


def _lockstep_step(sim, executor, rate) -> None:
    with sim.lock:
        sim.answered = False
        sim.reset_requested = False
    sim.awaiting_ns = stamp = sim.publish_state()
    wait = sim.lockstep_timeout if sim.armed else FIRST_ANSWER_RETRY
    deadline = time.perf_counter() + wait
    driven = True
    while not (sim.answered or sim.reset_requested or sim.stop.is_set()):
        remaining = deadline - time.perf_counter()
        if remaining <= 0:
            break
        executor.spin_once(timeout_sec=min(remaining, 0.1))
        driven = sim.core.effort_driven
        if not driven:
            break  # disabled, or another command: nothing answers this state any more
    if sim.stop.is_set() or sim.reset_requested:
        return  # (after a reset: publish the reset state and wait for its answer)
    if sim.answered or not driven:
        sim.advance()
    elif not sim.armed:
        # Nothing answered yet (a controller still connecting): the first state is
        # published again rather than stepped past, so no run starts unanswered.
        _say_waiting(sim, stamp)
        return
    else:
        sim.error(
            f"lockstep: no servo_jf answered the state at t = {stamp * 1e-9:.4f} s within "
            f"lockstep_timeout {sim.lockstep_timeout} s; stepping on with zero effort",
            "lockstep:timeout",
            log_level="warning",
        )
        sim.advance(sim.zero)
    rate.tick()


class Pacer:
    """Absolute wall-clock deadlines, one per period: sleep overshoot never accumulates, and
    a stall longer than MAX_LAG_PERIODS re-anchors instead of bursting to catch up."""

    def __init__(self, period: float, rate):
        self.period, self.rate = period, rate
        self.restart()

    def restart(self) -> None:
        self.start, self.k = time.perf_counter(), 0

    def next_deadline(self) -> float:
        """The wall time [perf_counter s] the next period is due."""
        self.k += 1
        deadline = self.start + self.k * self.period
        now = time.perf_counter()
        if now - deadline > MAX_LAG_PERIODS * self.period:
            self.rate.overruns += 1  # stalled (machine busy): re-anchor rather than burst
            self.restart()
            return now
        return deadline


def _say_waiting(sim, stamp: int) -> None:
    if not sim._said_waiting:
        sim._said_waiting = True
        sim.log.info(
            f"lockstep: holding t = {stamp * 1e-9:.3f} s until a first servo_jf answers it"
        )


def _wait_for_peers(sim, executor) -> None:
    """Lockstep starts once a controller is there, so no state goes unanswered by design."""
    said = False
    while not sim.stop.is_set():
        if sim.crtk.peers_ready():
            sim.audience.refresh()  # whoever is already listening gets every state
            return
        if not said:
            sim.log.info(
                f"lockstep: waiting for a /{sim.arm}/servo_jf publisher and a "
                f"/{sim.arm}/measured_js subscriber"
            )
            said = True
        executor.spin_once(timeout_sec=0.05)


def run_realtime(sim) -> None:
    """Physics paced by absolute wall-clock deadlines (own thread); a failure stops all."""
    try:
        _realtime_loop(sim)
    except Exception as exc:
        sim.failure = exc
        sim.log.fatal(f"physics thread failed: {exc!r}")
        sim.stop.set()
        raise


def _realtime_loop(sim) -> None:
    period = sim.world.control_period / sim.real_time_factor
    rate = RateMeter(sim, period)
    pacer = Pacer(period, rate)
    k = 0
    while not sim.stop.is_set():
        if sim.ambf is not None and sim.ambf.throttled():
            _throttled_period(sim, rate)
            pacer.restart()  # free running resumes from now
            continue
        if k % sim.state_every == 0:
            sim.publish_state()
        k += 1
        wait = pacer.next_deadline() - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        sim.advance()
        rate.tick()


def _throttled_period(sim, rate) -> None:
    """AMBF step throttling: the steps the World client granted, at once, then the state
    (also published every idle period while no step is granted)."""
    from sim_bridge.adapters.ambf import IDLE_PERIOD

    for _ in range(sim.ambf.wait_for_steps(IDLE_PERIOD)):
        sim.advance()
        rate.tick()
    sim.publish_state()


class RateMeter:
    """Control steps per wall second: published every second, logged with period stats."""

    def __init__(self, sim, period: float | None = None):
        self.sim, self.period = sim, period
        self.overruns = 0
        self.periods = np.zeros(10_000)  # ring of step-to-step wall intervals [s]
        self.count = 0
        now = time.perf_counter()
        self.last = now
        self.published_at, self.published_count = now, 0
        self.logged_at, self.logged_count = now, 0

    def tick(self) -> None:
        now = time.perf_counter()
        self.periods[self.count % self.periods.size] = now - self.last
        self.last = now
        self.count += 1
        if now - self.published_at >= RATE_PUBLISH_PERIOD:
            rate = (self.count - self.published_count) / (now - self.published_at)
            self.sim.control.publish_rate(rate)
            self.published_at, self.published_count = now, self.count
        if now - self.logged_at >= RATE_LOG_PERIOD:
            n = min(self.count - self.logged_count, self.periods.size)
            rate = (self.count - self.logged_count) / (now - self.logged_at)
            recent = np.roll(self.periods, -(self.count % self.periods.size))[-n:]
            p50, p99 = np.percentile(recent, [50, 99]) * 1e3
            sim_rate = rate * self.sim.world.control_period
            target = f", target {1.0 / self.period:.1f} Hz" if self.period else ""
            self.sim.log.info(
                f"{self.sim.mode}: {rate:.1f} steps/s{target} ({sim_rate:.2f}x real time), "
                f"period p50 {p50:.3f} ms p99 {p99:.3f} ms max {recent.max() * 1e3:.3f} ms, "
                f"overruns {self.overruns}"
            )
            self.logged_at, self.logged_count = now, self.count
