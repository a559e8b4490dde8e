"""Managed (lifecycle) nodes: the base of ``plant_sim``, ``can_bridge`` and the controllers.

A :class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode``: the standard services
``<node>/change_state``, ``get_state``, ``get_available_states``,
``get_available_transitions``, ``get_transition_graph`` and the ``<node>/transition_event``
topic are there, so ``ros2 lifecycle get|set|list|nodes`` works on it. What the states
mean here (doc/safety.md, "Managed nodes"):

``unconfigured``
    The parameters are declared (a malformed ``-p`` value still stops the process at
    start) and every one of them may be set (validated as at start); nothing else exists.
``configure``
    Reads the parameters, validates their relations, builds the core objects and the
    node's publishers, subscriptions, services and timers (:meth:`ManagedNode.configure`).
    A bad value fails the transition with the parameter named in the log; the node stays
    unconfigured.
``inactive``
    Built but not in the loop: the lifecycle publishers (the samples, the commands, the
    estimates) publish nothing; a valve side applies its safe state, a controller sends
    nothing; diagnostics go on and say so.
``activate`` / ``deactivate``
    :meth:`ManagedNode.activate` / :meth:`ManagedNode.deactivate` of the node.
``cleanup``
    Drops the core objects and destroys every ROS entity that configure made (the
    lifecycle services stay): back to unconfigured, where the parameters read at
    configure may be set again.
``shutdown``
    Deactivates and cleans up whatever state the node is in; the node is ``finalized``
    and the process keeps running until it is stopped (SIGINT), as ``ros2 launch``
    expects of a finalized node.

``lifecycle_autostart`` (default true) configures and activates the node as soon as it is
constructed (:func:`airbrake_ros.ros.executor.run`), which is how every node behaved
before it was managed: ``ros2 run``, the launch files and the tests that start a node by
hand see no difference. ``airbrake bench`` starts its nodes with it false and drives the
transitions itself (configure all, activate all; deactivate all at the end).
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass

from rclpy.lifecycle import LifecycleNode, LifecyclePublisher, TransitionCallbackReturn

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.ros import params as ros_params

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


@dataclass(frozen=True)
class LifecycleSettings(ParameterSet):
    lifecycle_autostart: bool = param(
        True, "configure and activate at start (as an unmanaged node); false: stay "
        "unconfigured until `ros2 lifecycle set <node> configure` (and activate)")


class ManagedNode(LifecycleNode):
    """A lifecycle node whose subclass implements :meth:`configure` (build),
    :meth:`activate`, :meth:`deactivate` and :meth:`cleanup` (drop what configure built;
    the ROS entities it created are destroyed here). ``configured`` and ``active`` say
    where the node is."""

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self.lifecycle = ros_params.declare(self, LifecycleSettings)
        self.configured = False
        self.active = False
        self.configure_error: BaseException | None = None
        self._entities: list = []       # (destroy, entity) made by configure
        # rclpy 7.1.5 lets a change_state request of a transition that the current state
        # does not offer (by id: activate while unconfigured) raise in the service
        # callback, which ends the node's process; refuse it here with success = false
        service = self._service_change_state
        self._rclpy_change_state = service.callback
        service.callback = self._on_change_state

    # --- what a node implements ------------------------------------------------------
    def configure(self) -> None:
        """Read the parameters, build the core objects and the ROS entities; raise
        ParameterError for a bad value."""

    def activate(self) -> None:
        """Start publishing / accepting commands (lifecycle publishers are enabled)."""

    def deactivate(self) -> None:
        """Stop (a valve side: apply the safe state); lifecycle publishers go silent."""

    def cleanup(self) -> None:
        """Drop the core objects (the ROS entities are destroyed by the base)."""

    # --- parameters -----------------------------------------------------------------
    def declare_set(self, cls, prefix: str = "", **kwargs) -> ros_params.DeclaredParameters:
        """A parameter set whose every parameter may be set while the node is
        unconfigured (``configure`` reads ``.value``); ``dynamic`` ones also while
        configured, as for any node."""
        return ros_params.DeclaredParameters(self, cls, prefix,
                                             settable_while=lambda: not self.configured,
                                             **kwargs)

    # --- the start -------------------------------------------------------------------
    def start_lifecycle(self) -> None:
        """``lifecycle_autostart``: configure and activate now; a failed configure raises
        what failed it (a ParameterError: the process ends with exit code 2)."""
        if not self.lifecycle.lifecycle_autostart:
            name = self.get_fully_qualified_name()
            self.get_logger().info(f"unconfigured: waiting for `ros2 lifecycle set {name} "
                                   "configure` (then activate)")
            return
        if self.trigger_configure() != SUCCESS:
            raise self.configure_error or RuntimeError(f"{self.get_name()}: configure "
                                                       "failed")
        if self.trigger_activate() != SUCCESS:
            raise RuntimeError(f"{self.get_name()}: activate failed")

    def _on_change_state(self, request, response):
        transition = request.transition
        if not transition.label:
            offered = {t[0]: t[1] for t in self._state_machine.available_transitions}
            if transition.id not in offered:
                state = self._state_machine.current_state[1]
                self.get_logger().warning(
                    f"transition {transition.id} refused: {state} offers "
                    + (", ".join(f"{label} [{i}]" for i, label in sorted(offered.items()))
                       or "none"))
                response.success = False
                return response
        return self._rclpy_change_state(request, response)

    # --- transition callbacks (rclpy) ---------------------------------------------------
    def _entity_lists(self) -> list:
        return [(self.destroy_timer, set(self.timers)),
                (self.destroy_subscription, set(self.subscriptions)),
                (self.destroy_service, set(self.services)),
                (self.destroy_client, set(self.clients)),
                (self._destroy_publisher, set(self.publishers))]

    def _destroy_publisher(self, publisher) -> None:
        if isinstance(publisher, LifecyclePublisher):
            self.destroy_lifecycle_publisher(publisher)
        else:
            self.destroy_publisher(publisher)

    def _destroy_entities(self) -> None:
        for destroy, entity in reversed(self._entities):
            destroy(entity)
        self._entities = []

    def on_configure(self, state) -> TransitionCallbackReturn:
        before = self._entity_lists()
        self.configure_error = None
        try:
            self.configure()
        except Exception as exc:   # noqa: BLE001 - a failed transition, not a dead node
            self.configure_error = exc
            self.get_logger().error(f"configure failed: {exc}" if isinstance(
                exc, ParameterError) else f"configure failed:\n{traceback.format_exc()}")
            ok = False
        else:
            ok = True
        after = self._entity_lists()
        self._entities = [(destroy, e) for (destroy, old), (_, now) in zip(before, after)
                          for e in now - old]
        if not ok:
            self._safe_cleanup()
            return FAILURE
        self.configured = True
        self.get_logger().info("configured (inactive)")
        return SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        result = super().on_activate(state)     # the lifecycle publishers publish again
        self.active = True
        try:
            self.activate()
        except Exception:   # noqa: BLE001
            self.get_logger().error(f"activate failed:\n{traceback.format_exc()}")
            self._deactivate_quietly(state)
            return FAILURE
        self.get_logger().info("active")
        return result

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._deactivate_quietly(state)
        self.get_logger().info("deactivated (inactive)")
        return SUCCESS

    def _deactivate_quietly(self, state) -> None:
        self.active = False
        try:
            self.deactivate()
        finally:
            super().on_deactivate(state)        # the lifecycle publishers go silent

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._safe_cleanup()
        self.get_logger().info("cleaned up (unconfigured)")
        return SUCCESS

    def _safe_cleanup(self) -> None:
        try:
            self.cleanup()
        finally:
            self._destroy_entities()
            self.configured = False

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        if self.active:
            self._deactivate_quietly(state)
        if self.configured:
            self._safe_cleanup()
        self.get_logger().info("shut down (finalized)")
        return SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        """A transition callback raised (rclpy turned it into ERROR): back to
        unconfigured, with what configure built dropped."""
        self.get_logger().error("a lifecycle transition raised: cleaning up")
        self.active = False
        if self.configured:
            self._safe_cleanup()
        return SUCCESS
