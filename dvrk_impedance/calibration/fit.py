"""The bounded least-squares fit of a robot's gravity parameters to quasi-static samples, and
its report.

Unknowns per moving body: its mass m [kg] (bounded to a ratio range of the nominal one, so
positive) and its centre of mass c [m] in its frame (inside a box around the nominal one).
The residual is the gravity torque Y(q) [m, m c] minus the measured effort (plus the joint
springs' torque, which the description knows), per joint divided by that joint's torque RMS
so that the wrist counts as much as the shoulder. Only the base parameters move g; among the
physical parameters that give them, a small pull toward the nominal ones picks the nearest
(scipy's trust-region reflective solver, analytic Jacobian).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from dvrk_impedance.calibration.regressor import (
    BaseParameters,
    GravityRegressor,
    base_parameters,
    condition_number,
)
from dvrk_impedance.calibration.samples import IdentificationError, Samples

PRIOR_WEIGHT = 1e-5  # pull toward the nominal parameters, relative to the data's residual


@dataclass
class Identification:
    """An identification: phi (4 B,) [m, m c] per body of `regressor.bodies`, and its quality.

    rms_before / rms_after: (n,) RMS per joint of the measured minus the modelled gravity
    torque [N m or N] with the nominal and the identified parameters; condition: the base
    regressor's condition number (unit columns); rank of `structural_rank` base parameters.
    """

    regressor: GravityRegressor
    samples: Samples
    phi: np.ndarray
    base: BaseParameters
    structural_rank: int
    condition: float
    rms_before: np.ndarray
    rms_after: np.ndarray

    def bodies(self) -> dict[str, dict]:
        """{body: {"mass": kg, "com": (3,) m in its frame}}, as an overlay writes them."""
        out = {}
        for k, name in enumerate(self.regressor.bodies):
            m, h = self.phi[4 * k], self.phi[4 * k + 1 : 4 * k + 4]
            out[name] = {"mass": float(m), "com": (h / m).tolist()}
        return out

    def gravity(self, q) -> np.ndarray:
        """(n,) the identified holding torque at q [N m], the springs included."""
        robot = self.regressor.robot
        return self.regressor.gravity_torque(q, self.phi) - robot.spring_torque(q)


def _x_to_phi(x):
    """[m, c] per body -> [m, m c] per body, and d phi / d x (block diagonal)."""
    x = x.reshape(-1, 4)
    m, c = x[:, :1], x[:, 1:]
    phi = np.hstack((m, m * c)).reshape(-1)
    D = np.zeros((x.size, x.size))
    for k, (mk, ck) in enumerate(zip(m[:, 0], c, strict=True)):
        i = 4 * k
        D[i, i] = 1.0
        D[i + 1 : i + 4, i] = ck
        D[i + 1 : i + 4, i + 1 : i + 4] = mk * np.eye(3)
    return phi, D


def identify(
    robot, samples: Samples, *, mass_ratio=(0.1, 10.0), com_box: float = 0.05
) -> Identification:
    """Fit the gravity parameters of `robot` (its description's moving bodies) to samples.

    mass_ratio: (low, high) bounds of each mass over its nominal one; com_box: [m] half
    width of the box around each nominal centre of mass. IdentificationError when the
    samples cannot identify the base parameters (with how many more configurations it takes).
    """
    Y = GravityRegressor(robot)
    n = robot.nv
    N = len(samples.q)
    structural, fewest = Y.structural_rank()
    if N == 0:
        raise IdentificationError(
            f"{samples.topic}: no quasi-static configuration (the arm never held still long "
            f"enough); {structural} base parameters need at least {fewest} distinct ones"
        )
    W = Y.stack(samples.q)
    base = base_parameters(W)
    if base.rank < structural:
        raise IdentificationError(
            f"{samples.topic}: {N} distinct quasi-static configurations identify {base.rank} "
            f"of the {structural} base parameters (rank deficient): record at least "
            f"{max(fewest - N, 1)} more, spread over the joint space ({fewest} well-spread "
            "configurations identify them all)"
        )
    springs = np.array([robot.spring_torque(q) for q in samples.q])
    tau = (samples.tau + springs).reshape(-1)
    rms = np.sqrt(np.mean(samples.tau**2, axis=0))
    sigma = np.maximum(rms, max(1e-2 * float(rms.max()), 1e-9))
    weight = np.tile(1.0 / sigma, N)
    # ||Ww phi - tau_w|| = ||R phi - Q^T tau_w|| (+ a constant) with Ww = Q R: the solver's
    # every iteration then works on p rows instead of N n.
    Q_w, Ww = np.linalg.qr(W * weight[:, None])
    tau_w = Q_w.T @ (tau * weight)

    x0 = Y.phi_nominal.reshape(-1, 4).copy()
    x0[:, 1:] /= x0[:, :1]  # nominal centres of mass
    x0 = x0.reshape(-1)
    mass0 = x0[0::4]
    lower, upper = x0.copy(), x0.copy()
    lower[0::4], upper[0::4] = mass0 * mass_ratio[0], mass0 * mass_ratio[1]
    for k in range(3):
        lower[1 + k :: 4] -= com_box
        upper[1 + k :: 4] += com_box
    scale = np.where(np.arange(len(x0)) % 4 == 0, np.repeat(mass0, 4), com_box)
    prior = PRIOR_WEIGHT * np.sqrt(N * n) / scale

    def residual(x):
        phi, _ = _x_to_phi(x)
        return np.concatenate((Ww @ phi - tau_w, prior * (x - x0)))

    def jacobian(x):
        _, D = _x_to_phi(x)
        return np.vstack((Ww @ D, np.diag(prior)))

    tiny = 1e-15
    fit = scipy.optimize.least_squares(
        residual, x0, jac=jacobian, bounds=(lower, upper), method="trf", x_scale="jac",
        ftol=tiny, xtol=tiny, gtol=tiny, max_nfev=200,
    )  # fmt: skip
    phi, _ = _x_to_phi(fit.x)
    after = (tau - W @ phi).reshape(N, n)
    before = (tau - W @ Y.phi_nominal).reshape(N, n)
    return Identification(
        regressor=Y,
        samples=samples,
        phi=phi,
        base=base,
        structural_rank=structural,
        condition=condition_number(W, base),
        rms_before=np.sqrt(np.mean(before**2, axis=0)),
        rms_after=np.sqrt(np.mean(after**2, axis=0)),
    )


def report(ident: Identification, *, source: str = "") -> str:
    """The printed report: samples, base parameters, condition number, residual per joint."""
    s, Y = ident.samples, ident.regressor
    lines = [
        f"{source or s.topic}: {s.messages} joint states, {len(s.q)} distinct quasi-static "
        f"configurations ({s.n_samples} samples averaged)",
        f"regressor: {len(Y.phi_nominal)} parameters of {len(Y.bodies)} bodies, "
        f"{ident.base.rank} base parameters (of {ident.structural_rank} identifiable), "
        f"condition number {ident.condition:.4g}",
        f"{'joint':<20} {'samples':>8} {'rms before':>12} {'rms after':>12}  [N m or N]",
    ]
    for k, name in enumerate(Y.robot.joint_names):
        lines.append(
            f"{name:<20} {len(s.q):>8} {ident.rms_before[k]:>12.4g} {ident.rms_after[k]:>12.4g}"
        )
    return "\n".join(lines)
