"""The baseline PID controller: the paper's Eq. 1 and the aids a bench engineer gives it.

Eq. 1 of the paper, at sample k with sample time :math:`T_s`:

.. math::

    u(k) = K_p e(k) + K_I \\sum_{i=0}^{k} e(i) T_s + K_D \\frac{e(k) - e(k-1)}{T_s}

with :math:`e = r - y` in bar (the unit the valve's local controller works in) and u the
dimensionless valve command that the PWM rule of section 2.2 turns into solenoid duties
(|u| <= 0.1 closes both solenoids).

What the valve does with u (``doc/plant_model.md``): the supply or exhaust solenoid fills
or vents a small pilot chamber, and the relay stage makes the brake chamber follow the
pilot's pressure, some 70 ms behind. So u sets the *rate* of the pilot pressure, and a hold
needs both solenoids closed: the static map from a reference pressure to the command that
holds it is 0, and feed-forward means the reference's *derivative* divided by the pilot's
fill (or vent) rate per unit duty, :math:`G(p)` (:class:`PilotFillModel`): filling is
choked and constant up to about 2.6 bar and falls to 0 towards supply; venting is
proportional to the absolute pilot pressure, five times slower at 0.5 bar than filling.
The smallest pulse the PWM rule allows (duty just above 0.1 for one sample) moves the
pilot by 0.01 s x 0.1 x G: 0.094 bar when filling below 2.6 bar, 0.02-0.08 bar venting.

The aids, each switched off by its parameter's default (the defaults are Eq. 1 literally,
apart from the output clamp, which the valve's command range imposes):

* **output clamp and anti-windup**: u is clamped to ``[u_min, u_max]``; the sum is not
  extended at a sample where the output is saturated and the error would drive it
  further into saturation (conditional integration), nor while |e| is larger than
  ``integral_band_bar`` (integral separation), nor while the hold logic rests, so a long
  charge does not wind the integral up and overshoot on arrival. This matters on this
  valve: inside the PWM dead band the loop is open, and a wound-up integral becomes a
  lasting offset.
* **derivative filter** (``derivative_filter_time_constant_s``): a first-order filter on
  the derivative term.
* **pilot fill feed-forward** (``feedforward_gain``): :math:`u_{ff} = \\dot r_p / G(r_p)`,
  the duty that moves the pilot, and so the chamber, with the pilot target
  :math:`r_p = r + T_{lead} \\dot r_f` (the reference, led by ``feedforward_lead_s`` times
  its derivative through a lag of ``feedforward_lead_filter_s``, which makes up the
  chamber's lag behind the pilot on ramps and sines and over-fills the pilot briefly on a
  step). The feed-forward keeps a ledger of the pilot pressure change it still owes:
  what the command range or the PWM dead band does not deliver in one sample is carried
  to the next (the feed-forward's own anti-windup), so a step gets its whole pilot charge
  at full duty at once and a ramp slower than the dead band's 9 bar/s gets pulses just
  above the dead band at the right mean rate. A remainder smaller than half the smallest
  pulse is left, so the pilot lands within half a pulse of its target and the solenoids
  then rest. Given the samples' times (the node gives them), a sample that comes late
  (real time on a loaded machine) is accounted at its real length: the command before it
  lasted longer and delivered more.
* **hold logic** (``hold_band_bar``, ``hold_release_band_bar``, ``hold_settle_s``): at a
  constant reference the feedback rests (u = 0 from it, both solenoids closed, the
  integral frozen) once the feed-forward has paid its due and |e| is within the band or
  the reference has been constant for the settle time. An error beyond the release band
  then either hands back to the feedback (no settle time) or, a settle time after the rest
  began or after the last trim, *trims* the pilot by the error through the feed-forward's
  ledger: one pulse sized by the fill rate, since the chamber follows the pilot (a trim
  is rounded against half the smallest pulse in its own direction).

Aids measured and left out (``doc/pid_tuning.md``): scheduling the feedback's gain on
:math:`G(y)`, adding part of the dead band to the feedback's output, and a reference model
for the feedback (two-degree-of-freedom) all made the suite's score worse, with and
without the feed-forward.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.plant import critical_pressure_ratio, orifice_mass_flow
from airbrake_ros.core.pwm import DEFAULT_DEADBAND
from airbrake_ros.core.units import PA_PER_BAR, STANDARD_ATMOSPHERE_PA
from airbrake_ros.core.valve_driver import ValveDriverParameters

#: Feed-forward remainders below this share of the smallest pulse are left undelivered.
HALF_PULSE = 0.5
#: A pulse "just above the dead band": the PWM rule opens for |u| strictly above it.
PULSE_MARGIN = 1.0e-6
#: A sample this share of a sample time early or late is accounted at its real length.
LATE_SAMPLE_SHARE = 0.25
#: The longest a command is applied: the valve driver's command timeout.
LONGEST_COMMAND_S = ValveDriverParameters().command_timeout_s


@dataclass(frozen=True)
class PidParameters(ParameterSet):
    """Gains in the units of Eq. 1 with the error in bar, and the aids (all off by default)."""

    kp_per_bar: float = param(2.5, "proportional gain K_p, command per bar of error",
                              low=0.0)
    ki_per_bar_s: float = param(0.0, "integral gain K_I, command per bar second", low=0.0)
    kd_s_per_bar: float = param(0.0, "derivative gain K_D, command second per bar", low=0.0)
    sample_time_s: float = param(0.01, "sample time T_s of Eq. 1", low=0.0, low_open=True,
                                 high=1.0)
    u_min: float = param(-1.0, "lower output clamp (valve command)", low=-1.0, high=0.0)
    u_max: float = param(1.0, "upper output clamp (valve command)", low=0.0, high=1.0)
    derivative_filter_time_constant_s: float = param(
        0.0, "first-order filter on the derivative term; 0 = Eq. 1 literally", low=0.0,
        high=1.0)
    integral_band_bar: float = param(
        1.0e9, "integrate only while |e| is below this (integral separation); "
        "very large = Eq. 1 literally", low=0.0, low_open=True)
    feedforward_gain: float = param(
        0.0, "pilot fill feed-forward: share of the reference's change fed to the pilot "
        "at the pilot fill rate; 1 = the whole change, 0 = off (Eq. 1)", low=0.0, high=2.0)
    supply_pressure_gauge_bar: float = param(
        5.8, "supply pressure the pilot fill rate is computed for (the bench's setting)",
        low=0.0, low_open=True, high=20.0)
    pilot_rate_constant_per_s: float = param(
        13.8, "pilot pressure rate at full duty in choked flow per bar of upstream "
        "absolute pressure (a full-duty fill from vent over the absolute supply pressure)",
        low=0.0, low_open=True, high=1000.0)
    feedforward_lead_s: float = param(
        0.0, "while the reference rises, the pilot target leads it by this times its "
        "derivative, so the chamber's lag behind the pilot is made up; 0 = no lead",
        low=0.0, high=1.0)
    feedforward_vent_lead_s: float = param(
        0.0, "the same lead while the reference falls (the relay's exhaust follows the "
        "pilot faster than its inlet); 0 = no lead", low=0.0, high=1.0)
    feedforward_lead_filter_s: float = param(
        0.02, "time constant of the lag the lead's derivative is taken through (a step "
        "becomes a decaying pulse of the pilot target)", low=0.0, low_open=True, high=1.0)
    hold_band_bar: float = param(
        0.0, "at a constant reference the feedback rests (u = 0, integral frozen) once "
        "|e| is below this; 0 = no hold logic", low=0.0, high=1.0)
    hold_release_band_bar: float = param(
        0.0, "a resting feedback resumes when |e| exceeds this (at least hold_band_bar)",
        low=0.0, high=1.0)
    hold_settle_s: float = param(
        0.0, "a rest this long with |e| beyond the release band trims the pilot by the "
        "error (one pulse sized by the pilot fill rate), then waits again; 0 = no trims: "
        "the feedback resumes", low=0.0, high=5.0)

    def validate(self) -> None:
        if self.u_min >= self.u_max:
            raise ParameterError("u_min", f"must be below u_max={self.u_max}")
        if self.hold_band_bar > 0.0 and self.hold_release_band_bar < self.hold_band_bar:
            raise ParameterError("hold_release_band_bar",
                                 f"must be at least hold_band_bar={self.hold_band_bar}")


class PilotFillModel:
    """G(p): how fast one unit of duty moves the pilot pressure, filling or venting.

    The solenoid orifice's isentropic flow (:func:`airbrake_ros.core.plant.orifice_mass_flow`)
    into the isothermal pilot chamber: filling from the supply p_s at pilot pressure p,
    :math:`c\\, p_s\\, \\psi(p / p_s)`; venting to the atmosphere,
    :math:`c\\, p\\, \\psi(p_{atm} / p)` (absolute pressures), with :math:`\\psi` the flow
    relative to choked flow and c ``pilot_rate_constant_per_s``. Rates in bar/s per unit
    duty, never below ``floor_share`` of the choked fill rate (a vented pilot has none).
    """

    def __init__(self, params: PidParameters, atmospheric_pressure_pa: float,
                 floor_share: float = 1.0e-3):
        self.atmosphere_bar = atmospheric_pressure_pa / PA_PER_BAR
        self.supply_bar = self.atmosphere_bar + params.supply_pressure_gauge_bar
        self.constant_per_s = params.pilot_rate_constant_per_s
        self.choked_fill_rate = self.constant_per_s * self.supply_bar
        self._floor = floor_share * self.choked_fill_rate

    @staticmethod
    @functools.cache
    def _flow_table(points: int = 512) -> tuple[list[float], list[float]]:
        """psi at evenly spaced pressure ratios from the critical one to 1 (1 .. 0)."""
        critical = critical_pressure_ratio()
        ratios = [critical + (1.0 - critical) * i / points for i in range(points + 1)]
        choked = orifice_mass_flow(1.0, 1.0, 1.0, 0.0, 1.0)
        return ratios, [orifice_mass_flow(1.0, 1.0, 1.0, r, 1.0) / choked for r in ratios]

    @classmethod
    def relative_flow(cls, upstream_bar: float, downstream_bar: float) -> float:
        """psi: the orifice's flow relative to choked flow from the same upstream pressure
        (linear between the table's ratios)."""
        ratios, psi = cls._flow_table()
        r = downstream_bar / upstream_bar
        if r <= ratios[0]:
            return 1.0
        if r >= 1.0:
            return 0.0
        i = min(int((r - ratios[0]) / (ratios[1] - ratios[0])), len(ratios) - 2)
        w = (r - ratios[i]) / (ratios[i + 1] - ratios[i])
        return psi[i] + w * (psi[i + 1] - psi[i])

    def rate(self, pilot_gauge_bar: float, direction: float) -> float:
        """bar/s per unit duty at that pilot pressure, filling (direction > 0) or venting."""
        p = min(max(self.atmosphere_bar + pilot_gauge_bar, self.atmosphere_bar),
                self.supply_bar)
        if direction > 0.0:
            g = self.choked_fill_rate * self.relative_flow(self.supply_bar, p)
        else:
            g = self.constant_per_s * p * self.relative_flow(p, self.atmosphere_bar)
        return max(g, self._floor)

    def change(self, pilot_gauge_bar: float, duty: float, duration_s: float,
               substeps: int = 5) -> float:
        """The pilot pressure change (bar) of ``duty`` (signed: > 0 fills, < 0 vents) held
        for ``duration_s`` from ``pilot_gauge_bar``, in ``substeps`` Euler steps (the
        vent rate falls with the pressure within one sample)."""
        h = duration_s / substeps
        top = self.supply_bar - self.atmosphere_bar
        p = pilot_gauge_bar
        for _ in range(substeps):
            p = min(max(p + duty * self.rate(p, duty) * h, 0.0), top)
        return p - pilot_gauge_bar


@dataclass(frozen=True)
class PidOutput:
    """One step of the controller: the clamped command and its parts."""

    u: float
    u_unclamped: float
    proportional: float
    integral: float
    derivative: float
    saturated: bool
    feedforward: float = 0.0
    resting: bool = False


class PidController:
    """Discrete PID of Eq. 1 with the aids; ``make_step(measured, reference)`` gives one
    command.

    The measured value comes first, as for every controller of ``core.control``.
    ``pwm_deadband`` and ``atmospheric_pressure_pa`` are those of the loop the PID runs in
    (the node's control-loop settings); the feed-forward and the hold trims need them.
    """

    def __init__(self, params: PidParameters, *, pwm_deadband: float = DEFAULT_DEADBAND,
                 atmospheric_pressure_pa: float = STANDARD_ATMOSPHERE_PA):
        self.pwm_deadband = pwm_deadband
        self.atmospheric_pressure_pa = atmospheric_pressure_pa
        self.params = params
        self.reset()

    @property
    def params(self) -> PidParameters:
        return self._params

    @params.setter
    def params(self, params: PidParameters) -> None:
        """New gains keep the controller's state: a gain change must not bump."""
        self._params = params
        self._pilot = PilotFillModel(params, self.atmospheric_pressure_pa)

    @property
    def owed_bar(self) -> float:
        """The pilot pressure change the feed-forward still owes (bar)."""
        return self._owed_bar

    def reset(self) -> None:
        self._error_sum_bar_s = 0.0
        self._previous_error_bar: float | None = None
        self._derivative_state = 0.0
        self._previous_reference_bar: float | None = None
        self._owed_bar = 0.0          # pilot pressure change the feed-forward still owes
        self._delivering = 0.0        # the feed-forward's share of the last command
        self._interval_s = self.params.sample_time_s  # how long a command is applied
        self._previous_t_s: float | None = None
        self._pilot_target_bar = 0.0  # the pilot pressure the feed-forward aims at
        self._reference_rate_bar_per_s = 0.0  # the reference's derivative through a lag
        self._resting = False
        self._trimming = False        # the owed charge is a hold trim
        self._rested_s = 0.0          # time since the rest began or the pilot was trimmed
        self._constant_s = 0.0        # time the reference has been constant

    # ------------------------------------------------------------------ the parts

    def _owe_reference_change(self, measurement_bar: float, reference_bar: float) -> None:
        """The feed-forward's share of this sample's change of the pilot target, owed to
        the pilot. The target is the reference plus the lead (``feedforward_lead_s``
        times the reference's derivative through a lag of ``feedforward_lead_filter_s``);
        the first sample owes the way from the measured pressure."""
        p = self.params
        if p.feedforward_gain == 0.0:
            self._pilot_target_bar = reference_bar   # where a hold trim starts from
            return
        if self._previous_reference_bar is None:
            self._pilot_target_bar = measurement_bar
        target = reference_bar
        if self._previous_reference_bar is not None and (
                p.feedforward_lead_s > 0.0 or p.feedforward_vent_lead_s > 0.0):
            a = math.exp(-p.sample_time_s / p.feedforward_lead_filter_s)
            change = (reference_bar - self._previous_reference_bar) / p.sample_time_s
            self._reference_rate_bar_per_s = (a * self._reference_rate_bar_per_s
                                              + (1.0 - a) * change)
            rate = self._reference_rate_bar_per_s
            target += (p.feedforward_lead_s if rate > 0.0 else p.feedforward_vent_lead_s) * rate
        self._owed_bar += p.feedforward_gain * (target - self._pilot_target_bar)
        self._pilot_target_bar = target

    def _pilot_estimate_bar(self) -> float:
        """Where the feed-forward's ledger puts the pilot: its target less what is owed."""
        return self._pilot_target_bar - self._owed_bar

    def _feedforward(self, reference_bar: float) -> float:
        """The command that pays what is owed to the pilot (0 when nothing is)."""
        if self._owed_bar == 0.0:
            return 0.0
        direction = math.copysign(1.0, self._owed_bar)
        if direction < 0.0 and reference_bar <= 0.0:
            return -1.0   # venting to atmosphere never ends: the exhaust stays open
        # a trim rounds in its own direction; otherwise a remainder is rounded against
        # the larger of the two smallest pulses, so rounding up never calls for a pulse back
        if abs(self._owed_bar) < self._half_pulse_bar(direction if self._trimming else 0.0):
            self._trimming = False
            return 0.0
        rate = self._pilot.rate(self._pilot_estimate_bar(), direction)
        wanted = abs(self._owed_bar) / (rate * self._interval_s)
        return direction * min(max(wanted, self.pwm_deadband + PULSE_MARGIN), 1.0)

    def _record_delivery(self, feedforward: float, u: float) -> None:
        """The feed-forward's share of what the valve delivers of this command (signed
        duty; 0 inside the dead band or when the feedback turned the command around)."""
        if feedforward == 0.0 or abs(u) <= self.pwm_deadband or u * feedforward <= 0.0:
            self._delivering = 0.0
        else:
            self._delivering = math.copysign(min(abs(feedforward), abs(u)), feedforward)

    def _credit_feedforward(self, t_s: float | None) -> None:
        """Debit the owed charge by what the last command delivered of the feed-forward's
        share, over the time it was applied: one sample time, or, when ``t_s`` says the
        sample came more than a quarter of a sample early or late (real time, a loaded
        machine), the time since the last sample, at most the valve driver's command
        timeout (after which the driver no longer applies it). The next command is sized
        for as long as this one lasted (at least a sample time)."""
        ts = self.params.sample_time_s
        duration = ts
        if t_s is not None and self._previous_t_s is not None:
            elapsed = t_s - self._previous_t_s
            if abs(elapsed - ts) > LATE_SAMPLE_SHARE * ts:
                duration = min(max(elapsed, 0.0), LONGEST_COMMAND_S)
        self._previous_t_s = t_s
        self._interval_s = max(duration, ts)   # the next command is expected to last this
        if self._delivering != 0.0:
            self._owed_bar -= self._pilot.change(self._pilot_estimate_bar(),
                                                 self._delivering, duration)
            self._delivering = 0.0

    def _update_rest(self, error: float, reference_bar: float) -> bool:
        """Hold logic: whether the feedback rests this sample.

        A rest begins at a constant reference once the feed-forward has paid its due and
        either |e| is within ``hold_band_bar`` or the reference has been constant for
        ``hold_settle_s``. While resting, an error beyond ``hold_release_band_bar`` either
        ends the rest (no trims, ``hold_settle_s`` = 0) or, ``hold_settle_s`` after the rest
        began or the last trim, trims the pilot by the error (owed to the feed-forward's
        ledger: the chamber follows the pilot). A change of the reference ends the rest.
        """
        p = self.params
        if p.hold_band_bar == 0.0:
            return False
        if reference_bar != self._previous_reference_bar:
            self._resting, self._trimming, self._constant_s = False, False, 0.0
            return False
        self._constant_s += p.sample_time_s
        if not self._resting:
            settled = p.hold_settle_s > 0.0 and self._constant_s >= p.hold_settle_s
            self._resting = ((abs(error) < p.hold_band_bar or settled)
                             and abs(self._owed_bar) < self._half_pulse_bar())
            self._rested_s = 0.0
        elif abs(error) <= p.hold_release_band_bar:
            self._rested_s += p.sample_time_s
        elif p.hold_settle_s == 0.0:
            self._resting = False          # no trims: the feedback takes over again
        elif self._rested_s >= p.hold_settle_s:
            self._owed_bar += error        # move the pilot, and so the chamber, by e
            self._trimming = True
            self._rested_s = 0.0
        else:
            self._rested_s += p.sample_time_s
        return self._resting

    def _half_pulse_bar(self, direction: float = 0.0) -> float:
        """Half the pilot change of the smallest pulse filling (direction > 0), venting
        (< 0) or, for 0, whichever of the two is larger."""
        pilot = self._pilot_estimate_bar()
        rate = (self._pilot.rate(pilot, direction) if direction else
                max(self._pilot.rate(pilot, 1.0), self._pilot.rate(pilot, -1.0)))
        return HALF_PULSE * self.pwm_deadband * rate * self.params.sample_time_s

    def _derivative(self, error: float) -> float:
        p = self.params
        previous = error if self._previous_error_bar is None else self._previous_error_bar
        raw = p.kd_s_per_bar * (error - previous) / p.sample_time_s
        if p.derivative_filter_time_constant_s == 0.0:
            return raw
        a = math.exp(-p.sample_time_s / p.derivative_filter_time_constant_s)
        self._derivative_state = a * self._derivative_state + (1.0 - a) * raw
        return self._derivative_state

    # ------------------------------------------------------------------ one sample

    def step(self, measurement_bar: float, reference_bar: float,
             t_s: float | None = None) -> PidOutput:
        """One sample; ``t_s``, the sample's time, lets the feed-forward account for a
        late sample (without it every sample is taken to last the sample time)."""
        if not (math.isfinite(reference_bar) and math.isfinite(measurement_bar)):
            raise ValueError(
                f"PID inputs must be finite: measurement={measurement_bar!r}, "
                f"reference={reference_bar!r}")
        p = self.params
        self._credit_feedforward(t_s)
        self._owe_reference_change(measurement_bar, reference_bar)
        error = reference_bar - measurement_bar
        resting = self._update_rest(error, reference_bar)
        feedforward = self._feedforward(reference_bar)
        derivative = self._derivative(error)
        proportional = p.kp_per_bar * error
        candidate_sum = self._error_sum_bar_s + error * p.sample_time_s
        u_candidate = feedforward + proportional + p.ki_per_bar_s * candidate_sum + derivative
        winding_up = ((u_candidate > p.u_max and error > 0.0)
                      or (u_candidate < p.u_min and error < 0.0)
                      or abs(error) > p.integral_band_bar or resting)
        if not winding_up:
            self._error_sum_bar_s = candidate_sum
        integral = p.ki_per_bar_s * self._error_sum_bar_s
        feedback = 0.0 if resting else proportional + integral + derivative
        u_unclamped = feedforward + feedback
        u = min(max(u_unclamped, p.u_min), p.u_max)
        self._record_delivery(feedforward, u)
        self._previous_error_bar = error
        self._previous_reference_bar = reference_bar
        return PidOutput(u=u, u_unclamped=u_unclamped, proportional=proportional,
                         integral=integral, derivative=derivative,
                         saturated=u != u_unclamped, feedforward=feedforward,
                         resting=resting)

    def make_step(self, measurement_bar: float, reference_bar: float,
                  t_s: float | None = None) -> float:
        """do-mpc style: the command for this sample."""
        return self.step(measurement_bar, reference_bar, t_s).u
