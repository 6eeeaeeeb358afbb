"""A recorded lockstep run: the simulator records its own traffic in-process, so the bag holds
every measured_js it published and every servo_jf it received, and the bag opens with the
readers users have (mcap_ros2, rosbags) with the same values as ours."""

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader

from dvrk_impedance.bags import read_bag
from dvrk_impedance.experiments.runner import executable


def test_lockstep_run_is_recorded_whole_and_opens_everywhere(start_node, peer, tmp_path):
    bag_path = tmp_path / "run.mcap"
    sim = start_node(
        "dvrk-sim", robot="mtm", mode="lockstep", start_enabled=True, record=str(bag_path)
    )
    ctl = start_node("dvrk-controller", robot="mtm", mode="impedance", use_sim_time=True)
    sim_log = sim.log
    # Let it run about a simulated second (the sim logs its rate every 5 s; watch the file).
    peer.spin_until(
        lambda: bag_path.exists() and bag_path.stat().st_size > 200_000, 120, "the bag", (sim, ctl)
    )
    assert ctl.stop() == 0
    assert sim.stop() == 0
    text = sim_log.read_text()
    found = re.search(r"measured_js published (\d+), servo_jf received (\d+)", text)
    assert found, text[-2000:]
    published, received = map(int, found.groups())

    bag = read_bag(bag_path)
    assert bag.complete
    js, jf = bag.topic("/MTMR/measured_js"), bag.topic("/MTMR/servo_jf")
    assert js.count == published and jf.count == received and published > 500
    # Every state was answered, stamp for stamp (the last one may be cut by the stop).
    assert set(np.round(jf.stamp, 6)) >= set(np.round(js.stamp[:-1], 6))

    with open(bag_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert reader.get_header().profile == "ros2"
    for channel in summary.channels.values():
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"]
    info = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert counts["/MTMR/measured_js"] == published and counts["/MTMR/servo_jf"] == received

    # Both readers decode every message of every topic, to the values our reader gives.
    by_mcap, by_rosbags = {}, {}
    for m in read_ros2_messages(str(bag_path)):
        by_mcap.setdefault(m.channel.topic, []).append(m.ros_msg)
    with AnyReader([bag_path]) as any_reader:
        for c, _, raw in any_reader.messages():
            by_rosbags.setdefault(c.topic, []).append(any_reader.deserialize(raw, c.msgtype))
    recorded = {name: info.count for name, info in bag.topics.items() if info.count}
    assert {k: len(v) for k, v in by_mcap.items()} == recorded
    assert {k: len(v) for k, v in by_rosbags.items()} == recorded
    cp = bag.topic("/MTMR/measured_cp")
    for decoded in (by_mcap, by_rosbags):
        js_positions = [list(m.position) for m in decoded["/MTMR/measured_js"]]
        np.testing.assert_array_equal(js_positions, js.position)
        np.testing.assert_array_equal(
            [list(m.effort) for m in decoded["/MTMR/servo_jf"]], jf.effort
        )
        tips = [
            [m.pose.position.x, m.pose.position.y, m.pose.position.z]
            for m in decoded["/MTMR/measured_cp"]
        ]
        np.testing.assert_array_equal(tips, cp.position)


ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "bags" / "sample_disturbance_mtm.mcap"
SCENARIO = ROOT / "config" / "scenarios" / "disturbance_mtm.yaml"


def test_sample_bag_is_a_whole_disturbance_run_that_dvrk_analyze_reads():
    """The committed sample: small, complete, the scenario's run, and dvrk-analyze works on it."""
    assert SAMPLE.stat().st_size < 2_000_000
    scenario = yaml.safe_load(SCENARIO.read_text())
    bag = read_bag(SAMPLE)
    assert bag.complete and not bag.truncated
    crtk = {"measured_js", "measured_cp", "measured_cv", "spatial/measured_cf", "servo_jf"}
    assert {f"/MTMR/{name}" for name in crtk | {"setpoint_cp", "sim/applied_wrench"}} <= set(
        bag.topics
    )
    # counts as mcap's own summary and the rosbag2 metadata state them
    with open(SAMPLE, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    by_mcap = {
        summary.channels[cid].topic: n
        for cid, n in summary.statistics.channel_message_counts.items()
    }
    info = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    by_rosbag2 = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    ours = {name: t.count for name, t in bag.topics.items() if t.count}
    assert by_mcap == ours and {k: v for k, v in by_rosbag2.items() if v} == ours
    assert info["relative_file_paths"] == [SAMPLE.name]
    # the scenario's run: its duration at 1 kHz, every state answered, its push on the record
    js, jf = bag.topic("/MTMR/measured_js"), bag.topic("/MTMR/servo_jf")
    assert abs(js.stamp[-1] - js.stamp[0] - scenario["duration"]) < 0.02
    np.testing.assert_allclose(np.diff(js.stamp), 1e-3, atol=1e-9)
    assert set(np.round(jf.stamp, 6)) >= set(np.round(js.stamp[:-1], 6))
    pushes = [e for e in scenario["events"] if "push" in e]
    wrench = bag.topic("/MTMR/sim/applied_wrench")
    np.testing.assert_allclose(wrench.stamp, [e["at"] for e in pushes], atol=1e-9)
    np.testing.assert_allclose(wrench.force, [e["push"] for e in pushes], atol=1e-12)

    done = subprocess.run(
        [*executable("dvrk-analyze"), str(SAMPLE), "--json"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["summary"]["message_count"] == bag.message_count
    push = next(e for e in result["arms"]["MTMR"]["events"] if e["event"] == "push")
    assert abs(push["t_on_s"] - pushes[0]["at"]) < 2e-3 and "y" in push["axes"]
    y = result["arms"]["MTMR"]["tracking"]["axes"]["y"]
    # its peak error along y, recomputed here from the poses themselves
    cp, target = (
        bag.topic("/MTMR/measured_cp"),
        bag.topic("/MTMR/setpoint_cp"),
    )  # recorded before the controller topics moved under /MTMR/controller
    _, i, k = np.intersect1d(np.round(cp.stamp, 6), np.round(target.stamp, 6), return_indices=True)
    peak = np.max(np.abs(cp.position[i, 1] - target.position[k, 1]))
    assert abs(y["max_error_m"] - peak) < 1e-9 and 1e-3 < peak < 1e-2
