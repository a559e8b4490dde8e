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

A valve whose solenoids pass another air per duty than the valve file's (a bore or a
discharge coefficient 10-15 % off) leaves the pilot that share of every pulse wrong, and
at a hold the pilot sits in the relay's dead band where the chamber does not show it.
With ``flow_gain_spread`` > 0 a second filter, :class:`FlowGainLearner`, learns the two
gains (and the chamber's speed, so that a slower chamber does not read as a weaker
solenoid); the pilot model takes them once they are confidently off (``doc/mpc.md``
12.10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airbrake_ros.core.models.pilot_relay import CHARGE, EXHAUST, PilotStage, RelayChamberModel
from airbrake_ros.core.parameters import ParameterSet, param

__all__ = ["PilotKalmanParameters", "PilotEstimate", "PilotRelayEstimator", "FlowGainLearner"]

#: The resolution of the flow gains the filter's pilot model is switched to.
FLOW_GAIN_STEP = 0.02
#: The learnt flow gains stay within these factors of the valve file's.
FLOW_GAIN_LIMITS = (0.5, 2.0)
#: The flow-gain learner's chamber speeds (charge and exhaust, the lag against the
#: table's): started at 1 with this standard deviation, within these factors. A chamber
#: slower than the table would otherwise read as a pilot short of its model.
CHAMBER_SPEED_SPREAD = 0.5
#: A learnt flow gain is taken once it is this many of its standard deviations from 1.
GAIN_CONFIDENCE = 2.0
CHAMBER_SPEED_LIMITS = (0.5, 2.0)


def chamber_sensitivities(chamber: RelayChamberModel, pilot_bar: float, chamber_bar: float
                          ) -> tuple[float, float, float]:
    """(a, g, h): how one sample's chamber pressure depends on the chamber, the pilot and
    the drift at its start, p_b(k+1) ~ a p_b + g p_p + h d, with the relay in its band
    (first order, the lag of its mode; both ports closed: a = 1, g = 0, h = T)."""
    mode = chamber.mode(pilot_bar, chamber_bar)
    if mode in (CHARGE, EXHAUST):
        a = chamber.coefficients(chamber_bar, mode)[0]
        tau = chamber.time_constants(chamber_bar)[0 if mode == CHARGE else 1]
        return a, 1.0 - a, tau * (1.0 - a)
    return 1.0, 0.0, chamber.sample_time_s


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
    flow_gain_spread: float = param(
        0.0, "the solenoids' flow gains (air per duty: their orifices' C_d A against the "
        "valve file's, supply and exhaust apart) are learnt by a second filter whose state "
        "holds them too, started at 1 with this standard deviation (doc/mpc.md 12.10); 0: "
        "the valve file's gains", low=0.0, high=1.0)
    flow_gain_tolerance: float = param(
        0.05, "the filter's pilot model keeps a gain of 1 while the learnt one is within "
        "this share of it (the learner's wander on the valve of the file)", low=0.0,
        high=1.0)
    flow_gain_pilot_tolerance_bar: float = param(
        0.0, "with the solenoids closed the filter takes the learner's pilot when it is "
        "this far from its own, before the gains are taken (the learner's pilot is "
        "corrected by the chamber with the gains' uncertainty); 0: only once they are",
        low=0.0, high=10.0)
    flow_gain_walk: float = param(
        1e-7, "variance per sample of the change of each learnt flow gain", low=0.0,
        high=1.0)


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
        #: the flow gains (supply, exhaust) of the filter's pilot model
        self.flow_gains = (1.0, 1.0)
        spread = self.params.flow_gain_spread
        self.gain_learner = (FlowGainLearner(self, y, spread) if spread > 0.0 else None)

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
        if self.gain_learner is not None:
            self.flow_gains = self.gain_learner.correct(float(y_measured))
            learnt_pilot = float(self.gain_learner.x[0])
            tolerance = self.params.flow_gain_pilot_tolerance_bar
            resting = self.supply_opening < 1e-6 and self.exhaust_opening < 1e-6
            if self.flow_gains != (1.0, 1.0) or (tolerance > 0.0 and resting and abs(
                    learnt_pilot - self.pilot_bar) > tolerance):
                # the learner's pilot is the one consistent with the learnt gains (and,
                # with the solenoids closed and farther than the tolerance from the
                # filter's, with their uncertainty: a rest in the dead band the filter's
                # chamber model does not explain)
                self.pilot_bar = learnt_pilot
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
        stage = self.pilot.with_flow_gains(*self.flow_gains)
        if self.command_delay_s > 0.0:
            pp1, self.supply_opening, self.exhaust_opening = stage.advance_delayed(
                pp0, self.supply_opening, self.exhaust_opening, self._duties,
                (supply_duty, exhaust_duty), self.command_delay_s)
        else:
            pp1, self.supply_opening, self.exhaust_opening = stage.advance(
                pp0, self.supply_opening, self.exhaust_opening, supply_duty, exhaust_duty)
        previous, self._duties = self._duties, (supply_duty, exhaust_duty)
        if self.gain_learner is not None:
            self.gain_learner.predict(supply_duty, exhaust_duty)
        chamber = self.chamber
        a, g, h = chamber_sensitivities(chamber, pp0, pb0)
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


class FlowGainLearner:
    """The solenoids' flow gains, learnt (``doc/mpc.md`` 12.10).

    A second extended Kalman filter beside the estimator's, on the state
    :math:`(p_p, p_b, d, g_s, g_e, \\kappa_c, \\kappa_e)`: the pilot of a sample moves by
    :math:`g_s \\Delta` (:math:`g_e \\Delta` for :math:`\\Delta < 0`), :math:`\\Delta` the
    valve file's pilot stage's change for the duties; the chamber travels
    :math:`\\kappa_c` (:math:`\\kappa_e` while it vents) times the table's travel (a
    chamber of another volume: the fully open ports show it,
    and it keeps a slow chamber from reading as a weak solenoid). The gains are a slow
    random walk (``flow_gain_walk``) started at 1 with the variance
    ``flow_gain_spread``^2, the speeds at 1 with ``CHAMBER_SPEED_SPREAD``^2. The
    chamber shows the pilot while a relay port is in its band (the Jacobian of the
    estimator's time update, with the gains' columns :math:`\\Delta^+, \\Delta^-` in the
    pilot's row and the table's travel in the speed's), so every pulse the relay
    answers in its band tells the gain of the solenoid that made it. :meth:`correct`
    returns the gains the estimator's pilot model takes: 1 while the learnt gain is within
    ``flow_gain_tolerance`` of it or within ``GAIN_CONFIDENCE`` of its standard
    deviations (the filter exactly as before on the valve of the file), else the learnt
    one in steps of ``FLOW_GAIN_STEP``.
    """

    def __init__(self, estimator: "PilotRelayEstimator", y_measured: float, spread: float):
        self.estimator = estimator
        prm = estimator.params
        self.x = np.array([y_measured, y_measured, 0.0, 1.0, 1.0, 1.0, 1.0], dtype=float)
        c = prm.initial_covariance_bar2
        self.p = np.diag([c, c, c, spread * spread, spread * spread,
                          CHAMBER_SPEED_SPREAD ** 2, CHAMBER_SPEED_SPREAD ** 2])
        self.w = np.diag([prm.pilot_process_noise_bar2, prm.chamber_process_noise_bar2,
                          prm.drift_process_noise, prm.flow_gain_walk, prm.flow_gain_walk,
                          prm.flow_gain_walk, prm.flow_gain_walk])
        self.supply_opening = self.exhaust_opening = 0.0
        self._duties = (0.0, 0.0)

    @property
    def gains(self) -> tuple[float, float]:
        """The learnt (supply, exhaust) flow gains."""
        return float(self.x[3]), float(self.x[4])

    @property
    def chamber_speed(self) -> float:
        """The learnt chamber speed against the table's."""
        return float(self.x[5])

    @property
    def exhaust_speed(self) -> float:
        """The learnt chamber speed of the exhausts against the table's."""
        return float(self.x[6])

    def correct(self, y_measured: float) -> tuple[float, float]:
        """Measurement update; the gains for the estimator's pilot model."""
        p = self.p
        row = p[1]
        k = row / (row[1] + self.estimator.params.measurement_noise_bar2)
        x = self.x
        x += k * (y_measured - x[1])
        p -= np.multiply.outer(k, row)
        low, high = FLOW_GAIN_LIMITS
        x[3] = min(max(x[3], low), high)
        x[4] = min(max(x[4], low), high)
        x[5] = min(max(x[5], CHAMBER_SPEED_LIMITS[0]), CHAMBER_SPEED_LIMITS[1])
        x[6] = min(max(x[6], CHAMBER_SPEED_LIMITS[0]), CHAMBER_SPEED_LIMITS[1])
        tolerance = self.estimator.params.flow_gain_tolerance
        out = []
        for g, variance in ((float(x[3]), float(p[3, 3])), (float(x[4]), float(p[4, 4]))):
            # taken once it is beyond the tolerance and beyond GAIN_CONFIDENCE standard
            # deviations of its own uncertainty (the first charges' pulses do not switch
            # it yet)
            margin = max(tolerance, GAIN_CONFIDENCE * math.sqrt(max(variance, 0.0)))
            out.append(1.0 if abs(g - 1.0) <= margin
                       else round(round(g / FLOW_GAIN_STEP) * FLOW_GAIN_STEP, 6))
        return out[0], out[1]

    def predict(self, supply_duty: float, exhaust_duty: float) -> None:
        """Time update with the duties (the estimator's, with the learnt gains): the
        valve file's pilot stage from this filter's own pilot (the exhaust's flow
        depends on where the pilot is: the estimator's pilot, off by the gains' error,
        would bias them)."""
        est = self.estimator
        x = self.x
        pp0, pb0, d = float(x[0]), float(x[1]), float(x[2])
        gs, ge = float(x[3]), float(x[4])
        if est.command_delay_s > 0.0:
            pp_n, self.supply_opening, self.exhaust_opening = est.pilot.advance_delayed(
                pp0, self.supply_opening, self.exhaust_opening, self._duties,
                (supply_duty, exhaust_duty), est.command_delay_s)
        else:
            pp_n, self.supply_opening, self.exhaust_opening = est.pilot.advance(
                pp0, self.supply_opening, self.exhaust_opening, supply_duty, exhaust_duty)
        previous, self._duties = self._duties, (supply_duty, exhaust_duty)
        change = pp_n - pp0
        up, down = (change, 0.0) if change > 0.0 else (0.0, change)
        pp1 = min(max(pp0 + gs * up + ge * down, 0.0), est.pilot.supply_gauge_bar)
        chamber = est.chamber
        a, g, h = chamber_sensitivities(chamber, pp0, pb0)
        drift_step = d * chamber.sample_time_s
        travel = chamber.step(pb0, pp0, pp1, est.params.prediction_substeps, d) - pb0 - (
            drift_step)
        # the charge's and the exhaust's speed apart (their tables' errors differ)
        column = 5 if travel >= 0.0 else 6
        kappa = float(x[column])
        x[0], x[1] = pp1, pb0 + drift_step + kappa * travel
        # P <- F P F' + W, F the identity but for the pilot's and the chamber's rows
        p = self.p
        r0 = p[0] + up * p[3] + down * p[4]
        r1 = kappa * g * p[0] + (1.0 - kappa * (1.0 - a)) * p[1] + h * p[2] + travel * p[column]
        p[0], p[1] = r0, r1
        c0 = p[:, 0] + up * p[:, 3] + down * p[:, 4]
        c1 = kappa * g * p[:, 0] + (1.0 - kappa * (1.0 - a)) * p[:, 1] + h * p[:, 2] + (
            travel * p[:, column])
        p[:, 0], p[:, 1] = c0, c1
        p += self.w
        spread = est.params.command_delay_noise_s
        if spread > 0.0 and previous != self._duties:
            # the command's timing spread, as the estimator's (not a gain's error)
            p[0, 0] += est._timing_variance(pp0, previous, spread)
