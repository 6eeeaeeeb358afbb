"""One description, two engines: Pinocchio's actuated dynamics against MuJoCo's full model,
the MTM against its standard-DH table, and the real AMBF files."""

import mujoco
import numpy as np
import pytest
from conftest import AMBF_ROBOTS

from dvrk_impedance.model import mujoco_model
from dvrk_impedance.model.robot import load

needs_ambf = pytest.mark.skipif(
    not AMBF_ROBOTS.is_dir(), reason=f"AMBF reference models not at {AMBF_ROBOTS}"
)
PI = np.pi
# Standard DH of the MTMR (FACTS.md): alpha, a, d, offset.
MTM_DH = [
    (PI / 2, 0.0, 0.0, -PI / 2),
    (0.0, 0.2794, 0.0, -PI / 2),
    (-PI / 2, 0.3645, 0.0, PI / 2),
    (PI / 2, 0.0, 0.1506, 0.0),
    (-PI / 2, 0.0, 0.0, 0.0),
    (PI / 2, 0.0, 0.0, -PI / 2),
    (0.0, 0.0, 0.0, PI / 2),
]


def dh_forward_kinematics(q):
    """Plain standard-DH chain: T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha), theta = q + offset."""
    T = np.eye(4)
    for (alpha, a, d, offset), qi in zip(MTM_DH, q, strict=True):
        ct, st = np.cos(qi + offset), np.sin(qi + offset)
        ca, sa = np.cos(alpha), np.sin(alpha)
        T = T @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0, sa, ca, d],
                [0, 0, 0, 1],
            ]
        )
    return T


def random_configurations(robot, n, seed, margin=0.0):
    lo, hi = np.clip(robot.joint_limits[:, 0], -PI, PI), np.clip(robot.joint_limits[:, 1], -PI, PI)
    span = hi - lo
    return np.random.default_rng(seed).uniform(
        lo + margin * span, hi - margin * span, size=(n, robot.nv)
    )


class MuJoCoArm:
    """The robot's MuJoCo model with its actuated joints addressed by name."""

    def __init__(self, robot):
        self.robot = robot
        self.m = mujoco_model.build(robot.description).compile()
        self.d = mujoco.MjData(self.m)
        ids = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joint_names]
        self.qadr = self.m.jnt_qposadr[ids]
        self.vadr = self.m.jnt_dofadr[ids]
        self.site = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, "ee")
        root = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, robot.description.root)
        mujoco.mj_kinematics(self.m, self.d)
        self.R_world_base = self.d.xmat[root].reshape(3, 3).copy()

    def set(self, q):
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[:] = self.robot.full_configuration(q)
        mujoco.mj_forward(self.m, self.d)

    def hold_drift(self, q0, seconds, compensate=True):
        """Max |q - q0| [rad] over `seconds` with tau = robot.gravity(q) (or zero) each step."""
        self.set(q0)
        drift = 0.0
        for _ in range(int(round(seconds / self.m.opt.timestep))):
            q = self.d.qpos[self.qadr]
            self.d.ctrl[:] = self.robot.gravity(q) if compensate else 0.0
            mujoco.mj_step(self.m, self.d)
            drift = max(drift, float(np.max(np.abs(self.d.qpos[self.qadr] - q0))))
        return drift


@pytest.fixture(scope="module")
def kuka():
    return load("kuka")


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


def test_kuka_pinocchio_matches_mujoco(kuka):
    arm = MuJoCoArm(kuka)
    assert kuka.nv == 7 and arm.m.nu == 7
    M_mj = np.zeros((arm.m.nv, arm.m.nv))
    jacp, jacr = np.zeros((3, arm.m.nv)), np.zeros((3, arm.m.nv))
    worst = {"g": 0.0, "M": 0.0, "J": 0.0}
    for q in random_configurations(kuka, 100, seed=1):
        arm.set(q)
        worst["g"] = max(worst["g"], np.abs(arm.d.qfrc_bias[arm.vadr] - kuka.gravity(q)).max())
        mujoco.mj_fullM(arm.m, arm.d, M_mj)
        M_mj_a = M_mj[np.ix_(arm.vadr, arm.vadr)]
        worst["M"] = max(worst["M"], np.abs(M_mj_a - kuka.mass_matrix(q)).max())
        mujoco.mj_jacSite(arm.m, arm.d, jacp, jacr, arm.site)
        J_mj = np.vstack([arm.R_world_base.T @ jacp, arm.R_world_base.T @ jacr])[:, arm.vadr]
        worst["J"] = max(worst["J"], np.abs(J_mj - kuka.jacobian(q)).max())
    assert worst["g"] < 1e-8, worst
    assert worst["M"] < 1e-8, worst
    assert worst["J"] < 1e-9, worst
    # Armature is part of both: without it the diagonals would differ by exactly it.
    assert np.all(arm.m.dof_armature[arm.vadr] > 0)


def test_kuka_gravity_torques_are_substantial(kuka):
    q = np.array([0.0, 0.8, 0.0, -0.8, 0.0, 0.5, 0.0])
    assert np.abs(kuka.gravity(q)).max() > 10.0  # a 24 kg arm: tens of N m at the shoulder


def test_mtm_forward_kinematics_equals_standard_dh(mtm):
    assert mtm.joint_names == [
        "outer_yaw", "shoulder_pitch", "elbow_pitch", "wrist_platform",
        "wrist_pitch", "wrist_yaw", "wrist_roll",
    ]  # fmt: skip
    worst_p = worst_R = 0.0
    for q in random_configurations(mtm, 200, seed=2):
        T, T_dh = mtm.forward_kinematics(q), dh_forward_kinematics(q)
        worst_p = max(worst_p, np.abs(T[:3, 3] - T_dh[:3, 3]).max())
        R_err = T_dh[:3, :3].T @ T[:3, :3]
        worst_R = max(worst_R, np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1)))
    assert worst_p < 1e-6 and worst_R < 1e-6, (worst_p, worst_R)


def test_mtm_jacobian_matches_mujoco_with_the_loop(mtm):
    arm = MuJoCoArm(mtm)
    jacp, jacr = np.zeros((3, arm.m.nv)), np.zeros((3, arm.m.nv))
    for q in random_configurations(mtm, 10, seed=3):
        arm.set(q)
        mujoco.mj_jacSite(arm.m, arm.d, jacp, jacr, arm.site)
        # With the passive joints following (v_full = S v), the tip moves as J_full S.
        J_mj = np.vstack([arm.R_world_base.T @ jacp, arm.R_world_base.T @ jacr])
        S = mtm.closure.velocity_map(mtm.full_configuration(q))
        assert np.abs(J_mj @ S - mtm.jacobian(q)).max() < 1e-9
        assert np.abs(arm.d.site_xpos[arm.site] - mtm.forward_kinematics(q)[:3, 3]).max() < 1e-9


def test_mtm_gravity_magnitudes_are_those_of_a_real_mtm(mtm):
    G = np.array([mtm.gravity(q) for q in random_configurations(mtm, 300, seed=4)])
    lo, hi = G.min(axis=0), G.max(axis=0)
    # FACTS.md: joint 2 about 0.24..0.82 N m, joint 3 0.05..0.53, joints 1, 4 within
    # -0.14..0.10, joints 5..6 within +-0.07, joint 7 zero.
    assert 0.2 < lo[1] and hi[1] < 0.9, (lo, hi)
    assert 0.0 < lo[2] and hi[2] < 0.6, (lo, hi)
    assert np.all(np.abs(G[:, [0, 3]]) < 0.14)
    assert np.all(np.abs(G[:, 4:6]) < 0.07)
    assert np.all(np.abs(G[:, 6]) < 1e-9)
    assert mtm._P is not None, "the parallelogram coupling should be detected as affine"


def test_mtm_gravity_holds_in_mujoco_with_the_loop_closed(mtm):
    arm = MuJoCoArm(mtm)
    assert arm.m.neq == 1 and arm.m.nv == 9
    drifts = [arm.hold_drift(q, 2.0) for q in random_configurations(mtm, 20, seed=5, margin=0.05)]
    assert max(drifts) < 1e-4, max(drifts)
    falls = [
        arm.hold_drift(q, 2.0, compensate=False) for q in random_configurations(mtm, 3, seed=6)
    ]
    assert min(falls) > 0.05, falls


@needs_ambf
@pytest.mark.parametrize("name", ["blender-kuka.yaml", "blender-mtm.yaml"])
def test_real_ambf_files_load_into_both_engines_and_hold(name):
    robot = load(AMBF_ROBOTS / name, gravity=(0.0, 0.0, -9.81))
    d = robot.description
    assert robot.nv == 7
    arm = MuJoCoArm(robot)
    assert arm.m.nu == 7
    if name == "blender-mtm.yaml":
        assert robot.joint_names[:3] == [
            "Top Panel-OutPitch Shoulder", "OutPitch Shoulder-ArmParallel", "ArmParallel-BottomArm",
        ]  # fmt: skip
        passive = {j.name for j in d.joints + d.loops if j.passive}
        assert passive == {
            "ArmParallel-ArmParallel1",
            "ArmParallel1-ArmFront",
            "ArmFront-BottomArm",
        }
        assert [j.name for j in d.loops] == ["ArmFront-BottomArm"] and arm.m.neq == 1
        assert set(d.ignored_bodies) == {"target_fk", "target_ik"}
        assert all(b.inertia_source.startswith("mesh") for b in d.bodies.values() if b.mass > 0)
    else:
        assert robot.joint_names == [
            "base-link1", "link1-link2", "link2-link3", "link3-link4",
            "link4-link5", "link5-link6", "link6-link7",
        ]  # fmt: skip
    # 8 random configurations: a link whose mass or centre differs between the two engines
    # shows in each of them (1 % off in one joint's gravity: 0.07 to 0.2 rad, 700 x the bound).
    configurations = random_configurations(robot, 8, seed=7, margin=0.05)
    drifts = [arm.hold_drift(q, 2.0) for q in configurations]
    assert max(drifts) < 1e-4, max(drifts)
    falls = [arm.hold_drift(q, 2.0, compensate=False) for q in configurations[:3]]
    assert min(falls) > 0.05, falls


def test_mjcf_export_round_trips(tmp_path, mtm):
    from dvrk_impedance.model.summary import main

    out = tmp_path / "mtm.xml"
    assert main(["mtm", "--mjcf", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    ref = mujoco_model.build(mtm.description).compile()
    assert (m.nq, m.nu, m.neq, m.nbody) == (ref.nq, ref.nu, ref.neq, ref.nbody)
    assert np.allclose(m.body_mass, ref.body_mass)


def test_mimic_fast_path_equals_the_projected_dynamics(mtm):
    slow = mtm.copy()
    slow._dm = None  # force the general path: q_full = phi(q), projections by S
    rng = np.random.default_rng(8)
    for q in random_configurations(mtm, 10, seed=9):
        v = rng.normal(size=mtm.nv)
        fast_terms, slow_terms = mtm.compute(q, v), slow.compute(q, v)
        for name in ("g", "M", "h", "oMee", "J", "Jdot_v"):
            assert np.allclose(getattr(fast_terms, name), getattr(slow_terms, name), atol=1e-10), (
                name
            )
        assert np.allclose(fast_terms.M, mtm.mass_matrix(q)) and np.allclose(
            fast_terms.g, mtm.gravity(q)
        )


@pytest.mark.parametrize("name", ["mtm", pytest.param("ambf-mtm", marks=needs_ambf)])
def test_jacobian_derivative_matches_finite_differences(name):
    if name == "mtm":
        robot = load("mtm")
    else:
        robot = load(AMBF_ROBOTS / "blender-mtm.yaml", gravity=(0, 0, -9.81))
    q = random_configurations(robot, 1, seed=10, margin=0.2)[0]
    v = np.random.default_rng(11).normal(size=robot.nv)
    dt = 1e-6
    Jdot = (robot.jacobian(q + v * dt) - robot.jacobian(q - v * dt)) / (2 * dt)
    assert np.allclose(robot.ee_bias_acceleration(q, v), Jdot @ v, atol=1e-5)
    # Coriolis: h - g is quadratic in v (h(q, 2v) - g = 4 (h(q, v) - g)).
    g = robot.gravity(q)
    assert np.allclose(
        robot.nonlinear_effects(q, 2 * v) - g, 4 * (robot.nonlinear_effects(q, v) - g)
    )


def ambf_files():
    return sorted(AMBF_ROBOTS.glob("*.yaml")) if AMBF_ROBOTS.is_dir() else []


@needs_ambf
@pytest.mark.parametrize("path", ambf_files(), ids=lambda p: p.name)
def test_every_ambf_file_loads_into_both_engines(path):
    robot = load(path, gravity=(0.0, 0.0, -9.81))
    m = mujoco_model.compile_model(robot.description)
    assert robot.nv >= 6 and m.nu == robot.nv
    closing = [j for j in robot.description.loops if j.role == "loop"]
    assert m.neq == len(closing)
    assert np.all(np.isfinite(robot.gravity(robot.home)))


# dVRK PSM names (FACTS.md) of the AMBF PSM's actuated joints; its two gripper joints carry the
# wrist yaw and the jaw between them.
PSM_NAMES = {
    "base link-yaw link": "outer_yaw",
    "yaw link-pitch back link": "outer_pitch",
    "pitch end link-main insertion link": "outer_insertion",
    "main insertion link-tool roll link": "outer_roll",
    "tool roll link-tool pitch link": "outer_wrist_pitch",
    "tool pitch link-tool gripper1 link": "outer_wrist_yaw / jaw",
    "tool pitch link-tool gripper2 link": "outer_wrist_yaw / jaw",
}


@pytest.mark.skipif(
    not (AMBF_ROBOTS / "blender-psm.yaml").is_file(),
    reason=f"AMBF's PSM file not found at {AMBF_ROBOTS / 'blender-psm.yaml'} (set DVRK_SHARED)",
)
def test_ambf_psm_loop_closes_and_pinocchio_gravity_holds_it_in_mujoco():
    robot = load(AMBF_ROBOTS / "blender-psm.yaml", gravity=(0.0, 0.0, -9.81))
    d = robot.description
    assert list(PSM_NAMES) == robot.joint_names
    types = {j.name: j.type for j in d.actuated}
    assert types["pitch end link-main insertion link"] == "prismatic"
    assert [t for n, t in types.items() if n != "pitch end link-main insertion link"] == [
        "revolute"
    ] * 6
    # The file marks one parallelogram joint active; the loops determine it.
    assert [j.name for j in d.joints if j.demoted] == ["pitch front link-pitch bottom link"]
    roles = {j.name: (j.type, j.role) for j in d.loops}
    assert roles["yaw link-pitch end link"] == ("p2p", "redundant")
    arm = MuJoCoArm(robot)
    assert arm.m.neq == 2
    for q in random_configurations(robot, 5, seed=12, margin=0.05):
        assert arm.hold_drift(q, 2.0) < 1e-3
        # Held, the loops are closed in MuJoCo: the connect sites coincide.
        gap = [
            np.linalg.norm(
                arm.d.site_xpos[arm.m.site(f"loop{k}_a").id]
                - arm.d.site_xpos[arm.m.site(f"loop{k}_b").id]
            )
            for k in range(2)
        ]
        assert max(gap) < 1e-4, gap
    falls = arm.hold_drift(random_configurations(robot, 1, seed=13)[0], 1.0, compensate=False)
    assert falls > 0.05


def test_psm_description_holds_and_speaks_dvrk_names():
    from dvrk_impedance.model.robot import default_arm

    psm = load("psm")
    assert psm.joint_names == [
        "outer_yaw", "outer_pitch", "outer_insertion", "outer_roll",
        "outer_wrist_pitch", "outer_wrist_yaw", "jaw",
    ]  # fmt: skip
    assert [j.type for j in psm.description.actuated][2] == "prismatic"
    assert default_arm("psm") == "PSM1"
    # The remote centre of motion is the base origin: yaw and pitch move the tip on a sphere
    # about it, and at home the tip is past it along the insertion (down, with gravity).
    tips = [psm.forward_kinematics(np.r_[y, p, psm.home[2:]])[:3, 3] for y, p in
            [(0, 0), (0.5, 0.3), (-0.7, -0.4)]]  # fmt: skip
    radii = [np.linalg.norm(t) for t in tips]
    assert np.ptp(radii) < 1e-12 and tips[0][2] < -0.05, (radii, tips)
    arm = MuJoCoArm(psm)
    drifts = [arm.hold_drift(q, 2.0) for q in random_configurations(psm, 5, seed=14, margin=0.05)]
    assert max(drifts) < 1e-4, drifts
    assert arm.hold_drift(psm.home, 1.0, compensate=False) > 0.05


@needs_ambf
@pytest.mark.parametrize("name", ["blender-mtm.yaml", "blender-psm.yaml"])
def test_solved_loop_terms_agree_with_differences_of_kinematics_and_energy(name):
    """AMBF's own MTM and PSM loops are not exact parallelograms, so their passive joints are
    solved every cycle (no mimic joints). The one-pass `compute` of that path against routes
    that use only the loop solve (`full_configuration`) and Pinocchio's energies: J and
    Jdot v from differences of the end-effector pose, g from the potential energy's gradient,
    v^T M v from the kinetic energy, v^T C v from M's rate (v^T (Mdot - 2C) v = 0)."""
    import pinocchio as pin

    robot = load(AMBF_ROBOTS / name, gravity=(0.0, 0.0, -9.81))
    assert robot.closure.P is None and robot._dm is None  # the solved path, not the mimic one
    model, data = robot.model, robot.model.createData()
    eps = 1e-6

    def pose(q):
        T = robot.forward_kinematics(q)
        return T[:3, 3].copy(), T[:3, :3].copy()

    def q_dot_full(q, v):
        return (robot.full_configuration(q + eps * v) - robot.full_configuration(q - eps * v)) / (
            2 * eps
        )

    rng = np.random.default_rng(21)
    for q in random_configurations(robot, 4, seed=22, margin=0.1):
        v = rng.normal(size=robot.nv)
        t = robot.compute(q, v)
        J_fd = np.zeros((6, robot.nv))
        for i in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[i] = eps
            (p1, R1), (p0, R0) = pose(q + dq), pose(q - dq)
            J_fd[:3, i] = (p1 - p0) / (2 * eps)
            J_fd[3:, i] = pin.log3(R1 @ R0.T) / (2 * eps)
        np.testing.assert_allclose(t.J, J_fd, atol=1e-6)
        Jv = [robot.compute(q + s * eps * v, v).J @ v for s in (1.0, -1.0)]
        np.testing.assert_allclose(t.Jdot_v, (Jv[0] - Jv[1]) / (2 * eps), atol=1e-5)

        def potential(q):
            return pin.computePotentialEnergy(model, data, robot.full_configuration(q))

        g_fd = np.array(
            [
                (potential(q + eps * e) - potential(q - eps * e)) / (2 * eps)
                for e in np.eye(robot.nv)
            ]
        )
        assert not robot.spring_torque(q).any()  # AMBF's files: no joint springs
        np.testing.assert_allclose(t.g, g_fd, atol=1e-5)
        qd_full = q_dot_full(q, v)
        q_full = robot.full_configuration(q)
        kinetic = pin.computeKineticEnergy(model, data, q_full, qd_full)
        kinetic += 0.5 * float(model.armature @ qd_full**2)
        assert v @ t.M @ v == pytest.approx(2 * kinetic, rel=1e-6)
        M_dot = (robot.compute(q + eps * v, v).M - robot.compute(q - eps * v, v).M) / (2 * eps)
        assert v @ t.c == pytest.approx(0.5 * v @ M_dot @ v, rel=1e-5, abs=1e-7)
