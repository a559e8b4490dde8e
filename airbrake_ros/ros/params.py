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
* run-time changes are validated by the same checks in an on-set callback.
"""

from __future__ import annotations

from typing import Any, Callable, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from airbrake_ros.core import parameters as core_params
from airbrake_ros.core.parameters import ParameterError, ParamSpec

T = TypeVar("T")

# Parameters that rclpy or the middleware declare or interpret themselves.
_FRAMEWORK_PREFIXES = ("use_sim_time", "qos_overrides.", "start_type_description_service")

_ARRAY_TYPES = {float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


def _descriptor(full_name: str, spec: ParamSpec, read_only: bool) -> ParameterDescriptor:
    desc = ParameterDescriptor(
        name=full_name, description=spec.description, read_only=read_only,
        additional_constraints=f"accepted: {spec.range_text()}")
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


class ParameterSet:
    """One core parameter dataclass declared on a node under an optional prefix."""

    def __init__(self, node: Node, cls: type, prefix: str = "", *,
                 dynamic: bool = False,
                 on_change: Callable[[Any], None] | None = None):
        self.node = node
        self.cls = cls
        self.prefix = prefix
        self.specs = {prefix + s.name: s for s in core_params.specs(cls)}
        self._on_change = on_change
        values = {}
        overrides = node._parameter_overrides  # rclpy keeps no public accessor for these
        for full_name, spec in self.specs.items():
            if full_name in overrides:
                raw = _value(overrides[full_name])
                try:
                    value = spec.check(raw)
                except ParameterError as exc:
                    raise ParameterError(full_name, str(exc).split(": ", 1)[1]) from None
            else:
                value = spec.default
            descriptor = _descriptor(full_name, spec, read_only=not dynamic)
            if spec.kind is list and not value:
                node.declare_parameter(full_name, _ARRAY_TYPES[spec.item], descriptor,
                                       ignore_override=True)
            else:
                node.declare_parameter(full_name, value, descriptor, ignore_override=True)
            values[spec.name] = value
        self.value = self._build(values, name_prefix=prefix)
        if dynamic:
            node.add_on_set_parameters_callback(self._on_set)

    def _build(self, values: dict, name_prefix: str) -> Any:
        try:
            return core_params.build(self.cls, values)
        except ParameterError as exc:
            raise ParameterError(name_prefix + exc.name, str(exc).split(": ", 1)[1]) from None

    def _on_set(self, changed: list[Parameter]) -> SetParametersResult:
        mine = [p for p in changed if p.name in self.specs]
        if not mine:
            return SetParametersResult(successful=True)
        values = core_params.as_dict(self.value)
        try:
            for p in mine:
                values[self.specs[p.name].name] = self.specs[p.name].check(_value(p))
            new_value = self._build(values, self.prefix)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.value = new_value
        if self._on_change is not None:
            self._on_change(new_value)
        return SetParametersResult(successful=True)


def declare(node: Node, cls: type[T], prefix: str = "", **kwargs) -> T:
    """Declare ``cls``'s parameters on ``node`` and return the validated instance."""
    return ParameterSet(node, cls, prefix, **kwargs).value


def reject_unknown_overrides(node: Node) -> None:
    """Raise ParameterError for a ``--params-file``/``-p`` name the node never declared."""
    declared = set(node._parameters)
    for name in sorted(node._parameter_overrides):
        if name in declared or name.startswith(_FRAMEWORK_PREFIXES):
            continue
        known = sorted(n for n in declared if not n.startswith(_FRAMEWORK_PREFIXES))
        raise ParameterError(name, core_params.unknown_message(name, known,
                                                               f"node '{node.get_name()}'"))
