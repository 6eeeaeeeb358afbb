"""A recorded lockstep run: the simulator records its own traffic in-process, so the bag holds
every measured_js it published and every servo_jf it received, and the bag opens with the
readers users have (mcap_ros2, rosbags) with the same values as ours."""

import re

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader

from dvrk_impedance.bags import read_bag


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
