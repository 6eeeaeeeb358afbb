"""The coupled teleop loop's stability against its loop gain and delay, in lockstep.

    .venv/bin/python bench/teleop_stability.py [--force-scales 0.1 0.2 0.5 1.0] [--delays 0 0.3]

Runs config/scenarios/teleop_contact.yaml (in-process, deterministic) for each force_scale and
feedback_delay and prints, per point, the loop gain k_fb = force_scale x scale x k_psm over
the MTM's stiffness K (k_fb measured: the feedback force's slope against the MTM's travel in
contact), the delayed spring's k_fb x delay over the MTM's damping D (the
passivity margin of a spring fed back late), and what the run did: the MTM's speed ratio in
contact, the tips' kinetic energy at the end over its peak after contact (stable: well under
1), and the peak contact force.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from pathlib import Path

import numpy as np
import yaml

from dvrk_impedance.experiments import checks, scenarios, theory
from dvrk_impedance.experiments.teleop_check import teleop_figures
from dvrk_impedance.experiments.teleop_inprocess import run_teleop
from dvrk_impedance.model.robot import config_dir, load
from sim_bridge.arm import default_gains


def feedback_stiffness(tr, contact_time: float) -> float:
    """[N/m] the spring the MTM feels in contact: the slope of the feedback force against the
    MTM tip's travel along z while the hand still moves, from the run's own signals."""
    t = tr.time
    window = (t > contact_time + 0.3) & (t < 2.3)
    slope = np.polyfit(tr.tip[window, 2], np.linalg.norm(tr.feedback[window], axis=1), 1)[0]
    return float(abs(slope))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--force-scales", type=float, nargs="+", default=[0.1, 0.2, 0.5, 1.0])
    parser.add_argument("--delays", type=float, nargs="+", default=[0.0, 0.3])
    args = parser.parse_args()
    path = config_dir() / "scenarios" / "teleop_contact.yaml"
    base = yaml.safe_load(path.read_text())
    mtm = load("mtm")
    K = float(base["controller"]["stiffness"][2])
    Lambda = theory.task_inertia(mtm, mtm.home)[0][2, 2]
    D = 2 * float(base["controller"]["damping_ratio"]) * np.sqrt(Lambda * K)
    psm = load("psm")
    k_insertion = default_gains(psm)[0][psm.joint_names.index("outer_insertion")]
    print(
        f"K {K:g} N/m, D {D:.1f} N s/m (Lambda_zz {Lambda:.2f} kg), PSM insertion servo gain "
        f"{k_insertion:.0f} N/m"
    )
    print(
        "force_scale delay_s k_fb_N/m k_fb/K k_fb*delay/D slowdown energy_end/peak peak_contact_n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for delay in args.delays:
            for fs in args.force_scales:
                doc = copy.deepcopy(base)
                doc["teleop"].update(force_scale=fs, feedback_delay=delay, max_force=1e3)
                scenario = scenarios.plan_document(doc, path=path)
                bag = Path(tmp) / f"fs{fs}_d{delay}.mcap"
                try:
                    run_teleop(scenario.runs[0], bag)
                except RuntimeError as exc:  # the simulation itself blew up
                    print(f"{fs:g} {delay:g} unstable: {exc}")
                    continue
                tr = checks.trace_run(scenario.runs[0], bag)
                f = teleop_figures(tr, contact_min=0.5, settle=0.5)
                k_fb = feedback_stiffness(tr, f["contact_time_s"])
                slow = f["mtm_speed_in_contact_m_s"] / f["mtm_speed_before_m_s"]
                decay = f["energy_late_max"] / f["energy_peak_after_contact"]
                print(
                    f"{fs:g} {delay:g} {k_fb:.1f} {k_fb / K:.3f} {k_fb * delay / D:.3f} {slow:.3f} "
                    f"{decay:.3g} {f['peak_contact_n']:.3g}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
