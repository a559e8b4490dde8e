"""Declare the core's parameter sets on an rclpy node, typed and range-checked.

The core describes parameters (name with unit, default, range, description) in
``airbrake_ros.core.parameters``; this module is the only place that turns such a
description into ROS parameters:

* each field is declared with a ``ParameterDescriptor`` carrying its type, description,
  unit and a ``FloatingPointRange``/``IntegerRange`` where it has one, so that a parameter
  tool shows and enforces the same ranges;
* values from ``--params-file``/``-p`` are checked with the core's own check before they
  are declared (an integer written for a real-valued parameter is accepted as a float);
* :func:`reject_unknown_overrides` stops a node whose parameter file names a parameter
  that it does not have, instead of silently ignoring a typo;
* run-time changes of the ``dynamic`` parameters of a set (the tuning knobs: all of the
  set, or the names given) follow ROS 2's split: the on-set callback only validates (the
  same checks, relations between fields included) and may reject; the post-set callback,
  called once the change is in place, applies it;
* every other parameter is read at start: a change is refused with a reason that says
  so and how to set it (restart with ``-p``), and :func:`keep_time_source` refuses
  ``use_sim_time`` under a node whose clock must not change while it runs.
"""

from __future__ import annotations

from typing import Any, Callable, Collection, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rcl_interfaces.srv import ListParameters
from rclpy.node import Node
from rclpy.parameter import Parameter

from airbrake_ros.core import parameters as core_params
from airbrake_ros.core.parameters import ParameterError, ParameterSet, ParamSpec

T = TypeVar("T", bound=ParameterSet)

# Parameters that rclpy or the middleware declare or interpret themselves.
_FRAMEWORK_PREFIXES = ("use_sim_time", "qos_overrides.", "start_type_description_service")

_ARRAY_TYPES = {float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


def _descriptor(full_name: str, spec: ParamSpec, dynamic: bool) -> ParameterDescriptor:
    # not read_only even when fixed: rclpy would refuse with its own reason, before the
    # on-set callback that says what to do instead
    when = "changeable while running" if dynamic else "read at start (restart with -p)"
    desc = ParameterDescriptor(
        name=full_name, description=spec.description,
        additional_constraints=f"accepted: {spec.range_text()}; {when}")
    if spec.kind is float and spec.low is not None and spec.high is not None:
        # A FloatingPointRange is closed; open bounds are enforced by the core's check.
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    if spec.kind is int and spec.low is not None and spec.high is not None:
        desc.integer_range = [IntegerRange(
            from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return desc


def _value(parameter: Parameter) -> Any:
    if parameter.type_ == Parameter.Type.NOT_SET:
        return None
    value = parameter.value
    if parameter.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.INTEGER_ARRAY,
                           Parameter.Type.STRING_ARRAY, Parameter.Type.BOOL_ARRAY):
        return list(value)
    return value


class DeclaredParameters:
    """One core parameter set declared on a node under an optional prefix.

    ``value`` is the validated instance; it follows accepted changes of the ``dynamic``
    parameters (True: all of the set; or the names of those that may change) and
    ``on_change`` is told of each; a rejected change leaves it as it was.
    """

    def __init__(self, node: Node, cls: type[ParameterSet], prefix: str = "", *,
                 dynamic: bool | Collection[str] = False,
                 on_change: Callable[[Any], None] | None = None,
                 settable_while: Callable[[], bool] | None = None):
        self.node = node
        # a managed node (ros/managed.py) reads every parameter when it configures: while
        # unconfigured (settable_while() true) each one may change, validated as at start
        self._settable_while = settable_while
        self.cls = cls
        self.prefix = prefix
        self.specs = {prefix + s.name: s for s in core_params.specs(cls)}
        unknown = set() if isinstance(dynamic, bool) else set(dynamic) - {
            s.name for s in self.specs.values()}
        if unknown:
            raise ValueError(f"{cls.__name__} has no parameters {sorted(unknown)}")
        self.dynamic = {n for n, s in self.specs.items()
                        if dynamic is True or (not isinstance(dynamic, bool)
                                               and s.name in dynamic)}
        self._on_change = on_change
        values = {}
        for full_name, spec in self.specs.items():
            value = self._initial_value(full_name, spec)
            descriptor = _descriptor(full_name, spec, full_name in self.dynamic)
            if spec.kind is list and not value:
                node.declare_parameter(full_name, _ARRAY_TYPES[spec.item], descriptor,
                                       ignore_override=True)
            else:
                node.declare_parameter(full_name, value, descriptor, ignore_override=True)
            values[spec.name] = value
        self.value = self._build(values)
        node.add_on_set_parameters_callback(self._validate_change)
        if self.dynamic or settable_while is not None:
            node.add_post_set_parameters_callback(self._apply_change)

    def _all_settable(self) -> bool:
        return self._settable_while is not None and self._settable_while()

    def _initial_value(self, full_name: str, spec: ParamSpec) -> Any:
        """The ``--params-file``/``-p`` value, checked by the core, else the default.

        rclpy 7.1 has no public accessor for the overrides; they are read here so that the
        core's check (and conversion: an integer for a real) runs before the declaration.
        """
        overrides = self.node._parameter_overrides
        if full_name not in overrides:
            return spec.default
        try:
            return spec.check(_value(overrides[full_name]))
        except ParameterError as exc:
            raise ParameterError(full_name, str(exc).split(": ", 1)[1]) from None

    def _build(self, values: dict) -> Any:
        try:
            return core_params.build(self.cls, values)
        except ParameterError as exc:
            raise ParameterError(self.prefix + exc.name,
                                 str(exc).split(": ", 1)[1]) from None

    def _with_changes(self, changed: list[Parameter]) -> Any:
        """The parameter set with ``changed`` applied to the current value (validated)."""
        values = core_params.as_dict(self.value)
        for p in changed:
            spec = self.specs[p.name]
            try:
                values[spec.name] = spec.check(_value(p))
            except ParameterError as exc:
                raise ParameterError(p.name, str(exc).split(": ", 1)[1]) from None
        return self._build(values)

    def _validate_change(self, changed: list[Parameter]) -> SetParametersResult:
        """On-set callback: accept or reject, change nothing (ROS 2's rule)."""
        mine = [p for p in changed if p.name in self.specs]
        fixed = [p for p in mine if p.name not in self.dynamic and not self._all_settable()]
        if fixed:
            return SetParametersResult(successful=False, reason=restart_reason(
                self.node, fixed[0].name, sorted(self.dynamic),
                managed=self._settable_while is not None))
        if mine:
            try:
                self._with_changes(mine)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_change(self, changed: list[Parameter]) -> None:
        """Post-set callback: the accepted change is in place; take it over."""
        mine = [p for p in changed if p.name in self.specs]
        if not mine:
            return
        self.value = self._with_changes(mine)
        # unconfigured: nothing is built from the set yet, configure reads ``value``
        if self._on_change is not None and not self._all_settable():
            self._on_change(self.value)


def restart_reason(node: Node, name: str, changeable=(), managed: bool = False) -> str:
    """Why ``name`` cannot change now, and what to do instead (a managed node: clean it
    up, set it, configure it again)."""
    tail = (f"; changeable while running: {', '.join(changeable)}" if changeable else "")
    if managed:
        lifecycle = node.get_fully_qualified_name()
        return (f"{name} is read when {node.get_name()} configures: restart it with "
                f"--ros-args -p {name}:=<value> (or set it in its --params-file), or "
                f"`ros2 lifecycle set {lifecycle} deactivate`, `... cleanup`, set it, "
                f"`... configure`, `... activate`{tail}")
    return (f"{name} is read when {node.get_name()} starts: restart it with --ros-args "
            f"-p {name}:=<value> (or set it in its --params-file){tail}")


def keep_time_source(node: Node, why: str) -> None:
    """Refuse any change of ``use_sim_time`` while ``node`` runs (``why``: what it would
    break, e.g. the plant's wall-clock timers)."""
    def refuse(changed: list[Parameter]) -> SetParametersResult:
        if any(p.name == "use_sim_time" for p in changed):
            return SetParametersResult(successful=False, reason=(
                f"use_sim_time cannot change while {node.get_name()} runs ({why}): "
                "restart it with --ros-args -p use_sim_time:=<true|false>"))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(refuse)


def declare(node: Node, cls: type[T], prefix: str = "", **kwargs) -> T:
    """Declare ``cls``'s parameters on ``node`` and return the validated instance."""
    return DeclaredParameters(node, cls, prefix, **kwargs).value


def reject_unknown_overrides(node: Node) -> None:
    """Raise ParameterError for a ``--params-file``/``-p`` name the node never declared.

    The overrides are read from rclpy's ``_parameter_overrides`` (no public accessor in
    rclpy 7.1): undeclared ones are nowhere else to be seen.
    """
    for name in sorted(node._parameter_overrides):
        if node.has_parameter(name) or name.startswith(_FRAMEWORK_PREFIXES):
            continue
        declared = node.list_parameters([], ListParameters.Request.DEPTH_RECURSIVE).names
        known = sorted(n for n in declared if not n.startswith(_FRAMEWORK_PREFIXES))
        raise ParameterError(name, core_params.unknown_message(name, known,
                                                               f"node '{node.get_name()}'"))
