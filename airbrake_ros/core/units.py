"""Pressure units, defined once: bar, pascal, gauge and absolute.

Topics carry absolute pascals (``sensor_msgs/FluidPressure``); the models of the paper
work in bar of gauge pressure (chamber pressure above the atmosphere); parameters carry
their unit in their name (``_pa`` absolute or ``_gauge_pa``).
"""

from __future__ import annotations

from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterSet, param

#: Pascal per bar.
PA_PER_BAR = 1.0e5

#: Standard atmosphere (ISO 2533), the default of ``atmospheric_pressure_pa``.
STANDARD_ATMOSPHERE_PA = 101_325.0


@dataclass(frozen=True)
class AtmosphereParameters(ParameterSet):
    """The ambient pressure, the one declaration of ``atmospheric_pressure_pa``.

    Every parameter set that needs it derives from this class (the plant, the control
    loop, the reference generator, the CAN bridge), so each node declares it with the same
    range and description under the same name.
    """

    atmospheric_pressure_pa: float = param(
        STANDARD_ATMOSPHERE_PA, "ambient absolute pressure: where the valve exhausts to and "
        "the zero of every gauge pressure (topics carry absolute pressures)", low=5.0e4,
        high=1.2e5)


def bar_to_pa(p_bar: float) -> float:
    """Pressure in bar -> Pa (both gauge or both absolute)."""
    return p_bar * PA_PER_BAR


def pa_to_bar(p_pa: float) -> float:
    """Pressure in Pa -> bar (both gauge or both absolute)."""
    return p_pa / PA_PER_BAR


def gauge_to_absolute_pa(gauge_pa: float, atmospheric_pressure_pa: float) -> float:
    return gauge_pa + atmospheric_pressure_pa


def absolute_to_gauge_pa(absolute_pa: float, atmospheric_pressure_pa: float) -> float:
    return absolute_pa - atmospheric_pressure_pa
