"""The LPV model file: YAML text <-> :class:`~airbrake_ros.core.models.lpv.LpvModel`.

Files store every float with ``repr()`` (shortest exact round trip), never rounded: the
models are nearly integrating, and the printed digits of Table 1 already decide the sign
of their DC gains (see :mod:`airbrake_ros.core.models.lpv`). Format::

    lpv_model:
      source: "paper Table 1"
      sample_time_s: 0.01
      input: {name: u, unit: "1"}
      output: {name: chamber_pressure_deviation, unit: bar}
      operating_points:
        - operating_point_gauge_bar: 2.0    # or operating_point_gauge_pa (exactly one)
          theta1: 0.01497
          theta2: 0.01529
          theta3: -1.923
          theta4: 0.9226
      metadata: {}                          # optional, free-form

:func:`dump_lpv` / :func:`save_lpv` write it (atomically), :func:`parse_lpv` /
:func:`load_lpv` read it, :func:`load_model_parameter` reads the file a node's
``lpv_model_path`` parameter names (absolute, or in the package's config directory).
"""

from __future__ import annotations

import difflib
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from airbrake_ros.core.models.lpv import LpvModel
from airbrake_ros.core.models.second_order import THETA_NAMES, SecondOrderModel
from airbrake_ros.core.parameters import ParameterError, yaml_load_ros
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system import config as config_files
from airbrake_ros.system.atomic_file import write_text_atomically

#: Signal names and units every LPV file must declare (the core's conventions).
INPUT_SIGNAL = {"name": "u", "unit": "1"}
OUTPUT_SIGNAL = {"name": "chamber_pressure_deviation", "unit": "bar"}

_OPERATING_POINT_KEYS = ("operating_point_gauge_bar", "operating_point_gauge_pa")


class LpvFormatError(ValueError):
    """An LPV file is malformed; the message names the file and the key."""

    def __init__(self, origin: str, key: str, message: str):
        super().__init__(f"{origin}: key '{key}': {message}")
        self.origin = origin
        self.key = key


def _yaml_float(x: float) -> str:
    """repr(x) written so that any YAML 1.1 loader reads a float (exact round trip)."""
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    text = repr(float(x))
    if "e" in text and "." not in text:
        text = text.replace("e", ".0e", 1)
    return text


def _yaml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a YAML double-quoted scalar


def _plain(value: Any, key: str) -> Any:
    """Metadata converted to YAML-safe builtins (numpy scalars/arrays, tuples)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{key}.{k}") for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), key)
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        return _plain(value.item(), key)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"metadata key '{key}': cannot write a {type(value).__name__} "
                    "(use numbers, strings, booleans, lists and mappings)")


def _header_lines(header: str | None) -> list[str]:
    if not header:
        return []
    return [("# " + line).rstrip() for line in header.splitlines()]


def dump_lpv(model: LpvModel, header: str | None = None) -> str:
    """The YAML text of ``model`` (every float as ``repr``: loads back bit-exact).

    The operating point is written in bar (``operating_point_gauge_bar``) when the bar
    value converted back gives the stored Pa value exactly, otherwise in Pa
    (``operating_point_gauge_pa``). ``header`` becomes leading comment lines.
    """
    if not isinstance(model, LpvModel):
        raise TypeError(f"dump_lpv: expected an LpvModel, got {type(model).__name__}")
    lines = _header_lines(header)
    lines += [
        "lpv_model:",
        f"  source: {_yaml_str(model.source)}",
        f"  sample_time_s: {_yaml_float(model.sample_time_s)}",
        f"  input: {{name: {INPUT_SIGNAL['name']}, unit: {_yaml_str(INPUT_SIGNAL['unit'])}}}",
        f"  output: {{name: {OUTPUT_SIGNAL['name']}, unit: {OUTPUT_SIGNAL['unit']}}}",
        "  operating_points:",
    ]
    for m in model.models:
        p_pa = m.operating_point_gauge_pa
        p_bar = p_pa / PA_PER_BAR
        if p_bar * PA_PER_BAR == p_pa:
            lines.append(f"    - operating_point_gauge_bar: {_yaml_float(p_bar)}")
        else:
            lines.append(f"    - operating_point_gauge_pa: {_yaml_float(p_pa)}")
        for name in THETA_NAMES:
            lines.append(f"      {name}: {_yaml_float(getattr(m, name))}")
    meta = _plain(model.metadata, "metadata")
    if meta:
        text = yaml.safe_dump(meta, default_flow_style=False, sort_keys=False,
                              allow_unicode=True, width=1 << 30)
        lines.append("  metadata:")
        lines += ["    " + line for line in text.rstrip("\n").splitlines()]
    else:
        lines.append("  metadata: {}")
    return "\n".join(lines) + "\n"


def save_lpv(model: LpvModel, path, header: str | None = None) -> Path:
    """Write ``model`` to ``path`` atomically; returns the path.

    The text is produced first, then written to a temporary file in the same directory,
    flushed and fsync'ed, and moved over ``path`` with ``os.replace``: readers see the old
    file or the new one, never a part, and a failure at any stage leaves the previous
    file untouched and no temporary file behind. The new file keeps the mode of the file
    it replaces (0644 for a new one): :func:`~airbrake_ros.system.atomic_file.
    write_text_atomically`.
    """
    return write_text_atomically(path, dump_lpv(model, header=header))


def _check_keys(origin: str, key: str, mapping: Mapping, required: Sequence[str],
                optional: Sequence[str] = ()) -> None:
    known = list(required) + list(optional)
    for name in mapping:
        if name not in known:
            close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise LpvFormatError(origin, f"{key}.{name}" if key else str(name),
                                 f"unknown key{hint}; known keys: " + ", ".join(known))
    for name in required:
        if name not in mapping:
            raise LpvFormatError(origin, f"{key}.{name}" if key else name, "missing")


def _number(origin: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LpvFormatError(origin, key, f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise LpvFormatError(origin, key, f"must be finite, got {value!r}")
    return value


def _top_mapping(text: str, origin: str) -> Mapping:
    """The ``lpv_model`` mapping of the document, its keys checked."""
    try:
        doc = yaml_load_ros(text)  # reads 7.0e5 as ROS does
    except yaml.YAMLError as exc:
        raise LpvFormatError(origin, "lpv_model", f"not valid YAML: {exc}") from None
    if not isinstance(doc, Mapping):
        raise LpvFormatError(origin, "lpv_model", "missing (the file is not a mapping "
                             "with a top-level 'lpv_model' key)")
    _check_keys(origin, "", doc, ["lpv_model"])
    top = doc["lpv_model"]
    if not isinstance(top, Mapping):
        raise LpvFormatError(origin, "lpv_model", f"expected a mapping, got {top!r}")
    _check_keys(origin, "lpv_model", top,
                ["source", "sample_time_s", "input", "output", "operating_points"],
                ["metadata"])
    return top


def _check_signals(origin: str, top: Mapping) -> None:
    """``input`` and ``output`` name the core's signals in the core's units."""
    for name, expected in (("input", INPUT_SIGNAL), ("output", OUTPUT_SIGNAL)):
        key = f"lpv_model.{name}"
        signal = top[name]
        if not isinstance(signal, Mapping):
            raise LpvFormatError(origin, key, f"expected a mapping, got {signal!r}")
        _check_keys(origin, key, signal, ["name", "unit"])
        for sub in ("name", "unit"):
            if str(signal[sub]) != expected[sub]:
                raise LpvFormatError(
                    origin, f"{key}.{sub}", f"must be {expected[sub]!r}, got "
                    f"{signal[sub]!r} (the core's models map u (1) to the chamber "
                    "pressure deviation in bar)")


def _operating_point(origin: str, key: str, entry: Any, sample_time_s: float,
                     previous_pa: float | None) -> SecondOrderModel:
    """One entry of ``operating_points``, above the previous point ``previous_pa``."""
    if not isinstance(entry, Mapping):
        raise LpvFormatError(origin, key, f"expected a mapping, got {entry!r}")
    has_bar, has_pa = (name in entry for name in _OPERATING_POINT_KEYS)
    if has_bar == has_pa:
        raise LpvFormatError(origin, f"{key}.operating_point_gauge_bar",
                             "give exactly one of operating_point_gauge_bar and "
                             "operating_point_gauge_pa" + (", not both" if has_bar
                                                           else " (missing)"))
    op_key = _OPERATING_POINT_KEYS[0] if has_bar else _OPERATING_POINT_KEYS[1]
    _check_keys(origin, key, entry, [op_key, *THETA_NAMES])
    op = _number(origin, f"{key}.{op_key}", entry[op_key])
    p_pa = op * PA_PER_BAR if has_bar else op
    if previous_pa is not None and not p_pa > previous_pa:
        raise LpvFormatError(
            origin, f"{key}.{op_key}", "operating points must be strictly increasing: "
            f"{p_pa / PA_PER_BAR!r} bar after {previous_pa / PA_PER_BAR!r} bar")
    theta = [_number(origin, f"{key}.{name}", entry[name]) for name in THETA_NAMES]
    return SecondOrderModel(*theta, sample_time_s=sample_time_s,
                            operating_point_gauge_pa=p_pa)


def parse_lpv(text: str, origin: str = "<string>") -> LpvModel:
    """An :class:`LpvModel` from the YAML text of an LPV file (``origin`` names it in errors)."""
    top = _top_mapping(text, origin)
    source = top["source"]
    if not isinstance(source, str):
        raise LpvFormatError(origin, "lpv_model.source", f"expected a string, got {source!r}")
    ts = _number(origin, "lpv_model.sample_time_s", top["sample_time_s"])
    if ts <= 0.0:
        raise LpvFormatError(origin, "lpv_model.sample_time_s", f"must be > 0, got {ts!r}")
    _check_signals(origin, top)
    points = top["operating_points"]
    if not isinstance(points, list) or not points:
        raise LpvFormatError(origin, "lpv_model.operating_points",
                             f"expected a non-empty list, got {points!r}")
    models: list[SecondOrderModel] = []
    for i, entry in enumerate(points):
        previous = models[-1].operating_point_gauge_pa if models else None
        models.append(_operating_point(origin, f"lpv_model.operating_points[{i}]", entry,
                                       ts, previous))
    metadata = top.get("metadata")
    if metadata is None:
        metadata = {}
    if not isinstance(metadata, Mapping):
        raise LpvFormatError(origin, "lpv_model.metadata",
                             f"expected a mapping, got {metadata!r}")
    return LpvModel(tuple(models), source=source, metadata=metadata)


def load_lpv(path) -> LpvModel:
    """An :class:`LpvModel` from an LPV file (the paper's preset or an identified model).

    Raises :class:`LpvFormatError` (a ValueError) naming the file and the key for a
    missing or unknown key, a wrong type, a non-finite number or non-increasing points.
    """
    path = Path(path)
    with open(path, encoding="utf-8") as stream:
        text = stream.read()
    return parse_lpv(text, origin=str(path))


def load_paper_lpv() -> LpvModel:
    """The paper's Table 1 preset, ``config/lpv_paper.yaml``."""
    return load_lpv(config_files.path("lpv_paper.yaml"))


def resolve_model_path(path: str) -> Path:
    """An ``lpv_model_path`` parameter as a file: absolute, or in the config directory."""
    p = Path(path)
    return p if p.is_absolute() else config_files.config_dir() / p


def load_model_parameter(path: str, parameter: str = "lpv_model_path"
                         ) -> tuple[LpvModel, Path]:
    """(model, file) of the LPV file a parameter names (:func:`resolve_model_path`).

    Raises :class:`~airbrake_ros.core.parameters.ParameterError` naming ``parameter``
    when the file cannot be read or is not an LPV file.
    """
    file = resolve_model_path(path)
    try:
        return load_lpv(file), file
    except (OSError, ValueError) as exc:
        raise ParameterError(parameter, f"cannot load {file}: {exc}") from None
