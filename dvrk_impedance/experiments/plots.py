"""Figures: dvrk-analyze's per-arm plots of a bag, and one figure per scenario (matplotlib, Agg).

Every panel carries its own title or axis labels and a legend naming each line; a panel with
no data (no push, no contact) is left out rather than drawn as a flat zero line.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from dvrk_impedance.experiments.metrics import AXES
from dvrk_impedance.experiments.theory import predicted_response
from dvrk_impedance.experiments.trace import find_arms, has_wrenches, sorted_by_stamp
from dvrk_impedance.topics import desired_pose


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path, written: list[str], dpi: int = 100) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    written.append(str(path))


# --- dvrk-analyze ---------------------------------------------------------------------------


def _position(plt, bag, name, t0):
    ns = f"/{name}"
    t_m, p_m = sorted_by_stamp(bag.topic(f"{ns}/measured_cp"), "position")
    sp = desired_pose(bag.topics, name)
    t_s, p_s = sorted_by_stamp(bag.topic(sp), "position") if sp else (None, None)
    fig, axs = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for k, axis in enumerate(AXES):
        axs[k].plot(t_m - t0, p_m[:, k] * 1e3, label="measured_cp")
        if t_s is not None:
            axs[k].plot(t_s - t0, p_s[:, k] * 1e3, "--", label="setpoint_cp")
        axs[k].set_ylabel(f"{axis} [mm]")
        axs[k].grid(True)
        axs[k].legend(loc="best", fontsize="small")
    axs[0].set_title(f"{name}: desired vs actual tip position")
    axs[-1].set_xlabel("time [s]")
    return fig


def _velocity(plt, bag, name, t0):
    ns = f"/{name}"
    cv = f"{ns}/measured_cv"
    if cv in bag.topics and bag.topics[cv].count and "linear" in bag.topic(cv):
        t_v, v = sorted_by_stamp(bag.topic(cv), "linear")
        source = "measured_cv"
    else:
        t_v, p = sorted_by_stamp(bag.topic(f"{ns}/measured_cp"), "position")
        v = np.gradient(p, t_v, axis=0) if len(t_v) > 1 else p * 0
        source = "d/dt measured_cp"
    fig, ax = plt.subplots(figsize=(8, 4))
    for k, axis in enumerate(AXES):
        ax.plot(t_v - t0, v[:, k] * 1e3, label=axis)
    ax.set(
        title=f"{name}: tip linear velocity ({source})", xlabel="time [s]", ylabel="velocity [mm/s]"
    )
    ax.grid(True)
    ax.legend(loc="best")
    return fig


def _joint_torque(plt, bag, name, t0):
    jf = f"/{name}/servo_jf"
    if not (jf in bag.topics and bag.topics[jf].count and "effort" in bag.topic(jf)):
        return None
    data = bag.topic(jf)
    t_j, effort = sorted_by_stamp(data, "effort")
    fig, ax = plt.subplots(figsize=(8, 4))
    for j in range(effort.shape[1]):
        label = data.names[j] if j < len(data.names) else f"joint {j}"
        ax.plot(t_j - t0, effort[:, j], label=label)
    ax.set(
        title=f"{name}: commanded joint torques (servo_jf)",
        xlabel="time [s]",
        ylabel="effort [N·m or N]",
    )
    ax.grid(True)
    ax.legend(loc="best", fontsize="small", ncol=2)
    return fig


def _force(plt, bag, name, t0):
    ns = f"/{name}"
    labels = {"spatial/measured_cf": "contact (measured_cf)", "sim/applied_wrench": "push"}
    sources = [s for s in labels if has_wrenches(bag, f"{ns}/{s}")]
    if not sources:
        return None
    fig, ax = plt.subplots(figsize=(8, 4))
    for s, style in zip(sources, ("-", "--"), strict=False):
        t_f, f = sorted_by_stamp(bag.topic(f"{ns}/{s}"), "force")
        for k, axis in enumerate(AXES):
            ax.plot(t_f - t0, f[:, k], style, label=f"{labels[s]} {axis}")
    ax.set(title=f"{name}: force on the tip", xlabel="time [s]", ylabel="force [N]")
    ax.grid(True)
    ax.legend(loc="best", fontsize="small")
    return fig


def analysis_plots(bag, out_dir: str | Path, arm: str | None = None) -> list[str]:
    """Write PNG plots per arm into ``out_dir`` (created); returns their paths.

    ``<arm>_position.png``: desired vs actual x/y/z; ``<arm>_velocity.png``: measured_cv linear
    velocity (or the finite difference of measured_cp); ``<arm>_joint_torque.png``: servo_jf
    efforts; ``<arm>_force.png``: tip force (measured_cf and applied wrench), when recorded.
    Time axis: stamps relative to the first measured_cp stamp, s.
    """
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    for name in [arm] if arm else find_arms(bag):
        t0 = float(sorted_by_stamp(bag.topic(f"/{name}/measured_cp"), "position")[0][0])
        for kind, draw in (
            ("position", _position),
            ("velocity", _velocity),
            ("joint_torque", _joint_torque),
            ("force", _force),
        ):
            fig = draw(plt, bag, name, t0)
            if fig is not None:
                _save(plt, fig, out / f"{name}_{kind}.png", written)
    return written


# --- scenarios ------------------------------------------------------------------------------


def _signal(kind: str, check: dict, run, tr, ax) -> str:
    """Draw the signal a scenario's claim is about for one run; returns the y label."""
    t, label = tr.t - tr.t[0], run.label
    if kind == "hold":
        ax.plot(t, np.max(np.abs(tr.q - tr.q[0]), axis=1), label=label)
        return "max |q - q0| [rad]"
    if kind == "tracking":
        ax.plot(t, 1e3 * np.linalg.norm(tr.error, axis=1), label=label)
        return "|p - p_d| [mm]"
    if kind == "stiffness":  # what the check uses: the simulator's tip and push
        a = "xyz".index(check.get("axis", "y"))
        (line,) = ax.plot(t, 1e3 * (tr.tip[:, a] - tr.tip[0, a]), label=f"{label} measured_cp")
        K = float(run.values.get("stiffness", run.controller["stiffness"][a]))
        ax.plot(t, 1e3 * tr.push[:, a] / K, "--", color=line.get_color(), lw=0.8,
                label=f"{label} push / K")  # fmt: skip
        return f"{'xyz'[a]} - {'xyz'[a]}(0) [mm]"
    if kind in ("disturbance", "damping"):
        a = "xyz".index(check.get("axis", "y"))
        (line,) = ax.plot(t, 1e3 * tr.error[:, a], label=f"{label} measured")
        if kind == "damping":
            from dvrk_impedance.model.robot import load

            theory = predicted_response(load(run.robot), run, tr, a)
            ax.plot(theory["t"], 1e3 * theory["full"], ":", color=line.get_color(),
                    label=f"{label} second-order model")  # fmt: skip
        return f"{'xyz'[a]} - {'xyz'[a]}_d [mm]"
    if kind == "teleop":  # the PSM follows scale x the MTM, until the block stops it
        d = int(np.argmax(np.abs(run.controller.get("trajectory_direction", [1, 0, 0]))))
        scale = float(run.teleop.get("scale", 0.2))
        ax.plot(t, 1e3 * (tr.tip[:, d] - tr.tip[0, d]), label=f"{label} MTM tip")
        ax.plot(t, 1e3 * (tr.target[:, d] - tr.target[0, d]), ":", label=f"{label} MTM target")
        psm = tr.peer.tip[:, d] - tr.peer.tip[0, d]
        ax.plot(t, 1e3 * psm / scale, "--", label=f"{label} PSM tip / scale")
        return f"{'xyz'[d]} - {'xyz'[d]}(0) [mm]"
    if kind == "selective":
        for i, name in enumerate("xyz"):
            ax.plot(t, 1e3 * tr.error[:, i], label=f"{label} {name}")
        return "p - p_d [mm]"
    d = int(np.argmax(np.abs(run.controller.get("trajectory_direction", [1, 0, 0]))))
    (line,) = ax.plot(t, 1e3 * (tr.tip[:, d] - tr.tip[0, d]), label=f"{label} tip")
    target = 1e3 * (tr.target[:, d] - tr.target[0, d])
    ax.plot(t, target, ":", color=line.get_color(), label=f"{label} target")
    for name, p in tr.objects.items():
        if np.nanmax(np.abs(p - p[0])) >= 1e-4:  # the moving objects, not the static table
            ax.plot(t, 1e3 * (p[:, d] - p[0, d]), "--", label=f"{label} {name}")
    return f"{'xyz'[d]} - {'xyz'[d]}(0) [mm]"


def scenario_figure(scenario, traces: list, path) -> Path:
    """One PNG per scenario: the signal its claim is about, per run, and, when any run was
    pushed or touched something, the forces on the tip below it."""
    plt = _pyplot()
    kind = scenario.check["kind"]
    if kind == "teleop_delay":  # its own three panels (experiments.teleop_delay)
        from dvrk_impedance.experiments.teleop_delay import delay_figure

        return delay_figure(scenario, scenario.runs, traces, path)
    forces = any(np.any(tr.push) or np.any(tr.contact) or tr.peer is not None for tr in traces)
    if forces:
        fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), height_ratios=(3, 1))
    else:
        fig, top = plt.subplots(figsize=(8, 4.5))
    for run, tr in zip(scenario.runs, traces, strict=True):
        top.set_ylabel(_signal(kind, scenario.check, run, tr, top))
        if not forces:
            continue
        t = tr.t - tr.t[0]
        if np.any(tr.push):
            bottom.plot(t, np.linalg.norm(tr.push, axis=1), label=f"{run.label}: push applied")
        if np.any(tr.contact):
            bottom.plot(
                t, np.linalg.norm(tr.contact, axis=1), label=f"{run.label}: contact on the tip"
            )
        if tr.peer is not None:
            bottom.plot(t, np.linalg.norm(tr.peer.contact, axis=1), label="PSM contact force")
            bottom.plot(t, np.linalg.norm(tr.feedback, axis=1), label="MTM feedback force")
    top.set_title("\n".join(textwrap.wrap(scenario.title, 85)), fontsize=10)
    top.grid(True, alpha=0.3)
    if len(scenario.runs) <= 6 or kind != "hold":
        top.legend(fontsize=7, ncol=2)
    if forces:
        bottom.set_ylabel("|force| [N]")
        bottom.grid(True, alpha=0.3)
        bottom.legend(fontsize=7, ncol=2)
    (bottom if forces else top).set_xlabel("simulated time [s]")
    path = Path(path)
    _save(plt, fig, path, [], dpi=90)
    return path
