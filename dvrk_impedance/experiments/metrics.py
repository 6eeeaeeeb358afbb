"""The run metrics, one definition each, for dvrk-analyze and the scenario checks (pure numpy).

Arrays in, plain numbers out: times in s (increasing), positions in m, forces in N. The
tracking error is ``e(t) = y(t) - d(t)`` (measured minus desired) per Cartesian axis x, y, z.

- transients: :func:`step_response` (a setpoint jump or a sustained push), :func:`pulse_response`
  (a push that is released: the return), :func:`settling_time` shared by both;
- tracking: :func:`tracking_error`; stiffness: :func:`hooke_ratio`; line loops:
  :func:`completion_time`; noise: :func:`velocity_noise`;
- theory: :func:`second_order_response`, the response of ``Lambda e'' + D e' + K e = F(t)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

AXES = ("x", "y", "z")

DEFAULT_BAND = 5e-4  # m, settling band half-width
DEFAULT_STEP_MIN = 1e-3  # m, smallest setpoint jump between two samples counted as a step
DEFAULT_FORCE_MIN = 0.2  # N, force magnitude that marks a push (onset / release at half)
DEFAULT_STEADY_FRACTION = 0.2  # last fraction of the response window taken as steady state
PRE_EVENT_WINDOW = 0.05  # s, averaging window for the value before an event
MIN_DEFLECTION = 1e-6  # m, below this the stiffness F/deflection is undefined
MIN_OVERSHOOT = 1e-3  # fraction: a smaller overshoot is noise (it would mean zeta > 0.91)


def interpolate_setpoint(
    t_measured: np.ndarray, t_setpoint: np.ndarray, p_setpoint: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Desired position at the measured stamps.

    :param t_measured: (N,) measured stamps, s, increasing.
    :param t_setpoint: (M,) setpoint stamps, s.
    :param p_setpoint: (M, 3) desired positions, m.
    :returns: (mask (N,) bool of measured samples inside the setpoint's span,
        d (K, 3) desired positions at ``t_measured[mask]``).
    """
    order = np.argsort(t_setpoint, kind="stable")
    ts, ps = t_setpoint[order], p_setpoint[order]
    mask = (t_measured >= ts[0]) & (t_measured <= ts[-1])
    tm = t_measured[mask]
    d = np.column_stack([np.interp(tm, ts, ps[:, k]) for k in range(ps.shape[1])])
    return mask, d


def damping_from_overshoot(overshoot: float) -> float | None:
    """Damping ratio of a 2nd-order system (no zeros) from its fractional step overshoot.

    ``zeta = -ln(Mp) / sqrt(pi^2 + ln(Mp)^2)`` for ``0 < Mp < 1``; None for ``Mp <= 0``
    (no overshoot: ``zeta >= 1``, not identifiable) and 0 for ``Mp >= 1``.
    """
    if overshoot <= 0.0:
        return None
    if overshoot >= 1.0:
        return 0.0
    log_mp = math.log(overshoot)
    return -log_mp / math.sqrt(math.pi**2 + log_mp**2)


def damping_from_log_decrement(peaks: list[float]) -> float | None:
    """Damping ratio from successive same-sign peak amplitudes ``x0, x1, ... xn`` (> 0).

    ``delta = ln(x0 / xn) / n``, ``zeta = delta / sqrt(4 pi^2 + delta^2)``; None for < 2 peaks.
    """
    if len(peaks) < 2 or peaks[0] <= 0 or peaks[-1] <= 0:
        return None
    delta = math.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    return delta / math.sqrt(4 * math.pi**2 + delta**2)


def _positive_lobe_peaks(dev: np.ndarray, floor: float) -> list[float]:
    """Maximum of ``dev`` over each run where ``dev > 0`` whose maximum exceeds ``floor``."""
    peaks: list[float] = []
    positive = dev > 0
    edges = np.flatnonzero(np.diff(positive.astype(np.int8))) + 1
    bounds = np.concatenate(([0], edges, [len(dev)]))
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        if positive[start]:
            peak = float(dev[start:stop].max())
            if peak > floor:
                peaks.append(peak)
    return peaks


def settling_time(t: np.ndarray, dev: np.ndarray, t_from: float, band: float) -> float | None:
    """Time after ``t_from`` of the first sample from which ``|dev| <= band`` holds to the end.

    :param t: (N,) stamps, s, increasing, all ``>= t_from``. :param dev: (N,) deviation from
        the settled value, m. :returns: 0 if always inside; None if the last sample is outside
        (not settled).
    """
    outside = np.abs(dev) > band
    if not outside.any():
        return 0.0
    if outside[-1]:
        return None
    return float(t[int(np.flatnonzero(outside)[-1]) + 1] - t_from)


def step_response(
    t: np.ndarray,
    y: np.ndarray,
    t_event: float,
    *,
    t_end: float | None = None,
    band: float = DEFAULT_BAND,
    steady_fraction: float = DEFAULT_STEADY_FRACTION,
) -> dict[str, Any]:
    """Transient metrics of one axis after a step (setpoint jump or force onset).

    :param t: (N,) stamps, s, increasing. :param y: (N,) measured position on the axis, m.
    :param t_event: time of the step, s. :param t_end: end of the response window (default
        last sample). :param band: settling band half-width, m.

    Definitions, over the window ``t_event <= t <= t_end``:

    - ``initial_m`` y0: mean of y over the ``PRE_EVENT_WINDOW`` s before ``t_event`` (first
      window sample if there is none);
    - ``final_m`` yf: mean of y over the last ``steady_fraction`` of the window;
    - ``step_m`` A = yf - y0;
    - ``overshoot_pct`` = 100 * max(0, max_t sign(A) (y - yf)) / |A|, i.e. the peak excursion
      past the final value as a percentage of the step; None when |A| < band;
    - ``peak_time_s``: time of that peak after ``t_event``;
    - ``settling_time_s``: :func:`settling_time` of ``y - yf`` within ``band``;
    - ``damping_ratio``: from the overshoot (:func:`damping_from_overshoot`), None without
      overshoot (below ``MIN_OVERSHOOT``);
    - ``damping_ratio_log_decrement``: from the successive peaks of sign(A)(y - yf) above
      ``band`` (:func:`damping_from_log_decrement`), None with fewer than 2 peaks.
    """
    t_end = float(t[-1]) if t_end is None else float(t_end)
    window = (t >= t_event) & (t <= t_end)
    result: dict[str, Any] = {
        "event_time_s": float(t_event),
        "window_end_s": t_end,
        "initial_m": None,
        "final_m": None,
        "step_m": None,
        "overshoot_pct": None,
        "peak_time_s": None,
        "settling_time_s": None,
        "damping_ratio": None,
        "damping_ratio_log_decrement": None,
    }
    if window.sum() < 3:
        return result
    tw, yw = t[window], y[window]
    before = (t < t_event) & (t >= t_event - PRE_EVENT_WINDOW)
    y0 = float(y[before].mean()) if before.any() else float(yw[0])
    steady = tw >= t_end - steady_fraction * (t_end - t_event)
    yf = float(yw[steady].mean())
    step = yf - y0
    result.update(initial_m=y0, final_m=yf, step_m=step)
    result["settling_time_s"] = settling_time(tw, yw - yf, t_event, band)
    if abs(step) >= band:
        dev = np.sign(step) * (yw - yf)
        k = int(np.argmax(dev))
        overshoot = max(0.0, float(dev[k])) / abs(step)
        result["overshoot_pct"] = 100.0 * overshoot
        if overshoot >= MIN_OVERSHOOT:
            result["peak_time_s"] = float(tw[k] - t_event)
            result["damping_ratio"] = damping_from_overshoot(overshoot)
        peaks = _positive_lobe_peaks(dev, band)
        result["damping_ratio_log_decrement"] = damping_from_log_decrement(peaks)
    return result


def pulse_response(
    t: np.ndarray, dev: np.ndarray, t_on: float, t_off: float, *, band: float = DEFAULT_BAND
) -> dict[str, float | None]:
    """The return after a push that starts at ``t_on`` and is released at ``t_off``.

    :param t: (N,) stamps, s. :param dev: (N,) deviation from the path on the pushed axis, m
        (NaN samples are dropped). Definitions, with s the sign of the mean deviation during
        the push:

    - ``peak_deviation_m`` P = max over ``t >= t_on`` of s dev;
    - ``overshoot_ratio`` = max(0, max over ``t >= t_off`` of -s dev) / P: how far the arm
      swings through the path on its way back, as a fraction of how far it was pushed;
    - ``settling_time_s``: :func:`settling_time` of dev within ``band`` after ``t_off``.
    """
    finite = np.isfinite(dev)
    t, dev = t[finite], dev[finite]
    during = (t >= t_on) & (t <= t_off)
    sign = float(np.sign(dev[during].mean())) if during.any() else 1.0
    after_on, after_off = t >= t_on, t >= t_off
    peak = float(np.max(sign * dev[after_on]))
    swing = max(0.0, float(np.max(-sign * dev[after_off])))
    return {
        "peak_deviation_m": peak,
        "overshoot_ratio": swing / peak if peak > 0 else None,
        "settling_time_s": settling_time(t[after_off], dev[after_off], t_off, band),
    }


def tracking_error(error: np.ndarray) -> dict[str, float]:
    """RMS and maximum of the error's norm |e(t)| over its finite samples, m."""
    e = np.linalg.norm(error, axis=1)
    e = e[np.isfinite(e)]
    return {"rms_error_m": float(np.sqrt(np.mean(e**2))), "max_error_m": float(np.max(e))}


def hooke_ratio(force: float, deflection: float, stiffness: float) -> float | None:
    """F / (K x): 1 where the force and the deflection it causes obey Hooke's law with K.

    None when the deflection is below ``MIN_DEFLECTION`` (the ratio would be noise).
    """
    if abs(deflection) < MIN_DEFLECTION:
        return None
    return force / (stiffness * deflection)


def completion_time(t: np.ndarray, tip: np.ndarray, end: np.ndarray, band: float) -> float:
    """Time of the last sample at which the tip is farther than ``band`` from ``end`` (3,).

    The run is complete from then on: the tip stays within ``band`` of the path's end.
    """
    far = np.linalg.norm(tip - end, axis=1) > band
    return float(t[far].max()) if far.any() else 0.0


def arrival_times(t: np.ndarray, tip: np.ndarray, goals: np.ndarray, band: float) -> list:
    """Times at which the tip (N, 3) reaches each goal of ``goals`` (M, 3) in turn, within
    ``band``: goal k counts only after goal k - 1 was reached. As many times as goals reached."""
    times: list[float] = []
    start = 0
    for goal in goals:
        near = np.flatnonzero(np.linalg.norm(tip[start:] - goal, axis=1) <= band)
        if not len(near):
            break
        start += int(near[0])
        times.append(float(t[start]))
    return times


def velocity_noise(v: np.ndarray, width: int) -> float:
    """Peak |v - moving average of v over ``width`` samples|, m/s: the jitter a smooth motion
    would not have (the first and last ``width`` samples, where the average is cut, left out)."""
    kernel = np.ones(width) / width
    smooth = np.column_stack([np.convolve(v[:, i], kernel, mode="same") for i in range(3)])
    return float(np.linalg.norm(v - smooth, axis=1)[width:-width].max())


def first_step(t_sp: np.ndarray, p_sp: np.ndarray, step_min: float) -> float | None:
    """Stamp of the sample after the largest jump between consecutive setpoints, if >= step_min."""
    if len(t_sp) < 2:
        return None
    jumps = np.abs(np.diff(p_sp))
    k = int(np.argmax(jumps))
    return float(t_sp[k + 1]) if jumps[k] >= step_min else None


def push_window(t_f: np.ndarray, force: np.ndarray, force_min: float) -> tuple[float, float]:
    """(onset, release) stamps of a push: |F| first >= force_min, then first < force_min / 2.

    NaN onset when no push; release = last stamp when the push lasts to the end.
    """
    magnitude = np.linalg.norm(force, axis=1)
    on = np.flatnonzero(magnitude >= force_min)
    if len(on) == 0:
        return math.nan, math.nan
    onset = int(on[0])
    off = np.flatnonzero(magnitude[onset:] < force_min / 2)
    release = float(t_f[onset + off[0]]) if len(off) else float(t_f[-1])
    return float(t_f[onset]), release


# --- theory ---------------------------------------------------------------------------------


def _expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential: scaling and squaring of a degree-16 Taylor series (numpy has none;
    exact enough for the small, well-conditioned state matrices used here)."""
    norm = np.linalg.norm(A, 1)
    squarings = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0 else 0
    X = A / 2**squarings
    term, out = np.eye(len(A)), np.eye(len(A))
    for k in range(1, 17):
        term = term @ X / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def second_order_response(
    Lambda: np.ndarray,
    D: np.ndarray,
    K: np.ndarray,
    pushes: list[tuple[float, np.ndarray]],
    t: np.ndarray,
) -> np.ndarray:
    """Response e(t) of ``Lambda e'' + D e' + K e = F(t)`` from rest, F piecewise constant.

    :param Lambda, D, K: (n, n) inertia, damping, stiffness. :param pushes: (time [s], force
        (n,)) pairs, each force held until the next. :param t: (N,) sample times, s, evenly
        spaced from 0. :returns: (N, n) e at the samples, exact for that input (zero-order
        hold on the sample grid: a push starts at the first sample at or after its time).
    """
    n = len(K)
    dt = float(t[1] - t[0])
    M_inv = np.linalg.inv(Lambda)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n], A[n:, n:] = -M_inv @ K, -M_inv @ D
    augmented = np.zeros((3 * n, 3 * n))
    augmented[: 2 * n, : 2 * n] = A * dt
    augmented[n : 2 * n, 2 * n :] = M_inv * dt
    Phi = _expm(augmented)
    Ad, Bd = Phi[: 2 * n, : 2 * n], Phi[: 2 * n, 2 * n :]
    force = np.zeros((len(t), n))
    for at, f in sorted(pushes, key=lambda p: p[0]):
        force[t >= at - 1e-9] = f
    x = np.zeros(2 * n)
    out = np.zeros((len(t), n))
    for k in range(len(t)):
        out[k] = x[:n]
        x = Ad @ x + Bd @ force[k]
    return out
