"""The teleoperation contact scenario's check: numbers from the two arms' traces (the MTM's,
with the PSM's as its `peer`, see trace.read_teleop_trace). Pure: no ROS."""

from __future__ import annotations

import math

import numpy as np

from dvrk_impedance.experiments.teleop_inprocess import TeleopSpec
from dvrk_impedance.experiments.trace import Trace


def teleop_figures(tr: Trace, *, contact_min: float, settle: float) -> dict:
    """The contact scenario's numbers, from the simulators' side: the PSM's measured contact
    force against the feedback force the MTM received, the MTM's speed before and in contact,
    and the two tips' kinetic energy (unit mass) after the contact."""
    psm = tr.peer
    contact = np.linalg.norm(psm.contact, axis=1)
    felt = np.linalg.norm(tr.feedback, axis=1)
    touching = contact > contact_min
    if not touching.any():
        return {"peak_contact_n": float(contact.max()), "touched": False}
    t = tr.time
    k_touch = int(np.flatnonzero(touching)[0])
    t_touch = float(t[k_touch])
    speed = np.linalg.norm(tr.tip_velocity, axis=1)
    energy = 0.5 * speed**2 + 0.5 * np.linalg.norm(psm.tip_velocity, axis=1) ** 2
    target_speed = np.linalg.norm(np.gradient(tr.target, axis=0), axis=1) / np.gradient(tr.t)
    moving = target_speed > 0.5 * np.nanmax(target_speed)
    before = speed[moving & (t < t_touch)]
    during = speed[moving & (t > t_touch + settle)]
    after = energy[t >= t_touch]
    late = energy[t >= t[-1] - settle]
    # Feedback lags the contact by one period (it answers the state that measured it).
    ratio = felt[1:][touching[:-1]] / contact[:-1][touching[:-1]]
    window = t >= t_touch - 0.5
    return {
        "touched": True,
        "contact_time_s": t_touch,
        "peak_contact_n": float(contact.max()),
        "peak_feedback_n": float(felt.max()),
        "feedback_over_contact": float(np.median(ratio)),
        "correlation": float(np.corrcoef(contact[window][:-1], felt[window][1:])[0, 1]),
        "mtm_speed_before_m_s": float(np.median(before)) if before.size else math.nan,
        "mtm_speed_in_contact_m_s": float(np.median(during)) if during.size else math.nan,
        "energy_peak_after_contact": float(after.max()),
        "energy_late_max": float(late.max()),
    }


def check_teleop(scenario, runs, traces):
    """The MTM feels the PSM's contact: the feedback is force_scale times the contact force
    (within ratio_tolerance, relative, below the bound), follows it (correlation), the MTM
    slows in contact (speed ratio under slowdown_max) and the tips' kinetic energy decays."""
    c = scenario.check
    rows, ok = [], True
    for run, tr in zip(runs, traces, strict=True):
        spec = TeleopSpec.from_dict(run.teleop)
        row = teleop_figures(tr, contact_min=c.get("contact_min", 0.5), settle=c.get("settle", 0.5))
        if not row.pop("touched"):
            ok = False
            rows.append({"run": run.label, **row})
            continue
        saturated = row["peak_feedback_n"] >= 0.999 * spec.max_force
        ratio_ok = abs(row["feedback_over_contact"] / spec.force_scale - 1) <= c["ratio_tolerance"]
        slowdown = row["mtm_speed_in_contact_m_s"] / row["mtm_speed_before_m_s"]
        decay = row["energy_late_max"] / row["energy_peak_after_contact"]
        row.update(slowdown=slowdown, energy_decay=decay)
        ok &= (ratio_ok or saturated) and row["correlation"] >= c.get("correlation_min", 0.9)
        ok &= slowdown <= c["slowdown_max"] and decay <= c["energy_decay_max"]
        rows.append({"run": run.label, **row})
    limits = {k: c[k] for k in ("ratio_tolerance", "slowdown_max", "energy_decay_max")}
    return ok, limits, rows
