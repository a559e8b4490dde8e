"""The Kalman estimator of the pilot-relay model: pilot, chamber and drift (section 4.2).

The paper's filter (Eq. 16-18) estimates the state of a linear second-order model whose
states have no physical meaning. On the pilot-relay model
(:mod:`airbrake_ros.core.models.pilot_relay`) the state is physical,

.. math::

    x = \\begin{bmatrix} p_p \\\\ p_b \\\\ d \\end{bmatrix}
    \\quad\\text{(pilot and chamber pressure, bar gauge; chamber drift, bar/s)},

d the drift the relay model does not explain, mostly the heat exchange of the gas with
the chamber wall (a fast charge heats the gas and the pressure sinks for seconds after
it, a release cools it), a random walk as the disturbance model of offset-free MPC. The
same two steps as Eq. 16-18 make an extended Kalman filter:

* time update: the pilot from the realised solenoid duties through the first-principles
  :class:`PilotStage` (its openings ``a_s, a_e`` follow the duties and are known exactly),
  the chamber through the relay-chamber lag :meth:`RelayChamberModel.step` plus the drift;
  the covariance as Eq. 18, :math:`P \\leftarrow F P F^T + W`,
  :math:`W = \\mathrm{diag}(w_p, w_b, w_d)`, with the Jacobian of the relay's mode at the
  start of the sample,

  .. math::

      F = \\begin{bmatrix} 1 & 0 & 0 \\\\ 1 - a & a & \\tau (1 - a) \\\\ 0 & 0 & 1
          \\end{bmatrix} \\ \\text{(a port in its band, } a = e^{-T/\\tau}),\\qquad
      F = \\begin{bmatrix} 1 & 0 & 0 \\\\ 0 & 1 & T \\\\ 0 & 0 & 1 \\end{bmatrix}
      \\ \\text{(closed or fully open: the chamber does not feel the pilot)};

  with a command delay d (the CAN path's sample-to-command latency, ``command_delay_s``)
  the previous sample's duties act for the first d of the sample and the new ones for
  the rest: the pilot's integration over the sample splits at d;
* measurement update with :math:`C = [0\\ 1\\ 0]`: the gain
  :math:`M = P C^T (V + C P C^T)^{-1}` of Eq. 17 (filtered form, as
  ``core.control.kalman``), :math:`\\hat x \\leftarrow \\hat x + M (y_m - \\hat p_b)`.

The pilot's process noise is small (the model is the plant's own physics), so the
chamber's innovation corrects the pilot only through their covariance, i.e. while a relay
port is in its proportional band.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airbrake_ros.core.models.pilot_relay import CHARGE, EXHAUST, PilotStage, RelayChamberModel
from airbrake_ros.core.parameters import ParameterSet, param

__all__ = ["PilotKalmanParameters", "PilotEstimate", "PilotRelayEstimator"]


@dataclass(frozen=True)
class PilotKalmanParameters(ParameterSet):
    """W, V and the initial covariance of the pilot-relay estimator (Eq. 7, 18)."""

    pilot_process_noise_bar2: float = param(
        1e-8, "w_p: variance per sample of what the pilot model does not predict",
        low=0.0, high=1.0)
    chamber_process_noise_bar2: float = param(
        1e-4, "w_b: the same for the chamber (relay model error)", low=0.0, low_open=True,
        high=1.0)
    drift_process_noise: float = param(
        1e-6, "w_d: variance per sample of the change of the drift d ((bar/s)^2)",
        low=0.0, high=100.0)
    measurement_noise_bar2: float = param(
        1e-4, "V: variance of the pressure sensor (bar^2)", low=0.0, low_open=True,
        high=1.0)
    initial_covariance_bar2: float = param(
        1e-6, "P(0) = this * I (the filter starts at rest: pilot = chamber = y_m, d = 0)",
        low=0.0, high=1.0)
    prediction_substeps: int = param(
        5, "sub-steps of the chamber's lag in the time update", low=1, high=100)
    command_delay_noise_s: float = param(
        0.0, "the spread (standard deviation) of the command delay about the one the "
        "model takes: a command that acts sigma_d earlier or later changes the pilot by "
        "sigma_d times the change of the pilot's rate it makes, added to w_p at every "
        "change of the duties; 0: the delay is exact (lockstep)", low=0.0, high=0.01)


@dataclass(frozen=True, slots=True)
class PilotEstimate:
    """The estimate at sample k after the measurement (bar gauge; openings 0..1)."""

    pilot_bar: float
    chamber_bar: float
    drift_bar_per_s: float
    supply_opening: float
    exhaust_opening: float
    predicted_chamber_bar: float   # before the measurement
    innovation_bar: float

    @property
    def state(self) -> tuple[float, float, float, float, float]:
        """What the estimator publishes: (p_p, p_b, d, a_s, a_e)."""
        return (self.pilot_bar, self.chamber_bar, self.drift_bar_per_s, self.supply_opening,
                self.exhaust_opening)

    @classmethod
    def from_state(cls, state) -> "PilotEstimate":
        """The estimate of a published state (:attr:`state`)."""
        pilot, chamber, drift, a_s, a_e = (float(v) for v in state)
        return cls(pilot, chamber, drift, a_s, a_e, chamber, 0.0)


class PilotRelayEstimator:
    """Extended Kalman filter of the pilot and the chamber pressure (module docstring)."""

    def __init__(self, pilot: PilotStage, chamber: RelayChamberModel,
                 params: PilotKalmanParameters | None = None, *,
                 command_delay_s: float = 0.0):
        self.pilot = pilot
        self.chamber = chamber
        self.params = params if params is not None else PilotKalmanParameters()
        pilot.delay_substeps(command_delay_s)   # ValueError beyond one sample
        #: d: a command acts from d after its sample (the previous one until then)
        self.command_delay_s = float(command_delay_s)
        # the lag's table of the time update, built now rather than in the first sample
        chamber.lag_table(self.params.prediction_substeps)
        self.reset(0.0)

    def reset(self, y_measured: float) -> None:
        """At rest at ``y_measured``: pilot = chamber, no drift, solenoids closed."""
        y = float(y_measured)
        self.pilot_bar = self.chamber_bar = y
        self.drift_bar_per_s = 0.0
        self.supply_opening = self.exhaust_opening = 0.0
        self._duties = (0.0, 0.0)   # the command acting at the sample (its first d)
        c = self.params.initial_covariance_bar2
        # P00, P01, P02, P11, P12, P22
        self._p = [c, 0.0, 0.0, c, 0.0, c]
        self.predicted_chamber_bar = y

    def correct(self, y_measured: float) -> PilotEstimate:
        """Measurement update with the chamber pressure ``y_measured`` (bar gauge)."""
        p00, p01, p02, p11, p12, p22 = self._p
        s = p11 + self.params.measurement_noise_bar2
        k0, k1, k2 = p01 / s, p11 / s, p12 / s
        e = float(y_measured) - self.chamber_bar
        self.predicted_chamber_bar = self.chamber_bar
        self.pilot_bar += k0 * e
        self.chamber_bar += k1 * e
        self.drift_bar_per_s += k2 * e
        # P - M C P, M = P C' / s, C P = row 1 of P
        self._p = [p00 - k0 * p01, p01 - k0 * p11, p02 - k0 * p12,
                   p11 - k1 * p11, p12 - k1 * p12, p22 - k2 * p12]
        return self.estimate(e)

    def estimate(self, innovation_bar: float = 0.0) -> PilotEstimate:
        return PilotEstimate(self.pilot_bar, self.chamber_bar, self.drift_bar_per_s,
                             self.supply_opening, self.exhaust_opening,
                             self.predicted_chamber_bar, innovation_bar)

    def predict(self, supply_duty: float, exhaust_duty: float) -> None:
        """Time update to the next sample with the duties the solenoids were given.

        With a command delay d the previous duties act for d of the sample and these for
        the rest (:meth:`PilotStage.advance_delayed`)."""
        pp0, pb0, d = self.pilot_bar, self.chamber_bar, self.drift_bar_per_s
        if self.command_delay_s > 0.0:
            pp1, self.supply_opening, self.exhaust_opening = self.pilot.advance_delayed(
                pp0, self.supply_opening, self.exhaust_opening, self._duties,
                (supply_duty, exhaust_duty), self.command_delay_s)
        else:
            pp1, self.supply_opening, self.exhaust_opening = self.pilot.advance(
                pp0, self.supply_opening, self.exhaust_opening, supply_duty, exhaust_duty)
        previous, self._duties = self._duties, (supply_duty, exhaust_duty)
        chamber = self.chamber
        mode = chamber.mode(pp0, pb0)
        if mode in (CHARGE, EXHAUST):
            a = chamber.coefficients(pb0, mode)[0]
            tau = chamber.time_constants(pb0)[0 if mode == CHARGE else 1]
            g, h = 1.0 - a, tau * (1.0 - a)
        else:
            a, g, h = 1.0, 0.0, chamber.sample_time_s
        self.chamber_bar = chamber.step(pb0, pp0, pp1, self.params.prediction_substeps, d)
        self.pilot_bar = pp1
        # P <- F P F' + W, F = [[1, 0, 0], [g, a, h], [0, 0, 1]]
        p00, p01, p02, p11, p12, p22 = self._p
        f10 = g * p00 + a * p01 + h * p02   # (F P)[1][0]
        f11 = g * p01 + a * p11 + h * p12
        f12 = g * p02 + a * p12 + h * p22
        prm = self.params
        w_p = prm.pilot_process_noise_bar2
        if prm.command_delay_noise_s > 0.0 and previous != self._duties:
            w_p += self._timing_variance(pp0, previous, prm.command_delay_noise_s)
        self._p = [p00 + w_p, f10, p02,
                   g * f10 + a * f11 + h * f12 + prm.chamber_process_noise_bar2, f12,
                   p22 + prm.drift_process_noise]

    def _timing_variance(self, pilot_bar: float, previous: tuple[float, float],
                         spread_s: float) -> float:
        """The variance of the pilot change a command makes when it acts ``spread_s``
        (one standard deviation) earlier or later than modelled: the jump of the
        pilot's rate (bar/s, the solenoids' capacities times the duty changes) times the
        spread, squared."""
        cs, ce = self.pilot.capacity(pilot_bar)
        ds, de = self._duties
        jump = (cs * (ds - previous[0]) - ce * (de - previous[1])) / self.pilot.sample_time_s
        return (jump * spread_s) ** 2

    @property
    def covariance(self) -> np.ndarray:
        """P (3 x 3) of (p_p, p_b, d)."""
        p00, p01, p02, p11, p12, p22 = self._p
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])
