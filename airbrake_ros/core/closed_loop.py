"""Offline closed loop of the bench, without ROS: the same arithmetic as the lockstep nodes.

At every control sample k (t_k = k T_s) the controller sees the chamber pressure and the
reference at t_k, its output u goes through the PWM rule (section 2.2) and the valve driver
to the solenoids, and the plant advances T_s in its own integration steps. The pressures
make the same round trip through absolute pascals as on the topics, and times the same
round trip through integer nanoseconds, so a lockstep run over DDS reproduces this loop
sample for sample (the integration tests check it).

With ``command_delay_steps`` it is also the loop of the CAN bench (``doc/can.md``): there
the emulator applies a command when its frame arrives, on its 1 ms integration grid, a
sample-to-command latency of tau ms after the sample it answers, i.e. floor(tau)
integration steps late -- possibly after later samples were taken, and never before the
command sent before it (the path is first in, first out). The pressure frames quantize
the measurement (``pressure_resolution_pa``) and the reference generator's own timer runs
at an arbitrary phase to the valve's sample cycle (``reference_lag_s``).

``controller`` is any callable ``(t_s, reference_gauge_pa, measured_gauge_pa) -> u``; with
``reference_preview_samples`` N > 0 it is called as ``(t_s, reference_gauge_pa,
measured_gauge_pa, preview)`` with the reference at the next N samples (the
``ReferencePreview`` of the reference generator, the same floats through the same
absolute pascals).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

from airbrake_ros.core.parameters import build
from airbrake_ros.core.plant import PlantParameters, ValvePlant
from airbrake_ros.core.pwm import duties_from_u
from airbrake_ros.core.reference import preview_times
from airbrake_ros.core.valve_driver import ValveCommand, ValveDriver, ValveDriverParameters

Controller = Callable[[float, float, float], float]


@dataclass
class LoopRecord:
    """Samples of a closed-loop run; pressures gauge in Pa (y as measured)."""

    t_s: np.ndarray
    reference_pa: np.ndarray
    pressure_pa: np.ndarray
    u: np.ndarray


def simulate(plant_params: PlantParameters, controller: Controller,
             reference: Callable[[float], float], duration_s: float, *,
             control_period_s: float = 0.01, integration_step_s: float = 0.001,
             pwm_deadband: float = 0.1, initial_gauge_pa: float = 0.0,
             measurement_noise_std_pa: float = 0.0, seed: int = 1,
             command_delay_steps: Callable[[int], int] | None = None,
             pressure_resolution_pa: float = 0.0, reference_lag_s: float = 0.0,
             reference_preview_samples: int = 0) -> LoopRecord:
    """Run the loop for ``duration_s``; ``reference(t_s)`` gives the gauge reference.

    ``measurement_noise_std_pa``: white noise on the measured pressure (``seed``);
    ``pressure_resolution_pa``: its quantization, after the noise (the CAN frames' 50 Pa);
    ``command_delay_steps(k)``: how many integration steps late the command of sample k
    reaches the valve driver (None: at once, as in lockstep), first in, first out;
    ``reference_lag_s``: the reference the controller uses is this much older than the
    sample (not before t = 0); ``reference_preview_samples``: give the controller the
    reference preview of that many samples (from the same, possibly older, instant).
    """
    atm = plant_params.atmospheric_pressure_pa
    plant = ValvePlant(plant_params, dt_s=integration_step_s)
    plant.reset(chamber_pressure_pa=atm + initial_gauge_pa)
    driver = ValveDriver(build(ValveDriverParameters, {}))
    steps = round(control_period_s / integration_step_s)
    n = int(round(duration_s / control_period_s)) + 1
    rng = np.random.default_rng(seed)
    t_out, r_out, y_out, u_out = (np.empty(n) for _ in range(4))
    pending: deque = deque()   # (integration step from which it applies, command)
    last_apply = 0
    for k in range(n):
        t_ns = round(plant.time_s * 1e9)
        t = t_ns * 1e-9
        measured_abs = plant.chamber_pressure_pa
        if measurement_noise_std_pa:
            measured_abs += rng.normal(0.0, measurement_noise_std_pa)
        if pressure_resolution_pa > 0:
            measured_abs = round(measured_abs / pressure_resolution_pa) * pressure_resolution_pa
        y = measured_abs - atm
        t_ref = max(0.0, t - reference_lag_s)
        r = (reference(t_ref) + atm) - atm
        if reference_preview_samples > 0:
            preview = tuple((reference(tp) + atm) - atm for tp in preview_times(
                t_ref, control_period_s, reference_preview_samples))
            u = controller(t, r, y, preview)
        else:
            u = controller(t, r, y)
        t_out[k], r_out[k], y_out[k], u_out[k] = t, r, y, u
        if k == n - 1:
            break
        delay = 0 if command_delay_steps is None else max(int(command_delay_steps(k)), 0)
        last_apply = max(k * steps + delay, last_apply)
        supply, exhaust = duties_from_u(u, pwm_deadband)
        pending.append((last_apply, ValveCommand(u=u, supply_duty=supply,
                                                 exhaust_duty=exhaust, sequence=k + 1)))
        for step in range(k * steps, (k + 1) * steps):
            while pending and pending[0][0] <= step:
                driver.submit(pending.popleft()[1], plant.time_s)
            s, e, _mode = driver.output(plant.time_s, plant.chamber_pressure_gauge_pa,
                                        plant_params.supply_pressure_gauge_pa,
                                        plant.pilot_pressure_gauge_pa)
            plant.step(s, e)
    return LoopRecord(t_s=t_out, reference_pa=r_out, pressure_pa=y_out, u=u_out)
