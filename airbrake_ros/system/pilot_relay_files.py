"""The parameter files of the pilot-relay model: the valve's and the identified table.

``valve_model_path`` names a plant parameter file (section ``plant_sim``: the valve's
documented parameters, whose pilot stage the model integrates) and ``relay_model_path``
the relay-chamber table (section ``relay_chamber_model``, written by
``analysis.relay_identification``); each absolute, or a name in the package's config
directory, as ``lpv_model_path``.
"""

from __future__ import annotations

from pathlib import Path

from airbrake_ros.core.models.pilot_relay import RelayChamberParameters
from airbrake_ros.core.parameters import ParameterError, load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.system import config as config_files

#: Sections of the two files.
VALVE_SECTION = "plant_sim"
RELAY_SECTION = "relay_chamber_model"


def resolve(path: str) -> Path:
    """A path parameter as a file: absolute, or in the config directory."""
    p = Path(path)
    return p if p.is_absolute() else config_files.config_dir() / p


def _load(cls, path: str, section: str, parameter: str):
    file = resolve(path)
    if not file.is_file():
        raise ParameterError(parameter, f"no such file {file}")
    try:
        return load(cls, [file], section), file
    except ParameterError as exc:
        raise ParameterError(parameter, f"{file}: {exc}") from None
    except (OSError, ValueError) as exc:
        raise ParameterError(parameter, f"cannot load {file}: {exc}") from None


def load_pilot_relay(valve_model_path: str, relay_model_path: str
                     ) -> tuple[PlantParameters, RelayChamberParameters, Path, Path]:
    """(valve parameters, relay-chamber table, their files); a ParameterError names the
    parameter whose file is missing or wrong."""
    valve, valve_file = _load(PlantParameters, valve_model_path, VALVE_SECTION,
                              "valve_model_path")
    relay, relay_file = _load(RelayChamberParameters, relay_model_path, RELAY_SECTION,
                              "relay_model_path")
    return valve, relay, valve_file, relay_file
