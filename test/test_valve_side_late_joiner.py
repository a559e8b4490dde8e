"""A respawned valve side publishes from its first tick, before the recorder has matched
its new writers: in realtime its writers keep their history for late joiners, and a
reader that subscribes as the recorder does (adapting to the offers, as rosbag2) gets the
samples published before it matched; a controller's volatile reader does not get old
samples (doc/safety.md section 9.3: 3 samples of a respawned plant_sim and 192 of a
respawned CAN bridge reached no bag before)."""

import time

import pytest


@pytest.fixture
def node(private_node):
    return private_node


def _received(node, qos, seconds=1.0):
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import FluidPressure

    from airbrake_ros.interface import topics

    got = []
    sub = node.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE,
                                   lambda m: got.append(m.fluid_pressure), qos)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end and len(got) < 3:
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_subscription(sub)
    return got


@pytest.mark.parametrize("late_joiners", [True, False])
def test_the_recorder_gets_what_a_valve_side_published_before_it_matched(node,
                                                                         late_joiners):
    from sensor_msgs.msg import FluidPressure

    from airbrake_ros.interface import topics
    from airbrake_ros.ros.bag_qos import offered_qos_profiles, subscription_qos_for_offers
    from airbrake_ros.ros.qos import CONTROL_QOS
    from airbrake_ros.ros.valve_side import create_valve_side_publishers

    pressure, _supply, _state = create_valve_side_publishers(node, late_joiners)
    for pa in (1.0e5, 2.0e5, 3.0e5):       # nobody subscribed yet
        pressure.publish(FluidPressure(fluid_pressure=pa))
    assert _received(node, CONTROL_QOS, 0.3) == []     # a controller: only what is new
    recorder_qos = subscription_qos_for_offers(
        offered_qos_profiles(node, topics.CHAMBER_PRESSURE), depth=1000)
    got = _received(node, recorder_qos)
    assert got == ([1.0e5, 2.0e5, 3.0e5] if late_joiners else [])
