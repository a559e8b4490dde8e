"""The bench session's own node: what it watches while an experiment runs.

:mod:`airbrake_ros.runner.session` starts the node processes and decides when the
experiment starts and ends; this node tells it what the graph shows: the recorder's
matched publishers (from its ``/diagnostics``), the simulated time (``/clock``), and it
calls the services: the managed nodes' lifecycle transitions, the valve side's owner
switch and arming (doc/safety.md), the start.

The progress (``/clock``, the newest command) is read when the session asks for it, from
readers of a second node that no executor spins, each keeping only the latest message:
taken by an executor, the two messages of every lockstep period cost the session 0.7 ms
of CPU per period (23 % of the PID loop's, doc/performance.md 11) for a figure it looks
at every 50 ms. With ``follow_clock=False`` there are no such readers at all (nothing of
the loop is delivered to the session): the progress is the valve side's diagnostics, its
``sim_time_s`` and ``lockstep_finished`` (``plant_sim`` stops its clock by itself at
``lockstep_stop_s``; ``airbrake identify``, doc/performance.md 8).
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
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from airbrake_ros.interface import topics
from airbrake_ros.ros import stamps
from airbrake_ros.ros.qos import DIAGNOSTICS_QOS, PROGRESS_QOS

RECORDER = "mcap_recorder"
#: The session's second node, of the polled progress readers (ignored by ``airbrake
#: status`` as the session's own node is).
PROGRESS_NODE = "airbrake_bench_progress"
#: The newest command only, but every one delivered (a best-effort reader may miss the
#: last sample's command, which the session waits for).
LATEST_RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)


def _take_all(subscription):
    """Every message waiting in ``subscription``'s reader, oldest first (taken here: the
    subscription's node is in no executor)."""
    out = []
    with subscription.handle:
        while True:
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if taken is None:
                return out
            out.append(taken[0])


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
        self._progress = rclpy.create_node(
            PROGRESS_NODE, namespace=topics.normalize_namespace(namespace),
            context=self._context, start_parameter_services=False,
            cli_args=["--ros-args", *topics.clock_remap(namespace)])
        self._clock_s = -1.0
        #: The valve side's diagnostics: its simulated time, and whether its lockstep
        #: clock stopped at its end (``plant_sim``'s ``lockstep_stop_s``).
        self.valve_side_sim_s = -1.0
        self.lockstep_finished = False
        self._recorder: dict[str, str] = {}
        self._commanding: dict[str, tuple[str, bool]] = {}   # status -> (owner, in command)
        self._clients: dict[str, object] = {}
        self._last_command_s = -1.0
        self._clock_reader = self._command_reader = None
        if follow_clock:
            # the latest tick only: the session reads the progress, it does not take part
            # in the loop (a reliable reader of every tick lagged behind a fast loop)
            self._clock_reader = self._progress.create_subscription(
                Clock, topics.CLOCK, lambda msg: None, PROGRESS_QOS)
            self._command_reader = self._progress.create_subscription(
                ValveCommand, topics.VALVE_COMMAND, lambda msg: None, LATEST_RELIABLE_QOS)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                      DIAGNOSTICS_QOS)

    @property
    def clock_s(self) -> float:
        """The newest simulated time on ``/clock`` (s), -1 before the first tick (or
        without ``follow_clock``)."""
        for msg in _take_all(self._clock_reader) if self._clock_reader else ():
            self._clock_s = stamps.stamp_ns(msg.clock) * 1e-9
        return self._clock_s

    @property
    def last_command_s(self) -> float:
        """The newest sample (its stamp, s) that a valve command has answered (-1
        without ``follow_clock``)."""
        for msg in _take_all(self._command_reader) if self._command_reader else ():
            self._last_command_s = max(self._last_command_s,
                                       stamps.stamp_ns(msg.header.stamp) * 1e-9)
        return self._last_command_s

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
        self._progress.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)
