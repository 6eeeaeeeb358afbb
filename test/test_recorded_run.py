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
    sim = start_node("dvrk-sim", robot="mtm", mode="lockstep", record=str(bag_path))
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

    positions = [
        list(m.ros_msg.position) for m in read_ros2_messages(str(bag_path), ["/MTMR/measured_js"])
    ]
    np.testing.assert_array_equal(np.array(positions), js.position)
    with AnyReader([bag_path]) as any_reader:
        connections = [c for c in any_reader.connections if c.topic == "/MTMR/servo_jf"]
        efforts = [
            any_reader.deserialize(raw, c.msgtype).effort
            for c, _, raw in any_reader.messages(connections)
        ]
    np.testing.assert_array_equal(np.array(efforts), jf.effort)
