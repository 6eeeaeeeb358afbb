"""Teleoperation in lockstep, in one process: an MTM World under the impedance controller core,
a PSM World under the simulated arm's own servo_cp loop, and the teleop core between them, all
stepped on one clock. No DDS: no delays but the one control period each message takes and
the block's `delay` (one way, both directions; `teleop.channel`), through the channel's
passivity layer (`teleop.passivity`, on unless `passivity: false`).

Each period, in the order the nodes would: both simulators' states (recorded as they publish
them), the teleop's update on those states (PSM servo_cp, hold, MTM alignment), the force
feedback (the PSM's spatial/measured_cf through `teleop.feedback_wrench` onto the MTM
controller's `servo_cf`: tau += J^T w on top of the impedance law), the MTM controller's answer
(servo_jf), then one step of each world. The PSM's servo_cp goes through the simulator's own
arm (`sim_bridge.arm.Arm`: inverse kinematics, joint PID and gravity compensation), as
`dvrk-sim` runs it. The operator is the MTM controller's own trajectory (its target moving
along a line: a hand holding the handle through a spring-damper) and/or timed pushes.

Both arms go into one bag under the topics the DDS set-up has (/MTMR/..., /PSM1/..., the
block's /sim/block/measured_cp, /MTMR_PSM1/current_state), so `dvrk-analyze` reports both.
With the controller's compiled engine (the default) the worlds' steps, their state messages
and the fixed-layout answers are the compiled core's (`teleop_recording.CompiledTeleopBag`);
with `engine: python` all of it is the Python reference (`TeleopBag`); the bags are the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dvrk_impedance.bags import BagWriter
from dvrk_impedance.control.core import Controller
from dvrk_impedance.experiments.inprocess import JOINT_STATE, POSE, WRENCH
from dvrk_impedance.experiments.teleop_recording import STRING, CompiledTeleopBag, TeleopBag
from dvrk_impedance.model.robot import default_arm, load
from dvrk_impedance.teleop import (
    DVRK_REGISTRATION,
    NonFinite,
    Settings,
    Teleop,
    TeleopState,
    feedback_wrench,
    registration_matrix,
)
from dvrk_impedance.teleop.channel import TeleopChannel, check_delay
from dvrk_impedance.teleop.parameters import CONTACT_DAMPING, MAX_DAMPING
from dvrk_impedance.topics import controller_servo_cf, controller_setpoint_cp

# The stable defaults (see docs/results/RESULTS.md, teleop_contact): the loop gain of the
# contact, force_scale x scale x k_psm (k_psm ~ 2.2 kN/m: the PSM's joint servo in series with
# the rigid block), stays under the MTM's stiffness, and max_force bounds an impact's spike.
FORCE_SCALE = 0.2
MAX_FORCE = 5.0  # [N]

TELEOP_KEYS = {
    "psm": str,  # robot of the PSM (shipped name or ADF path)
    "scene": str,  # the PSM's scene (config/scenes/...)
    "psm_initial_joint_positions": list,
    "registration": list,
    "scale": float,
    "force_feedback": bool,
    "force_scale": float,
    "max_force": float,
    "operator_at": float,  # [s] operator present from then on
    "clutch": list,  # [[t_on, t_off], ...] [s]
    "align": bool,  # start the MTM with its orientation on the PSM's (inverse kinematics)
    "delay": float,  # [s] one way, both directions (a transport's latency)
    "feedback_delay": float,  # [s] the feedback held back this long more
    "passivity": bool,  # the channel's passivity layer (teleop.passivity); False: off
    "passivity_max_damping": float,  # [N s/m] its bound on the MTM's damper
    "passivity_contact_damping": float,  # [N s/m] delayed, the MTM's damper in contact
    "period": float,  # [s] the teleop's period (dvrk-teleop's); 0: every control period
}


@dataclass
class TeleopSpec:
    """A scenario's `teleop` block, checked (`from_dict`)."""

    psm: str = "psm"
    scene: str = ""
    psm_initial_joint_positions: list | None = None
    registration: list = field(default_factory=lambda: [x for r in DVRK_REGISTRATION for x in r])
    scale: float = 0.2
    force_feedback: bool = True
    force_scale: float = FORCE_SCALE
    max_force: float = MAX_FORCE
    operator_at: float = 0.0
    clutch: list = field(default_factory=list)
    align: bool = True
    delay: float = 0.0
    feedback_delay: float = 0.0
    passivity: bool = True
    passivity_max_damping: float = MAX_DAMPING
    passivity_contact_damping: float = CONTACT_DAMPING
    period: float = 0.0

    @classmethod
    def from_dict(cls, block: dict, where: str = "teleop") -> TeleopSpec:
        """ValueError naming `where`.key for an unknown key or a value of the wrong kind."""
        if not isinstance(block, dict):
            raise ValueError(f"{where}: expected a mapping, got {block!r}")
        for key, value in block.items():
            kind = TELEOP_KEYS.get(key)
            if kind is None:
                raise ValueError(f"{where}.{key}: unknown key (teleop takes {sorted(TELEOP_KEYS)})")
            ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
            if kind is float:
                ok = isinstance(value, (int, float)) and not isinstance(value, bool)
                ok = ok and bool(np.isfinite(value))
            if not ok:
                raise ValueError(f"{where}.{key}: expected {kind.__name__}, got {value!r}")
        spec = cls(**block)
        for name in ("delay", "feedback_delay"):
            check_delay(getattr(spec, name), f"{where}.{name}")
        for name in ("scale", "force_scale", "max_force", "passivity_max_damping"):
            if not getattr(spec, name) > 0:
                raise ValueError(f"{where}.{name}: must be > 0, got {getattr(spec, name)!r}")
        if not 0.0 <= spec.period <= 0.1:
            raise ValueError(f"{where}.period: expected [0, 0.1] s, got {spec.period!r}")
        for k, window in enumerate(spec.clutch):
            if not (
                isinstance(window, list)
                and len(window) == 2
                and all(isinstance(x, (int, float)) for x in window)
                and window[0] < window[1]
            ):
                raise ValueError(f"{where}.clutch[{k}]: expected [t_on, t_off] [s], got {window!r}")
        try:
            Settings(registration=spec.registration, scale=spec.scale).check()
        except ValueError as exc:
            raise ValueError(f"{where}.registration: {exc}") from None
        return spec

    def clutched(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.clutch)


def aligned_start(mtm_robot, psm_robot, q_mtm, q_psm, registration) -> np.ndarray:
    """MTM joints near q_mtm with its tip where it is and its orientation on the PSM's
    (R_reg R_mtm = R_psm): the operator starts with the handle aligned."""
    from sim_bridge.motion import inverse_kinematics

    T = mtm_robot.forward_kinematics(q_mtm).copy()
    T[:3, :3] = np.asarray(registration).T @ psm_robot.forward_kinematics(q_psm)[:3, :3]
    return inverse_kinematics(mtm_robot, T, np.asarray(q_mtm, dtype=float))


class TeleopRun:
    """One lockstep teleoperation run (see the module's doc); `run()` records it."""

    def __init__(self, run, spec: TeleopSpec, *, typed=None):
        from sim_bridge.arm import Arm
        from sim_bridge.world import World, load_scene

        self.run, self.spec, self.typed = run, spec, typed
        self.mtm_robot, self.psm_robot = load(run.robot), load(spec.psm)
        self.mtm_arm, self.psm_arm_name = run.arm, default_arm(spec.psm, self.psm_robot)
        q_psm = spec.psm_initial_joint_positions or self.psm_robot.home
        self.psm_world = World(
            self.psm_robot,
            scene=load_scene(spec.scene) if spec.scene else None,
            initial_joint_positions=q_psm,
        )
        q_mtm = run.initial_joint_positions or self.mtm_robot.home
        if spec.align:
            R_reg = registration_matrix(spec.registration)
            q_mtm = aligned_start(self.mtm_robot, self.psm_robot, q_mtm, q_psm, R_reg)
        self.mtm_world = World(
            self.mtm_robot,
            scene=load_scene(run.scene) if run.scene else None,
            initial_joint_positions=q_mtm,
        )
        if self.mtm_world.period_ns != self.psm_world.period_ns:
            raise ValueError("the MTM and PSM worlds must share one control period")
        self.controller = Controller(self.mtm_robot, dict(run.controller))
        # The PSM simulator's own arm, enabled and homed where it starts (its servo_cp path).
        self.psm = Arm(
            self.psm_robot.copy(),
            control_period=self.psm_world.control_period,
            start_enabled=True,
            engine=self.controller.engine,
        )
        self.psm.reset(self.psm_world.initial_joint_positions)
        self.psm.use_gravity_compensation = True
        self.psm.hold()  # position mode where it stands until the teleop commands it
        self.teleop = Teleop(
            Settings(registration=spec.registration, scale=spec.scale),
            self.mtm_arm,
            self.psm_arm_name,
        )
        for arm in (self.teleop.mtm, self.teleop.psm):  # both arms ENABLED and homed
            arm.state, arm.is_homed = "ENABLED", True
        self.insertion = list(self.psm_world.joint_names).index("outer_insertion")
        self.feedback = np.zeros(6)
        self.channel = TeleopChannel(
            delay=spec.delay, feedback_delay=spec.feedback_delay,
            passivity=spec.passivity and spec.force_feedback,
            max_damping=spec.passivity_max_damping, max_force=spec.max_force,
            power_scale=spec.force_scale / spec.scale,
            registration=registration_matrix(spec.registration),
            # Undelayed, lockstep's loop is one period late: nothing for the damper to answer
            # (and the feedback stays force_scale x the contact, as teleop_contact checks).
            contact_damping=spec.passivity_contact_damping * (spec.delay + spec.feedback_delay > 0),
        )  # fmt: skip
        # The teleop's period, a whole number of control periods (dvrk-teleop's timer over
        # DDS): between two, the PSM holds its last servo_cp and the MTM its last feedback.
        self.every = max(1, round(spec.period / self.psm_world.control_period))
        self.dt = self.every * self.psm_world.control_period
        self.following = False  # the channel carries commands (reset on every change)
        self.p_mtm: np.ndarray | None = None  # (3,) [m] the MTM tip at the last period
        self.f_mtm = np.zeros(3)  # [N] the feedback force it got then
        self.p_psm: np.ndarray | None = None  # (3,) [m] the PSM command of the last period
        self.dropped = 0  # non-finite PSM wrenches not fed back
        self.errors: list[str] = []  # what the PSM's arm refused, what was dropped
        self.states: list[tuple[float, str]] = []  # (t, teleop state text) on every change

    def _feedback(self, t: float, cf_psm: np.ndarray, v_mtm: np.ndarray, p_mtm=None) -> np.ndarray:
        """The wrench for the MTM this period: the scaled contact force while following,
        through the channel (delayed, made passive against the MTM tip's velocity v_mtm (3,)
        [m/s]; its observer counts the last period's force on the tip's motion since, p_mtm
        (3,) [m] where the tip is now), zero otherwise (clutched: the MTM free of it); a
        non-finite one is dropped."""
        s = self.spec
        w = np.zeros(6)
        if p_mtm is not None:
            if self.p_mtm is not None:
                self.channel.observe(self.f_mtm, p_mtm - self.p_mtm)
            self.p_mtm = np.array(p_mtm, dtype=float)
        if s.force_feedback and self.teleop.state is TeleopState.FOLLOWING:
            try:
                self.feedback = feedback_wrench(
                    cf_psm, self.teleop.s.registration, scale=s.force_scale, max_force=s.max_force
                )
            except NonFinite as exc:
                self.dropped += 1
                self.errors.append(f"feedback dropped ({self.dropped} so far): {exc}")
            self.channel.send_feedback(t, self.feedback[:3])
            w[:3] = self.channel.feedback(t, v_mtm, self.dt)
        # The channel's part: the contact damper's dissipation is no channel energy.
        self.f_mtm = self.channel.sent.copy() if w.any() else w[:3].copy()
        return w

    def _teleop(self, t: float, T_mtm, T_psm, q_psm, cf_psm, topics, t_ns) -> None:
        from sim_bridge.arm import Refused

        tel, spec = self.teleop, self.spec
        tel.mtm.pose, tel.psm.pose = T_mtm, T_psm
        tel.mtm.pose_time = tel.psm.pose_time = t  # one clock, every state fresh
        tel.mtm.is_busy = False
        tel.insertion = float(q_psm[self.insertion])
        tel.operator_present = t >= spec.operator_at
        tel.clutch = spec.clutched(t)
        cmd = tel.update(t)
        if cmd.following != self.following:  # nothing in flight survives a stop or a start
            self.channel.reset()
            self.following = cmd.following
            self.p_mtm = self.p_psm = None
        try:
            if cmd.psm_hold:
                self.psm.hold()
            if cmd.mtm_align is not None:  # the MTM's move_cp: its impedance target turns
                self.controller.servo_cp(cmd.mtm_align)
            if cmd.psm_servo_cp is not None:
                self.channel.send_command(t, cmd.psm_servo_cp)
            T_cmd = self.channel.command(t, cf_psm[:3], self.dt) if cmd.following else None
            if T_cmd is not None:
                if self.p_psm is not None:  # lockstep: this period's force on this motion
                    self.channel.observe_psm(cf_psm[:3], T_cmd[:3, 3] - self.p_psm)
                self.p_psm = T_cmd[:3, 3].copy()
                self.psm.servo_cp(T_cmd)
                topics.pose(f"/{self.psm_arm_name}/servo_cp", t_ns, T_cmd)
        except Refused as exc:
            self.errors.append(f"t = {t:.3f} s: {exc}")
        if cmd.changed or not self.states:
            text = tel.state.value + (f": {tel.reason}" if tel.reason else "")
            self.states.append((t, text))
            topics.text(f"/{self.mtm_arm}_{self.psm_arm_name}/current_state", t_ns, text)

    def run_to(self, bag_path: Path) -> dict:
        """Run for the scenario's duration, recording to bag_path; message counts per topic."""
        run, mtm_w, psm_w = self.run, self.mtm_world, self.psm_world
        m, p = f"/{self.mtm_arm}", f"/{self.psm_arm_name}"
        fm, fp = f"{self.mtm_arm}_base", f"{self.psm_arm_name}_base"
        pushes = sorted(
            (round(float(e["at"]) * 1e9), mtm_w.check_wrench((list(e["push"]) + [0.0] * 6)[:6]))
            for e in run.events
            if "push" in e
        )
        gains = [e for e in run.events if "set" in e]
        end_ns = round(run.duration * 1e9)
        with BagWriter(bag_path) as bag:
            compiled = self.controller.engine == "compiled"
            topics = (CompiledTeleopBag if compiled else TeleopBag)(bag)
            topics.add_state(m, fm, mtm_w)
            topics.add(f"{m}/servo_jf", JOINT_STATE, fm, mtm_w.joint_names, efforts_only=True)
            topics.add(controller_setpoint_cp(self.mtm_arm), POSE, fm)
            topics.add(controller_servo_cf(self.mtm_arm), WRENCH, fm)
            topics.add(f"{m}/sim/applied_wrench", WRENCH, fm)
            topics.add_state(p, fp, psm_w)
            topics.add(f"{p}/setpoint_cp", POSE, fp)
            topics.add(f"{p}/servo_cp", POSE, fp)
            bag.add_topic(f"{m}_{self.psm_arm_name}/current_state", STRING)
            bag.add_metadata(
                "dvrk_impedance",
                {"robot": run.robot, "scene": run.scene, "arm": self.mtm_arm,
                 "psm_robot": self.spec.psm, "psm_scene": self.spec.scene,
                 "psm_arm": self.psm_arm_name},
            )  # fmt: skip
            try:
                self._periods(topics, pushes, gains, end_ns)
            finally:  # what the core recorded reaches the bag, even on an error
                topics.close()
            return dict(bag.message_counts)

    def _periods(self, topics, pushes: list, gains: list, end_ns: int) -> None:
        """The lockstep periods until end_ns, recorded through `topics` (a TeleopBag)."""
        run, mtm_w, psm_w = self.run, self.mtm_world, self.psm_world
        m, p = f"/{self.mtm_arm}", f"/{self.psm_arm_name}"
        last_ns, k = None, 0  # k: control periods since the start
        while True:
            t_ns = mtm_w.time_ns
            T_m, q_m, v_m, cv_m, _ = topics.state(m, mtm_w, t_ns)
            T_p, q_p, v_p, _, cf_p = topics.state(p, psm_w, t_ns)
            if t_ns >= end_ns:
                break
            t = t_ns * 1e-9
            if k % self.every == 0:
                self._teleop(t, T_m, T_p, q_p, cf_p, topics, t_ns)
                w = self._feedback(t, cf_p, cv_m[:3], T_m[:3, 3])
                self.controller.servo_cf(w)
                topics.message(controller_servo_cf(self.mtm_arm), t_ns, w)
            k += 1
            while gains and t_ns >= round(float(gains[0]["at"]) * 1e9):
                changes = gains.pop(0)["set"]
                self.controller.configure(
                    {k: self.typed(k, x) if self.typed else x for k, x in changes.items()}
                )
            dt = self.controller.dt if last_ns is None else (t_ns - last_ns) * 1e-9
            last_ns = t_ns
            tau = self.controller.update(t, q_m, v_m, dt=min(dt, 0.1))
            topics.message(f"{m}/servo_jf", t_ns, tau)
            topics.pose(controller_setpoint_cp(self.mtm_arm), t_ns, self.controller.target.oMd)
            while pushes and pushes[0][0] <= t_ns:
                at, wrench = pushes.pop(0)
                topics.set_applied_wrench(mtm_w, wrench)
                topics.message(f"{m}/sim/applied_wrench", t_ns, wrench, stamp_ns=at)
            mtm_w.set_effort(tau)  # in its joint order, clamped to its effort limits
            # The PSM simulator's period: its arm's servo loop on its measured state.
            psm_w.set_effort(self.psm.update(q_p, v_p))
            setpoint = self.psm.setpoint_js()
            if setpoint is not None:
                T_sp = self.psm.robot.forward_kinematics(setpoint[0])
                topics.pose(f"{p}/setpoint_cp", t_ns, T_sp)
            for kind, payload in self.psm.outbox:
                if kind == "error":
                    self.errors.append(f"{p}: {payload}")
            self.psm.outbox.clear()
            for world in (mtm_w, psm_w):
                if not topics.step(world):
                    raise RuntimeError(f"run {run.label}: {world.instability}")


def run_teleop(run, bag_path: Path, *, typed=None) -> dict:
    """Run one teleop scenario `Run` (its `teleop` block) into bag_path; message counts."""
    return TeleopRun(run, TeleopSpec.from_dict(run.teleop or {}), typed=typed).run_to(bag_path)
