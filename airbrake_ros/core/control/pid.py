"""The paper's baseline PID controller (Eq. 1) with anti-windup and an output clamp.

Eq. 1 of the paper, at sample k with sample time :math:`T_s`:

.. math::

    u(k) = K_p e(k) + K_I \\sum_{i=0}^{k} e(i) T_s + K_D \\frac{e(k) - e(k-1)}{T_s}

with :math:`e = r - y` in bar (the unit the valve's local controller works in) and u the
dimensionless valve command that the PWM rule of section 2.2 turns into solenoid duties.

Two additions make it a fair bench baseline, both inactive in the linear range:

* the output is clamped to ``[u_min, u_max]`` (the valve command range);
* anti-windup by conditional integration: the sum is not extended at a sample where the
  output is saturated and the error would drive it further into saturation, nor (with
  ``integral_band_bar`` finite, "integral separation") while the error is larger than
  that band, so a long charge does not wind the integral up and overshoot on arrival.
  This matters on this valve: the PWM rule's dead band (|u| <= 0.1 closes both
  solenoids) turns a wound-up integral into a lasting offset that only unwinds at the
  rate K_I e.

An optional first-order filter on the derivative term (``derivative_filter_time_constant_s``
> 0) is available; 0 reproduces Eq. 1 literally.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param


@dataclass(frozen=True)
class PidParameters(ParameterSet):
    """Gains in the units of Eq. 1 with the error in bar."""

    kp_per_bar: float = param(2.5, "proportional gain K_p, command per bar of error",
                              low=0.0)
    ki_per_bar_s: float = param(0.0, "integral gain K_I, command per bar second", low=0.0)
    kd_s_per_bar: float = param(0.0, "derivative gain K_D, command second per bar", low=0.0)
    sample_time_s: float = param(0.01, "sample time T_s of Eq. 1", low=0.0, low_open=True,
                                 high=1.0)
    u_min: float = param(-1.0, "lower output clamp (valve command)", low=-1.0, high=0.0)
    u_max: float = param(1.0, "upper output clamp (valve command)", low=0.0, high=1.0)
    derivative_filter_time_constant_s: float = param(
        0.0, "first-order filter on the derivative term; 0 = Eq. 1 literally", low=0.0)
    integral_band_bar: float = param(
        1.0e9, "integrate only while |e| is below this (integral separation); "
        "very large = Eq. 1 literally", low=0.0, low_open=True)

    def validate(self) -> None:
        if self.u_min >= self.u_max:
            raise ParameterError("u_min", f"must be below u_max={self.u_max}")


@dataclass(frozen=True)
class PidOutput:
    """One step of the controller: the clamped command and its parts."""

    u: float
    u_unclamped: float
    proportional: float
    integral: float
    derivative: float
    saturated: bool


class PidController:
    """Discrete PID of Eq. 1; ``make_step(measured, reference)`` gives one command.

    The measured value comes first, as for every controller of ``core.control``.
    """

    def __init__(self, params: PidParameters):
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._error_sum_bar_s = 0.0
        self._previous_error_bar: float | None = None
        self._derivative_state = 0.0

    def step(self, measurement_bar: float, reference_bar: float) -> PidOutput:
        if not (math.isfinite(reference_bar) and math.isfinite(measurement_bar)):
            raise ValueError(
                f"PID inputs must be finite: measurement={measurement_bar!r}, "
                f"reference={reference_bar!r}")
        p = self.params
        ts = p.sample_time_s
        error = reference_bar - measurement_bar
        previous = error if self._previous_error_bar is None else self._previous_error_bar
        derivative_raw = p.kd_s_per_bar * (error - previous) / ts
        if p.derivative_filter_time_constant_s > 0.0:
            a = math.exp(-ts / p.derivative_filter_time_constant_s)
            self._derivative_state = a * self._derivative_state + (1.0 - a) * derivative_raw
            derivative = self._derivative_state
        else:
            derivative = derivative_raw
        proportional = p.kp_per_bar * error
        candidate_sum = self._error_sum_bar_s + error * ts
        u_candidate = proportional + p.ki_per_bar_s * candidate_sum + derivative
        winding_up = ((u_candidate > p.u_max and error > 0.0)
                      or (u_candidate < p.u_min and error < 0.0)
                      or abs(error) > p.integral_band_bar)
        if not winding_up:
            self._error_sum_bar_s = candidate_sum
        integral = p.ki_per_bar_s * self._error_sum_bar_s
        u_unclamped = proportional + integral + derivative
        u = min(max(u_unclamped, p.u_min), p.u_max)
        self._previous_error_bar = error
        return PidOutput(u=u, u_unclamped=u_unclamped, proportional=proportional,
                         integral=integral, derivative=derivative,
                         saturated=u != u_unclamped)

    def make_step(self, measurement_bar: float, reference_bar: float) -> float:
        """do-mpc style: the command for this sample."""
        return self.step(measurement_bar, reference_bar).u
