"""The dVRK's own MTM gravity calibration file (gc-MTMx-SN.json), both ways.

The dVRK (jhu-dvrk's dvrk-gravity-compensation fits it; sawIntuitiveResearchKit's
`robGravityCompensationMTM` runs it) does not fit masses: its model of joints 1..6 is a
lumped regressor, tau = Y(q) theta, with 40 columns: 10 gravity terms in joints 2..6 (sums of
products of sines and cosines of q2, q2 + q3, q4, q5, q6, times g) and a 4th-order polynomial
of each joint's own angle (columns 10 + 5 j .. 14 + 5 j for joint j + 1: the cables'
springiness). One theta for motion in the positive direction (`gc_dynamic_params_pos`), one for
the negative (`gc_dynamic_params_neg`), sharing the 10 gravity terms (70 numbers in all), blended
by a weight of each joint's velocity, then clamped to `safe_{upper,lower}_torque_limit`.

Version followed: the file as sawIntuitiveResearchKit's robGravityCompensationMTM reads it
(core/components/code/robGravityCompensationMTM.cpp), `"version": "2.0"` with the blend
`db_vel_vec`, `sat_vec_vec`, `fric_comp_ratio_vec` (alpha: 0.5 inside the dead band, 0.5 +- 0.5
ratio beyond saturation, linear between). Version 1.0 files (`beta_vel_amplitude`, a sine blend)
are read too. Joint 7 gets no torque from this model, as on the dVRK.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dvrk_impedance.calibration.samples import IdentificationError

G = 9.81  # [m/s^2] the value the dVRK's regressor is written with
N_JOINTS = 6
N_PARAMETERS = 40
N_GRAVITY = 10
VECTORS_V2 = ("safe_upper_torque_limit", "safe_lower_torque_limit", "db_vel_vec", "sat_vec_vec",
              "fric_comp_ratio_vec")  # fmt: skip
MTM_JOINTS = ("outer_yaw", "shoulder_pitch", "elbow_pitch", "wrist_platform", "wrist_pitch",
              "wrist_yaw", "wrist_roll")  # fmt: skip
VECTORS_V1 = ("safe_upper_torque_limit", "safe_lower_torque_limit", "beta_vel_amplitude")


def regressor(q) -> np.ndarray:
    """(6, 40) the dVRK MTM gravity regressor at q (>= 6,) [rad], dVRK joint order."""
    q1, q2, q3, q4, q5, q6 = np.asarray(q, dtype=float)[:N_JOINTS]
    s2, c2 = np.sin(q2), np.cos(q2)
    s23, c23 = np.sin(q2 + q3), np.cos(q2 + q3)
    s4, c4 = np.sin(q4), np.cos(q4)
    s5, c5 = np.sin(q5), np.cos(q5)
    s6, c6 = np.sin(q6), np.cos(q6)
    Y = np.zeros((N_JOINTS, N_PARAMETERS))
    # Joints 2 and 3 share the terms of the links beyond the elbow (the parallelogram).
    elbow = [
        c23,
        -s23,
        c23 * c4,
        -c23 * s4,
        -(c23 * c4 * s5 + s23 * c5),
        c23 * c4 * c5 - s23 * s5,
        c23 * (s4 * s6 - c4 * c5 * c6) + s23 * s5 * c6,
        c23 * (s4 * c6 + c4 * c5 * s6) - s23 * s5 * s6,
    ]
    Y[1, 0:2] = s2, c2
    Y[1, 2:10] = elbow
    Y[2, 2:10] = elbow
    Y[3, 4:10] = (
        -s23 * s4,
        -s23 * c4,
        s23 * s4 * s5,
        -s23 * s4 * c5,
        s23 * (c4 * s6 + s4 * c5 * c6),
        s23 * (c4 * c6 - s4 * c5 * s6),
    )
    pitch = s23 * c4 * s5 - c23 * c5  # joint 5's lever of the yaw and roll links
    Y[4, 6:10] = (
        -(c23 * s5 + s23 * c4 * c5),
        -pitch,
        c6 * pitch,
        -s6 * pitch,
    )
    Y[5, 8:10] = (
        s23 * s4 * c6 + c23 * s5 * s6 + s23 * c4 * c5 * s6,
        c23 * s5 * c6 - s23 * s4 * s6 + s23 * c4 * c5 * c6,
    )
    Y[:, :N_GRAVITY] *= G
    for j, x in enumerate((q1, q2, q3, q4, q5, q6)):
        Y[j, N_GRAVITY + 5 * j : N_GRAVITY + 5 * j + 5] = 1.0, x, x * x, x**3, x**4
    return Y


class GcModel:
    """A gc-MTMx.json gravity model: `gravity(q, v)` (7,) [N m] for the MTM's joints.

    pos, neg: (40,) parameters; upper, lower: (6,) torque clamps [N m]; blend: the velocity
    weight's settings (version 2: db, sat, ratio (6,) each; version 1: amplitude (6,)).
    """

    def __init__(self, pos, neg, upper, lower, *, version=2, blend=None):
        self.pos, self.neg = np.asarray(pos, dtype=float), np.asarray(neg, dtype=float)
        self.upper, self.lower = np.asarray(upper, dtype=float), np.asarray(lower, dtype=float)
        self.version = int(version)
        self.blend = blend or {}

    def weight(self, v) -> np.ndarray:
        """(6,) weight of the positive-direction parameters at joint velocities v [rad/s]."""
        v = np.zeros(N_JOINTS) if v is None else np.asarray(v, dtype=float)[:N_JOINTS]
        if self.version == 1:
            amp = self.blend["beta_vel_amplitude"]
            return np.clip(0.5 + 0.5 * np.sin(np.clip(v / amp, -1, 1) * np.pi / 2), 0, 1)
        db, sat, ratio = (self.blend[k] for k in VECTORS_V2[2:])
        ramp = np.clip((np.abs(v) - db) / np.maximum(sat - db, 1e-12), 0.0, 1.0)
        return 0.5 + 0.5 * ratio * np.sign(v) * ramp

    def gravity(self, q, v=None) -> np.ndarray:
        """(7,) torque [N m]: joints 1..6 from the model, clamped; joint 7 zero."""
        Y = regressor(q)
        a = self.weight(v)
        tau = a * (Y @ self.pos) + (1.0 - a) * (Y @ self.neg)
        out = np.zeros(7)
        out[:N_JOINTS] = np.clip(tau, self.lower, self.upper)
        return out


def read(path) -> GcModel:
    """A gc-MTMx-SN.json file (versions 1.0 and 2.0). IdentificationError naming the file and
    the key of anything missing or of the wrong length."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise IdentificationError(f"{path}: cannot read a gc JSON file ({exc})") from None
    gc = doc.get("GC_controller") if isinstance(doc, dict) else None
    if not isinstance(gc, dict):
        raise IdentificationError(f"{path}: 'GC_controller': missing")
    try:
        version = int(float(str(doc.get("version"))))
    except ValueError:
        version = None
    if version not in (1, 2):
        raise IdentificationError(
            f"{path}: 'version': {doc.get('version')!r} (expected 1.0 or 2.0)"
        )

    def vector(key, n):
        value = gc.get(key)
        ok = isinstance(value, list) and len(value) == n
        if not ok or not all(isinstance(x, (int, float)) and np.isfinite(x) for x in value):
            raise IdentificationError(f"{path}: 'GC_controller.{key}': expected {n} numbers")
        return np.array(value, dtype=float)

    pos, neg = (
        vector("gc_dynamic_params_pos", N_PARAMETERS),
        vector("gc_dynamic_params_neg", N_PARAMETERS),
    )
    keys = VECTORS_V2 if version == 2 else VECTORS_V1
    values = {k: vector(k, N_JOINTS) for k in keys}
    upper, lower = values.pop("safe_upper_torque_limit"), values.pop("safe_lower_torque_limit")
    return GcModel(pos, neg, upper, lower, version=version, blend=values)


def fit(q, tau) -> tuple[np.ndarray, np.ndarray]:
    """(theta (40,), rms (6,) [N m]) least squares of the dVRK regressor on quasi-static
    samples q (N, >= 6) [rad], tau (N, >= 6) [N m]. Still poses carry no direction of motion:
    the same theta serves both directions. IdentificationError when rank deficient."""
    q, tau = np.atleast_2d(q), np.atleast_2d(tau)[:, :N_JOINTS]
    W = np.vstack([regressor(x) for x in q])
    # Columns the data never excite (a polynomial of a joint held at one angle) stay zero.
    theta, _, rank, _ = np.linalg.lstsq(W, tau.reshape(-1), rcond=None)
    live = np.linalg.norm(W, axis=0) > 0
    if rank < int(live.sum()):
        need = int(live.sum()) - rank
        raise IdentificationError(
            f"{len(q)} configurations give the dVRK gc regressor rank {rank} of {int(live.sum())}: "
            f"record at least {-(-need // N_JOINTS)} more, spread over the joint space"
        )
    rms = np.sqrt(np.mean((tau - (W @ theta).reshape(-1, N_JOINTS)) ** 2, axis=0))
    return theta, rms


def write(path, theta, effort_limits, *, db=0.01, sat=0.1, ratio=1.0) -> Path:
    """A version 2.0 gc file with theta (40,) for both directions; torque clamps at +-
    effort_limits (>= 6,) [N m]; the blend (db, sat [rad/s], ratio) per joint."""
    theta = [float(x) for x in theta]
    limits = np.asarray(effort_limits, dtype=float)[:N_JOINTS]
    doc = {
        "version": "2.0",
        "GC_controller": {
            "gc_dynamic_params_pos": theta,
            "gc_dynamic_params_neg": theta,
            "safe_upper_torque_limit": limits.tolist(),
            "safe_lower_torque_limit": (-limits).tolist(),
            "db_vel_vec": [db] * N_JOINTS,
            "sat_vec_vec": [sat] * N_JOINTS,
            "fric_comp_ratio_vec": [ratio] * N_JOINTS,
        },
    }
    path = Path(path)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path


def with_gc_gravity(robot, model: GcModel, path=""):
    """`robot` (a model.robot.Robot of the MTM) whose gravity is the gc file's model: the
    controller's gravity compensation then runs a real arm's dVRK calibration. Mass matrix,
    kinematics and Coriolis terms stay the description's."""
    from dvrk_impedance.model.robot import DescriptionError, Robot

    if tuple(robot.joint_names[:N_JOINTS]) != MTM_JOINTS[:N_JOINTS] or robot.nv != 7:
        raise DescriptionError(
            path, "GC_controller", None,
            f"a gc-MTMx.json model is the MTM's; {robot.name} has joints {robot.joint_names}",
        )  # fmt: skip

    class GcGravityRobot(Robot):
        def __init__(self, base):
            self.__dict__.update(base.__dict__)
            self.gc = model

        def copy(self):
            return GcGravityRobot(Robot.copy(self))

        def gravity(self, q):
            return self.gc.gravity(q)

        def nonlinear_effects(self, q, v):
            return (
                Robot.nonlinear_effects(self, q, v) - Robot.gravity(self, q) + self.gc.gravity(q, v)
            )

        def compute(self, q, v):
            terms = Robot.compute(self, q, v)
            g = self.gc.gravity(q, v)
            terms.h = terms.h - terms.g + g
            terms.g = g
            return terms

    return GcGravityRobot(robot)
