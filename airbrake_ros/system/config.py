"""Where the shipped parameter files are: the source tree's ``config/`` when running from
a checkout (editable install), else the package's share directory of a ROS install."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def config_dir() -> Path:
    source = Path(__file__).resolve().parents[2] / "config"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory("airbrake_ros")) / "config"


def path(name: str) -> Path:
    p = config_dir() / name
    if not p.is_file():
        raise FileNotFoundError(f"no parameter file {name} in {config_dir()}")
    return p


def scenario(name_or_path: str) -> Path:
    """A scenario by name (``config/scenarios/<name>.yaml``) or by file path."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") and candidate.is_file():
        return candidate.resolve()
    p = config_dir() / "scenarios" / f"{name_or_path}.yaml"
    if not p.is_file():
        known = sorted(q.stem for q in (config_dir() / "scenarios").glob("*.yaml"))
        raise FileNotFoundError(f"unknown scenario '{name_or_path}'; known: "
                                + ", ".join(known))
    return p
