"""The simulation's DDS discovery profile (config/dds/fastdds_local.xml), which every process of
the suite, of dvrk-run and of dvrk-teleop-sim runs with: Fast DDS loads it, and with it a
participant started beside a running node finds that node within a fraction of a second.

Without it (Fast DDS's five initial announcements, then one every 3 s) a start that missed the
others' first announcements waited for the next one: 4 of 12 starts here took 2.3-3.1 s to
see a running dvrk-controller, the others 0-0.46 s. With it: 0-0.48 s in 12 of 12.
"""

import time

import pytest
import rclpy
from rclpy.context import Context

STARTS = 8  # without the profile about one in three is slow: 8 fast ones by chance ~4 %
BOUND = 1.5  # [s] 3x the slowest start measured with it; under the 2.3 s ones without it


@pytest.mark.wall_clock  # the announcements' period is the point
def test_a_new_participant_finds_a_running_node_within_a_fraction_of_a_second(
    start_node, ros_domain
):
    ctl = start_node("dvrk-controller", robot="mtm")
    time.sleep(1.0)  # its own first announcements over before any participant below starts
    waits = []
    for _ in range(STARTS):
        context = Context()
        rclpy.init(context=context, domain_id=ros_domain)
        try:
            node = rclpy.create_node("discovery_probe", context=context)
            t0 = time.monotonic()
            while "dvrk_controller" not in node.get_node_names():
                assert ctl.running(), ctl.output()
                assert time.monotonic() - t0 < 10.0, "dvrk_controller never discovered"
                time.sleep(0.005)
            waits.append(time.monotonic() - t0)
            node.destroy_node()
        finally:
            rclpy.shutdown(context=context)
    assert max(waits) < BOUND, [round(w, 3) for w in waits]
    assert ctl.stop() == 0
    # A profile Fast DDS cannot read is reported only on stderr, and discovery falls back to
    # its defaults: the node's output must have no such report.
    assert "XMLPARSER" not in ctl.output(), ctl.output()
