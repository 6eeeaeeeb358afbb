"""The AMBF-style client against dvrk-sim over real DDS, used as AMBF scripts use it:
step throttling (exact step counts, bit-identical runs) and MTM gravity compensation computed
by the script from the positions the client reads."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from ambf_client import Client  # as AMBF scripts import it
from dvrk_impedance.ambf.objects import KEEPALIVE
from dvrk_impedance.model import load

AMBF = {"interfaces": "[crtk, ambf]", "start_enabled": True}  # effort-driven arm, no brakes
# 500 toggles (each a DDS round trip to the simulator and back): the exact count and the
# identical runs are what this checks; the 10,000 (its speed) are bench/ambf.py's (--toggles
# 10000), DVRK_AMBF_TOGGLES=10000 runs them here.
TOGGLES = int(os.environ.get("DVRK_AMBF_TOGGLES", "500"))
SECOND = min(500, 5 * TOGGLES)  # steps of the second, single-step run (a multiple of 5)


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


@pytest.fixture
def client(ros_domain):
    c = Client("test_ambf_client")
    yield c
    c.clean_up()


def connect(client, sim):
    deadline = time.monotonic() + 30
    while True:
        try:
            client.connect(timeout=1.0)
            return
        except TimeoutError:
            if not sim.running() or time.monotonic() > deadline:
                raise AssertionError(f"no AMBF objects from the sim:\n{sim.output()}") from None


def throttled_run(world, base, n_skip: int, toggles: int, probe: int | None = None):
    """Reset (sim_step 0), then `toggles` updates, each waiting for World/State to show its
    steps. Returns (final step, root joint positions then, those at sim_step `probe`, seconds)."""
    world.set_num_step_skips(n_skip)
    world.reset()
    deadline = time.monotonic() + 5
    while world.get_sim_step() != 0:  # idle states (50 Hz) show the reset
        assert time.monotonic() < deadline, "World/Command/Reset not taken"
        time.sleep(0.005)
    # A reset drops every command, the joint targets too; the client publishes its unchanged
    # Command again within KEEPALIVE. The world is held (throttled) meanwhile, so waiting
    # three of them puts the target back before the first granted step in both runs alike.
    time.sleep(3 * KEEPALIVE)
    step, at_probe = 0, None
    start = time.perf_counter()
    for _ in range(toggles):
        world.update()
        shown = world.wait_for_step(step + n_skip, timeout=5.0)
        assert shown == step + n_skip, f"asked for {n_skip} steps after {step}, got {shown}"
        step = shown
        if step == probe:
            at_probe = _root_at(base, step)
    elapsed = time.perf_counter() - start
    return step, _root_at(base, step), at_probe, elapsed


def held(world, quiet: float = 0.1, timeout: float = 5.0) -> None:
    """Until World/State stops moving: the throttle has taken the clock."""
    deadline = time.monotonic() + timeout
    while True:
        step = world.get_sim_step()
        time.sleep(quiet)
        if world.get_sim_step() == step:
            return
        assert time.monotonic() < deadline, "the world never held still under throttling"


def _root_at(base, step: int) -> np.ndarray:
    deadline = time.monotonic() + 5
    while base.get_sim_step() != step:
        assert time.monotonic() < deadline, f"root state of step {step} not received"
        time.sleep(0.0002)
    return np.array(base.get_all_joint_pos(), dtype=np.float32)


def test_step_throttling_counts_exactly_and_runs_are_identical(start_node, client, mtm):
    sim = start_node("dvrk-sim", robot="mtm", **AMBF)
    connect(client, sim)
    world = client.get_obj_handle("World")
    base = client.get_obj_handle(mtm.description.root)
    assert base.get_joint_names() == mtm.joint_names
    # The arm moves during the runs: joint position set points through the joint PID.
    target = mtm.home + np.array([0.3, 0.2, -0.2, 0.5, 0.3, -0.3, 0.5])
    base.set_multiple_joint_pos(target.tolist(), list(range(7)))
    world.enable_throttling(True)
    held(world)

    # TOGGLES five-step grants; then a second run from the reset, by single steps, to the
    # first run's state at step SECOND (0.5 s into the move): the same state.
    step5, _, q5_probe, t5 = throttled_run(world, base, 5, TOGGLES, probe=SECOND)
    step1, q1, _, t1 = throttled_run(world, base, 1, SECOND)
    world.enable_throttling(False)
    print(
        f"\n{TOGGLES} toggles over DDS: {t5:.1f} s with n_skip_steps 5 "
        f"({t5 / TOGGLES * 1e3:.2f} ms each), {SECOND} in {t1:.1f} s with 1"
    )
    assert (step5, step1) == (5 * TOGGLES, SECOND)
    assert np.abs(q1 - target).max() < np.abs(mtm.home - target).max()  # it did move
    np.testing.assert_array_equal(q1, q5_probe)


def test_gravity_compensation_through_the_client_holds_the_mtm(start_node, client, mtm):
    """The seed paper's use: the script reads q, computes G(q) with the model, sends it."""
    sim = start_node("dvrk-sim", robot="mtm", **AMBF)
    connect(client, sim)
    base = client.get_obj_handle(mtm.description.root)
    world = client.get_obj_handle("World")
    index = list(range(base.get_num_joints()))

    def compensate():
        q = np.array(base.get_all_joint_pos())
        base.set_multiple_joint_effort(mtm.gravity(q).tolist(), index)
        time.sleep(0.001)
        return q

    for _ in range(200):
        compensate()
    # Back to rest at home, with the command already G(home) when the world starts: a reset
    # drops every command, so the world is held (step throttling) across it until G(home) is
    # in; a fallen pose's command, or none, would kick the light wrist joints.
    step = base.get_sim_step()
    world.enable_throttling(True)
    time.sleep(0.2)  # the client's thread publishes it; the world is held from then on
    world.reset()
    time.sleep(0.2)
    base.set_multiple_joint_effort(mtm.gravity(mtm.home).tolist(), index)
    time.sleep(0.2)
    world.enable_throttling(False)
    while base.get_sim_step() >= step:  # pre-reset states would give G of the fallen pose
        time.sleep(0.001)
    settle = time.monotonic() + 0.5
    while time.monotonic() < settle:
        compensate()
    # 5 s of simulated time, however long the (shared, loaded) machine takes for them.
    q0, drift, sim_start = compensate(), 0.0, base.get_sim_time()
    deadline = time.monotonic() + 60.0
    while base.get_sim_time() - sim_start < 5.0:
        assert time.monotonic() < deadline, "5 s of simulated time took over 60 s"
        drift = max(drift, float(np.abs(compensate() - q0).max()))
    print(f"\nAMBF-client gravity compensation: drift {drift:.2e} rad over 5 s simulated")
    assert np.abs(q0 - mtm.home).max() < 1e-3
    assert drift < 1e-3
