"""What a valve side is on ROS: the one definition shared by ``plant_sim`` and
``can_bridge``, so that estimators, controllers, the recorder and the operator's tools
cannot tell them apart.

* :func:`create_valve_side_publishers`: chamber pressure, supply pressure, valve state;
* :class:`ValveSideSafety`: the protection around the core's
  :class:`~airbrake_ros.core.safety.CommandGate` (doc/safety.md): the services
  ``/brake/valve/arm`` (``std_srvs/SetBool``), ``/brake/valve/switch_owner``
  (``airbrake_msgs/SwitchValveOwner``), ``/brake/valve/emergency_stop`` and
  ``/brake/valve/reset`` (``std_srvs/Trigger``), the latched e-stop input topic
  ``/brake/emergency_stop`` and the latched ``/brake/valve_owner``. The node says how to
  apply the gate's state (its safe or stop state) and how to reset its own faults.
"""

from __future__ import annotations

import math
from typing import Callable

from airbrake_msgs.msg import EmergencyStop, ValveOwner, ValveState
from airbrake_msgs.srv import SwitchValveOwner
from rclpy.node import Node
from rclpy.publisher import Publisher
from sensor_msgs.msg import FluidPressure
from std_srvs.srv import SetBool, Trigger

from airbrake_ros.core.safety import BEST_EFFORT, STRICT, CommandGate, GatedCommand
from airbrake_ros.interface import topics
from airbrake_ros.ros.qos import (
    CONTROL_QOS,
    LATCHED_QOS,
    PROMISED_QOS,
    kept_for_late_joiners,
)

#: Why a valve side applies its safe state while its lifecycle state is not active.
INACTIVE = "inactive (lifecycle)"


def create_valve_side_publishers(node: Node, late_joiners: bool | None = None
                                 ) -> tuple[Publisher, Publisher, Publisher]:
    """(chamber pressure, supply pressure, valve state) publishers of a valve side; the
    chamber pressure promises its period (deadline and liveliness: ros/qos.py). On a
    managed node they are lifecycle publishers: an inactive valve side publishes no
    samples (its diagnostics still give the chamber pressure and the safe state).

    ``late_joiners`` (realtime): the writers keep their history for a reader that matches
    them later (``qos.kept_for_late_joiners``): a valve side respawned while the bench
    runs publishes from its first tick, before the recorder has matched its new writers;
    those samples reached no bag and nobody counted them (3 in the kill_valve step row
    of session 6). In lockstep nothing is published before the bench starts the loop.
    None: realtime unless the node has a ``clock_mode`` parameter that says otherwise
    (plant_sim's; the CAN bridge is always realtime)."""
    create = getattr(node, "create_lifecycle_publisher", node.create_publisher)
    if late_joiners is None:
        late_joiners = not node.has_parameter("clock_mode") or \
            node.get_parameter("clock_mode").value == "realtime"

    def qos(profile):
        return kept_for_late_joiners(profile) if late_joiners else profile
    return (create(FluidPressure, topics.CHAMBER_PRESSURE, qos(PROMISED_QOS)),
            create(FluidPressure, topics.SUPPLY_PRESSURE, qos(CONTROL_QOS)),
            create(ValveState, topics.VALVE_STATE, qos(CONTROL_QOS)))


def gated(msg) -> GatedCommand:
    """What the gate judges of an ``airbrake_msgs/ValveCommand``."""
    stamp = msg.header.stamp
    return GatedCommand(controller=msg.controller, sequence=int(msg.sequence),
                        stamp_ns=stamp.sec * 1_000_000_000 + stamp.nanosec, u=msg.u)


class ValveSideSafety:
    """Services and latched topics of a valve side's protection.

    ``on_change(event)`` is called after every change of the gate (armed, disarmed, owner,
    emergency stop, reset): the node applies the state (:meth:`forced_state`) at once and
    reports it. ``reset_faults()`` clears the node's own latched faults (the pressure
    envelope) and says why not, or None; ``blocking_fault()`` names a fault that forbids
    arming. ``measured_pressure_pa()`` is the absolute chamber pressure now.
    """

    def __init__(self, node: Node, gate: CommandGate, *, on_change: Callable[[str], None],
                 measured_pressure_pa: Callable[[], float],
                 reset_faults: Callable[[], str | None],
                 blocking_fault: Callable[[], str | None]):
        self.node = node
        self.gate = gate
        self._on_change = on_change
        self._measured = measured_pressure_pa
        self._reset_faults = reset_faults
        self._blocking_fault = blocking_fault
        self._owner_pub = node.create_publisher(ValveOwner, topics.VALVE_OWNER, LATCHED_QOS)
        node.create_subscription(EmergencyStop, topics.EMERGENCY_STOP, self._on_input,
                                 LATCHED_QOS)
        node.create_service(SetBool, topics.VALVE_ARM, self._on_arm)
        node.create_service(SwitchValveOwner, topics.VALVE_SWITCH_OWNER, self._on_switch)
        node.create_service(Trigger, topics.VALVE_EMERGENCY_STOP, self._on_stop)
        node.create_service(Trigger, topics.VALVE_RESET, self._on_reset)
        self._previous_owner = ""
        self.publish_owner()

    def forced_state(self, safe_state: str) -> tuple[str, str] | None:
        """(state name, reason) the valve must apply whatever is commanded, or None."""
        g = self.gate
        if g.emergency_stop is not None:
            return g.params.emergency_stop_state, g.describe()
        if not self.active:
            return safe_state, INACTIVE
        if not g.armed:
            return safe_state, "disarmed"
        return None

    def publish_owner(self) -> None:
        g, last = self.gate, self.gate.last_applied
        msg = ValveOwner(owner=g.owner, previous_owner=self._previous_owner, armed=g.armed,
                         measured_pressure_pa=self._measured(),
                         has_applied_command=last is not None)
        if last is not None:
            msg.last_applied_u = float(last.u)
            msg.last_applied_sequence = max(0, int(last.sequence))
            msg.last_applied_controller = last.controller
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._owner_pub.publish(msg)

    @property
    def active(self) -> bool:
        """Whether the node is in the loop (a managed node's lifecycle state: active)."""
        return getattr(self.node, "active", True)

    def notify(self, event: str) -> None:
        """The node changed the gate itself (a lifecycle transition): apply and report."""
        self._changed(event)

    def _changed(self, event: str) -> None:
        self.node.get_logger().info(f"valve side: {event} ({self.gate.describe()})")
        self.publish_owner()
        self._on_change(event)

    # --- services and the e-stop input -------------------------------------------------
    def _on_input(self, msg: EmergencyStop) -> None:
        if self.gate.emergency_stop_input(msg.source, msg.pressed, msg.reason):
            self.node.get_logger().error(
                f"EMERGENCY STOP pressed by {msg.source or '(unnamed)'}: {msg.reason}")
            self._changed("emergency stop input")

    def _on_stop(self, request, response):
        new = self.gate.trigger_emergency_stop("service", "emergency_stop service")
        if new:
            self.node.get_logger().error("EMERGENCY STOP by service call")
            self._changed("emergency stop service")
        response.success = True
        response.message = self.gate.describe()
        return response

    def _on_reset(self, request, response):
        why = [w for w in (self.gate.reset_emergency_stop(), self._reset_faults()) if w]
        response.success = not why
        response.message = "; ".join(why) if why else (
            "reset: no fault latched; " + ("armed" if self.gate.armed else
                                            "arm the valve side to apply commands"))
        self._changed("reset" if not why else "reset refused")
        return response

    def _on_arm(self, request, response):
        if request.data and not self.active:
            ok, message = False, (f"{INACTIVE}: activate it first (ros2 lifecycle set "
                                  f"{self.node.get_fully_qualified_name()} activate)")
        elif request.data:
            fault = self._blocking_fault()
            ok, message = (False, f"{fault}: reset first") if fault else self.gate.arm()
        else:
            ok, message = self.gate.disarm()
        response.success, response.message = ok, message
        if ok:
            self._changed("armed" if request.data else "disarmed")
        return response

    def _on_switch(self, request, response):
        strictness = BEST_EFFORT if request.strictness == SwitchValveOwner.Request.BEST_EFFORT \
            else STRICT
        result = self.gate.switch_owner(request.activate_controller,
                                        request.deactivate_controller, strictness)
        response.ok, response.message = result.ok, result.message
        response.previous_owner, response.owner = result.previous_owner, result.owner
        measured = self._measured()
        response.measured_pressure_pa = measured if math.isfinite(measured) else math.nan
        last = result.last_applied
        response.has_applied_command = last is not None
        if last is not None:
            response.last_applied_u = float(last.u)
            response.last_applied_sequence = max(0, int(last.sequence))
        if result.ok:
            self._previous_owner = result.previous_owner
            self._changed(result.message)
        else:
            self.node.get_logger().warning(f"owner switch refused: {result.message}")
        return response
