"""The teleoperation's state machine and motion mapping, as the dVRK's mtsTeleOperationPSM.

Position is relative: while following, the PSM tip goes to p_psm0 + scale R_reg (p_mtm -
p_mtm0), anchored where both tips were when following began (or the clutch was released).
Orientation is absolute: R_psm = R_reg R_mtm R_offset, with R_offset the residual (within the
tolerance) when following began, so nothing jumps. Following waits for both arms ENABLED and
homed, the PSM's tool inserted past its remote centre of motion, the MTM's orientation aligned
with the PSM's, and the operator present; the clutch freezes the PSM (the MTM moves alone and
is re-anchored on release). A stale MTM or PSM stream stops the PSM.

Frames: poses are (4, 4) in each arm's base frame; R_reg (3, 3) turns MTM base axes into PSM
base axes. Times are seconds of one monotonic clock (the caller's).
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

# Rotation MTM base -> PSM base of the dVRK's sample consoles without a camera arm (MTMR with
# PSM1): a half turn about z, the PSM facing the operator.
DVRK_REGISTRATION = ((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0))


ALIGN_SETTLE = 1.0  # [s] after an alignment move_cp before judging it (its state must arrive)


class TeleopState(enum.StrEnum):
    WAITING = "WAITING"  # an arm not ready, or the PSM not inserted: `reason` says which
    ALIGNING = "ALIGNING"  # the MTM's orientation is turned onto the PSM's
    READY = "READY"  # aligned, waiting for the operator
    FOLLOWING = "FOLLOWING"
    CLUTCHED = "CLUTCHED"  # the PSM frozen, the MTM free
    STALE = "STALE"  # a stream fell silent: the PSM was stopped


@dataclass
class ArmStatus:
    """What the teleop knows of one arm (filled by its shell)."""

    name: str
    state: str = "unknown"  # CRTK operating state
    is_homed: bool = False
    is_busy: bool = False
    pose: np.ndarray | None = None  # (4, 4) measured_cp
    pose_time: float = -np.inf  # [s] when it arrived

    def ready(self) -> str:
        """'' when ENABLED and homed; else why not."""
        if self.state == "unknown":
            return f"{self.name}: no operating_state yet"
        if self.state != "ENABLED":
            return f"{self.name} is {self.state} (send enable, then home)"
        if not self.is_homed:
            return f"{self.name} is not homed (send home)"
        return ""


@dataclass
class Settings:
    """The teleop's parameters (validated by `check`)."""

    registration: np.ndarray = field(default_factory=lambda: np.array(DVRK_REGISTRATION))
    scale: float = 0.2  # PSM translation per MTM translation
    orientation_tolerance: float = np.radians(5.0)  # [rad]
    min_insertion: float = 0.05  # [m] PSM insertion past the remote centre before following
    stale_timeout: float = 0.25  # [s] (the sims publish at 1 kHz; a loaded machine stalls)
    align_mtm: bool = True  # turn the MTM's wrist onto the PSM's orientation (move_cp)

    def check(self) -> None:
        R = registration_matrix(self.registration)
        self.registration = R
        for name in ("scale", "orientation_tolerance", "stale_timeout"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value}")
        if not (np.isfinite(self.min_insertion) and self.min_insertion >= 0):
            raise ValueError(f"min_insertion must be >= 0 [m], got {self.min_insertion}")


def registration_matrix(values) -> np.ndarray:
    """(3, 3) rotation from 9 row-major values (or a 3x3); ValueError if not a rotation."""
    R = np.asarray(values, dtype=float).reshape(-1)
    if R.size != 9 or not np.all(np.isfinite(R)):
        raise ValueError(f"registration must be 9 finite numbers (row-major 3x3), got {R.size}")
    R = R.reshape(3, 3)
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(f"registration is not a rotation matrix: {R.tolist()}")
    return R


@dataclass
class Command:
    """What one update asks of the arms (None / False: nothing)."""

    psm_servo_cp: np.ndarray | None = None  # (4, 4) PSM base
    psm_hold: bool = False
    mtm_align: np.ndarray | None = None  # (4, 4) MTM move_cp goal (once per alignment)
    following: bool = False
    changed: bool = False  # the state or its reason changed


def _words(text: str) -> str:
    return re.sub(r"[-+]?[0-9.]+", "#", text)


def angle(R: np.ndarray) -> float:
    """Rotation angle [rad] of R."""
    return float(np.linalg.norm(pin.log3(R)))


class Teleop:
    """One MTM-PSM pair. Call `update(now)` each period after refreshing `mtm`, `psm`,
    `insertion`, `operator_present` and `clutch`."""

    def __init__(self, settings: Settings, mtm: str = "MTMR", psm: str = "PSM1"):
        settings.check()
        self.s = settings
        self.mtm, self.psm = ArmStatus(mtm), ArmStatus(psm)
        self.insertion: float | None = None  # [m] PSM outer_insertion
        self.operator_present = False
        self.clutch = False
        self.state, self.reason = TeleopState.WAITING, "starting"
        self.R_offset = np.eye(3)
        self.anchor: tuple[np.ndarray, np.ndarray] | None = None  # (p_mtm0, p_psm0)
        self.psm_goal: np.ndarray | None = None  # last (4, 4) sent to the PSM
        self.align_sent, self.align_time = False, -np.inf

    # --- the mapping ----------------------------------------------------------------------

    def orientation_error(self) -> float:
        """[rad] between the PSM orientation the MTM asks for and the PSM's own (its last
        goal when there is one: the clutch holds it)."""
        R_psm = (self.psm_goal if self.psm_goal is not None else self.psm.pose)[:3, :3]
        return angle((self.s.registration @ self.mtm.pose[:3, :3] @ self.R_offset).T @ R_psm)

    def mtm_alignment_goal(self) -> np.ndarray:
        """(4, 4) the MTM where it is, turned so the PSM's orientation is its own."""
        R_psm = (self.psm_goal if self.psm_goal is not None else self.psm.pose)[:3, :3]
        T = self.mtm.pose.copy()
        T[:3, :3] = self.s.registration.T @ R_psm @ self.R_offset.T
        return T

    def _anchor(self) -> None:
        p_psm = (self.psm_goal if self.psm_goal is not None else self.psm.pose)[:3, 3]
        self.anchor = (self.mtm.pose[:3, 3].copy(), p_psm.copy())

    def psm_target(self) -> np.ndarray:
        """(4, 4) PSM goal for the MTM's current pose (anchored)."""
        p_mtm0, p_psm0 = self.anchor
        T = np.eye(4)
        T[:3, 3] = p_psm0 + self.s.scale * self.s.registration @ (self.mtm.pose[:3, 3] - p_mtm0)
        T[:3, :3] = self.s.registration @ self.mtm.pose[:3, :3] @ self.R_offset
        return T

    # --- the state machine ----------------------------------------------------------------

    def _set(self, cmd: Command, state: TeleopState, reason: str = "") -> None:
        # A new reason is news, the same one with new numbers (an angle, an age) is not.
        if state is not self.state or _words(reason) != _words(self.reason):
            cmd.changed = True
        if state is TeleopState.FOLLOWING and self.state is not TeleopState.FOLLOWING:
            self._anchor()
        if state is TeleopState.READY:
            self.psm_goal = None  # someone else may move the PSM: re-anchor where it is
        if state is TeleopState.ALIGNING and self.state is not TeleopState.ALIGNING:
            self.align_sent = False
        self.state, self.reason = state, reason

    def _blocked(self, now: float) -> str:
        """Why following cannot go on ('' if it can)."""
        for arm in (self.mtm, self.psm):
            why = arm.ready()
            if why:
                return why
        for arm in (self.mtm, self.psm):
            if arm.pose is None:
                return f"{arm.name}: no measured_cp yet"
        if self.insertion is None:
            return f"{self.psm.name}: no measured_js yet (insertion unknown)"
        if self.insertion < self.s.min_insertion:
            return (
                f"{self.psm.name} tool not inserted past the remote centre of motion: "
                f"insertion {self.insertion:.4f} m < {self.s.min_insertion:g} m (insert it first)"
            )
        return ""

    def _stale(self, now: float) -> str:
        for arm in (self.mtm, self.psm):
            age = now - arm.pose_time
            if arm.pose is not None and age > self.s.stale_timeout:
                return (
                    f"{arm.name} measured_cp stale: last {age:.3f} s ago "
                    f"(stale_timeout {self.s.stale_timeout:g} s); the PSM is stopped"
                )
        return ""

    def update(self, now: float) -> Command:
        cmd = Command()
        active = self.state in (TeleopState.FOLLOWING, TeleopState.CLUTCHED, TeleopState.ALIGNING)
        stale = self._stale(now)
        if stale:
            if self.state is not TeleopState.STALE:
                cmd.psm_hold = active or self.psm_goal is not None
                self.psm_goal = None
            self._set(cmd, TeleopState.STALE, stale)
            return cmd
        blocked = self._blocked(now)
        if blocked:
            if self.state in (TeleopState.FOLLOWING, TeleopState.CLUTCHED):
                cmd.psm_hold = True
            self.psm_goal = None
            self._set(cmd, TeleopState.WAITING, blocked)
            return cmd
        if self.state in (TeleopState.WAITING, TeleopState.STALE):
            self.R_offset = np.eye(3)
            self._set(cmd, TeleopState.ALIGNING, "")
        if self.state is TeleopState.ALIGNING:
            self._align(cmd, now)
        elif self.state is TeleopState.READY:
            if self.orientation_error() > self.s.orientation_tolerance:
                self._set(cmd, TeleopState.ALIGNING, "")
            elif self.operator_present and not self.clutch:
                self._set(cmd, TeleopState.FOLLOWING)
        elif self.state is TeleopState.FOLLOWING:
            if not self.operator_present:
                self._set(cmd, TeleopState.READY, "operator not present")
            elif self.clutch:
                self._set(cmd, TeleopState.CLUTCHED)
            else:
                self.psm_goal = cmd.psm_servo_cp = self.psm_target()
        elif self.state is TeleopState.CLUTCHED and not self.clutch:
            if not self.operator_present:
                self._set(cmd, TeleopState.READY, "operator not present")
            elif self.orientation_error() > self.s.orientation_tolerance:
                self._set(cmd, TeleopState.ALIGNING, "")
            else:
                self._set(cmd, TeleopState.FOLLOWING)
                self.psm_goal = cmd.psm_servo_cp = self.psm_target()
        cmd.following = self.state is TeleopState.FOLLOWING
        return cmd

    def _align(self, cmd: Command, now: float) -> None:
        error = self.orientation_error()
        tol = self.s.orientation_tolerance
        # Judged only once our move_cp has ended: taken mid-turn, the residual would become an
        # offset the rest of the turn then exceeds (READY and ALIGNING in turn, the offset
        # drifting with every round).
        moving = self.align_sent and (self.mtm.is_busy or now - self.align_time < ALIGN_SETTLE)
        if error <= tol and not moving:
            # The residual becomes the offset: following starts without a jump.
            R_psm = (self.psm_goal if self.psm_goal is not None else self.psm.pose)[:3, :3]
            self.R_offset = self.R_offset @ (
                (self.s.registration @ self.mtm.pose[:3, :3] @ self.R_offset).T @ R_psm
            )
            self._set(cmd, TeleopState.READY, "waiting for the operator")
            return
        reason = (
            f"MTM orientation {np.degrees(error):.1f} deg from the PSM's "
            f"(orientation_tolerance {np.degrees(tol):.1f} deg)"
        )
        if not self.s.align_mtm:
            reason += ": align the MTM by hand"
        elif not self.align_sent and not self.mtm.is_busy:
            cmd.mtm_align = self.mtm_alignment_goal()
            self.align_sent, self.align_time = True, now
            reason += ": turning the MTM's wrist"
        elif moving:
            reason += ": turning the MTM's wrist"
        else:  # the move ended short of the tolerance: one more, from where it stopped
            reason += ": the MTM's alignment move ended short, trying again"
            self.align_sent = False
        self._set(cmd, TeleopState.ALIGNING, reason)
