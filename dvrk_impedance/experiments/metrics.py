"""The run metrics, one definition each, for dvrk-analyze and the scenario checks (pure numpy).

Arrays in, plain numbers out: times in s (increasing), positions in m, forces in N. The
tracking error is ``e(t) = y(t) - d(t)`` (measured minus desired) per Cartesian axis x, y, z.

- events: :func:`push_events` (pushes from a force record), :func:`setpoint_steps`;
- transients: :func:`push_response` (a push: a pulse's free return, with the second-order
  model through its first swing :func:`first_swing_fit` and the least-squares fit of all of it
  :func:`free_response_fit`, or a sustained push's static deflection and stiffness),
  :func:`step_response` (a setpoint jump), :func:`settling_time` shared by them;
- tracking: :func:`tracking_error`; stiffness: :func:`hooke_ratio`; line loops:
  :func:`completion_time`, :func:`arrival_times`; noise: :func:`velocity_noise`.

The model each prediction compares against is in :mod:`.theory`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

AXES = ("x", "y", "z")

DEFAULT_BAND = 5e-4  # m, settling band half-width
DEFAULT_STEP_MIN = 1e-3  # m, smallest setpoint jump between two samples counted as a step
DEFAULT_FORCE_MIN = 0.2  # N, force magnitude that marks a push (onset / release at half)
DEFAULT_STEADY_FRACTION = 0.2  # last fraction of a setpoint step's window taken as steady state
DEFAULT_STEADY = 0.5  # s, the end of a push's hold averaged as its static deflection
DEFAULT_SMOOTHING = 50  # samples of the moving average velocity noise is measured against
PRE_EVENT_WINDOW = 0.05  # s, averaging window for the value before an event
MIN_DEFLECTION = 1e-6  # m, below this the stiffness F/deflection is undefined
MIN_OVERSHOOT = 1e-3  # fraction: a smaller overshoot is noise (it would mean zeta > 0.91)
# A return that swings through the path by less than a second-order system with this damping
# ratio would is reported as "no overshoot: damping ratio NO_OVERSHOOT_ZETA or more": the
# damping of an arm that does not overshoot cannot be read from its return.
NO_OVERSHOOT_ZETA = 0.9


def overshoot_of(zeta: float) -> float:
    """Fractional step overshoot of a 2nd-order system (no zeros): exp(-pi zeta / sqrt(1 -
    zeta^2)), 0 from zeta 1 on. It is also a free return's swing through its rest over its
    starting deflection, when it starts at rest (at the peak of a push)."""
    return math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)) if zeta < 1 else 0.0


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


def setpoint_steps(t: np.ndarray, target: np.ndarray, step_min: float) -> list[int]:
    """Indices k where the desired position (N, 3) jumps by at least ``step_min`` [m] (norm)
    from sample k - 1 to k (NaN samples skipped)."""
    finite = np.flatnonzero(np.all(np.isfinite(target), axis=1))
    jumps = np.linalg.norm(np.diff(target[finite], axis=0), axis=1)
    return [int(finite[i + 1]) for i in np.flatnonzero(jumps >= step_min)]


def push_events(
    t: np.ndarray, force: np.ndarray, force_min: float = DEFAULT_FORCE_MIN
) -> list[tuple[float, float | None]]:
    """(onset, release) of each push in a force record (N, 3) [N] on stamps t (N,) [s]: the
    magnitude first at or above ``force_min``, then first below half of it (release None:
    held to the end)."""
    magnitude = np.linalg.norm(np.nan_to_num(force), axis=1)
    events: list[tuple[float, float | None]] = []
    k = 0
    while True:
        on = np.flatnonzero(magnitude[k:] >= force_min)
        if not len(on):
            return events
        onset = k + int(on[0])
        off = np.flatnonzero(magnitude[onset:] < force_min / 2)
        if not len(off):
            return [*events, (float(t[onset]), None)]
        k = onset + int(off[0])
        events.append((float(t[onset]), float(t[k])))


def free_response_fit(t: np.ndarray, x: np.ndarray) -> dict[str, float] | None:
    """Damping ratio and natural frequency of ``x`` (N,) [m] on stamps t (N,) [s] taken as the
    free response of a second-order system about a rest value: the least-squares fit of
    x[k+2] = a1 x[k+1] + a2 x[k] + c (exact for such a response, sampled evenly; the samples
    are put on an even grid at their median step first), whose two poles z give s = ln(z)/dt,
    omega_n = sqrt(s1 s2), zeta = -(s1 + s2) / (2 omega_n). None with fewer than 10 samples or
    unstable poles."""
    if len(t) < 10:
        return None
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1] + dt / 2, dt)
    xs = np.interp(grid, t, x)
    A = np.column_stack([xs[1:-1], xs[:-2], np.ones(len(xs) - 2)])
    a1, a2, _ = np.linalg.lstsq(A, xs[2:], rcond=None)[0]
    z = np.roots([1.0, -a1, -a2]).astype(complex)
    if np.any(np.abs(z) >= 1) or np.any(z == 0):
        return None
    s = np.log(z) / dt
    omega = math.sqrt(abs(s[0] * s[1]))
    return {"damping_ratio": float(-(s[0] + s[1]).real / (2 * omega)), "omega_n_rad_s": omega}


def first_swing_fit(t: np.ndarray, x: np.ndarray) -> dict[str, float | None]:
    """The second-order model through a free return's first swing: ``x`` (N,) [m] from a
    peak at rest (x[0] > 0) on stamps t (N,) [s] swings through its rest to -Mp x[0] half a
    damped period later; zeta from Mp (:func:`damping_from_overshoot`, exact for a
    second-order system released at rest), omega_n = pi / (half period sqrt(1 - zeta^2)).
    The first swing is the arm's dominant mode; the coupled axes' slower modes that a
    least-squares fit of the whole return also sees (:func:`free_response_fit`) hardly move
    it. None for what the swing does not show (no swing, or still swinging at the end)."""
    j = int(np.argmin(x))
    zeta = damping_from_overshoot(-float(x[j]) / float(x[0])) if x[0] > 0 and x[j] < 0 else None
    if zeta is None or j == len(x) - 1:
        return {"damping_ratio": zeta, "omega_n_rad_s": None}
    half = float(t[j] - t[0])
    return {"damping_ratio": zeta, "omega_n_rad_s": math.pi / (half * math.sqrt(1 - zeta**2))}


def push_response(
    t: np.ndarray,
    dev: np.ndarray,
    t_on: float,
    t_off: float | None,
    *,
    force: np.ndarray | None = None,
    t_end: float | None = None,
    band: float = DEFAULT_BAND,
    steady: float = DEFAULT_STEADY,
) -> dict[str, Any]:
    """One axis' response to a push held from ``t_on`` to ``t_off`` (None: to the end) [s].

    :param t: (N,) stamps, s, increasing. :param dev: (N,) deviation from the path on the axis
        (tracking error), m; NaN samples are dropped. :param force: (N,) force on the axis, N.
    :param t_end: end of the event's window (the next event), default the last sample.

    With s the sign of dev's mean during the push and the hold's steady part its last
    ``steady`` s (at most half of it):

    - ``kind``: ``"sustained push"`` when dev stays within ``band`` of its mean over the steady
      part (the arm came to rest under the push), else ``"pulse push"`` (released before it
      settled; held to the end without settling: ``"sustained push"``, ``settled`` False);
    - ``force_n``: mean force over the steady part (a pulse: over the hold); NaN without
      ``force``;
    - ``peak_deviation_m`` P = max of s dev from the onset to ``t_end`` (from the path);
    - a settled push: ``static_deflection_m`` X = its mean dev L over the steady part minus
      the mean over the ``PRE_EVENT_WINDOW`` before the push (where the arm rested),
      ``stiffness_n_per_m`` = force_n / X (None when |X| < ``MIN_DEFLECTION``),
      ``step_overshoot_ratio`` = max(0, max s (dev - L) during the hold) / |X| and
      ``settling_time_s`` (:func:`settling_time` of dev - L from the onset);
    - a released push, its free return: ``overshoot_ratio`` = max(0, max -s dev after the
      release) / P (how far it swings through the path), ``return_settling_time_s`` (dev
      within ``band`` after the release), and from the peak after the release on:
      ``damping_ratio`` and ``omega_n_rad_s`` of :func:`first_swing_fit`, ``fit_damping_ratio``
      and ``fit_omega_n_rad_s`` of :func:`free_response_fit` (the whole return),
      ``damping_ratio_log_decrement`` where it rings (2 peaks or more above ``band``); with
      ``overshoot_ratio`` under :func:`overshoot_of` (``NO_OVERSHOOT_ZETA``),
      ``damping_ratio`` is None and ``damping_ratio_min`` = ``NO_OVERSHOOT_ZETA``.
    """
    finite = np.isfinite(dev)
    t, dev = t[finite], dev[finite]
    f = np.full_like(t, np.nan) if force is None else np.asarray(force, dtype=float)[finite]
    t_end = float(t[-1]) if t_end is None else float(t_end)
    before = (t < t_on) & (t >= t_on - PRE_EVENT_WINDOW)
    rest = float(dev[before].mean()) if before.any() else 0.0
    d = dev
    hold_end = t_end if t_off is None else t_off
    hold = (t >= t_on) & (t < hold_end) if t_off is not None else (t >= t_on) & (t <= t_end)
    sign = float(np.sign(d[hold].mean())) if hold.any() and d[hold].mean() != 0 else 1.0
    span = max(0.0, hold_end - t_on)
    steady_part = hold & (t >= hold_end - min(steady, span / 2))
    level = float(d[steady_part].mean()) if steady_part.any() else math.nan
    settled = bool(steady_part.any()) and bool(np.all(np.abs(d[steady_part] - level) <= band))
    static = level - rest
    window = (t >= t_on) & (t <= t_end)
    peak = float(np.max(sign * d[window])) if window.any() else math.nan
    out: dict[str, Any] = {
        "kind": "sustained push" if settled or t_off is None else "pulse push",
        "settled": settled,
        "force_n": float(f[steady_part if settled else hold].mean()) if hold.any() else math.nan,
        "peak_deviation_m": peak,
    }
    if settled:
        step = sign * (d[hold] - level)
        out.update(
            static_deflection_m=static,
            stiffness_n_per_m=out["force_n"] / static
            if abs(static) >= MIN_DEFLECTION and math.isfinite(out["force_n"])
            else None,
            step_overshoot_ratio=max(0.0, float(step.max())) / abs(static) if static else None,
            settling_time_s=settling_time(t[hold], d[hold] - level, t_on, band),
        )
    if t_off is None:
        return out
    after = (t >= t_off) & (t <= t_end)
    swing = max(0.0, float(np.max(-sign * d[after]))) if after.any() else 0.0
    overshoot = swing / peak if peak > 0 else None
    out.update(
        overshoot_ratio=overshoot,
        return_settling_time_s=settling_time(t[after], d[after], t_off, band),
        damping_ratio=None,
        omega_n_rad_s=None,
    )
    if overshoot is None or overshoot < overshoot_of(NO_OVERSHOOT_ZETA):
        out["damping_ratio_min"] = NO_OVERSHOOT_ZETA
        return out
    ta, da = t[after], sign * d[after]
    k = int(np.argmax(da))
    out.update(first_swing_fit(ta[k:], da[k:]))
    fit = free_response_fit(ta[k:], da[k:]) or {}
    out["fit_damping_ratio"] = fit.get("damping_ratio")
    out["fit_omega_n_rad_s"] = fit.get("omega_n_rad_s")
    out["damping_ratio_log_decrement"] = damping_from_log_decrement(
        _positive_lobe_peaks(da[k:], band)
    )
    return out
