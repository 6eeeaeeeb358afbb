"""The controller's parameters: one table (`PARAMETERS`) of `dvrk_impedance.parameter_spec.Spec`.

The node declares them from it, `Controller.configure` validates with it and reads from it
what a change rebuilds, `dvrk-controller --help` and the README table are generated from it:

    python -m dvrk_impedance.control.parameters --markdown     # the README table
    python -m dvrk_impedance.control.parameters --template kuka

What a change does (`Spec.rebuilds`): LAWS rebuilds the laws (they restart from the last
torque through the rate limiter), GAINS goes to the live laws through their first-order
filters, MODE switches the law, TRAJECTORY restarts the target from the current one; the
others are read every cycle. Upper bounds keep a typo (an extra zero, a stray exponent) from
commanding a violent arm; they sit well above anything the shipped arms can use.
"""

from __future__ import annotations

import sys

from dvrk_impedance.parameter_spec import (
    REALTIME_PRIORITY,
    Spec,
    Type,
    markdown_table,
    params_template,
)

MODES = ("gravity", "joint_pd", "computed_torque", "impedance", "pd_baseline")
TRAJECTORIES = ("hold", "line", "circle")
ENGINES = ("compiled", "python")
DAMPING_DESIGNS = ("diagonal", "modal")
ROBOTS = ("mtm", "kuka")  # shipped descriptions with their own defaults

LAWS, GAINS, MODE, TRAJECTORY = "laws", "gains", "mode", "trajectory"

# Bounds per element of a (6,) task vector: [linear x3, angular x3]
_TASK = "N/m x3, N m/rad x3"
_TASK_DAMPING = "N s/m x3, N m s/rad x3"
MAX_STIFFNESS = (1e5,) * 3 + (1e4,) * 3  # [N/m; N m/rad]
MAX_DAMPING = (1e4,) * 3 + (1e3,) * 3  # [N s/m; N m s/rad]
MAX_INERTIA = (1e3,) * 3 + (1e2,) * 3  # [kg; kg m^2]: the task-inertia cap is 1e3


def _positive(name, default, description, unit, maximum, **kw):
    return Spec(name, Type.DOUBLE, default, description, unit, 0.0, maximum,
                exclusive_minimum=True, **kw)  # fmt: skip


PARAMETERS = (
    Spec("robot", Type.STRING, "mtm", "robot description: mtm, kuka or a path to an ADF file",
         read_only=True, variants={"kuka": "kuka"}),
    Spec("arm", Type.STRING, "", "topic namespace; empty: MTMR for the MTM, KUKA for the KUKA",
         read_only=True),
    Spec("overlay", Type.STRING, "",
         "the model's calibration: an inertial overlay YAML (dvrk-identify) or a dVRK "
         "gc-MTMx.json gravity model; empty: the description as it is", read_only=True),
    Spec("crtk_handshake", Type.BOOL, True,
         "enable and home the arm (operating_state / state_command) and command it only while "
         "ENABLED; also sets the arm's use_gravity_compensation to the opposite of ours",
         read_only=True),
    Spec("engine", Type.STRING, "compiled",
         "where the periods run: compiled (the C++ core) or python (the reference)",
         choices=ENGINES, read_only=True),
    Spec("mode", Type.STRING, "gravity", "control law", choices=MODES, rebuilds=MODE),
    Spec("stiffness", Type.DOUBLE_ARRAY, [200.0, 200.0, 200.0, 0.2, 0.2, 0.2],
         "impedance stiffness K, base frame", _TASK, 0.0, MAX_STIFFNESS, length=6,
         rebuilds=GAINS,
         variants={"kuka": [1500.0, 1500.0, 1500.0, 100.0, 100.0, 100.0]}),
    Spec("damping", Type.DOUBLE_ARRAY, [], "impedance damping D; empty: from damping_ratio",
         _TASK_DAMPING, 0.0, MAX_DAMPING, length=6, empty_ok=True, rebuilds=GAINS),
    Spec("stiffness_negative", Type.DOUBLE_ARRAY, [],
         "the negative side's K per axis (e_i <= 0; stiffness: e_i > 0), as the dVRK's "
         "servo_ci; empty: as stiffness", _TASK, 0.0, MAX_STIFFNESS, length=6, empty_ok=True,
         rebuilds=GAINS),
    Spec("damping_negative", Type.DOUBLE_ARRAY, [],
         "the negative side's D per axis, with damping; empty: as damping", _TASK_DAMPING,
         0.0, MAX_DAMPING, length=6, empty_ok=True, rebuilds=GAINS),
    Spec("damping_ratio", Type.DOUBLE, 1.0,
         "zeta: D = 2 zeta sqrt(Lambda K), or sqrt(M_d K) with inertia", "", 0.0, 10.0,
         rebuilds=GAINS),
    Spec("inertia", Type.DOUBLE_ARRAY, [], "desired inertia M_d; empty: M_d = Lambda",
         "kg x3, kg m^2 x3", 0.0, MAX_INERTIA, exclusive_minimum=True, length=6,
         empty_ok=True, rebuilds=GAINS),
    Spec("nullspace_stiffness", Type.DOUBLE, 0.0, "posture stiffness for redundant arms",
         "N m/rad", 0.0, 1e4, rebuilds=GAINS, variants={"kuka": 20.0}),
    Spec("nullspace_damping", Type.DOUBLE, 0.0, "posture damping for redundant arms",
         "N m s/rad", 0.0, 1e3, rebuilds=GAINS, variants={"kuka": 2.0}),
    Spec("use_measured_wrench", Type.BOOL, False, "feed spatial/measured_cf to the law as F_ext"),
    Spec("joint_stiffness", Type.DOUBLE_ARRAY, [],
         "joint_pd [N m/rad] / computed_torque [1/s^2] gains; empty: defaults", "", 0.0, 1e5,
         length="joints", empty_ok=True, rebuilds=GAINS),
    Spec("joint_damping", Type.DOUBLE_ARRAY, [],
         "joint_pd [N m s/rad] / computed_torque [1/s] gains; empty: defaults", "", 0.0, 1e4,
         length="joints", empty_ok=True, rebuilds=GAINS),
    Spec("baseline_stiffness", Type.DOUBLE_ARRAY, [3000.0, 3000.0, 3000.0, 1.0, 1.0, 1.0],
         "pd_baseline Kp", _TASK, 0.0, MAX_STIFFNESS, length=6, rebuilds=GAINS,
         variants={"kuka": [20000.0, 20000.0, 20000.0, 500.0, 500.0, 500.0]}),
    Spec("baseline_damping", Type.DOUBLE_ARRAY, [60.0, 60.0, 60.0, 0.02, 0.02, 0.02],
         "pd_baseline Kd", _TASK_DAMPING, 0.0, MAX_DAMPING, length=6, rebuilds=GAINS,
         variants={"kuka": [800.0, 800.0, 800.0, 20.0, 20.0, 20.0]}),
    Spec("use_gravity_compensation", Type.BOOL, True,
         "the controller adds g(q); with crtk_handshake the arm's own use_gravity_compensation "
         "is set to the opposite, so gravity is added once",
         rebuilds=LAWS),
    Spec("damping_design", Type.STRING, "diagonal",
         "with M_d = Lambda: diagonal (2 zeta sqrt(Lambda_ii K_ii)) or modal (every mode damped)",
         choices=DAMPING_DESIGNS, rebuilds=LAWS),
    Spec("use_feedforward", Type.BOOL, True,
         "impedance: cancel target acceleration and task Coriolis; false: the paper's plain law",
         rebuilds=LAWS),
    Spec("max_torque_rate", Type.DOUBLE, 1000.0, "torque-rate limit per joint; 0: none",
         "N m/s", 0.0, 1e6, rebuilds=LAWS),
    Spec("gain_time_constant", Type.DOUBLE, 0.05, "first-order filter on gain changes", "s",
         0.0, 10.0, read_only=True, rebuilds=LAWS),
    Spec("trajectory", Type.STRING, "hold", "target (from the pose at start)",
         choices=TRAJECTORIES, rebuilds=TRAJECTORY),
    Spec("trajectory_direction", Type.DOUBLE_ARRAY, [1.0, 0.0, 0.0], "line direction, base frame",
         "", -1e3, 1e3, length=3, nonzero=True, rebuilds=TRAJECTORY),
    _positive("trajectory_extent", 0.1, "line length", "m", 2.0, rebuilds=TRAJECTORY),
    _positive("trajectory_speed", 0.05, "cruise speed", "m/s", 2.0, rebuilds=TRAJECTORY),
    Spec("trajectory_loops", Type.INTEGER, 1, "back-and-forth loops (line) or turns (circle)",
         "", 1, 10000, rebuilds=TRAJECTORY),
    _positive("trajectory_radius", 0.03, "circle radius", "m", 1.0, rebuilds=TRAJECTORY),
    Spec("trajectory_normal", Type.DOUBLE_ARRAY, [0.0, 0.0, 1.0],
         "circle plane normal, base frame", "", -1e3, 1e3, length=3, nonzero=True,
         rebuilds=TRAJECTORY),
    _positive("trajectory_acceleration", 0.5, "peak acceleration of start/stop ramps", "m/s^2",
              20.0, rebuilds=TRAJECTORY),
    Spec("trajectory_delay", Type.DOUBLE, 0.0, "hold the start pose this long before moving",
         "s", 0.0, 3600.0, rebuilds=TRAJECTORY),
    Spec("waypoints", Type.DOUBLE_ARRAY, [],
         "[dx, dy, dz, ...] from the tip's first position, in turn: the target moves on to "
         "the next once the tip is within waypoint_band (decided each period); empty: none",
         "m", -2.0, 2.0, empty_ok=True, rebuilds=TRAJECTORY),
    _positive("waypoint_band", 0.002, "a waypoint is reached within this distance", "m", 0.5,
              rebuilds=TRAJECTORY),
    Spec("waypoint_loops", Type.INTEGER, 1, "times through the waypoints", "", 1, 10000,
         rebuilds=TRAJECTORY),
    Spec("waypoint_delay", Type.DOUBLE, 0.0, "the first waypoint from this time on", "s",
         0.0, 3600.0, rebuilds=TRAJECTORY),
    Spec("stale_timeout", Type.DOUBLE, 0.05,
         "no measured_js for this long (node clock; on simulated time from the later of "
         "its arrival and its stamp) stops commanding", "s", 0.0, 10.0),
    Spec("stale_wall_timeout", Type.DOUBLE, 1.0,
         "same, in wall time, when running on simulated time", "s", 0.0, 60.0),
    REALTIME_PRIORITY,
)  # fmt: skip
SPECS = {s.name: s for s in PARAMETERS}


def robot_key(robot: str) -> str:
    """The variant of a robot parameter: 'kuka' for kuka and kuka_lbr, else the name."""
    return {"kuka_lbr": "kuka"}.get(robot, robot)


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--markdown"]:
        sys.stdout.write(markdown_table(PARAMETERS, ("kuka",)))
        return 0
    if args[:1] == ["--template"]:
        sys.stdout.write(params_template(PARAMETERS, robot_key(args[1]) if args[1:] else None))
        return 0
    print("usage: python -m dvrk_impedance.control.parameters --markdown | --template [ROBOT]")
    return 2


if __name__ == "__main__":
    sys.exit(main())
