"""The lockstep loop never dead-locks (issue 12, section 2): one message of each kind is
lost, at start-up and mid-run, and the run still completes with the same samples.

The GS-MPC chain has every kind of message: plant_sim's samples and /clock, the
reference, the state estimate, the command (to the valve and to the estimator). One node
of each run reads its input from ``/lossy/...`` (ROS remapping), which a relay in this
process fills from the real topic, dropping the first message and the 61st. plant_sim
publishes an unanswered sample again after ``lockstep_republish_s``; every node answers a
re-published input again with what it answered before, so the loop resumes, and the run
equals the ROS-free twin sample for sample.
"""

import threading

import pytest

from airbrake_ros.interface import topics

SCENARIO = """reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold]
    segment_values_gauge_bar: [0.0,  3.0]
    segment_durations_s:      [0.2,  1.0]
"""
DROPPED = (0, 60)     # the first message of the link and one in the middle of the run

#: kind of message -> (the node whose input is lost, the topic)
LINKS = {
    "sample": ("kalman_estimator", topics.CHAMBER_PRESSURE),
    "clock": ("reference_generator", topics.CLOCK),
    "reference": ("gs_mpc", topics.REFERENCE_PRESSURE),
    "estimate": ("gs_mpc", topics.STATE_ESTIMATE),
    "command_to_valve": ("plant_sim", topics.VALVE_COMMAND),
    "command_to_estimator": ("kalman_estimator", topics.VALVE_COMMAND),
}


class LossyRelay:
    """Forwards ``topic`` to ``/lossy<topic>`` (raw bytes, the bench's QoS), dropping the
    messages whose index is in ``DROPPED``; spins in its own thread and context."""

    def __init__(self, topic: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from airbrake_ros.bag.msgdef import import_message_type
        from airbrake_ros.ros.qos import CLOCK_QOS, CONTROL_QOS
        types = {topics.CHAMBER_PRESSURE: "sensor_msgs/msg/FluidPressure",
                 topics.REFERENCE_PRESSURE: "sensor_msgs/msg/FluidPressure",
                 topics.CLOCK: "rosgraph_msgs/msg/Clock",
                 topics.STATE_ESTIMATE: "airbrake_msgs/msg/StateEstimate",
                 topics.VALVE_COMMAND: "airbrake_msgs/msg/ValveCommand"}
        msg_type = import_message_type(types[topic])
        qos = CLOCK_QOS if topic == topics.CLOCK else CONTROL_QOS
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("lossy_relay", context=self.context)
        self.pub = self.node.create_publisher(msg_type, "/lossy" + topic, qos)
        self.node.create_subscription(msg_type, topic, self._forward, qos, raw=True)
        self.seen = 0
        self.dropped = 0
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _forward(self, data: bytes) -> None:
        index, self.seen = self.seen, self.seen + 1
        if index in DROPPED:
            self.dropped += 1
            return
        self.pub.publish(data)

    def _spin(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races
                return

    def close(self):
        self.context.try_shutdown()
        self.thread.join(timeout=2)


@pytest.mark.parametrize("kind", sorted(LINKS))
def test_a_lost_message_of_each_kind_does_not_stop_the_lockstep_loop(kind, tmp_path, domain):
    import numpy as np

    from airbrake_ros.analysis import comparison
    from airbrake_ros.analysis import record as records
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters
    from airbrake_ros.runner.experiment import experiment_files
    from airbrake_ros.runner.session import NodeSpec, run_session
    from airbrake_ros.runner.valve_side import ValveSide

    scenario = tmp_path / "short_step.yaml"
    scenario.write_text(SCENARIO)
    files = experiment_files(str(scenario), ValveSide("sim"))
    lossy_node, topic = LINKS[kind]
    remap = ["-r", f"{topic}:=/lossy{topic}"]
    args = {"plant_sim": ["-p", "clock_mode:=lockstep", "-p", "autostart:=false",
                          "-p", "start_min_subscribers:=2",
                          "-p", "lockstep_republish_s:=0.3"]}
    nodes = []
    for name in ("plant_sim", "kalman_estimator", "gs_mpc", "reference_generator"):
        nodes.append(NodeSpec(name, name, args.get(name, []) +
                              (remap if name == lossy_node else [])))
    relay = LossyRelay(topic)
    try:
        run_session(nodes, out=tmp_path, bag_dir=tmp_path / "bag", params_files=files,
                    lockstep=True, duration_s=1.2,
                    recorded_topics=list(topics.RECORDED) + [topics.STATE_ESTIMATE],
                    start_service="/plant_sim/start", domain_id=domain,
                    valve_owner="gs_mpc", timeout_factor=30.0, log=lambda m: None)
    finally:
        relay.close()
    assert relay.dropped == len(DROPPED), (kind, relay.seen)
    log = (tmp_path / "logs" / "plant_sim.log").read_text()
    plant = load(PlantParameters, files, "plant_sim")
    offline, _rows = comparison.offline_run("gs_mpc", str(scenario), plant)
    record = records.load_record(tmp_path / "bag", plant.atmospheric_pressure_pa)
    n = min(record.t_s.size, offline.t_s.size, record.u.size)
    assert n >= 118, (kind, n, log[-2000:])
    np.testing.assert_allclose(record.t_s[:n], offline.t_s[:n], atol=1e-9)
    np.testing.assert_allclose(record.pressure_pa[:n], offline.pressure_pa[:n], atol=1e-6)
    np.testing.assert_allclose(record.u[:n - 1], offline.u[:n - 1], atol=1e-9)
