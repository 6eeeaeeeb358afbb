"""dvrk-teleop's parameters: one table (`PARAMETERS`) of `dvrk_impedance.parameter_spec.Spec`,
from which the node declares and checks them and `dvrk-teleop --help` lists them. All are read
at start-up (read-only)."""

from __future__ import annotations

import numpy as np

from dvrk_impedance.parameter_spec import REALTIME_PRIORITY, Spec, Type, check_all
from dvrk_impedance.teleop.channel import MAX_DELAY
from dvrk_impedance.teleop.core import DVRK_REGISTRATION, Settings

FEEDBACK_VIA = ("arm", "controller")
# [N s/m] the passivity controller's damper on the MTM at most: 3x the MTM's own critical
# damping in the contact scenario (30 N s/m); with the force's norm held under max_force
# the wrench never exceeds what the feedback alone may command.
MAX_DAMPING = 100.0
# [N s/m] the MTM's damper in contact when delayed (passivity.MasterPassivity): over the
# delay's negative damping in the DDS test at 150 ms (23 N s/m less the hand's 10); 40 was
# too much (in lockstep at 150 ms its 10 ms hold rang: 4 cm/s).
CONTACT_DAMPING = 20.0


def _ro(*args, **kw) -> Spec:
    return Spec(*args, read_only=True, **kw)


# fmt: off
PARAMETERS = (
    _ro("mtm", Type.STRING, "MTMR", "MTM namespace"),
    _ro("psm", Type.STRING, "PSM1", "PSM namespace"),
    _ro("registration", Type.DOUBLE_ARRAY, [float(x) for row in DVRK_REGISTRATION for x in row],
        "rotation MTM base -> PSM base, 9 values row-major", length=9,
        minimum=-1.0, maximum=1.0),
    _ro("scale", Type.DOUBLE, 0.2, "PSM translation per MTM translation", minimum=0.0,
        exclusive_minimum=True, maximum=10.0),
    _ro("orientation_tolerance", Type.DOUBLE, 5.0,
        "MTM-PSM orientation difference to start following", unit="deg", minimum=0.0,
        exclusive_minimum=True, maximum=180.0),
    _ro("min_insertion", Type.DOUBLE, 0.05,
        "PSM insertion past the remote centre before following", unit="m", minimum=0.0,
        maximum=0.3),
    REALTIME_PRIORITY,
    _ro("stale_timeout", Type.DOUBLE, 0.25, "a measured_cp older than this stops the PSM",
        unit="s", minimum=0.0, exclusive_minimum=True, maximum=10.0),
    _ro("align_mtm", Type.BOOL, True, "turn the MTM's wrist onto the PSM's orientation (move_cp)"),
    _ro("period", Type.DOUBLE, 0.002, "teleoperation period", unit="s", minimum=0.0,
        exclusive_minimum=True, maximum=0.1),
    _ro("force_feedback", Type.BOOL, True, "PSM contact wrench onto the MTM (see feedback_via)"),
    _ro("feedback_via", Type.STRING, "arm",
        "arm: the MTM's spatial/servo_cf (a dVRK MTM, its own gravity compensation); "
        "controller: controller/servo_cf, added by dvrk-controller's impedance law",
        choices=FEEDBACK_VIA),
    _ro("force_scale", Type.DOUBLE, 0.2, "MTM feedback force per PSM contact force",
        minimum=0.0, exclusive_minimum=True, maximum=10.0),
    _ro("jaw_limits", Type.DOUBLE_ARRAY, [0.0, 1.0472],
        "PSM jaw range the MTM gripper angle is held within (the shipped PSM's)", unit="rad",
        length=2, minimum=-3.2, maximum=3.2),
    _ro("jaw_rate", Type.DOUBLE, 2.0, "fastest the jaw follows the gripper", unit="rad/s",
        minimum=0.0, exclusive_minimum=True, maximum=20.0),
    _ro("jaw_lead", Type.DOUBLE, 0.15,
        "farthest the jaw command runs ahead of the measured jaw (dvrk-sim faults past its "
        "tracking_error_limit, 0.3 rad): a slow PSM slows the jaw instead", unit="rad",
        minimum=0.0, exclusive_minimum=True, maximum=3.2),
    _ro("max_force", Type.DOUBLE, 5.0, "bound on the feedback force's norm", unit="N",
        minimum=0.0, exclusive_minimum=True, maximum=40.0),
    _ro("delay", Type.DOUBLE, 0.0,
        "one-way delay added to both directions (PSM commands, MTM feedback), to study it",
        unit="s", minimum=0.0, maximum=MAX_DELAY),
    _ro("passivity", Type.BOOL, True,
        "time-domain passivity observer and controller on both directions (with "
        "force_feedback); false: off, for comparison"),
    _ro("passivity_max_damping", Type.DOUBLE, MAX_DAMPING,
        "bound on the passivity controller's damper on the MTM", unit="N s/m", minimum=0.0,
        maximum=1000.0),
    _ro("passivity_contact_damping", Type.DOUBLE, CONTACT_DAMPING,
        "the damper on the MTM's velocity in contact, outside the channel: the delayed loop "
        "brought to rest (at most passivity_max_damping)", unit="N s/m", minimum=0.0,
        maximum=1000.0),
)
# fmt: on


def settings_from(values: dict) -> Settings:
    """The core's Settings from the parameters; ValueError naming the parameter otherwise."""
    check_all(PARAMETERS, values)
    lo, hi = values["jaw_limits"]
    if not lo < hi:
        raise ValueError(f"jaw_limits: expected [low, high] with low < high, got {[lo, hi]}")
    s = Settings(
        registration=values["registration"],
        scale=float(values["scale"]),
        orientation_tolerance=np.radians(float(values["orientation_tolerance"])),
        min_insertion=float(values["min_insertion"]),
        stale_timeout=float(values["stale_timeout"]),
        align_mtm=bool(values["align_mtm"]),
    )
    s.check()
    return s
