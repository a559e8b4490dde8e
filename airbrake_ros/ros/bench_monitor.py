"""The bench session's own node: what it watches while an experiment runs.

:mod:`airbrake_ros.runner.session` starts the node processes and decides when the
experiment starts and ends; this node tells it what the graph shows: the recorder's
matched publishers (from its ``/diagnostics``), the simulated time (``/clock``, or with
``follow_clock=False`` the valve side's diagnostics: its ``sim_time_s`` and
``lockstep_finished``, so that the session takes nothing per period), and it calls the
services: the managed nodes' lifecycle transitions, the valve side's owner switch and
arming (doc/safety.md), the start.
"""

from __future__ import annotations

import rclpy
from airbrake_msgs.msg import ValveCommand
from airbrake_msgs.srv import SwitchValveOwner
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from airbrake_ros.interface import topics
from airbrake_ros.ros import stamps
from airbrake_ros.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS, PROGRESS_QOS

RECORDER = "mcap_recorder"


class BenchMonitor:
    """A node of its own context named ``name`` in the bench's ``namespace`` (the relative
    names it is given resolve there); :meth:`close` ends both."""

    def __init__(self, name: str = "airbrake_bench", namespace: str = "/",
                 follow_clock: bool = True):
        self._context = Context()
        # Ctrl-C is the session's to handle (stop every node, keep the bag): no rclpy
        # handler that would shut this context down under a spin in the meantime
        rclpy.init(args=[], context=self._context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, namespace=topics.normalize_namespace(namespace),
                                      context=self._context,
                                      cli_args=["--ros-args", *topics.clock_remap(namespace)])
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self.clock_s = -1.0
        #: The valve side's diagnostics: its simulated time, and whether its lockstep
        #: clock stopped at its end (``plant_sim``'s ``lockstep_stop_s``).
        self.valve_side_sim_s = -1.0
        self.lockstep_finished = False
        self._recorder: dict[str, str] = {}
        self._commanding: dict[str, tuple[str, bool]] = {}   # status -> (owner, in command)
        self._clients: dict[str, object] = {}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                      DIAGNOSTICS_QOS)
        #: The newest sample (its stamp, s) that a valve command has answered.
        self.last_command_s = -1.0
        if follow_clock:
            # the latest tick only: the session reads the progress, it does not take part
            # in the loop (a reliable reader of every tick lagged behind a fast loop).
            # Each is still a wake-up of this process per period: 0.7 ms of CPU per
            # period in an identification (doc/performance.md section 8)
            self.node.create_subscription(Clock, topics.CLOCK, self._on_clock, PROGRESS_QOS)
            self.node.create_subscription(ValveCommand, topics.VALVE_COMMAND,
                                          self._on_command, CONTROL_QOS)

    def _on_clock(self, msg: Clock) -> None:
        self.clock_s = stamps.stamp_ns(msg.clock) * 1e-9

    def _on_command(self, msg: ValveCommand) -> None:
        self.last_command_s = max(self.last_command_s, stamps.stamp_ns(msg.header.stamp) * 1e-9)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith(RECORDER):
                self._recorder = {kv.key: kv.value for kv in status.values}
                continue
            values = {kv.key: kv.value for kv in status.values}
            if "lockstep_finished" in values:     # the valve side (plant_sim)
                self.valve_side_sim_s = float(values.get("sim_time_s", "-1"))
                self.lockstep_finished = values["lockstep_finished"] == "True"
            if "in_command" in values:      # a controller's control loop
                self._commanding[status.name] = (values.get("valve_owner", ""),
                                                 values["in_command"] == "True")

    def in_command(self, controller: str) -> bool:
        """A controller's control loop reports that the valve side has made
        ``controller`` its armed owner: its next sample gets the law, not the safe
        command."""
        return any(owner == controller and commanding
                   for owner, commanding in self._commanding.values())

    def recorder_matched(self, recorded_topics) -> bool:
        """The recorder reports a matched publisher on every one of ``recorded_topics``
        (relative names: in this node's namespace, as the recorder's are)."""
        return all(int(self._recorder.get(
            f"matched_publishers:{self.node.resolve_topic_name(t)}", "0")) >= 1
            for t in recorded_topics)

    def service_ready(self, service: str, srv_type=None) -> bool:
        """Whether the service ``service`` (of ``srv_type``, default ``std_srvs/Trigger``)
        is there to be called."""
        if service not in self._clients:
            self._clients[service] = self.node.create_client(srv_type or Trigger, service)
        return self._clients[service].service_is_ready()

    def call(self, service: str, request=None, srv_type=None):
        """Call the service (a Trigger unless told); the future (its ``done()`` says when
        it answered)."""
        srv_type = srv_type or Trigger
        self.service_ready(service, srv_type)
        return self._clients[service].call_async(request or srv_type.Request())

    def valve_owner_request(self, controller: str):
        """(service, request, type) that makes ``controller`` the valve side's owner."""
        return (topics.VALVE_SWITCH_OWNER,
                SwitchValveOwner.Request(activate_controller=controller,
                                         strictness=SwitchValveOwner.Request.STRICT),
                SwitchValveOwner)

    def valve_arm_request(self, armed: bool = True):
        """(service, request, type) that arms (or disarms) the valve side."""
        return topics.VALVE_ARM, SetBool.Request(data=armed), SetBool

    def lifecycle_request(self, node_name: str, transition: str):
        """(service, request, type) of the standard lifecycle transition ``transition``
        (configure, activate, deactivate, cleanup, shutdown) of the managed node
        ``node_name`` in this node's namespace (what `ros2 lifecycle set` calls)."""
        return (f"{node_name}/change_state",
                ChangeState.Request(transition=Transition(label=transition)), ChangeState)

    def spin(self, timeout_s: float) -> None:
        try:
            self._executor.spin_once(timeout_sec=timeout_s)
        except ExternalShutdownException:
            raise KeyboardInterrupt from None   # shut down from outside: an interruption

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)
