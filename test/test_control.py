"""Control laws against rigid-body simulation (no ROS).

Robots: `control_arms` (the shipped descriptions).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from control_arms import hold_target, make_arm, rk4, simulate

from dvrk_impedance.control.impedance import CartesianImpedance
from dvrk_impedance.control.laws import ComputedTorque, GravityCompensation, JointPD, PDBaseline
from dvrk_impedance.control.limits import (
    EffortClamp,
    GainFilter,
    TorqueLimits,
    TorqueRateLimiter,
    validate_gain,
)
from dvrk_impedance.control.targets import CartesianTarget, JointTarget
from dvrk_impedance.control.task_space import modal_damping, pose_error, task_inertia


@pytest.fixture(scope="module", params=["mtm", "kuka"])
def arm(request):
    return make_arm(request.param)


@pytest.fixture(scope="module")
def kuka():
    return make_arm("kuka")


# --------------------------------------------------------------------------------------------
# Impedance behaviour
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shaped", [False, True], ids=["Md=Lambda", "Md=given"])
def test_static_deflection_is_F_over_K(arm, shaped):
    """Under a constant push the tip settles at e = F / K (per axis, within 2%)."""
    robot, q0 = arm.robot, arm.q0
    # Shaped: M_d = 2 Lambda_ii, so the push must be measured (F_ext) to get the same F / K.
    Md = arm.Lam_ii * 2.0 if shaped else None
    law = CartesianImpedance(
        robot, arm.K, damping_ratio=1.0, inertia=Md, nullspace_damping=arm.D_null
    )
    _, v, hist = simulate(
        robot, law, q0, hold_target(robot, q0), T=1.0, F_push=arm.push, measure=shaped
    )
    assert np.max(np.abs(v)) < 1e-3, "not settled"
    np.testing.assert_allclose(hist[-1], arm.push / arm.K, rtol=0.02)


def _overshoot(hist, axes):
    """Largest overshoot past zero of e[axes] relative to the initial error (0.05 = 5%)."""
    return max(max(0.0, -np.min(hist[:, i] / hist[0, i])) for i in axes)


STEP = np.array([0.004, -0.003, 0.005])  # [m] initial offset of the target


def test_step_response_critically_damped_shaped(arm):
    """M_d given, zeta = 1: the loop is diagonal, a 3-axis few-mm step overshoots < 2%."""
    robot, q0 = arm.robot, arm.q0
    oMd = robot.forward_kinematics(q0).copy()
    oMd[:3, 3] += STEP
    law = CartesianImpedance(
        robot, arm.K, damping_ratio=1.0, inertia=arm.Lam_ii, nullspace_damping=arm.D_null
    )
    _, _, hist = simulate(robot, law, q0, CartesianTarget(oMd), T=1.0)
    assert _overshoot(hist, range(3)) < 0.02
    assert np.all(np.abs(hist[-1, :3]) < 0.01 * np.abs(STEP)), "did not converge"


@pytest.mark.parametrize("design", ["diagonal", "modal"])
def test_step_response_critically_damped_single_axis(arm, design):
    """M_d = Lambda, zeta = 1: a 5 mm step along x, y or z overshoots < 2% on that axis."""
    robot, q0 = arm.robot, arm.q0
    law = CartesianImpedance(
        robot, arm.K, damping_ratio=1.0, nullspace_damping=arm.D_null, damping_design=design
    )
    for i in range(3):
        oMd = robot.forward_kinematics(q0).copy()
        oMd[i, 3] += 0.005
        _, _, hist = simulate(robot, law, q0, CartesianTarget(oMd), T=0.5, dt=1e-3)
        assert _overshoot(hist, [i]) < 0.02, f"axis {i}"
        assert abs(hist[-1, i]) < 0.02 * 0.005, f"axis {i} did not converge"


def test_step_response_modal_multi_axis(arm):
    """M_d = Lambda, 3-axis step: the modal design stays < 2% on the real arms.

    The per-axis rule D_ii = 2 sqrt(Lambda_ii K_ii) ignores the coupling of Lambda (MTM y/z
    inertia correlation ~-0.7) and overshoots this step by ~5% on the MTM description.
    """
    robot, q0 = arm.robot, arm.q0
    oMd = robot.forward_kinematics(q0).copy()
    oMd[:3, 3] += STEP
    law = CartesianImpedance(
        robot, arm.K, damping_ratio=1.0, nullspace_damping=arm.D_null, damping_design="modal"
    )
    _, _, hist = simulate(robot, law, q0, CartesianTarget(oMd), T=1.0)
    assert _overshoot(hist, range(3)) < 0.02
    assert np.all(np.abs(hist[-1, :3]) < 0.01 * np.abs(STEP)), "did not converge"


def test_modal_damping_decouples(arm):
    """Modal D: in the modes of (Lambda, K) the damping is diagonal and equal to 2 zeta w."""
    robot, q0 = arm.robot, arm.q0
    Lam = task_inertia(robot.mass_matrix(q0), robot.jacobian(q0))
    D = modal_damping(Lam, arm.K, 0.7)
    w2, Q = _generalized_eigh(np.diag(arm.K), Lam)  # Q^T Lam Q = I, Q^T K Q = diag(w2)
    np.testing.assert_allclose(Q.T @ D @ Q, np.diag(2 * 0.7 * np.sqrt(w2)), atol=1e-8)
    np.testing.assert_allclose(D, D.T, atol=1e-10)
    # The law's damping, measured on its torques: the task force F = Lambda J M^-1 tau (what
    # the tip feels; nullspace torques give none) of a tip velocity, by central differences
    # (the velocity-squared terms cancel), is decoupled in the same modes, 2 zeta w each.
    law = CartesianImpedance(
        robot, arm.K, damping_ratio=0.7, damping_design="modal", use_gravity_compensation=False
    )
    target = hold_target(robot, q0)
    M, J = robot.mass_matrix(q0), robot.jacobian(q0)
    eps = 1e-4  # [m/s, rad/s]
    D_measured = np.empty((6, 6))
    for i in range(6):
        v = np.linalg.pinv(J) @ (eps * np.eye(6)[i])
        dtau = law.torque(q0, v, target) - law.torque(q0, -v, target)
        D_measured[:, i] = -Lam @ J @ np.linalg.solve(M, dtau) / (2 * eps)
    np.testing.assert_allclose(
        Q.T @ D_measured @ Q, np.diag(2 * 0.7 * np.sqrt(w2)), rtol=1e-5, atol=1e-6 * w2.max()
    )


def _generalized_eigh(K, Lam):
    L = np.linalg.cholesky(Lam)
    Li = np.linalg.inv(L)
    w2, U = np.linalg.eigh(Li @ K @ Li.T)
    return w2, Li.T @ U


def test_step_response_underdamped_overshoots(arm):
    """The same step with zeta = 0.3 must overshoot: the overshoot check can fail."""
    robot, q0 = arm.robot, arm.q0
    oMd = robot.forward_kinematics(q0).copy()
    oMd[:3, 3] += [0.0, 0.0, 0.005]
    law = CartesianImpedance(robot, arm.K, damping_ratio=0.3, nullspace_damping=arm.D_null)
    _, _, hist = simulate(robot, law, q0, CartesianTarget(oMd), T=0.3)
    assert _overshoot(hist, [2]) > 0.1


def test_anisotropic_stiffness(arm):
    """Stiff x/y, soft z: the same push moves z at least 10x more than x and y."""
    robot, q0 = arm.robot, arm.q0
    K = arm.K.copy()
    k = np.mean(K[:3])
    K[:3] = [4.0 * k, 4.0 * k, k / 4.0]
    f = np.mean(np.abs(arm.push[:3]))
    F = np.array([f, f, f, 0.0, 0.0, 0.0])
    law = CartesianImpedance(robot, K, damping_ratio=1.0, nullspace_damping=arm.D_null)
    _, _, hist = simulate(robot, law, q0, hold_target(robot, q0), T=1.0, F_push=F)
    e = np.abs(hist[-1, :3])
    assert e[2] >= 10.0 * max(e[0], e[1])
    np.testing.assert_allclose(hist[-1, :3], F[:3] / K[:3], rtol=0.02)


def test_pd_baseline_does_not_comply(arm):
    """The stiff PD baseline barely yields to the push the impedance law gives way to."""
    robot, q0 = arm.robot, arm.q0
    target = hold_target(robot, q0)
    imp = CartesianImpedance(robot, arm.K, damping_ratio=1.0, nullspace_damping=arm.D_null)
    Kp = 20.0 * arm.K
    Kd = 2.0 * np.sqrt(arm.Lam_ii * Kp)
    base = PDBaseline(robot, Kp, Kd, joint_damping=arm.D_null)
    e_imp = simulate(robot, imp, q0, target, T=0.5, F_push=arm.push)[2][-1, :3]
    e_pd = simulate(robot, base, q0, target, T=0.5, dt=2e-4, F_push=arm.push)[2][-1, :3]
    assert np.linalg.norm(e_pd) < 0.1 * np.linalg.norm(e_imp)


def test_orientation_error_is_log3():
    """Orientation error is the base-frame rotation vector, not an Euler-angle difference."""
    rng = np.random.default_rng(3)
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    theta = 1.1  # big enough that Euler-angle differences would be visibly off
    # Rodrigues by hand, independent of pin.exp3
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R_rel = np.eye(3) + math.sin(theta) * k + (1 - math.cos(theta)) * k @ k
    R_d = pin.exp3(rng.normal(size=3))
    oMd, oMee = np.eye(4), np.eye(4)
    oMd[:3, :3] = R_d
    oMd[:3, 3] = [0.1, 0.2, 0.3]
    # Rotation about a base-frame axis: e_rot = axis * theta
    oMee[:3, :3] = R_rel @ R_d
    oMee[:3, 3] = [0.15, 0.2, 0.28]
    e = pose_error(oMee, oMd)
    np.testing.assert_allclose(e[:3], [0.05, 0.0, -0.02], atol=1e-12)
    np.testing.assert_allclose(e[3:], axis * theta, atol=1e-12)
    np.testing.assert_allclose(e[3:], R_d @ pin.log3(R_d.T @ oMee[:3, :3]), atol=1e-12)
    # Rotation about a desired-frame (local) axis: e_rot = R_d axis theta
    oMee[:3, :3] = R_d @ R_rel
    np.testing.assert_allclose(pose_error(oMee, oMd)[3:], R_d @ axis * theta, atol=1e-12)
    rpy = pin.rpy.matrixToRpy(oMee[:3, :3]) - pin.rpy.matrixToRpy(R_d)
    assert np.linalg.norm(rpy - R_d @ axis * theta) > 0.05  # Euler differences would be wrong


def test_orientation_stiffness_restores_rotation(arm):
    """A pure tip torque deflects the orientation by m / K_rot, the position stays put."""
    robot, q0 = arm.robot, arm.q0
    F = arm.push.copy()
    F[:3] = 0.0
    law = CartesianImpedance(robot, arm.K, damping_ratio=1.0, nullspace_damping=arm.D_null)
    _, _, hist = simulate(robot, law, q0, hold_target(robot, q0), T=1.0, F_push=F)
    np.testing.assert_allclose(hist[-1, 3:], F[3:] / arm.K[3:], rtol=0.02)
    assert np.max(np.abs(hist[-1, :3])) < 1e-6


# --------------------------------------------------------------------------------------------
# Nullspace (redundant LBR)
# --------------------------------------------------------------------------------------------


def test_nullspace_torque_produces_no_task_force(kuka):
    """N^T tau_0 has no task-space effect: Lambda J M^-1 tau_ns = 0 and J M^-1 tau_ns = 0."""
    robot = kuka.robot
    q = kuka.q0 + np.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.1, 0.2])
    v = np.linspace(-0.2, 0.3, robot.nv)
    target = hold_target(robot, q)
    kw = dict(damping_ratio=1.0, use_gravity_compensation=False)
    plain = CartesianImpedance(robot, kuka.K, **kw)
    posture = CartesianImpedance(
        robot, kuka.K, nullspace_stiffness=30.0, nullspace_damping=2.0, **kw
    )
    posture.set_posture(q + 0.5)
    tau_ns = posture.torque(q, v, target) - plain.torque(q, v, target)
    assert np.linalg.norm(tau_ns) > 1.0  # the posture term is really there
    M, J = robot.mass_matrix(q), robot.jacobian(q)
    x_ddot = J @ np.linalg.solve(M, tau_ns)
    F_task = task_inertia(M, J) @ x_ddot  # = J^T#^T tau_ns
    assert np.max(np.abs(x_ddot)) < 1e-9 * np.linalg.norm(tau_ns)
    assert np.max(np.abs(F_task)) < 1e-9 * np.linalg.norm(tau_ns)
    # The naive kinematic projector I - J^T pinv(J^T) would leak into the task: guard the
    # test's sensitivity by checking that it does.
    tau0 = 30.0 * 0.5 - 2.0 * v
    naive = tau0 - J.T @ np.linalg.pinv(J.T) @ tau0
    assert np.max(np.abs(J @ np.linalg.solve(M, naive))) > 1e-3


def test_nullspace_posture_moves_joints_not_tip(kuka):
    """Pulled to another posture, the arm self-moves while the tip stays within 1 um."""
    robot, q0 = kuka.robot, kuka.q0
    target = hold_target(robot, q0)
    M = robot.mass_matrix(q0)
    Kn = 25.0 * np.diag(M)  # ~5 rad/s self-motion
    law = CartesianImpedance(
        robot, kuka.K, damping_ratio=1.0, nullspace_stiffness=Kn, nullspace_damping=kuka.D_null
    )
    law.set_posture(q0 + np.array([0.4, 0.0, 0.4, 0.0, 0.0, 0.0, 0.0]))
    qs = rk4(robot, law, q0, target, T=0.3, dt=2e-3)
    p0 = target.oMd[:3, 3]
    drift = max(np.linalg.norm(robot.forward_kinematics(q)[:3, 3] - p0) for q in qs)
    assert np.max(np.abs(qs[-1] - q0)) > 0.05  # it did move in the nullspace
    assert drift < 1e-6


def test_task_inertia_bounded_at_singularity(kuka):
    """Stretched-out LBR (singular): Lambda stays finite, eigenvalues capped; exact elsewhere."""
    robot = kuka.robot
    q = np.zeros(robot.nv)
    M, J = robot.mass_matrix(q), robot.jacobian(q)
    assert np.linalg.matrix_rank(J, tol=1e-9) < 6
    Lam = task_inertia(M, J, max_inertia=50.0)
    assert np.all(np.isfinite(Lam))
    assert np.max(np.linalg.eigvalsh(Lam)) <= 50.0 * (1 + 1e-9)
    q = kuka.q0
    M, J = robot.mass_matrix(q), robot.jacobian(q)
    exact = np.linalg.inv(J @ np.linalg.inv(M) @ J.T)
    np.testing.assert_allclose(task_inertia(M, J), exact, rtol=1e-8, atol=1e-10)
    law = CartesianImpedance(robot, kuka.K, max_task_inertia=50.0)
    tau = law.torque(np.zeros(robot.nv), np.zeros(robot.nv), hold_target(robot, q))
    assert np.all(np.isfinite(tau))


# --------------------------------------------------------------------------------------------
# Joint-space laws
# --------------------------------------------------------------------------------------------


def test_gravity_compensation_holds(arm):
    robot, q0 = arm.robot, arm.q0
    law = GravityCompensation(robot)
    q = q0.copy()
    v = np.zeros(robot.nv)
    for _ in range(200):
        terms = robot.compute(q, v)
        v += 1e-3 * np.linalg.solve(terms.M, law.torque(q, terms=terms) - terms.h)
        q += 1e-3 * v
    np.testing.assert_allclose(q, q0, atol=1e-9)
    np.testing.assert_allclose(law.torque(q0), robot.gravity(q0), atol=1e-12)


def test_joint_pd_and_computed_torque_track(arm):
    robot, q0 = arm.robot, arm.q0
    q_d = q0 + 0.05
    n = robot.nv
    ct = ComputedTorque(robot, stiffness=400.0, damping=40.0)
    tgt = JointTarget(q_d)
    q, v = q0.copy(), np.zeros(n)
    for _ in range(1000):
        terms = robot.compute(q, v)
        v += 1e-3 * np.linalg.solve(terms.M, ct.torque(q, v, tgt, terms=terms) - terms.h)
        q += 1e-3 * v
    np.testing.assert_allclose(q, q_d, atol=1e-4)


def _rest(robot, law, q0, target, tau_ext, *, T=1.5, dt=1e-3):
    """Where the arm comes to rest under `law` and a constant applied joint torque tau_ext
    (n,) [N m]: M a = tau + tau_ext - h integrated, returns (q, v) at T [s]."""
    q, v = q0.copy(), np.zeros(robot.nv)
    for _ in range(int(round(T / dt))):
        terms = robot.compute(q, v)
        tau = law.torque(q, v, target, dt=dt, terms=terms)
        v += dt * np.linalg.solve(terms.M, tau + tau_ext - terms.h)
        q += dt * v
    return q, v


def test_joint_pd_stiffness_is_applied_torque_over_deflection(arm):
    """JointPD as a joint spring: an applied torque tau_ext deflects each joint by
    tau_ext / Kp at rest (gravity compensated, so gravity adds nothing); without gravity
    compensation the spring alone carries the arm's weight: Kp (q_d - q) = g(q) at rest."""
    robot, q0 = arm.robot, arm.q0
    m = np.diag(robot.mass_matrix(q0))
    omega = 20.0  # [rad/s] per joint, on the joint's own inertia
    Kp, Kd = m * omega**2, 2.0 * m * omega  # [N m/rad], [N m s/rad]
    deflection = 0.01 * np.where(np.arange(robot.nv) % 2, -1.0, 1.0)  # [rad]
    tau_ext = Kp * deflection
    target = JointTarget(q0)
    pd = JointPD(robot, stiffness=Kp, damping=Kd)
    q, v = _rest(robot, pd, q0, target, tau_ext)
    assert np.abs(v).max() < 1e-5, "not at rest"
    np.testing.assert_allclose(q - q0, deflection, rtol=1e-3, atol=1e-7)
    pd_nog = JointPD(robot, stiffness=Kp, damping=Kd, use_gravity_compensation=False)
    q, v = _rest(robot, pd_nog, q0, target, np.zeros(robot.nv))
    assert np.abs(v).max() < 1e-5, "not at rest"
    sag = q0 - q
    assert np.abs(sag).max() > 1e-3, "gravity should make it sag"  # the check can fail
    np.testing.assert_allclose(Kp * sag, robot.compute(q, 0 * v).g, rtol=1e-3, atol=1e-6)


# --------------------------------------------------------------------------------------------
# Gains and safety
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, fragment",
    [
        ([100.0, 100.0, -1.0, 1.0, 1.0, 1.0], "-1.0"),
        ([100.0, float("nan"), 100.0, 1.0, 1.0, 1.0], "nan"),
        ([100.0, 100.0, 100.0, 1.0, 1.0], "shape (5,)"),
        ("stiff", "stiff"),
    ],
    ids=["negative", "nan", "length", "type"],
)
def test_gain_validation_is_atomic(kuka, bad, fragment):
    K0 = [500.0, 500.0, 500.0, 30.0, 30.0, 30.0]
    law = CartesianImpedance(kuka.robot, K0, damping_ratio=0.7, nullspace_stiffness=5.0)
    before = {k: v.copy() for k, v in law.gains().items()}
    with pytest.raises(ValueError) as err:
        # Valid K_null and zeta first, invalid K: nothing may change.
        law.set_gains(nullspace_stiffness=50.0, damping_ratio=1.0, stiffness=bad)
    msg = str(err.value)
    assert "gain stiffness" in msg and fragment in msg and "6 finite values >= 0" in msg
    after = law.gains()
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])
    with pytest.raises(ValueError, match="gain nullspace_damping"):
        law.set_gains(stiffness=[1.0] * 6, nullspace_damping=[1.0] * 3)
    np.testing.assert_array_equal(law.gains()["stiffness"], K0)
    with pytest.raises(ValueError, match="gain inertia"):
        law.set_gains(inertia=[1.0, 1.0, 0.0, 1.0, 1.0, 1.0])  # inertia must be > 0
    with pytest.raises(ValueError, match="gain stiffness"):
        CartesianImpedance(kuka.robot, [1.0] * 7)
    assert validate_gain("zeta", 0.5, 6, allow_scalar=True).tolist() == [0.5] * 6
    with pytest.raises(ValueError, match="gain K"):
        validate_gain("K", 500.0, 6)  # stiffness mixes units: no scalar broadcast


def test_gain_filter_smooths_step():
    f = GainFilter(np.full(6, 200.0), time_constant=0.05)
    f.set_target(np.full(6, 800.0))
    dt = 1e-3
    values = np.array([f.update(dt)[0] for _ in range(1500)])
    steps = np.diff(np.concatenate([[200.0], values]))
    assert values[0] < 215.0  # no jump
    assert np.all(steps >= 0) and np.max(steps) <= 600.0 * dt / 0.05 + 1e-9
    t63 = np.argmax(values >= 200.0 + 0.632 * 600.0) * dt
    assert 0.045 <= t63 <= 0.055  # first-order with the requested time constant
    assert values[-1] == 800.0 and f.settled


def test_stiffness_change_mid_run_is_smooth(kuka):
    """200 -> 800 N/m while deflected: the torque ramps instead of jumping."""
    robot, q0 = kuka.robot, kuka.q0
    target = hold_target(robot, q0)
    q = q0 + np.array([0.0, 0.02, 0.0, -0.02, 0.0, 0.0, 0.0])
    v = np.zeros(robot.nv)
    Ks = [200.0, 200.0, 200.0, 20.0, 20.0, 20.0]
    smooth = CartesianImpedance(robot, Ks, damping_ratio=1.0, gain_time_constant=0.1)
    instant = CartesianImpedance(robot, Ks, damping_ratio=1.0)
    tau0 = smooth.torque(q, v, target)
    K_new = [800.0, 800.0, 800.0, 20.0, 20.0, 20.0]
    smooth.set_gains(stiffness=K_new)
    instant.set_gains(stiffness=K_new)
    jump_instant = np.linalg.norm(instant.torque(q, v, target) - tau0)
    taus = [smooth.torque(q, v, target) for _ in range(2500)]
    jumps = np.linalg.norm(np.diff([tau0, *taus], axis=0), axis=1)
    assert np.max(jumps) < 0.02 * jump_instant
    np.testing.assert_allclose(smooth.gains()["stiffness"], K_new)
    np.testing.assert_allclose(taus[-1], instant.torque(q, v, target), rtol=1e-6)


def test_rate_limiter_bounds_torque_rate():
    rng = np.random.default_rng(1)
    rate = np.array([50.0, 100.0, 20.0])
    lim = TorqueRateLimiter(rate, 3)
    dt = 1e-3
    out = []
    for _ in range(300):
        tau = rng.normal(scale=10.0, size=3)
        lim(tau, dt)
        lim.commit(tau)
        out.append(tau.copy())
    d = np.abs(np.diff(out, axis=0)) / dt
    assert np.all(d <= rate * (1 + 1e-9))
    assert np.any(d > 0.9 * rate)  # it was binding, not idle
    with pytest.raises(ValueError, match="max_torque_rate"):
        TorqueRateLimiter([1.0, -1.0, 1.0], 3)


def test_clamp_respects_effort_limits(arm):
    robot, q0 = arm.robot, arm.q0
    clamp = EffortClamp([1.0, np.inf, 2.0])
    np.testing.assert_array_equal(clamp(np.array([5.0, -1e9, -3.0])), [1.0, -1e9, -2.0])
    oMd = robot.forward_kinematics(q0).copy()
    oMd[:3, 3] += [0.5, 0.5, 0.5]  # huge error: the raw law would exceed the limits
    K = arm.K * 1e4
    law = CartesianImpedance(robot, K, damping_ratio=1.0, max_torque_rate=1e5)
    law.reset(np.zeros(robot.nv))
    lim = np.asarray(robot.effort_limits, dtype=float)
    prev = np.zeros(robot.nv)
    for _ in range(50):
        tau = law.torque(q0, np.zeros(robot.nv), CartesianTarget(oMd), dt=1e-3)
        assert np.all(np.abs(tau) <= lim + 1e-12)
        assert np.all(np.abs(tau - prev) <= 1e5 * 1e-3 + 1e-9)
        prev = tau
    assert np.any(np.abs(tau) >= lim - 1e-9)  # saturating, so the check is meaningful


def test_non_finite_torque_raises(arm):
    """NaN would pass a min/max clamp: the output stage refuses it instead."""
    robot, q0 = arm.robot, arm.q0
    law = CartesianImpedance(robot, arm.K)
    v = np.zeros(robot.nv)
    v[0] = np.nan
    with pytest.raises(FloatingPointError, match="non-finite"):
        law.torque(q0, v, hold_target(robot, q0))
    with pytest.raises(FloatingPointError):
        TorqueLimits([1.0, 1.0]).apply(np.array([np.nan, 0.0]), 1e-3)


def test_torque_limits_order():
    """Rate limit then clamp: both bounds hold even when the clamp cuts the step."""
    lims = TorqueLimits([1.0, 1.0], max_torque_rate=100.0)
    lims.reset(np.array([0.95, -0.95]))
    out = lims.apply(np.array([5.0, 5.0]), 0.01)
    np.testing.assert_allclose(out, [1.0, 0.05])


def test_damping_modes(kuka):
    """zeta gives D = 2 zeta sqrt(m K) with m = Lambda_ii or M_d; D can be given directly."""
    robot, q = kuka.robot, kuka.q0
    v = np.linspace(0.1, -0.1, robot.nv)
    target = hold_target(robot, q)
    K = kuka.K
    Lam = task_inertia(robot.mass_matrix(q), robot.jacobian(q))
    D = 2 * 0.8 * np.sqrt(np.diag(Lam) * K)
    kw = dict(use_gravity_compensation=False, use_feedforward=False)
    a = CartesianImpedance(robot, K, damping_ratio=0.8, **kw).torque(q, v, target)
    b = CartesianImpedance(robot, K, damping=D, **kw).torque(q, v, target)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b, -robot.jacobian(q).T @ (D * (robot.jacobian(q) @ v)))
    with pytest.raises(ValueError, match="damping and damping_ratio"):
        CartesianImpedance(robot, K, damping=D, damping_ratio=1.0)
