"""The instants worth a keyframe in a recorded run (numpy only).

From what the simulator recorded: pushes start and end where the applied wrench turns on and
off, contact begins where the scene's force on the tip first exceeds CONTACT_FORCE, the
deflection is the tip's distance from the controller's target (`setpoint_cp`, the last one
sent at or before each tip sample), and the run's start and end. Too few events are filled
with the middles of the longest gaps, too many are cut by priority (the order below).
"""

from __future__ import annotations

import numpy as np

__all__ = ["events", "keyframes", "CONTACT_FORCE"]

CONTACT_FORCE = 0.1  # [N] contact force above which the tip touches the scene
MIN_GAP = 0.001  # of the run's duration: events closer than this show the same frame


def _pushes(applied) -> list[tuple[float, str]]:
    if applied is None:
        return []
    t, f = applied
    magnitude = np.linalg.norm(f, axis=1)
    on = magnitude > 0
    out = []
    for k in np.flatnonzero(np.diff(on.astype(int)) != 0) + 1:
        out.append((float(t[k]), "push starts" if on[k] else "push ends"))
    if on.size and on[0]:
        out.insert(0, (float(t[0]), "push starts"))
    return out


def _contact(contact) -> list[tuple[float, str]]:
    if contact is None:
        return []
    t, f = contact
    magnitude = np.linalg.norm(f, axis=1)
    touching = np.flatnonzero(magnitude > CONTACT_FORCE)
    if not touching.size:
        return []
    peak = int(np.argmax(magnitude))
    return [
        (float(t[touching[0]]), "contact begins"),
        (float(t[peak]), "max contact"),
    ]


def _deflection(setpoint, tip) -> list[tuple[float, str]]:
    if setpoint is None or tip is None or not len(setpoint[0]) or not len(tip[0]):
        return []
    ts, target = setpoint
    tt, p = tip
    k = np.searchsorted(ts, tt, side="right") - 1
    valid = k >= 0
    if not valid.any():
        return []
    error = np.full(len(tt), -1.0)
    error[valid] = np.linalg.norm(p[valid] - target[k[valid]], axis=1)
    peak = int(np.argmax(error))
    return [(float(tt[peak]), f"max deflection {error[peak] * 1e3:.1f} mm")]


def events(run) -> list[tuple[float, str]]:
    """(time [s], label) of the run's events, by priority (not time order)."""
    found = [(run.start, "start")]
    found += _pushes(run.applied)
    found += _deflection(run.setpoint, run.tip)
    found += _contact(run.contact)
    found.append((run.end, "end"))
    return found


def keyframes(run, count: int = 6) -> list[tuple[float, str]]:
    """`count` (time [s], label) pairs in time order, the run's events first (see module)."""
    duration = max(run.end - run.start, 1e-9)
    chosen: list[tuple[float, str]] = []
    for t, label in events(run):
        if all(abs(t - c) > MIN_GAP * duration for c, _ in chosen):
            chosen.append((t, label))
    ends = [c for c in chosen if c[1] in ("start", "end")]
    chosen = ends + [c for c in chosen if c[1] not in ("start", "end")][: max(count - 2, 0)]
    chosen.sort()
    if len(chosen) < 2:  # a single instant: nothing to spread over
        return (chosen * count)[:count]
    while len(chosen) < count:
        gaps = [b[0] - a[0] for a, b in zip(chosen[:-1], chosen[1:], strict=True)]
        k = int(np.argmax(gaps))
        chosen.insert(k + 1, ((chosen[k][0] + chosen[k + 1][0]) / 2.0, ""))
    return chosen[:count]
