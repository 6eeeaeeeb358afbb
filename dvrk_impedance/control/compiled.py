"""The controller's periods in the compiled core (`dvrk_impedance._compiled`, compiled/).

`Controller` stays the one authority on configuration: it validates every change with the
parameter table and applies it to its Python laws, with their semantics (filters, snaps,
rate-limiter resets). `CompiledPeriods` mirrors that state into the C++ controller after
each change (`push`) and reads back what the periods moved (`pull`: filtered gains, the
rate limiter's last torque, the nullspace posture) before the next one, so that a change made
between compiled periods acts exactly as it does on the Python reference.
"""

from __future__ import annotations

import numpy as np

from dvrk_impedance.model.robot_terms import _compiled, compiled_model

__all__ = ["CompiledPeriods"]

_FILTERS = {
    "impedance": (
        "stiffness",
        "damping",
        "damping_ratio",
        "inertia",
        "nullspace_stiffness",
        "nullspace_damping",
        "stiffness_negative",
        "damping_negative",
    ),
    "joint_pd": ("stiffness", "damping"),
    "computed_torque": ("stiffness", "damping"),
    "pd_baseline": ("stiffness", "damping", "joint_damping"),
    "gravity": (),
}
_KINDS = {k: getattr(_compiled.TrajectoryKind, k) for k in ("hold", "line", "circle")}
_MODES = {k: getattr(_compiled.Mode, k) for k in _FILTERS}


class CompiledPeriods:
    """The C++ twin of one Controller's laws, target and wrenches."""

    def __init__(self, robot):
        self.n = robot.nv
        self.core = _compiled.controller(compiled_model(robot))
        self.update = self.core.update  # (t, q, v, dt) -> tau: one period, no Python between

    # --- Python laws -> C++ ----------------------------------------------------------------

    def push(self, controller, *, restart_trajectory: bool, reset_joint_hold: bool) -> None:
        core, params = self.core, controller.params
        for name, law in controller.laws.items():
            claw = getattr(core, name)
            for key in _FILTERS[name]:
                f, cf = law._filters.get(key), getattr(claw, key)
                cf.present = f is not None
                if f is not None:
                    cf.value, cf.target = f.value, f.target
                    cf.time_constant, cf.settled = f.time_constant, f.settled
            rate = law.limits.rate
            limits = claw.limits
            limits.max_rate = np.zeros(0) if rate is None else rate.max_rate
            limits.has_prev = rate is not None and rate.prev is not None
            if limits.has_prev:
                limits.prev = rate.prev
            if name != "gravity":
                claw.use_gravity_compensation = bool(law.use_gravity_compensation)
        law, claw = controller.laws["impedance"], core.impedance
        claw.use_ratio, claw.shaped, claw.modal = (
            law._use_ratio,
            law._inertia is not None,
            law._modal,
        )
        claw.use_feedforward = law.use_feedforward
        claw.max_task_inertia = law._task_inertia.max_inertia
        claw.q_null = np.zeros(0) if law.q_null is None else law.q_null
        _compiled.refresh_impedance(claw, self.n)
        core.mode = _MODES[params["mode"]]
        spec = core.trajectory_spec
        spec.kind = _KINDS[params["trajectory"]]
        spec.direction = params["trajectory_direction"]
        spec.normal = params["trajectory_normal"]
        spec.extent, spec.speed = params["trajectory_extent"], params["trajectory_speed"]
        spec.accel, spec.radius = params["trajectory_acceleration"], params["trajectory_radius"]
        spec.loops = int(params["trajectory_loops"])
        core.trajectory_delay = float(params["trajectory_delay"])
        core.use_measured_wrench = bool(params["use_measured_wrench"])
        if restart_trajectory:
            core.has_trajectory = False
        if reset_joint_hold:
            core.has_joint_hold = False

    # --- C++ -> Python laws ----------------------------------------------------------------

    def pull(self, controller) -> None:
        core = self.core
        for name, law in controller.laws.items():
            claw = getattr(core, name)
            for key in _FILTERS[name]:
                f = law._filters.get(key)
                if f is not None:
                    cf = getattr(claw, key)
                    f.value, f.settled = np.array(cf.value), cf.settled
            law._moving = [f for f in law._filters.values() if not f.settled]
            rate = law.limits.rate
            if rate is not None:
                rate.prev = np.array(claw.limits.prev) if claw.limits.has_prev else None
        law, q_null = controller.laws["impedance"], core.impedance.q_null
        if len(q_null) == self.n:
            law.q_null = np.array(q_null)
        law._refresh()

    # --- the period and the commands between periods ---------------------------------------

    def target(self):
        core = self.core
        return (core.oMd, core.v_d, core.a_d) if core.has_target else None

    def servo_cp(self, oMd) -> None:
        self.core.servo_cp(oMd)

    def restart_target(self) -> None:
        self.core.has_target = False
        self.core.has_trajectory = False

    def set_measured_wrench(self, F_ext) -> None:
        self.core.F_ext, self.core.has_F_ext = F_ext, True

    def servo_cf(self, wrench) -> None:
        self.core.servo_cf = np.zeros(6) if wrench is None else wrench
        self.core.has_servo_cf = wrench is not None
