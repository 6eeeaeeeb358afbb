"""MuJoCo world of one robot description and its scene: the physics behind the simulator node.

Pure (no ROS). The robot is torque controlled (`set_effort`, motor gain 1), can be pushed at
the tool tip (`set_applied_wrench`) and is read the way the dVRK reads an arm: joint state,
tip pose, tip twist and the contact wrench at the tip. All Cartesian quantities are in the
robot's base frame (the description's root body), [linear; angular], SI units.

Stepping uses MuJoCo's mj_step2 / mj_step1 split: after every `step()` the kinematics, velocities
and contacts in `data` belong to the current state, so the measurements agree with qpos/qvel at
no extra cost, and the tip wrench is moved to the body's COM with the current lever arm.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from dvrk_impedance.model import mujoco_model as mjcf
from dvrk_impedance.model.mujoco_model import load_scene  # re-exported: the node's scene file

__all__ = ["World", "CommandError", "load_scene"]

# MuJoCo's own "bad value" bound (mjMAXVAL): beyond it a state is as useless as a NaN.
MAX_VALUE = 1e10
LIMIT_TOLERANCE = 1e-9  # [rad or m] slack on the initial positions vs the joint limits


class CommandError(ValueError):
    """A command (effort, wrench, joint names) rejected whole; the message says what is wrong.

    kind: the class of problem ("length", "non-finite", "type", "unknown joint",
    "duplicate joint", "missing joint"), e.g. to throttle reports per kind.
    """

    def __init__(self, message: str, kind: str):
        super().__init__(message)
        self.kind = kind


def _finite_vector(value, size: int, what: str) -> np.ndarray:
    try:
        v = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CommandError(f"{what}: not a vector of numbers ({exc})", "type") from None
    if v.shape != (size,):
        raise CommandError(f"{what}: {v.size} values, expected {size}", "length")
    if not np.all(np.isfinite(v)):
        bad = np.flatnonzero(~np.isfinite(v)).tolist()
        raise CommandError(f"{what}: non-finite values at indices {bad}", "non-finite")
    return v


class World:
    """A robot (dvrk_impedance.model.robot.Robot) and its scene in MuJoCo.

    scene: list of object dicts for `mjcf.add_scene` (name, type box, size (3,) [m], mass [kg],
    position (3,) [m], orientation (r, p, y) [rad], friction); physics_dt: MuJoCo time step [s];
    control_period: time advanced by one `step()` [s], a whole multiple of physics_dt;
    initial_joint_positions: (n,) [rad or m] in `joint_names` order (default robot.home).
    """

    def __init__(
        self,
        robot,
        *,
        scene: Sequence[dict] | None = None,
        physics_dt: float = 0.001,
        control_period: float = 0.001,
        initial_joint_positions=None,
    ):
        if not (physics_dt > 0 and np.isfinite(physics_dt)):
            raise ValueError(f"physics_dt must be a positive time [s], got {physics_dt}")
        if not (control_period > 0 and np.isfinite(control_period)):
            raise ValueError(f"control_period must be a positive time [s], got {control_period}")
        ratio = control_period / physics_dt
        n_sub = round(ratio)
        if n_sub < 1 or abs(ratio - n_sub) > 1e-6 * ratio:
            raise ValueError(
                f"control_period {control_period} s is not a whole multiple of "
                f"physics_dt {physics_dt} s"
            )
        self.robot = robot
        self.joint_names = list(robot.joint_names)
        self.n = len(self.joint_names)
        self.effort_limits = np.asarray(robot.effort_limits, dtype=float).copy()
        self.physics_dt = float(physics_dt)
        self.n_substeps = int(n_sub)
        self.control_period = self.n_substeps * self.physics_dt
        self.period_ns = round(self.control_period * 1e9)
        self.base_frame = robot.description.root
        self.scene = [dict(obj) for obj in (scene or [])]
        self.objects = [self._check_object(k, obj) for k, obj in enumerate(self.scene)]
        self.initial_joint_positions = self._check_initial(
            robot.home if initial_joint_positions is None else initial_joint_positions
        )

        m = mjcf.compile_model(robot.description, scene=self.scene, timestep=self.physics_dt)
        self.model = m
        # NaNs must reach us (to reset to *our* initial state), not MuJoCo's silent qpos0 reset.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        # Without a geom pair that may touch (robot geoms never touch each other, so: no
        # scene) collision detection finds nothing, every step: skip it (about 15 % of
        # MuJoCo's step for the MTM). The arm's constraints (loops, joint limits) then form
        # one island at most: skip the island search too (another 8 %). Same physics, bit
        # for bit (test_world).
        if not self._any_contact_possible(m) and m.ntree <= 1:
            m.opt.disableflags |= int(
                mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_ISLAND
            )
        self.data = mujoco.MjData(m)

        def joint(name):
            try:
                return m.joint(name)
            except KeyError:
                raise ValueError(f"MuJoCo model has no joint '{name}'") from None

        self._qadr = np.array([joint(n).qposadr[0] for n in self.joint_names], dtype=int)
        self._dadr = np.array([joint(n).dofadr[0] for n in self.joint_names], dtype=int)
        self._act = np.array([m.actuator(n).id for n in self.joint_names], dtype=int)
        # full_configuration follows Pinocchio's tree order: map it by name, never by position.
        tree = [robot.model.names[i] for i in range(1, robot.model.njoints)]
        self._tree_qadr = np.array([joint(n).qposadr[0] for n in tree], dtype=int)
        self._site = m.site(mjcf.EE_SITE).id
        self._ee_body = int(m.site_bodyid[self._site])
        self._root = m.body(self.base_frame).id
        self._object_bodies = [m.body(name).id for name in self.objects]
        # Distal bodies: the end-effector body and everything carried by it (the "sensor" side).
        distal = {self._ee_body}
        for b in range(m.nbody):
            a = b
            while a > 0 and a not in distal:
                a = int(m.body_parentid[a])
            if a in distal:
                distal.add(b)
        self._distal_geom = np.isin(m.geom_bodyid, sorted(distal))
        self._can_touch = bool(self._distal_geom.any() and self.objects)
        self._scratch6 = np.zeros(6)
        self._moment_cf = np.zeros(3)
        self._lever = np.zeros(3)
        self._moment = np.zeros(3)
        self._R_wb = np.eye(3)
        self.instability: str | None = None  # what the last unstable step did
        self.reset()
        # The base is welded to the world: its pose, computed once, converts frames.
        self._R_wb = self.data.xmat[self._root].reshape(3, 3).copy()
        self._p_wb = self.data.xpos[self._root].copy()

    # --- construction checks ------------------------------------------------------------

    @staticmethod
    def _any_contact_possible(m) -> bool:
        """Whether any two geoms pass MuJoCo's contype/conaffinity filter, or pairs are
        given explicitly (bodies' own filters left aside: a superset of what collides)."""
        if m.npair:
            return True
        ct = m.geom_contype.astype(np.int64)
        ca = m.geom_conaffinity.astype(np.int64)
        touch = (np.bitwise_and.outer(ct, ca) | np.bitwise_and.outer(ca, ct)) != 0
        np.fill_diagonal(touch, False)
        return bool(touch.any())

    @staticmethod
    def _check_object(k: int, obj: dict) -> str:
        name = obj.get("name")
        if not isinstance(name, str) or not name:
            raise ValueError(f"scene object #{k}: 'name' must be a non-empty string")
        if obj.get("type", "box") != "box":
            raise ValueError(f"scene object '{name}': type '{obj['type']}' unsupported (box)")
        size = np.asarray(obj.get("size", ()), dtype=float)
        if size.shape != (3,) or not np.all(size > 0):
            raise ValueError(f"scene object '{name}': 'size' must be 3 positive extents [m]")
        if not float(obj.get("mass", 0.0)) >= 0:
            raise ValueError(f"scene object '{name}': 'mass' must be >= 0 [kg]")
        return name

    def _check_initial(self, q) -> np.ndarray:
        q = np.array(q, dtype=float).reshape(-1)
        if q.shape != (self.n,):
            raise ValueError(f"initial_joint_positions: {q.size} values, expected {self.n}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"initial_joint_positions: non-finite values {q.tolist()}")
        lo, hi = self.robot.joint_limits.T
        for name, x, a, b in zip(self.joint_names, q, lo, hi, strict=True):
            if not (a - LIMIT_TOLERANCE <= x <= b + LIMIT_TOLERANCE):
                raise ValueError(
                    f"initial_joint_positions: {name} = {x} outside its limits [{a}, {b}]"
                )
        return q

    # --- commands -----------------------------------------------------------------------

    def by_name(self, names: Sequence[str], values, what: str = "efforts") -> np.ndarray:
        """(n,) values in `joint_names` order from values given per joint name.

        With names, every joint must appear exactly once; empty names mean the values are in
        `joint_names` order already. Only names and types are checked here (CommandError
        naming unknown, duplicated or missing joints); `check_effort` checks the values.
        what: the values' name in the messages.
        """
        try:
            v = np.array(values, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise CommandError(f"{what}: not a vector of numbers ({exc})", "type") from None
        order = self.joint_order(names, v.size, what)
        return v if order is None else v[order]

    def joint_order(self, names: Sequence[str], count: int, what: str = "efforts"):
        """Indices (n,) int32 taking `count` values given per name to `joint_names` order;
        None when they are in it already (no names, or ours). Raises CommandError as
        `by_name` does."""
        names = list(names)
        if not names:
            return None
        if len(names) != count:
            raise CommandError(f"{len(names)} joint names but {count} {what}", "length")
        if names == self.joint_names:
            return None  # the usual case: measured_js order
        unknown = [n for n in names if n not in self.joint_names]
        if unknown:
            raise CommandError(
                f"unknown joint names {unknown} (joints: {self.joint_names})", "unknown joint"
            )
        if len(set(names)) != len(names):
            twice = sorted({n for n in names if names.count(n) > 1})
            raise CommandError(f"joint names given twice: {twice}", "duplicate joint")
        missing = [n for n in self.joint_names if n not in names]
        if missing:
            raise CommandError(f"missing joints {missing}", "missing joint")
        return np.array([names.index(n) for n in self.joint_names], dtype=np.int32)

    def check_effort(self, tau) -> tuple[np.ndarray, tuple[str, ...]]:
        """Validated, clamped copy of tau (n,) [N m or N] and the names of the clamped joints.

        Raises CommandError (wrong length, not numbers, NaN or Inf). Thread-safe (no state).
        """
        try:
            tau = np.array(tau, dtype=float)
        except (TypeError, ValueError) as exc:
            raise CommandError(f"effort: not a vector of numbers ({exc})", "type") from None
        if tau.shape == (self.n,) and (np.abs(tau) <= self.effort_limits).all():
            return tau, ()  # the usual case, one pass (NaN compares False: not taken)
        tau = _finite_vector(tau, self.n, "effort")
        clamped = np.clip(tau, -self.effort_limits, self.effort_limits)
        over = np.flatnonzero(clamped != tau)
        return clamped, tuple(self.joint_names[k] for k in over)

    def set_effort(self, tau) -> tuple[str, ...]:
        """Joint torques (n,) [N m] applied from now on, clamped to the effort limits.

        Returns the names of the joints that were clamped; raises CommandError (nothing is
        applied) for a wrong length or non-finite values.
        """
        clamped, over = self.check_effort(tau)
        self.data.ctrl[self._act] = clamped
        return over

    def check_wrench(self, w) -> np.ndarray:
        """Validated copy of a wrench (6,) [N; N m]; raises CommandError."""
        return _finite_vector(w, 6, "wrench")

    def set_applied_wrench(self, w) -> None:
        """Apply w (6,) [force N; torque N m], base frame, at the tool tip until replaced.

        A zero wrench clears it. Raises CommandError (nothing changes) if w is malformed.
        """
        w = self.check_wrench(w)
        self._wrench = w
        self._wrench_on = bool(np.any(w))
        # The base is fixed: rotate once to world axes here, move to the COM every sub-step.
        self._force_w = self._R_wb @ w[:3]
        self._torque_w = self._R_wb @ w[3:]
        if not self._wrench_on:
            self.data.xfrc_applied[self._ee_body] = 0.0

    @property
    def applied_wrench(self) -> np.ndarray:
        """(6,) the wrench applied at the tip, base frame [N; N m]."""
        return self._wrench.copy()

    # --- time ---------------------------------------------------------------------------

    def step(self) -> bool:
        """Advance one control period (n_substeps physics steps).

        Returns True; False if the state went non-finite (or beyond 1e10), in which case the
        world has been reset to its initial state and `instability` says what happened.
        """
        m, d = self.model, self.data
        last = self.n_substeps - 1
        for k in range(self.n_substeps):
            if self._wrench_on:
                # MuJoCo applies xfrc at the COM: torque += (tip - com) x force.
                mujoco.mju_sub3(self._lever, d.site_xpos[self._site], d.xipos[self._ee_body])
                mujoco.mju_cross(self._moment, self._lever, self._force_w)
                d.xfrc_applied[self._ee_body, :3] = self._force_w
                d.xfrc_applied[self._ee_body, 3:] = self._torque_w + self._moment
            mujoco.mj_step2(m, d)
            if k == last:
                # Contacts and their forces agree only here, before mj_step1 finds new ones.
                self._cf_w = self._contact_wrench() if self._can_touch and d.ncon else None
            mujoco.mj_step1(m, d)
        self.steps += 1
        # One dot product each: NaN and Inf propagate, and it is far cheaper than abs().max().
        if not (d.qpos @ d.qpos + d.qvel @ d.qvel < MAX_VALUE * MAX_VALUE):
            self.went_unstable()
            return False
        return True

    def went_unstable(self) -> None:
        """Say what went unstable (`instability`) and reset to the initial state."""
        self.instability = self._describe_instability()
        self.reset()

    # --- the compiled step (dvrk_impedance._compiled: World's addresses and state) ------

    def compiled_layout(self) -> tuple:
        """The arguments of `_compiled.world_layout`: this world's MuJoCo model and data (by
        address: the compiled step acts on them), its indices and its base pose."""
        m = self.model
        return (
            m._address, self.data._address, self.n_substeps, self.period_ns, self._site,
            self._ee_body, self._qadr.astype(np.int32), self._dadr.astype(np.int32),
            self._act.astype(np.int32), list(self._object_bodies),
            self._distal_geom.tolist(), self._can_touch, self._R_wb, self._p_wb,
            self.effort_limits,
        )  # fmt: skip

    def compiled_state(self, state) -> None:
        """Copy what this world keeps between steps into a `_compiled.WorldState`."""
        state.steps = self.steps
        state.wrench, state.wrench_on = self._wrench, self._wrench_on
        state.force_w, state.torque_w = self._force_w, self._torque_w
        state.has_cf = self._cf_w is not None
        state.cf_w = np.zeros(6) if self._cf_w is None else self._cf_w

    def adopt_compiled_state(self, state) -> None:
        """Take back what compiled steps left in a `_compiled.WorldState`."""
        self.steps = int(state.steps)
        self._wrench, self._wrench_on = np.array(state.wrench), bool(state.wrench_on)
        self._force_w, self._torque_w = np.array(state.force_w), np.array(state.torque_w)
        self._cf_w = np.array(state.cf_w) if state.has_cf else None

    def _describe_instability(self) -> str:
        d = self.data
        bad = [
            n
            for n, a, b in zip(self.joint_names, self._qadr, self._dadr, strict=True)
            if not (abs(d.qpos[a]) < MAX_VALUE and abs(d.qvel[b]) < MAX_VALUE)
        ]
        where = f"joints {bad}" if bad else "passive joints or scene objects"
        return (
            f"simulation went unstable at t={self.time:.4f} s (non-finite or huge state in "
            f"{where}); reset to the initial state"
        )

    def _contact_wrench(self) -> np.ndarray | None:
        """(6,) world-axes wrench on the distal bodies from the scene, about the tip."""
        m, d = self.model, self.data
        geoms = d.contact.geom[: d.ncon]
        touching = self._distal_geom[geoms]
        hits = np.flatnonzero(touching.any(axis=1))
        if not hits.size:
            return None
        contact = d.contact
        live = hits[(contact.exclude[hits] == 0) & (contact.efc_address[hits] >= 0)]
        f, moment, total = self._scratch6, self._moment_cf, np.zeros(6)
        for i in live:
            mujoco.mj_contactForce(m, d, i, f)
            # mj_contactForce is the force of geom1 on geom2, in the contact frame (rows: axes).
            frame = contact.frame[i].reshape(3, 3)
            sign = 1.0 if touching[i, 1] else -1.0
            force = sign * (f[:3] @ frame)
            mujoco.mju_cross(moment, contact.pos[i] - d.site_xpos[self._site], force)
            total[:3] += force
            total[3:] += sign * (f[3:] @ frame) + moment
        return total

    def reset(self) -> None:
        """Back to the initial state, time zero, zero effort, no applied wrench."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)  # qpos0 (scene objects where placed), ctrl, xfrc, time
        d.qpos[self._tree_qadr] = self.robot.full_configuration(self.initial_joint_positions)
        mujoco.mj_step1(m, d)
        self.steps = 0
        self._wrench = np.zeros(6)
        self._wrench_on = False
        self._force_w = np.zeros(3)
        self._torque_w = np.zeros(3)
        self._cf_w = None

    @property
    def time_ns(self) -> int:
        """Simulated time since reset [ns], exact (step count x control period)."""
        return self.steps * self.period_ns

    @property
    def time(self) -> float:
        """Simulated time since reset [s]."""
        return self.time_ns * 1e-9

    # --- measurements -------------------------------------------------------------------

    def measured_js(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, v, effort), each (n,): positions [rad], MuJoCo's velocities [rad/s] and the
        torque the motors applied during the last step [N m]."""
        d = self.data
        return d.qpos[self._qadr], d.qvel[self._dadr], d.actuator_force[self._act]

    def measured_cp(self) -> np.ndarray:
        """(4,4) tool-tip pose (the "ee" site) in the base frame."""
        d = self.data
        T = np.eye(4)
        R_w = d.site_xmat[self._site].reshape(3, 3)
        T[:3, :3] = self._R_wb.T @ R_w
        T[:3, 3] = self._R_wb.T @ (d.site_xpos[self._site] - self._p_wb)
        return T

    def measured_cv(self) -> np.ndarray:
        """(6,) tool-tip twist [linear m/s; angular rad/s], base-frame axes."""
        v = self._scratch6
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self._site, v, 0)
        R = self._R_wb.T
        return np.concatenate((R @ v[3:], R @ v[:3]))  # MuJoCo's order is [angular; linear]

    def measured_cf(self) -> np.ndarray:
        """(6,) wrench [N; N m] the scene exerts on the distal bodies during the last step,
        taken about the tool tip, base-frame axes (zero without contact)."""
        if self._cf_w is None:
            return np.zeros(6)
        R = self._R_wb.T
        return np.concatenate((R @ self._cf_w[:3], R @ self._cf_w[3:]))

    def object_poses(self) -> dict[str, np.ndarray]:
        """{object name: (4,4) pose in the base frame} for every scene object."""
        d, R = self.data, self._R_wb.T
        poses = {}
        for name, b in zip(self.objects, self._object_bodies, strict=True):
            T = np.eye(4)
            T[:3, :3] = R @ d.xmat[b].reshape(3, 3)
            T[:3, 3] = R @ (d.xpos[b] - self._p_wb)
            poses[name] = T
        return poses
