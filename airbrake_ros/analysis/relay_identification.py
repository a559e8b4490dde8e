"""Identification of the relay-chamber table from the plant, and its parameter file.

The experiments of :mod:`airbrake_ros.core.ident.relay` run on the ROS-free plant (as
``analysis.identification`` validates its models on it): from rest at every starting
pressure of a grid, one PWM pulse on the supply or the exhaust solenoid moves the pilot by
``pulse_bar`` (its duty from the first-principles :class:`PilotStage`, whose pilot pressure
stands in for a sensor the bench does not have) and the chamber pressure is recorded at
the controllers' sample time for ``record_s``; a few larger pilot jumps drive the relay
into saturation for its bands. Every sample pair gives a local time constant, every rest
pressure a dead band; :func:`identify` condenses them into the table at the design
points, full precision, and :func:`write_parameter_file` writes it as the parameter file
the controllers load (``config/relay_chamber_identified.yaml``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from airbrake_ros.core.ident import relay
from airbrake_ros.core.models.pilot_relay import (
    PilotStage,
    RelayChamberModel,
    RelayChamberParameters,
    pilot_stage,
)
from airbrake_ros.core.physical_bound import steady_plant_at
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.system.atomic_file import write_text_atomically

#: Design points (bar gauge): dense where the chamber's compliance changes (push-rod
#: stroke from 0.148 to 0.492 bar on the default plant), up to 0.1 bar below supply.
DEFAULT_POINTS_BAR = (0.0, 0.07, 0.12, 0.14, 0.16, 0.18, 0.25, 0.33, 0.41, 0.46, 0.48, 0.49, 0.495,
                      0.5, 0.52, 0.6,
                      0.8, 1.0,
                      1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.3, 5.5, 5.7)

#: Section of the parameter file.
SECTION = "relay_chamber_model"


@dataclass
class RelayIdentification:
    """The identified table and what it was made of."""

    parameters: RelayChamberParameters
    charge_samples: list = field(default_factory=list)    # (pressure, tau)
    exhaust_samples: list = field(default_factory=list)
    charge_deadbands: list = field(default_factory=list)
    exhaust_deadbands: list = field(default_factory=list)
    charge_bands: list = field(default_factory=list)
    exhaust_bands: list = field(default_factory=list)


def pulse_response(plant: PlantParameters, stage: PilotStage, start_bar: float,
                   jump_bar: float, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(pilot, chamber) at the sample instants after a pilot jump of ``jump_bar`` from rest.

    The jump is made by full-duty samples and a last pulse of the duty the pilot stage
    gives for the remainder; the chamber is the plant's, the pilot the stage's model.
    """
    sim = steady_plant_at(plant, start_bar * PA_PER_BAR)
    steps = round(stage.sample_time_s / sim.dt_s)
    pilot, a_s, a_e = start_bar, 0.0, 0.0
    supply = jump_bar > 0.0
    remaining = abs(jump_bar)
    pilots, chambers = [pilot], [sim.chamber_pressure_gauge_pa / PA_PER_BAR]
    for _k in range(samples):
        duty = 0.0
        if remaining > 0.0:
            capacity = stage.capacity(pilot)[0 if supply else 1]
            if remaining >= capacity:
                duty = 1.0
            else:
                duty = stage.duty_for_increment(pilot, remaining if supply else -remaining)
        ds, de = (duty, 0.0) if supply else (0.0, duty)
        before = pilot
        pilot, a_s, a_e = stage.advance(pilot, a_s, a_e, ds, de)
        remaining = max(0.0, remaining - abs(pilot - before)) if duty else 0.0
        for _ in range(steps):
            sim.step(ds, de)
        pilots.append(pilot)
        chambers.append(sim.chamber_pressure_gauge_pa / PA_PER_BAR)
    return np.array(pilots), np.array(chambers)


def identify(plant: PlantParameters, *, points_bar: Sequence[float] = DEFAULT_POINTS_BAR,
             sample_time_s: float = 0.01, start_step_bar: float = 0.05,
             pulse_bar: float = 0.12, record_s: float = 0.6,
             band_jumps_bar: tuple[float, float] = (3.0, -2.0)) -> RelayIdentification:
    """The relay-chamber table of ``plant`` at ``points_bar`` (module docstring)."""
    stage = pilot_stage(plant, sample_time_s)
    top = plant.supply_pressure_gauge_pa / PA_PER_BAR
    n = round(record_s / sample_time_s)
    out = RelayIdentification(parameters=None)  # type: ignore[arg-type]
    starts = np.arange(0.0, top - 0.1, start_step_bar)
    responses = []
    for start in starts:
        for jump in (pulse_bar, -pulse_bar):
            if not 0.0 <= start + jump <= top:
                continue
            pilot, chamber = pulse_response(plant, stage, float(start), jump, n)
            responses.append((jump > 0.0, pilot, chamber))
            rest_gap = pilot[-1] - chamber[-1]
            (out.charge_deadbands if jump > 0 else out.exhaust_deadbands).append(
                abs(rest_gap))
    delta_c = float(np.median(out.charge_deadbands))
    delta_e = float(np.median(out.exhaust_deadbands))
    for charge, pilot, chamber in responses:
        offset = delta_c if charge else -delta_e
        (out.charge_samples if charge else out.exhaust_samples).extend(
            relay.local_time_constants(chamber, pilot, offset, sample_time_s))
    tau_c = relay.median_per_point(points_bar, out.charge_samples)
    tau_e = relay.median_per_point(points_bar, out.exhaust_samples)
    provisional = RelayChamberModel(RelayChamberParameters(
        design_points_bar=list(points_bar), charge_time_constants_s=tau_c,
        exhaust_time_constants_s=tau_e, charge_deadband_bar=delta_c,
        exhaust_deadband_bar=delta_e), sample_time_s)
    bands = {}
    for jump in band_jumps_bar:
        charge = jump > 0.0
        start = 1.0 if charge else min(top - 0.3, 4.0)
        pilot, chamber = pulse_response(plant, stage, start, jump, n)
        # saturated sample pairs: their band estimate tau |dp_b| / T is clearly below
        # the lead beyond the dead band (in the proportional band the two are equal);
        # saturated, the rate does not depend on the pilot, which may still be moving.
        # The creep of the rest (heat exchange) is left out by a floor on the lead.
        excess = (pilot - chamber - delta_c) if charge else (chamber - pilot - delta_e)
        tau = (lambda p: provisional.time_constants(p)[0]) if charge else (
            lambda p: provisional.time_constants(p)[1])
        floor = 0.5 * float(np.max(excess))
        values = []
        for k in range(len(chamber) - 1):
            lead = min(excess[k], excess[k + 1])
            if lead < floor:
                continue
            band = relay.saturated_bands(chamber[k:k + 2], tau, sample_time_s)[0]
            if band < 0.9 * lead:
                values.append(band)
        (out.charge_bands if charge else out.exhaust_bands).extend(values)
        bands[charge] = float(np.median(values))
    out.parameters = RelayChamberParameters(
        source=f"identified by analysis.relay_identification on the plant of supply "
               f"{top:g} bar: {len(responses)} pulses of {pulse_bar:g} bar from rest "
               f"every {start_step_bar:g} bar, T = {sample_time_s:g} s",
        design_points_bar=[float(v) for v in points_bar], charge_time_constants_s=tau_c,
        exhaust_time_constants_s=tau_e, charge_deadband_bar=delta_c,
        exhaust_deadband_bar=delta_e, charge_band_bar=bands[True],
        exhaust_band_bar=bands[False], identified_supply_gauge_bar=float(top))
    return out


def _flow_list(values: Sequence[float]) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def parameter_file_text(params: RelayChamberParameters) -> str:
    """The table as a ROS 2 parameter file (every float with ``repr``: exact)."""
    lines = [
        "# The relay-chamber table of the pilot-relay model (core/models/pilot_relay.py),",
        "# identified from this project's plant by analysis.relay_identification",
        "# (doc/mpc.md, section 11). Regenerate with",
        "#   python -m airbrake_ros.analysis.relay_identification config/plant.yaml OUT",
        f"{SECTION}:",
        "  ros__parameters:",
        f"    source: {yaml.safe_dump(params.source, default_style=chr(34), width=10000).strip()}",
        f"    design_points_bar: {_flow_list(params.design_points_bar)}",
        f"    charge_time_constants_s: {_flow_list(params.charge_time_constants_s)}",
        f"    exhaust_time_constants_s: {_flow_list(params.exhaust_time_constants_s)}",
        f"    charge_deadband_bar: {params.charge_deadband_bar!r}",
        f"    exhaust_deadband_bar: {params.exhaust_deadband_bar!r}",
        f"    charge_band_bar: {params.charge_band_bar!r}",
        f"    exhaust_band_bar: {params.exhaust_band_bar!r}",
        f"    identified_supply_gauge_bar: {params.identified_supply_gauge_bar!r}",
    ]
    return "\n".join(lines) + "\n"


def write_parameter_file(params: RelayChamberParameters, path: Path) -> Path:
    path = Path(path)
    write_text_atomically(path, parameter_file_text(params))
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m airbrake_ros.analysis.relay_identification PLANT_YAML OUT_YAML``."""
    import sys

    from airbrake_ros.core.parameters import load
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2:
        print(main.__doc__, file=sys.stderr)
        return 2
    plant = load(PlantParameters, [args[0]], "plant_sim")
    result = identify(plant)
    write_parameter_file(result.parameters, Path(args[1]))
    p = result.parameters
    for point, tc, te in zip(p.design_points_bar, p.charge_time_constants_s,
                             p.exhaust_time_constants_s):
        print(f"{point:5.2f} bar: tau_c {tc * 1e3:7.1f} ms, tau_e {te * 1e3:7.1f} ms")
    print(f"dead band {p.charge_deadband_bar:.4f} / {p.exhaust_deadband_bar:.4f} bar, band "
          f"{p.charge_band_bar:.3f} / {p.exhaust_band_bar:.3f} bar -> {args[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
