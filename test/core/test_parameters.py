import dataclasses
import importlib
import inspect
import pkgutil
from dataclasses import dataclass

import pytest

import airbrake_ros
from airbrake_ros.core.parameters import (ParameterError, ParameterSet, as_dict, build,
                                          param, read_params_files, specs)


@dataclass(frozen=True)
class Example(ParameterSet):
    volume_m3: float = param(1e-3, "a volume", low=0.0, low_open=True)
    ratio: float = param(0.5, "a coefficient", low=0.0, high=1.0)
    count: int = param(3, "a count", low=1, high=10)
    mode: str = param("hold", "a mode", choices=("hold", "vent"))
    names: list = param(["a"], "names", item=str)
    values: list = param([1.0], "values")


def test_defaults_and_integer_for_float():
    e = build(Example, {"volume_m3": 2})
    assert e.volume_m3 == 2.0 and isinstance(e.volume_m3, float)
    assert as_dict(e)["mode"] == "hold"


@pytest.mark.parametrize("values,match", [
    ({"volume_m3": 0.0}, r"volume_m3.*\(0\.0, \+inf\)"),
    ({"ratio": 1.5}, r"ratio.*\[0\.0, 1\.0\]"),
    ({"count": 2.5}, "count.*integer"),
    ({"mode": "open"}, "mode.*'hold', 'vent'"),
    ({"names": [1]}, "names.*strings"),
    ({"values": [float("nan")]}, "values.*finite"),
    ({"volume_m3": "big"}, "volume_m3.*number"),
    ({"volme_m3": 1.0}, "volme_m3.*unknown.*did you mean .volume_m3."),
])
def test_bad_values_name_parameter_and_range(values, match):
    with pytest.raises(ParameterError, match=match):
        build(Example, values)


def test_specs_carry_ranges():
    table = {s.name: s for s in specs(Example)}
    assert table["ratio"].range_text() == "[0.0, 1.0]"
    assert table["names"].item is str and table["values"].item is float


def test_read_params_files_merges_wildcard_node_and_later_files(tmp_path):
    a = tmp_path / "a.yaml"
    a.write_text("/**:\n  ros__parameters:\n    ratio: 0.1\n"
                 "node:\n  ros__parameters:\n    count: 4\n    nested:\n      x: 1\n"
                 "other:\n  ros__parameters:\n    count: 9\n")
    b = tmp_path / "b.yaml"
    b.write_text("node:\n  ros__parameters:\n    ratio: 0.2\n")
    values = read_params_files([a, b], "node")
    assert values == {"ratio": 0.2, "count": 4, "nested.x": 1}


def test_exponent_without_sign_is_a_float_as_for_ros(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("node:\n  ros__parameters:\n    a: 7.0e5\n    b: 1e-3\n    c: 5\n")
    assert read_params_files([f], "node") == {"a": 7.0e5, "b": 1e-3, "c": 5}


@dataclass(frozen=True)
class Ordered(ParameterSet):
    low_m: float = param(0.0, "lower bound", low=0.0)
    high_m: float = param(1.0, "upper bound", low=0.0)

    def validate(self) -> None:
        if self.high_m <= self.low_m:
            raise ParameterError("high_m", f"must exceed low_m={self.low_m}")


@pytest.mark.parametrize("values,match", [
    ({"volume_m3": 0.0}, r"volume_m3.*\(0\.0, \+inf\)"),
    ({"ratio": 1.5}, r"ratio.*\[0\.0, 1\.0\]"),
    ({"count": 2.5}, "count.*integer"),
    ({"mode": "open"}, "mode.*'hold', 'vent'"),
    ({"values": [float("nan")]}, "values.*finite"),
])
def test_construction_checks_ranges_directly_and_through_replace(values, match):
    with pytest.raises(ParameterError, match=match) as direct:
        Example(**values)
    assert direct.value.name == next(iter(values))
    with pytest.raises(ParameterError, match=match) as replaced:
        dataclasses.replace(Example(), **values)
    assert replaced.value.name == next(iter(values))


def test_construction_converts_like_build_and_checks_relations():
    e = Example(volume_m3=2, values=(1, 2))
    assert e.volume_m3 == 2.0 and isinstance(e.volume_m3, float)
    assert e.values == [1.0, 2.0]
    with pytest.raises(ParameterError, match="high_m.*must exceed") as relation:
        dataclasses.replace(Ordered(), low_m=2.0)
    assert relation.value.name == "high_m"
    with pytest.raises(ParameterError, match="low_m"):
        Ordered(low_m=-1.0)  # the range first, then the relation


def test_build_refuses_a_class_that_is_not_a_parameter_set():
    @dataclass(frozen=True)
    class Loose:
        ratio: float = param(0.5, "a coefficient", low=0.0, high=1.0)
    with pytest.raises(TypeError, match="Loose"):
        build(Loose, {"ratio": 2.0})


def _parameter_dataclasses():
    for info in pkgutil.walk_packages(airbrake_ros.__path__, "airbrake_ros."):
        try:
            module = importlib.import_module(info.name)
        except ImportError:  # a node's message package missing: checked where it runs
            continue
        for obj in vars(module).values():
            if inspect.isclass(obj) and dataclasses.is_dataclass(obj) \
                    and obj.__module__ == module.__name__ and specs(obj):
                yield obj


def test_every_parameter_dataclass_of_the_package_is_checked_at_construction():
    found = list(_parameter_dataclasses())
    assert len(found) > 10
    loose = [f"{c.__module__}.{c.__name__}" for c in found if not issubclass(c, ParameterSet)]
    assert not loose
