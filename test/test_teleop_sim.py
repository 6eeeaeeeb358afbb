"""dvrk-teleop-sim: one command starts both simulated arms, the teleop and one recorder of both
namespaces; the arms are homed; one dvrk-analyze run of the bag reports both arms."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

from ros_testing import console_script


def test_one_command_starts_both_arms_homes_them_and_records_one_bag(tmp_path, ros_domain):
    bag, log = tmp_path / "teleop.mcap", tmp_path / "teleop_sim.log"
    proc = subprocess.Popen(
        [*console_script("dvrk-teleop-sim"), "--home", "--record", str(bag)],
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
        env=dict(os.environ),
    )
    try:
        deadline = time.monotonic() + 60.0
        while "enabled and homed" not in log.read_text():
            assert proc.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, log.read_text()[-3000:]
            time.sleep(0.2)
        time.sleep(2.0)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(40.0)
    assert proc.returncode == 0, log.read_text()[-3000:]
    text = log.read_text()
    assert "teleop ALIGNING" in text or "teleop READY" in text
    report = subprocess.run(
        [*console_script("dvrk-analyze"), str(bag), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert report.returncode == 0, report.stderr
    result = json.loads(report.stdout)
    assert set(result["arms"]) == {"MTMR", "PSM1"}
    topics = result["summary"]["topics"]
    for topic in ("/MTMR/measured_cp", "/PSM1/measured_cp", "/MTMR_PSM1/current_state"):
        assert topics[topic]["count"] > 0, topic


def test_missing_scene_is_refused_before_anything_starts(tmp_path):
    out = subprocess.run(
        [*console_script("dvrk-teleop-sim"), "--psm-scene", str(tmp_path / "none.yaml")],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2 and "none.yaml not found" in out.stderr


def test_teleop_help_lists_its_parameters_and_bad_ones_are_named(ros_domain):
    from dvrk_impedance.teleop.parameters import PARAMETERS

    out = subprocess.run(
        [*console_script("dvrk-teleop"), "--help"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0 and "usage: dvrk-teleop" in out.stdout, out.stderr
    assert all(p.name in out.stdout for p in PARAMETERS)
    assert "[dvrk_teleop]" not in out.stdout + out.stderr  # answered without a node
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain)}
    for assignment, reason in (
        ("feedback_via:=hand", "feedback_via: expected one of arm, controller, got 'hand'"),
        ("scale:=-1.0", "scale: expected > 0"),
        ("registration:=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]", "not a rotation"),
    ):
        out = subprocess.run(
            [*console_script("dvrk-teleop"), "--ros-args", "-p", assignment],
            capture_output=True, text=True, timeout=60, env=env,
        )  # fmt: skip
        assert out.returncode == 2 and reason in out.stderr, (assignment, out.stderr)
