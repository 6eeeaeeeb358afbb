"""The delayed teleoperation study (config/scenarios/teleop_delay.yaml, check kind
`teleop_delay`): the contact scenario at several one-way delays, the passivity layer on and
off. Numbers from the two arms' traces (checks.trace_run), pure: no ROS.

The channel's energy is measured here at its two ports from what the arms received and
measured, not from the layer's own observers: at the MTM the feedback force it was given
against its measured tip velocity, at the PSM its contact force against the rate of its
setpoint (what its servo tracked), scaled by force_scale / scale (see teleop.passivity).
"""

from __future__ import annotations

import math

import numpy as np

from dvrk_impedance.experiments.teleop_check import teleop_figures
from dvrk_impedance.experiments.teleop_inprocess import TeleopSpec

ENERGY_MIN = -1e-3  # [J] the bound on the channel's observed energy


def channel_energy(tr, power_scale: float) -> np.ndarray:
    """(N,) [J] energy that went into the channel since the start (>= 0: passive), the MTM's
    port plus the PSM's, the sum of each period's power times its length; tr: a teleop run's
    checks.trace_run (the MTM's, with the PSM's as its peer)."""
    dt = np.diff(tr.t, append=tr.t[-1])
    p_mtm = -np.einsum("ij,ij->i", np.nan_to_num(tr.feedback), tr.tip_velocity)
    setpoint = tr.peer.target
    v_cmd = np.zeros_like(setpoint)
    v_cmd[1:] = np.diff(setpoint, axis=0) / np.diff(tr.t)[:, None]
    v_cmd = np.nan_to_num(v_cmd)  # no setpoint yet: no command, no power
    p_psm = power_scale * np.einsum("ij,ij->i", tr.peer.contact, v_cmd)
    return np.cumsum((p_mtm + p_psm) * dt)


def commanded_speed(tr) -> np.ndarray:
    """(N,) [m/s] the speed of the MTM's commanded (the hand's) target."""
    return np.linalg.norm(np.gradient(tr.target, axis=0), axis=1) / np.gradient(tr.t)


def delay_figures(tr, spec: TeleopSpec, *, contact_min: float, settle: float) -> dict:
    """A run's numbers: contact peak, the MTM's top speed over its commanded one, the
    channel's lowest energy, and the kinetic energy's decay (teleop_check.teleop_figures)."""
    base = teleop_figures(tr, contact_min=contact_min, settle=settle)
    energy = channel_energy(tr, spec.force_scale / spec.scale)
    speed = np.linalg.norm(tr.tip_velocity, axis=1)
    row = {
        "delay_s": spec.delay,
        "passivity": spec.passivity,
        "peak_contact_n": base["peak_contact_n"],
        "mtm_speed_max_m_s": float(speed.max()),
        "commanded_speed_m_s": float(np.nanmax(commanded_speed(tr))),
        "energy_min_j": float(energy.min()),
        "energy_end_j": float(energy[-1]),
    }
    row["speed_ratio"] = row["mtm_speed_max_m_s"] / row["commanded_speed_m_s"]
    if base["touched"]:
        row["energy_decay"] = base["energy_late_max"] / base["energy_peak_after_contact"]
    else:
        row["energy_decay"] = math.nan
    return row


def check_teleop_delay(scenario, runs, traces):
    """With the layer on, at every delay: the contact peak within peak_ratio_max of the
    zero-delay run's without the layer (the teleop as it is undelayed), the MTM never faster
    than speed_ratio_max times its commanded speed, the channel's energy never under
    energy_min [J], and the kinetic energy decaying (under energy_decay_max of its peak after
    the contact). Without it, the runs at the delays in `unstable_without_layer` must fail
    one of those (reported `stable: false`)."""
    c = scenario.check
    specs = [TeleopSpec.from_dict(run.teleop) for run in runs]
    rows = [
        {"run": run.label, **delay_figures(tr, spec, contact_min=c.get("contact_min", 0.5),
                                           settle=c.get("settle", 0.5))}
        for run, tr, spec in zip(runs, traces, specs, strict=True)
    ]  # fmt: skip
    reference = [r for r, s in zip(rows, specs, strict=True) if s.delay == 0 and not s.passivity]
    if not reference:
        raise ValueError(f"{scenario.name}: needs a run with delay 0 and passivity false")
    peak0 = reference[0]["peak_contact_n"]
    energy_min = c.get("energy_min", ENERGY_MIN)
    ok = True
    for row, spec in zip(rows, specs, strict=True):
        row["peak_ratio"] = row["peak_contact_n"] / peak0
        row["stable"] = bool(
            row["peak_ratio"] <= c["peak_ratio_max"]
            and row["speed_ratio"] <= c["speed_ratio_max"]
            and row["energy_min_j"] >= energy_min
            and row["energy_decay"] <= c["energy_decay_max"]
        )
        if spec.passivity:
            ok &= row["stable"]
        elif any(math.isclose(spec.delay, d) for d in c.get("unstable_without_layer", [])):
            ok &= not row["stable"]
    limits = {k: c[k] for k in ("peak_ratio_max", "speed_ratio_max", "energy_decay_max")}
    limits["energy_min"] = energy_min
    limits["unstable_without_layer"] = list(c.get("unstable_without_layer", []))
    return ok, limits, rows


def delay_figure(scenario, runs, traces, path):
    """Contact force, MTM speed and the channel's energy against time, one line per run
    (a colour per delay; solid: the layer on, dashed: off)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    specs = [TeleopSpec.from_dict(run.teleop) for run in runs]
    delays = sorted({s.delay for s in specs})
    colours = plt.get_cmap("viridis")(np.linspace(0, 0.9, len(delays)))
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
    for spec, tr in zip(specs, traces, strict=True):
        colour = colours[delays.index(spec.delay)]
        style = "-" if spec.passivity else "--"
        label = f"{spec.delay * 1e3:g} ms, layer {'on' if spec.passivity else 'off'}"
        t = tr.time
        kw = {"color": colour, "ls": style, "lw": 1.0, "label": label}
        axes[0].plot(t, np.linalg.norm(tr.peer.contact, axis=1), **kw)
        axes[1].plot(t, 1e3 * np.linalg.norm(tr.tip_velocity, axis=1), **kw)
        axes[2].plot(t, 1e3 * channel_energy(tr, spec.force_scale / spec.scale), **kw)
    axes[0].set_ylabel("PSM contact |f| [N]")
    axes[1].set_ylabel("MTM tip speed [mm/s]")
    axes[2].set_ylabel("channel energy [mJ]")
    axes[2].axhline(1e3 * scenario.check.get("energy_min", ENERGY_MIN), color="r", lw=0.6)
    axes[2].set_yscale("symlog", linthresh=1.0)
    axes[2].set_xlabel("simulated time [s]")
    axes[0].set_title(scenario.title, fontsize=9, wrap=True)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
