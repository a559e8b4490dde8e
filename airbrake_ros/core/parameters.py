"""Typed, range-checked parameter sets, independent of ROS.

Every configurable part of the package (plant, PID, scenarios, node settings, ...)
describes its parameters as a frozen dataclass derived from :class:`ParameterSet` whose
fields carry a :func:`param` specification: unit (also part of the name, e.g.
``chamber_dead_volume_m3``), accepted range and a one-line description. The same
specification serves every reader:

* constructing an instance, directly, through ``dataclasses.replace`` or through
  :func:`build`, checks every field against its range (:meth:`ParameterSet.__post_init__`)
  and then the relations between fields (the class's ``validate()``), so no path skips a
  check; a violation raises :class:`ParameterError` naming the parameter and its range;
* :func:`build` turns a plain mapping (a YAML ``ros__parameters`` section, a test's dict)
  into an instance and rejects unknown names;
* :func:`specs` lists the specifications so that the ROS layer declares every parameter
  with a typed ``ParameterDescriptor`` (see ``airbrake_ros.ros.params``);
* documentation and error messages quote the same ranges, so they cannot drift apart.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from dataclasses import dataclass
from typing import Any, Mapping, TypeVar

T = TypeVar("T")

_SPEC_KEY = "airbrake_spec"


class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or outside its accepted range."""

    def __init__(self, name: str, message: str):
        super().__init__(f"parameter '{name}': {message}")
        self.name = name


@dataclass(frozen=True)
class ParamSpec:
    """Specification of one scalar parameter.

    ``low``/``high`` bound the value; ``low_open``/``high_open`` make a bound exclusive
    (a volume must be > 0, a discharge coefficient <= 1). ``choices`` restricts a string.
    """

    name: str
    default: Any
    kind: type
    description: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    item: type | None = None  # element type of a list parameter (float or str)

    def range_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.low is None and self.high is None:
            return "any value"
        lo = "-inf" if self.low is None else repr(self.low)
        hi = "+inf" if self.high is None else repr(self.high)
        lb = "(" if (self.low_open or self.low is None) else "["
        hb = ")" if (self.high_open or self.high is None) else "]"
        return f"{lb}{lo}, {hi}{hb}"

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type, or raise ParameterError."""
        convert = _CONVERSIONS.get(self.kind)
        if convert is None:
            return value
        value = convert(self, value)
        if self.kind in (int, float):
            self._check_range(value)
        return value

    def _check_range(self, value: float) -> None:
        below = self.low is not None and (
            value < self.low or (self.low_open and value == self.low))
        above = self.high is not None and (
            value > self.high or (self.high_open and value == self.high))
        if below or above:
            raise ParameterError(
                self.name, f"{value!r} is outside the accepted range {self.range_text()}")


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _to_float(spec: ParamSpec, value: Any) -> float:
    # YAML writes 6 for 6.0; accept integers (and numpy scalars) for real parameters.
    if not _is_number(value):
        raise ParameterError(spec.name, f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(spec.name, f"must be finite, got {value!r}")
    return value


def _to_int(spec: ParamSpec, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterError(spec.name, f"expected an integer, got {value!r}")
    return int(value)


def _to_bool(spec: ParamSpec, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ParameterError(spec.name, f"expected true or false, got {value!r}")
    return value


def _to_str(spec: ParamSpec, value: Any) -> str:
    if not isinstance(value, str):
        raise ParameterError(spec.name, f"expected a string, got {value!r}")
    if spec.choices is not None and value not in spec.choices:
        raise ParameterError(spec.name, f"{value!r} is not accepted; use {spec.range_text()}")
    return value


def _to_list(spec: ParamSpec, value: Any) -> list:
    if spec.item is str:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ParameterError(spec.name, f"expected a list of strings, got {value!r}")
        return [str(v) for v in value]
    if not isinstance(value, (list, tuple)) or not all(
            _is_number(v) and math.isfinite(v) for v in value):
        raise ParameterError(spec.name, f"expected a list of finite numbers, got {value!r}")
    return [float(v) for v in value]


_CONVERSIONS = {float: _to_float, int: _to_int, bool: _to_bool, str: _to_str, list: _to_list}


class ParameterSet:
    """Base of every parameter dataclass: checked whenever an instance is made.

    ``__post_init__`` checks (and converts, as :meth:`ParamSpec.check` does: an integer
    given for a real-valued field becomes a float) every field against its
    :class:`ParamSpec`, then calls :meth:`validate`, which a subclass overrides for the
    relations between its fields. Subclasses are ``@dataclass(frozen=True)``.
    """

    def __post_init__(self) -> None:
        for spec in specs(type(self)):
            value = getattr(self, spec.name)
            checked = spec.check(value)
            if checked is not value:
                object.__setattr__(self, spec.name, checked)  # frozen: the converted value
        self.validate()

    def validate(self) -> None:
        """Relations between fields; every field's own range is checked already."""


def param(default: Any, description: str = "", *, low: float | None = None,
          high: float | None = None, low_open: bool = False, high_open: bool = False,
          choices: tuple[str, ...] | None = None, item: type | None = None) -> Any:
    """A dataclass field carrying a :class:`ParamSpec` (name and type are filled in later).

    A list parameter names its element type with ``item`` (float by default).
    """
    if isinstance(default, list) and item is None:
        item = float
    meta = {_SPEC_KEY: dict(description=description, low=low, high=high,
                            low_open=low_open, high_open=high_open, choices=choices,
                            item=item)}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def specs(cls: type) -> list[ParamSpec]:
    """The specifications of every parameter field of dataclass ``cls``, in field order."""
    return list(_specs(cls))


@functools.cache
def _specs(cls: type) -> tuple[ParamSpec, ...]:
    # every construction of a parameter set reads them: made once per class
    out = []
    for f in dataclasses.fields(cls):
        meta = f.metadata.get(_SPEC_KEY)
        if meta is None:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kind = type(default) if not isinstance(default, list) else list
        out.append(ParamSpec(name=f.name, default=default, kind=kind, **meta))
    return tuple(out)


def unknown_message(name: str, known: list[str], owner: str) -> str:
    """'unknown parameter' text with the likely intended names first."""
    import difflib
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
    return f"unknown parameter of {owner}{hint}; known parameters: " + ", ".join(known)


def build(cls: type[T], values: Mapping[str, Any] | None = None, *,
          ignore_unknown: bool = False) -> T:
    """The instance of parameter set ``cls`` with ``values`` (checked as any construction).

    Missing names take their defaults. Unknown names raise :class:`ParameterError` unless
    ``ignore_unknown`` (used when one YAML section feeds several parameter sets).
    """
    if not issubclass(cls, ParameterSet):
        raise TypeError(f"{cls.__name__} is not a ParameterSet: its fields would go "
                        "unchecked")
    values = dict(values or {})
    names = [s.name for s in specs(cls)]
    if not ignore_unknown:
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ParameterError(unknown[0], unknown_message(unknown[0], sorted(names),
                                                             cls.__name__))
    return cls(**{name: values[name] for name in names if name in values})


def as_dict(instance: Any) -> dict[str, Any]:
    """The parameter values of a parameter-set instance, by name."""
    return {s.name: getattr(instance, s.name) for s in specs(type(instance))}


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            _flatten(name, value, out)
        else:
            out[name] = value


def yaml_load_ros(stream):
    """``yaml.safe_load`` that reads ``7.0e5`` as a float, as ROS's parameter parser does.

    PyYAML follows YAML 1.1, where a float needs a signed exponent (``7.0e+5``).
    """
    import re

    import yaml  # local: the core must not need PyYAML unless files are read

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"))
    return yaml.load(stream, Loader=Loader)  # noqa: S506 - a SafeLoader subclass


def read_params_files(paths, node_name: str) -> dict[str, Any]:
    """Parameter values for ``node_name`` from ROS 2 parameter files, later files winning.

    Reads the standard layout (``<node>: {ros__parameters: {...}}``, with ``/**`` as a
    wildcard node name and ``/**/<node>`` for the node in any namespace, nested keys
    joined by dots), the same files a node is given with
    ``--ros-args --params-file``, so offline tools and benchmarks see the same values.
    """
    merged: dict[str, Any] = {}
    for path in paths:
        with open(path, encoding="utf-8") as stream:
            doc = yaml_load_ros(stream) or {}
        for key in ("/**", "/**/" + node_name, node_name, "/" + node_name):
            section = doc.get(key)
            if isinstance(section, Mapping) and isinstance(section.get("ros__parameters"),
                                                           Mapping):
                _flatten("", section["ros__parameters"], merged)
    return merged


def load(cls: type[T], paths, node_name: str) -> T:
    """The parameter set ``cls`` of node ``node_name`` from ROS 2 parameter files.

    Other parameters of the same node (a node declares several sets) are ignored here;
    the node itself rejects names that none of its sets knows.
    """
    return build(cls, read_params_files(paths, node_name), ignore_unknown=True)
