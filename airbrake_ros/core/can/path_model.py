"""The CAN path as the control loop sees it, for the offline twin (issue 11, section 4:
"with the latency of the CAN path as an option of the one simulator").

Through the CAN bench (``airbrake bench --bench can``, doc/can.md) three things separate
the loop from the lockstep twin, each a parameter of
:func:`airbrake_ros.core.closed_loop.simulate`:

* the command answering sample k reaches the valve tau_k after the sample, where the
  emulator applies it on its 1 ms integration grid: ``floor(tau_k / h)`` integration steps
  late (first in, first out). tau_k is drawn from a log-normal distribution with the
  measured median and 99th percentile of the sample-to-command latency,
  ``sigma = ln(p99 / median) / z_0.99``, the draws independent per sample and seeded;
* the pressure frames quantize the measurement (the DBC's resolution);
* the reference generator's own timer runs at an unknown phase to the valve's sample
  cycle: the reference is up to one period older than the sample (a fixed lag drawn
  uniformly per run from the same seed).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Callable

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param

#: The standard normal's 99th percentile.
_Z99 = 2.3263478740408408


@dataclass(frozen=True)
class CanPathModel(ParameterSet):
    median_latency_s: float = param(
        0.0021, "median sample-to-command latency of the CAN path (measured on the CAN "
        "bench, quiet machine: 2.1 ms)", low=0.0, high=0.1)
    p99_latency_s: float = param(
        0.0048, "its 99th percentile (measured: 4.8 ms)", low=0.0, high=0.5)
    pressure_resolution_pa: float = param(
        50.0, "quantization of the chamber pressure in the CAN status frame (DBC factor)",
        low=0.0, high=10000.0)
    reference_phase: bool = param(
        True, "the reference comes from a timer of its own at a random phase to the "
        "valve's samples (up to one control period old)")
    seed: int = param(1, "seed of the latency draws and of the reference phase",
                      low=0, high=2**31 - 1)

    def validate(self) -> None:
        if self.p99_latency_s < self.median_latency_s:
            raise ParameterError("p99_latency_s",
                                 f"must be >= median_latency_s={self.median_latency_s}")

    @property
    def sigma(self) -> float:
        """The log-normal's shape parameter (0: every command at the median)."""
        if self.median_latency_s <= 0.0 or self.p99_latency_s <= self.median_latency_s:
            return 0.0
        return math.log(self.p99_latency_s / self.median_latency_s) / _Z99

    def latencies_s(self, samples: int) -> list[float]:
        """``samples`` draws of the sample-to-command latency (seconds)."""
        rng = random.Random(self.seed)
        sigma, median = self.sigma, self.median_latency_s
        if median <= 0.0:
            return [0.0] * samples
        return [median * math.exp(sigma * rng.gauss(0.0, 1.0)) for _ in range(samples)]

    def delay_steps(self, samples: int, integration_step_s: float
                    ) -> Callable[[int], int]:
        """``command_delay_steps`` of :func:`simulate`: the integration steps by which the
        command of sample k is late (the last draw repeated past ``samples``)."""
        steps = [math.floor(tau / integration_step_s + 1e-9)
                 for tau in self.latencies_s(max(samples, 1))]
        return lambda k: steps[min(k, len(steps) - 1)]

    def reference_lag_s(self, control_period_s: float) -> float:
        """How much older than the sample the reference is, for the whole run."""
        if not self.reference_phase:
            return 0.0
        return random.Random(self.seed + 7919).uniform(0.0, control_period_s)

    def simulate_options(self, duration_s: float, control_period_s: float = 0.01,
                         integration_step_s: float = 0.001) -> dict:
        """The keyword arguments of :func:`simulate` for a run of ``duration_s``."""
        samples = int(round(duration_s / control_period_s)) + 1
        return {"command_delay_steps": self.delay_steps(samples, integration_step_s),
                "pressure_resolution_pa": self.pressure_resolution_pa,
                "reference_lag_s": self.reference_lag_s(control_period_s)}
