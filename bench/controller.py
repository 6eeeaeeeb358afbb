"""Per-cycle cost of the control laws, next to a plain-numpy reference of the same math.

    .venv/bin/python bench/controller.py [--cycles 3000] [--robots mtm kuka]

Each cycle includes ``robot.compute(q, v)`` (the laws call it themselves), on states drawn
around a working pose. The reference is the law written the obvious way (np.linalg.inv
everywhere, explicit projector matrices); both must give the same torque (allclose), which
makes the reference a check of the optimised hot path as well as a yardstick (to 1e-9 N m).
Prints median and p99 [us] (best of 3 rounds) and the ratio reference / law, pinned to one
core. Target: impedance law (robot.compute included) <= 12 us median on the MTM.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time

import numpy as np
import pinocchio as pin

from dvrk_impedance.control.impedance import CartesianImpedance
from dvrk_impedance.control.laws import ComputedTorque, GravityCompensation, JointPD, PDBaseline
from dvrk_impedance.control.targets import CartesianTarget, JointTarget
from dvrk_impedance.control.task_space import task_inertia
from dvrk_impedance.model.robot import load

TARGET_US = 12.0  # MTM impedance law (Md = Lambda), robot.compute included
ROBOTS = ("mtm", "kuka")
# Working poses [rad] (the descriptions' zero pose is singular for the LBR)
POSES = {
    "mtm": [0.1, 0.2, 0.1, 0.2, 0.3, 0.1, 0.2],
    "kuka": [0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0],
}
OMEGA = {"mtm": 15.0, "kuka": 30.0}  # [rad/s] K = Lambda_ii omega^2, as in the tests


# --------------------------------------------------------------------------------------------
# Plain-numpy references: same laws, written the obvious way
# --------------------------------------------------------------------------------------------


def clip(robot, tau):
    lim = np.asarray(robot.effort_limits, dtype=float)
    return np.clip(tau, -lim, lim)


def ref_gravity(robot, q, v, tgt):
    return clip(robot, robot.gravity(q))


def ref_joint_pd(robot, q, v, tgt, Kp, Kd):
    return clip(robot, Kp * (tgt.q_d - q) + Kd * (tgt.v_d - v) + robot.gravity(q))


def ref_computed_torque(robot, q, v, tgt, Kp, Kd):
    t = robot.compute(q, v)
    a = tgt.a_d + Kp * (tgt.q_d - q) + Kd * (tgt.v_d - v)
    return clip(robot, t.M @ a + t.h)


def ref_error(t, tgt, v):
    R, Rd = t.oMee[:3, :3], tgt.oMd[:3, :3]
    e = np.concatenate([t.oMee[:3, 3] - tgt.oMd[:3, 3], Rd @ pin.log3(Rd.T @ R)])
    return e, t.J @ v - tgt.v_d


def ref_modal_D(Lam, K, zeta):
    L = np.linalg.cholesky(Lam)
    Li = np.linalg.inv(L)
    w2, U = np.linalg.eigh(Li @ np.diag(K) @ Li.T)
    G = L @ U
    return 2.0 * zeta * G @ np.diag(np.sqrt(w2)) @ G.T


def ref_impedance(
    robot, q, v, tgt, K, zeta, Md=None, F_ext=None, K_null=0.0, D_null=0.0, q_null=None,
    modal=False,
):  # fmt: skip
    t = robot.compute(q, v)
    n = robot.nv
    J, M, I6 = t.J, t.M, np.eye(6)
    e, e_dot = ref_error(t, tgt, v)
    Minv = np.linalg.inv(M)
    Lam = np.linalg.inv(J @ Minv @ J.T)
    if Md is None:
        Mdm = Lam
        if modal:
            D = ref_modal_D(Lam, K, zeta)
        else:
            D = np.diag(2.0 * zeta * np.sqrt(np.diag(Lam) * K))
    else:
        Mdm = np.diag(Md)
        D = np.diag(2.0 * zeta * np.sqrt(Md * K))
    F_ext = np.zeros(6) if F_ext is None else F_ext
    mu = Lam @ (J @ Minv @ (t.h - t.g) - t.Jdot_v)
    LMi = Lam @ np.linalg.inv(Mdm)
    F = (LMi - I6) @ F_ext - LMi @ (D @ e_dot + np.diag(K) @ e) + Lam @ tgt.a_d + mu
    q_null = q if q_null is None else q_null
    tau0 = K_null * (q_null - q) - D_null * v
    JT_pinv = Lam @ J @ Minv  # dynamically consistent generalized inverse of J^T
    N_T = np.eye(n) - J.T @ JT_pinv
    return clip(robot, J.T @ F + N_T @ tau0 + t.g)


def ref_pd_baseline(robot, q, v, tgt, Kp, Kd, Dq):
    t = robot.compute(q, v)
    e, e_dot = ref_error(t, tgt, v)
    F = -(np.diag(Kp) @ e + np.diag(Kd) @ e_dot)
    return clip(robot, t.J.T @ F + t.g - Dq * v)


# --------------------------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------------------------


def time_cycles(fn, states, rounds=3):
    """Per-call wall time [us] of fn(q, v, target) over the states: (median, p99, outputs).

    The 2 cores are shared, so the states are timed ``rounds`` times and the round with the
    lowest median is kept (transient contention only ever adds time).
    """
    out = [fn(*s) for s in states[:50]]  # warm up caches and lazy init
    dts = np.empty(len(states))
    clock = time.perf_counter_ns
    best = None
    for _ in range(rounds):
        gc.disable()
        try:
            for k, s in enumerate(states):
                t0 = clock()
                fn(*s)
                dts[k] = clock() - t0
        finally:
            gc.enable()
        res = (np.median(dts) / 1e3, np.percentile(dts, 99) / 1e3)
        if best is None or res[0] < best[0]:
            best = res
    out = [fn(*s) for s in states]
    return best[0], best[1], out


def states_for(robot, name, cycles, rng, joint=False):
    """(q, v, target) tuples around the working pose: Cartesian or joint targets."""
    q0 = np.array(POSES[name])
    T0 = robot.forward_kinematics(q0).copy()
    out = []
    for _ in range(cycles):
        q = q0 + rng.uniform(-0.05, 0.05, robot.nv)
        v = rng.uniform(-0.3, 0.3, robot.nv)
        if joint:
            tgt = JointTarget(q0, np.zeros(robot.nv), rng.uniform(-1, 1, robot.nv))
        else:
            T = T0.copy()
            T[:3, 3] += rng.uniform(-0.003, 0.003, 3)
            tgt = CartesianTarget(T, rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.5, 0.5, 6))
        out.append((q, v, tgt))
    return out


def cases(robot, name):
    """(label, law fn, reference fn, joint-space targets?) for one robot."""
    q0 = np.array(POSES[name])
    Lam_ii = np.diag(task_inertia(robot.mass_matrix(q0), robot.jacobian(q0)))
    K = Lam_ii * OMEGA[name] ** 2
    n = robot.nv
    M = robot.mass_matrix(q0)
    D_null = 10.0 * np.diag(M) if n > 6 else np.zeros(n)
    K_null = 25.0 * np.diag(M) if n > 6 else np.zeros(n)
    lim = np.minimum(np.asarray(robot.effort_limits, dtype=float), 100.0)
    Kp_j, Kd_j = 0.2 * lim, 0.02 * lim
    F_ext = K * np.array([0.004, -0.003, 0.005, 0.02, -0.015, 0.01]) * 0.5

    gc_law = GravityCompensation(robot)
    pd_law = JointPD(robot, Kp_j, Kd_j)
    ct_law = ComputedTorque(robot, 400.0, 40.0)
    null_gains = dict(nullspace_damping=D_null, nullspace_stiffness=K_null, q_null=q0)
    imp = CartesianImpedance(robot, K, damping_ratio=1.0, **null_gains)
    modal = CartesianImpedance(robot, K, damping_ratio=1.0, damping_design="modal", **null_gains)
    shaped = CartesianImpedance(robot, K, damping_ratio=1.0, inertia=2.0 * Lam_ii, **null_gains)
    Kp_c = 20.0 * K
    Kd_c = 2.0 * np.sqrt(Lam_ii * Kp_c)
    base = PDBaseline(robot, Kp_c, Kd_c, joint_damping=D_null)
    null = dict(K_null=K_null, D_null=D_null, q_null=q0)
    return [
        (
            "GravityCompensation",
            lambda q, v, t: gc_law.torque(q, v),
            lambda q, v, t: ref_gravity(robot, q, v, t),
            1,
        ),
        (
            "JointPD",
            pd_law.torque,
            lambda q, v, t: ref_joint_pd(robot, q, v, t, Kp_j, Kd_j),
            1,
        ),
        (
            "ComputedTorque",
            ct_law.torque,
            lambda q, v, t: ref_computed_torque(robot, q, v, t, 400.0, 40.0),
            1,
        ),
        (
            "CartesianImpedance (Md=Lambda)",
            imp.torque,
            lambda q, v, t: ref_impedance(robot, q, v, t, K, 1.0, **null),
            0,
        ),
        (
            "CartesianImpedance (modal D)",
            modal.torque,
            lambda q, v, t: ref_impedance(robot, q, v, t, K, 1.0, modal=True, **null),
            0,
        ),
        (
            "CartesianImpedance (Md, F_ext)",
            lambda q, v, t: shaped.torque(q, v, t, F_ext),
            lambda q, v, t: ref_impedance(robot, q, v, t, K, 1.0, 2.0 * Lam_ii, F_ext, **null),
            0,
        ),
        (
            "PDBaseline",
            base.torque,
            lambda q, v, t: ref_pd_baseline(robot, q, v, t, Kp_c, Kd_c, D_null),
            0,
        ),
    ]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--robots", nargs="+", default=["mtm", "kuka"], choices=ROBOTS)
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):  # one core: no migration between timed calls
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    rng = np.random.default_rng(0)
    ok = True
    verdict = None
    header = f"{'robot':<16}{'law':<33}{'median':>8}{'p99':>8}{'ref med':>9}{'ratio':>7}  same"
    print(header + "\n" + "-" * len(header))
    for name in args.robots:
        robot, label = load(name), name
        cart = states_for(robot, name, args.cycles, rng)
        joint = states_for(robot, name, args.cycles, rng, joint=True)
        med, p99, _ = time_cycles(lambda q, v, t, r=robot: r.compute(q, v), cart)
        print(f"{label:<16}{'robot.compute only':<33}{med:8.1f}{p99:8.1f}")
        for law_name, fn, ref, is_joint in cases(robot, name):
            states = joint if is_joint else cart
            med, p99, out = time_cycles(fn, states)
            rmed, _, rout = time_cycles(ref, states)
            same = all(
                np.allclose(a, b, rtol=0.0, atol=1e-9) for a, b in zip(out, rout, strict=True)
            )
            ok &= same
            row = f"{label:<16}{law_name:<33}{med:8.1f}{p99:8.1f}{rmed:9.1f}"
            print(f"{row}{rmed / med:6.1f}x  {'yes' if same else 'NO'}")
            if name == "mtm" and law_name == "CartesianImpedance (Md=Lambda)":
                verdict = med
    print("\n[us] per cycle, robot.compute included; ratio = reference / law.")
    if verdict is not None:
        status = "OK" if verdict <= TARGET_US else "OVER"
        print(
            f"impedance law us per cycle (MTM, median): {verdict:.1f}, target <= "
            f"{TARGET_US:.0f}, ratio {TARGET_US / verdict:.2f} (target / figure): {status}"
        )
    if not ok:
        print("MISMATCH: an optimised law and its reference disagree")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
