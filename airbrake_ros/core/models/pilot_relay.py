"""The pilot-relay model of the valve, the model the default gain-scheduled MPC predicts with.

The paper's controllers (section 4) predict with single-input second-order models from
the valve command to the chamber pressure (Eq. 3, Eq. 5), identified around 2, 3 and
4 bar. This model keeps the structure of the valve instead (``doc/plant_model.md``)::

    command u --PWM rule (sec. 2.2)--> duties --solenoid lag--> openings
        --orifice flows--> pilot pressure p_p   (an integrator: both solenoids closed
                                                 freeze it)
        --relay: dead band, proportional band, saturation--> chamber pressure p_b

Two parts, each where it is best known:

* :class:`PilotStage`, from first principles: the solenoid lags, the orifice law and the
  isothermal pilot chamber of the plant (``doc/plant_model.md`` 3.2-3.4) with the valve's
  documented parameters (``config/plant.yaml``), integrated exactly as
  :class:`~airbrake_ros.core.plant.ValvePlant` integrates them (its steps 1 and 2 of
  section 5). On the nominal plant the model's pilot pressure is the plant's to rounding.
* :class:`RelayChamberModel`, identified from the plant (``analysis.relay_identification``):
  from the pilot pressure to the chamber pressure a first-order lag

  .. math::

      \\dot p_b = \\frac{1}{\\tau_c(p_b)} \\min(p_p - p_b - \\delta_c, B_c)
          \\quad (p_p - p_b > \\delta_c),\\qquad
      \\dot p_b = \\frac{1}{\\tau_e(p_b)} \\max(p_p - p_b + \\delta_e, -B_e)
          \\quad (p_p - p_b < -\\delta_e),

  and :math:`\\dot p_b = 0` in the relay's dead band: separate charge and exhaust time
  constants, tabulated at design points from the vented chamber to near supply and
  interpolated linearly in the chamber pressure (the gain schedule), the dead band
  :math:`\\delta` and the lead :math:`B` at which the relay's inlet (exhaust) is fully
  open. So a hold is "pilot at the right pressure, both solenoids closed": the chamber
  stops :math:`\\delta` short of the pilot and stays there with no solenoid moving.

Pressures are gauge, in bar, as the controllers' references and measurements.
"""

from __future__ import annotations

import bisect
import copy
import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Sequence

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.plant import PlantParameters, flow_law
from airbrake_ros.core.pwm import DEFAULT_DEADBAND
from airbrake_ros.core.units import PA_PER_BAR

__all__ = ["PilotStage", "pilot_stage", "RelayChamberParameters", "RelayChamberModel",
           "CHARGE", "EXHAUST", "CLOSED", "CHARGE_FULL", "EXHAUST_FULL"]

#: Relay modes: inlet in its proportional band, exhaust in its band, both closed (the
#: dead band), inlet fully open, exhaust fully open (the lead beyond the band).
CHARGE, EXHAUST, CLOSED, CHARGE_FULL, EXHAUST_FULL = 1, -1, 0, 2, -2

#: Grid of the pilot stage's tables: points from atmosphere to supply.
_GRID_POINTS = 61
#: Duties of the pulse tables, from the PWM dead band to full duty.
_DUTY_POINTS = 10
#: Spacing of the relay-chamber lag's coefficient tables (bar).
_LAG_GRID_BAR = 0.001
#: The rest pressure of a drifting chamber counts its drift over this long (s): about a
#: hold of the scenarios (0.6-1.5 s), long after the relay's own lag.
REST_DRIFT_S = 1.0
#: Grid of the chamber's travel through the schedule over one sub-step of the lag
#: (:meth:`RelayChamberModel.saturated_time_constants`), bar.
_TRAVEL_GRID_BAR = 1e-4


class PilotStage:
    """The pilot chamber of the valve from first principles (one sample = ``T``).

    ``advance`` is the plant's own integration of the solenoid lags and the pilot mass
    balance; the tables built at construction serve the MPC:

    * ``capacity(p)``: the pilot increment of one sample at full duty with the solenoid
      already open, charge and exhaust (bar per sample, both >= 0), and its slope;
    * ``pulse_increment(p, duty, supply)``: the whole pilot change one sample of ``duty``
      from rest makes, the tail of the closing solenoid included (bar);
    * ``duty_for_increment(p, w)``: its inverse, the duty whose pulse moves the pilot by
      ``w`` (the PWM rule's minimum duty at least);
    * the sample-level solenoid lag: of a pulse's pilot change the fraction
      ``1 - carry`` comes in its own sample, the rest over the next ones, decaying by
      ``carry_decay`` per sample (``carry = (tau/T)(1 - exp(-T/tau))``,
      ``carry_decay = exp(-T/tau)``, tau the supply solenoid's time constant).

    Pressures are gauge bar.
    """

    def __init__(self, plant: PlantParameters, sample_time_s: float = 0.01,
                 integration_step_s: float = 0.001, pwm_deadband: float = DEFAULT_DEADBAND):
        p = plant
        self.plant = plant
        self.sample_time_s = float(sample_time_s)
        self.pwm_deadband = float(pwm_deadband)
        #: the smallest duty the PWM rule passes (it closes both solenoids at the threshold)
        self.minimum_duty = self.pwm_deadband + 1e-6
        steps = round(self.sample_time_s / integration_step_s)
        if steps < 1 or abs(steps * integration_step_s - self.sample_time_s) > 1e-12:
            raise ValueError(f"sample time {sample_time_s!r} is not a multiple of the "
                             f"integration step {integration_step_s!r}")
        self._n = steps * p.integration_substeps
        self._h = integration_step_s / p.integration_substeps
        self._flow = flow_law(p)
        self._atm = p.atmospheric_pressure_pa
        self._ps = p.supply_pressure_pa
        self.supply_gauge_bar = p.supply_pressure_gauge_pa / PA_PER_BAR
        self._ts, self._tamb = p.supply_temperature_k, p.ambient_temperature_k
        self._kpil = p.gas_constant_j_per_kg_k * p.ambient_temperature_k / p.pilot_volume_m3
        self._cda_s = p.supply_solenoid_discharge_coefficient * p.supply_solenoid_area_m2
        self._cda_e = p.exhaust_solenoid_discharge_coefficient * p.exhaust_solenoid_area_m2
        h = self._h
        self._dec_s = math.exp(-h / p.supply_solenoid_time_constant_s)
        self._dec_e = math.exp(-h / p.exhaust_solenoid_time_constant_s)
        self._avg_s = p.supply_solenoid_time_constant_s / h * (1.0 - self._dec_s)
        self._avg_e = p.exhaust_solenoid_time_constant_s / h * (1.0 - self._dec_e)
        tau, big_t = p.supply_solenoid_time_constant_s, self.sample_time_s
        self.carry_decay = math.exp(-big_t / tau)
        self.carry = tau / big_t * (1.0 - self.carry_decay)
        self._build_tables()

    # ------------------------------------------------------------------ integration
    def advance(self, pilot_gauge_bar: float, supply_opening: float, exhaust_opening: float,
                supply_duty: float, exhaust_duty: float) -> tuple[float, float, float]:
        """(pilot, supply opening, exhaust opening) one sample later, for these duties.

        The plant's steps 1 and 2 (``doc/plant_model.md`` section 5): exact exponential
        solenoid lags whose mean opening drives the flow, linearly-implicit Euler of the
        pilot mass balance, on the plant's integration sub-steps.
        """
        return self._integrate(pilot_gauge_bar, supply_opening, exhaust_opening,
                               supply_duty, exhaust_duty, self._n)

    def delay_substeps(self, delay_s: float) -> int:
        """The integration sub-steps of the plant in ``delay_s`` (0 <= delay_s <= T):
        how long a command is late, on the grid the plant applies commands on."""
        delay = float(delay_s)
        if not 0.0 <= delay <= self.sample_time_s + 1e-12:
            raise ValueError(f"command delay {delay_s!r} s is not within one sample "
                             f"(0 to {self.sample_time_s} s)")
        return min(round(delay / self._h), self._n)

    def advance_for(self, pilot_gauge_bar: float, supply_opening: float,
                    exhaust_opening: float, supply_duty: float, exhaust_duty: float,
                    duration_s: float) -> tuple[float, float, float]:
        """:meth:`advance` over ``duration_s`` (up to one sample) instead of a sample."""
        return self._integrate(pilot_gauge_bar, supply_opening, exhaust_opening,
                               supply_duty, exhaust_duty, self.delay_substeps(duration_s))

    def advance_delayed(self, pilot_gauge_bar: float, supply_opening: float,
                        exhaust_opening: float, previous_duties: tuple[float, float],
                        duties: tuple[float, float], delay_s: float
                        ) -> tuple[float, float, float]:
        """One sample whose command reaches the valve ``delay_s`` after the sample (the
        CAN path's sample-to-command latency): the previous command's duties act for the
        delay d, the new ones for T - d. The integration over the sample splits at d; with
        d = 0 this is :meth:`advance`."""
        n = self.delay_substeps(delay_s)
        pp, a_s, a_e = self._integrate(pilot_gauge_bar, supply_opening, exhaust_opening,
                                       previous_duties[0], previous_duties[1], n)
        return self._integrate(pp, a_s, a_e, duties[0], duties[1], self._n - n)

    def _integrate(self, pilot_gauge_bar: float, a_s: float, a_e: float, ds: float,
                   de: float, substeps: int) -> tuple[float, float, float]:
        """``substeps`` integration sub-steps of the plant at constant duties."""
        pp = pilot_gauge_bar * PA_PER_BAR + self._atm
        if substeps <= 0 or (ds == 0.0 and de == 0.0 and a_s < 1e-12 and a_e < 1e-12):
            return pilot_gauge_bar, a_s, a_e
        flow, h, k = self._flow, self._h, self._kpil
        ps, ts, tamb, atm = self._ps, self._ts, self._tamb, self._atm
        cs_max, ce_max = self._cda_s, self._cda_e
        dec_s, dec_e, avg_s, avg_e = self._dec_s, self._dec_e, self._avg_s, self._avg_e
        for _ in range(substeps):
            cda_s = cs_max * (ds + (a_s - ds) * avg_s)
            cda_e = ce_max * (de + (a_e - de) * avg_e)
            a_s = ds + (a_s - ds) * dec_s
            a_e = de + (a_e - de) * dec_e
            if cda_s > 0.0 or cda_e > 0.0:
                qs, _, dqs = flow(cda_s, ps, ts, pp, tamb)
                qx, dqx, _ = flow(cda_e, pp, tamb, atm, tamb)
                pp += h * k * (qs - qx) / (1.0 - h * k * (dqs - dqx))
        return (pp - atm) / PA_PER_BAR, a_s, a_e

    # ---------------------------------------------------------------------- tables
    def _build_tables(self) -> None:
        top = self.supply_gauge_bar
        self._grid_step = top / (_GRID_POINTS - 1)
        grid = [i * self._grid_step for i in range(_GRID_POINTS)]
        self._cap_s = [self.advance(p, 1.0, 0.0, 1.0, 0.0)[0] - p for p in grid]
        self._cap_e = [p - self.advance(p, 0.0, 1.0, 0.0, 1.0)[0] for p in grid]
        lo = self.minimum_duty
        self.pulse_duties = [lo + (1.0 - lo) * j / (_DUTY_POINTS - 1)
                             for j in range(_DUTY_POINTS)]
        self._pulse_s = [[self._pulse(p, d, True) for d in self.pulse_duties] for p in grid]
        self._pulse_e = [[self._pulse(p, d, False) for d in self.pulse_duties] for p in grid]

    def _pulse(self, pilot: float, duty: float, supply: bool) -> float:
        ds, de = (duty, 0.0) if supply else (0.0, duty)
        p, a_s, a_e = self.advance(pilot, 0.0, 0.0, ds, de)
        for _ in range(3):  # the closing solenoid's tail: exp(-30 ms / 3 ms) is left
            p, a_s, a_e = self.advance(p, a_s, a_e, 0.0, 0.0)
        return abs(p - pilot)

    def _cell(self, pilot: float) -> tuple[int, float]:
        x = pilot / self._grid_step
        if x <= 0.0:
            return 0, 0.0
        i = int(x)
        if i >= _GRID_POINTS - 1:
            return _GRID_POINTS - 2, 1.0
        return i, x - i

    def capacity(self, pilot_gauge_bar: float) -> tuple[float, float]:
        """Pilot increment (bar) of one sample at full duty: (charge, exhaust), >= 0."""
        i, f = self._cell(pilot_gauge_bar)
        cs, ce = self._cap_s, self._cap_e
        return cs[i] + f * (cs[i + 1] - cs[i]), ce[i] + f * (ce[i + 1] - ce[i])

    def capacity_with_slope(self, pilot_gauge_bar: float
                            ) -> tuple[float, float, float, float]:
        """:meth:`capacity` and :meth:`capacity_slope` from one table look-up:
        (charge, exhaust, d charge / d pilot, d exhaust / d pilot)."""
        i, f = self._cell(pilot_gauge_bar)
        cs, ce = self._cap_s, self._cap_e
        g = self._grid_step
        return (cs[i] + f * (cs[i + 1] - cs[i]), ce[i] + f * (ce[i + 1] - ce[i]),
                (cs[i + 1] - cs[i]) / g, (ce[i + 1] - ce[i]) / g)

    def capacity_table(self) -> tuple[float, int, list[float], list[float]]:
        """(1/spacing, cells, charge, exhaust) of :meth:`capacity`, for hot loops."""
        return 1.0 / self._grid_step, _GRID_POINTS - 1, self._cap_s, self._cap_e

    def capacity_slope(self, pilot_gauge_bar: float) -> tuple[float, float]:
        """d capacity / d pilot (1/sample... bar per bar) of charge and exhaust."""
        i, _f = self._cell(pilot_gauge_bar)
        g = self._grid_step
        return ((self._cap_s[i + 1] - self._cap_s[i]) / g,
                (self._cap_e[i + 1] - self._cap_e[i]) / g)

    def _pulse_row(self, pilot: float, supply: bool) -> list[float]:
        i, f = self._cell(pilot)
        tab = self._pulse_s if supply else self._pulse_e
        a, b = tab[i], tab[i + 1]
        return [x + f * (y - x) for x, y in zip(a, b)]

    def minimum_pulse(self, pilot_gauge_bar: float) -> tuple[float, float]:
        """The smallest pilot change one sample can make: the pulse at the PWM rule's
        minimum duty, (charge, exhaust), bar."""
        i, f = self._cell(pilot_gauge_bar)
        s, e = self._pulse_s, self._pulse_e
        return (s[i][0] + f * (s[i + 1][0] - s[i][0]), e[i][0] + f * (e[i + 1][0] - e[i][0]))

    def pulse_increment(self, pilot_gauge_bar: float, duty: float, supply: bool) -> float:
        """The whole pilot change (bar, >= 0) of one sample of ``duty`` from rest."""
        row = self._pulse_row(pilot_gauge_bar, supply)
        return _interp(duty, self.pulse_duties, row)

    def duty_for_increment(self, pilot_gauge_bar: float, increment_bar: float) -> float:
        """The duty (deadband < duty <= 1) whose one-sample pulse moves the pilot by
        ``increment_bar`` (> 0: supply solenoid, < 0: exhaust); 1 beyond one sample's
        reach, the minimum duty below the smallest pulse."""
        row = self._pulse_row(pilot_gauge_bar, increment_bar > 0.0)
        return _interp(abs(increment_bar), row, self.pulse_duties)

    def with_flow_gains(self, supply_gain: float, exhaust_gain: float) -> "PilotStage":
        """A copy of this stage whose solenoids pass ``supply_gain`` (``exhaust_gain``)
        times the air of the valve file's: their orifices' C_d A scaled (another bore, a
        rounder edge: ``doc/mpc.md`` 12.10). :meth:`advance` integrates the scaled
        orifices exactly; the tables (capacity, pulses) are this stage's scaled by the
        gains, the first order of the orifice law in C_d A (a pulse's pilot change is
        short against the pressure differences that drive it), in microseconds instead
        of the 0.2 s of a new stage. Copies are kept per pair of gains."""
        key = (float(supply_gain), float(exhaust_gain))
        if key == (1.0, 1.0):
            return self
        scaled = self.__dict__.setdefault("_flow_gain_copies", {})
        out = scaled.get(key)
        if out is None:
            if len(scaled) >= 64:
                scaled.clear()
            gs, ge = key
            out = copy.copy(self)
            out._flow_gain_copies = {}
            out._cda_s, out._cda_e = self._cda_s * gs, self._cda_e * ge
            out._cap_s = [v * gs for v in self._cap_s]
            out._cap_e = [v * ge for v in self._cap_e]
            out._pulse_s = [[v * gs for v in row] for row in self._pulse_s]
            out._pulse_e = [[v * ge for v in row] for row in self._pulse_e]
            out.flow_gains = key
            scaled[key] = out
        return out

    #: the solenoids' flow gains against the valve file's (:meth:`with_flow_gains`)
    flow_gains = (1.0, 1.0)

    def carry_state(self, pilot_gauge_bar: float, supply_opening: float,
                    exhaust_opening: float) -> float:
        """The solenoid openings in bar per sample (the MPC's lag state ``s``): an opening
        a is a ``a * capacity`` pilot increment per sample still acting."""
        cs, ce = self.capacity(pilot_gauge_bar)
        return cs * supply_opening - ce * exhaust_opening


def _interp(x: float, xs: Sequence[float], ys: Sequence[float]) -> float:
    """Linear interpolation on increasing ``xs``, clamped at the ends."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, x) - 1
    x0, x1 = xs[i], xs[i + 1]
    return ys[i] + (x - x0) / (x1 - x0) * (ys[i + 1] - ys[i])


@functools.lru_cache(maxsize=16)
def pilot_stage(plant: PlantParameters, sample_time_s: float = 0.01,
                pwm_deadband: float = DEFAULT_DEADBAND) -> PilotStage:
    """A (shared, cached) :class:`PilotStage` of ``plant``: building its tables takes
    ~0.2 s, and every controller of one plant can share them (the stage is immutable)."""
    return PilotStage(plant, sample_time_s, pwm_deadband=pwm_deadband)


# ---------------------------------------------------------------- relay and chamber

@dataclass(frozen=True)
class RelayChamberParameters(ParameterSet):
    """The identified relay-chamber table (``config/relay_chamber_identified.yaml``)."""

    source: str = param("", "how the table was obtained")
    design_points_bar: list = param(
        [0.0, 1.0], "chamber pressures (bar gauge) of the design points, increasing")
    charge_time_constants_s: list = param(
        [0.06, 0.06], "tau_c per design point: chamber lag behind the pilot while the "
        "relay inlet is in its proportional band")
    exhaust_time_constants_s: list = param(
        [0.02, 0.02], "tau_e per design point: the same for the relay exhaust")
    charge_deadband_bar: float = param(
        0.02, "delta_c: the chamber stops this far below the pilot on a charge", low=0.0,
        high=1.0)
    exhaust_deadband_bar: float = param(
        0.02, "delta_e: the chamber stops this far above the pilot on an exhaust",
        low=0.0, high=1.0)
    charge_band_bar: float = param(
        1.4, "B_c: pilot lead beyond the dead band at which the inlet is fully open",
        low=0.0, low_open=True, high=20.0)
    exhaust_band_bar: float = param(
        0.45, "B_e: the same for the exhaust", low=0.0, low_open=True, high=20.0)
    identified_supply_gauge_bar: float = param(
        0.0, "the supply pressure the table was identified at; at another supply the "
        "charge time constants scale by the relay inlet's orifice flow "
        "(:meth:`at_supply`); 0: unknown, the table as it is at any supply", low=0.0,
        high=20.0)
    travel_matched_lag: bool = param(
        True, "a fully open port's step over a sub-step is the chamber's travel through "
        "the schedule over the sub-step (a sub-step that crosses the end of the push "
        "rod's stroke is that much faster); false: the time constant at the sub-step's "
        "start for the whole sub-step")

    def validate(self) -> None:
        n = len(self.design_points_bar)
        if n < 2:
            raise ParameterError("design_points_bar", "needs at least two design points")
        pts = [float(v) for v in self.design_points_bar]
        if any(b <= a for a, b in zip(pts, pts[1:])):
            raise ParameterError("design_points_bar", "must be strictly increasing")
        for name in ("charge_time_constants_s", "exhaust_time_constants_s"):
            values = getattr(self, name)
            if len(values) != n:
                raise ParameterError(name, f"needs {n} values, one per design point")
            if not all(0.0 < float(v) < 100.0 for v in values):
                raise ParameterError(name, "every time constant must be in (0, 100) s")

    def at_supply(self, valve: PlantParameters, supply_gauge_bar: float
                  ) -> "RelayChamberParameters":
        """The table at the supply pressure ``supply_gauge_bar`` (the measured one).

        The relay's inlet passes the supply's air into the chamber through an orifice:
        at each design point the charge flow, for the same opening, is the orifice law
        (``doc/plant_model.md`` 3.3, the valve's gas) from the supply to the chamber
        pressure, so the charge time constant scales by the flow at the identified supply
        over the flow at this one (a choked inlet: by the ratio of the absolute supply
        pressures, 0.85 at 7.0 bar for a 5.8 bar table). The exhaust's flow does not
        depend on the supply; the dead bands and the bands are the relay's geometry."""
        identified = self.identified_supply_gauge_bar
        if identified <= 0.0 or abs(supply_gauge_bar - identified) < 1e-9:
            return self
        flow = flow_law(valve)
        atm = valve.atmospheric_pressure_pa
        t_supply, t_chamber = valve.supply_temperature_k, valve.ambient_temperature_k
        p_from = atm + identified * PA_PER_BAR
        p_to = atm + supply_gauge_bar * PA_PER_BAR
        scaled = []
        for point, tau in zip(self.design_points_bar, self.charge_time_constants_s):
            p_chamber = atm + float(point) * PA_PER_BAR
            q_from = flow(1.0, p_from, t_supply, p_chamber, t_chamber)[0]
            q_to = flow(1.0, p_to, t_supply, p_chamber, t_chamber)[0]
            # at or above a supply no flow enters: the table's value (never reached)
            scaled.append(float(tau) * q_from / q_to if q_from > 0.0 and q_to > 0.0
                          else float(tau))
        return dataclasses.replace(self, charge_time_constants_s=scaled)


class RelayChamberModel:
    """The relay and the chamber: the pilot-to-chamber lag scheduled on the chamber
    pressure (module docstring), with the sample time ``T`` of the controllers."""

    def __init__(self, params: RelayChamberParameters, sample_time_s: float = 0.01):
        self.params = params
        self.sample_time_s = float(sample_time_s)
        self.points = [float(v) for v in params.design_points_bar]
        self._tc = [float(v) for v in params.charge_time_constants_s]
        self._te = [float(v) for v in params.exhaust_time_constants_s]
        self.charge_deadband = params.charge_deadband_bar
        self.exhaust_deadband = params.exhaust_deadband_bar
        self.charge_band = params.charge_band_bar
        self.exhaust_band = params.exhaust_band_bar
        self._lag_tables: dict[int, tuple] = {}
        self._lag_arrays: tuple | None = None

    def time_constants(self, chamber_bar: float) -> tuple[float, float]:
        """(tau_c, tau_e) at ``chamber_bar``: linear between design points, the end
        values outside them."""
        pts = self.points
        if chamber_bar <= pts[0]:
            return self._tc[0], self._te[0]
        if chamber_bar >= pts[-1]:
            return self._tc[-1], self._te[-1]
        i = bisect.bisect_right(pts, chamber_bar) - 1
        f = (chamber_bar - pts[i]) / (pts[i + 1] - pts[i])
        tc, te = self._tc, self._te
        return tc[i] + f * (tc[i + 1] - tc[i]), te[i] + f * (te[i + 1] - te[i])

    def weights(self, chamber_bar: float) -> list[float]:
        """The interpolation weight of every design point at ``chamber_bar`` (two
        neighbours share the weight, convexly, as in section 4.3)."""
        pts = self.points
        w = [0.0] * len(pts)
        if chamber_bar <= pts[0]:
            w[0] = 1.0
        elif chamber_bar >= pts[-1]:
            w[-1] = 1.0
        else:
            i = bisect.bisect_right(pts, chamber_bar) - 1
            f = (chamber_bar - pts[i]) / (pts[i + 1] - pts[i])
            w[i], w[i + 1] = 1.0 - f, f
        return w

    def mode(self, pilot_bar: float, chamber_bar: float) -> int:
        """Which relay port the lead p_p - p_b opens, and how far (the module constants)."""
        lead = pilot_bar - chamber_bar
        if lead > self.charge_deadband:
            return CHARGE_FULL if lead - self.charge_deadband >= self.charge_band else CHARGE
        if lead < -self.exhaust_deadband:
            return (EXHAUST_FULL if -lead - self.exhaust_deadband >= self.exhaust_band
                    else EXHAUST)
        return CLOSED

    def equilibrium(self, pilot_bar: float, chamber_bar: float,
                    disturbance_bar_per_s: float = 0.0) -> float:
        """Where the chamber comes to rest if the pilot stays at ``pilot_bar``.

        Inside the dead band it stays; outside, the relay takes it to the band's edge. A
        drift d (heat exchange: ``disturbance_bar_per_s``) moves the chamber by d over
        ``REST_DRIFT_S`` and the edge by d tau: the relay then holds the lead at which its
        flow makes up for the drift.
        """
        tc, te = self.time_constants(chamber_bar)
        d = disturbance_bar_per_s
        low = pilot_bar - self.charge_deadband + (d * tc if d < 0.0 else 0.0)
        high = pilot_bar + self.exhaust_deadband + (d * te if d > 0.0 else 0.0)
        return min(max(chamber_bar + d * REST_DRIFT_S, low), high)

    def coefficients(self, chamber_bar: float, mode: int
                     ) -> tuple[float, float, float, float]:
        """(a, c, offset, increment) of the sample-level linear model in ``mode``

        .. math::

            p_b(k+1) = a\\, p_b(k) + (1 - a)(p_p(k) - \\mathrm{offset})
                + c\\, (p_p(k+1) - p_p(k)) + \\mathrm{increment},

        in the proportional bands the exact discretisation of the first-order lag for a
        pilot pressure ramping linearly over the sample: :math:`a = e^{-T/\\tau}`,
        :math:`c = 1 - (\\tau/T)(1 - a)` (from the 1 mbar grid of :meth:`step`), offset
        :math:`\\delta_c` (charge) or :math:`-\\delta_e` (exhaust), no increment.
        CLOSED: (1, 0, 0, 0); a fully open port: (1, 0, 0, +/- B T / tau), the chamber's
        rate no longer depends on the pilot.
        """
        if mode == CLOSED:
            return 1.0, 0.0, 0.0, 0.0
        inv, cells, ac, cc, rc, ae, ce, re = self.lag_table(1)
        x = chamber_bar * inv
        i = 0 if x <= 0.0 else (cells - 1 if x >= cells else int(x))
        f = min(max(x - i, 0.0), 1.0)
        if mode == CHARGE:
            return (ac[i] + f * (ac[i + 1] - ac[i]), cc[i] + f * (cc[i + 1] - cc[i]),
                    self.charge_deadband, 0.0)
        if mode == EXHAUST:
            return (ae[i] + f * (ae[i + 1] - ae[i]), ce[i] + f * (ce[i + 1] - ce[i]),
                    -self.exhaust_deadband, 0.0)
        if mode == CHARGE_FULL:
            return 1.0, 0.0, 0.0, self.charge_band * (rc[i] + f * (rc[i + 1] - rc[i]))
        return 1.0, 0.0, 0.0, -self.exhaust_band * (re[i] + f * (re[i + 1] - re[i]))

    def coefficient_arrays(self, chamber_bar, modes) -> tuple:
        """:meth:`coefficients` for arrays of chamber pressures and modes (numpy), as
        (a, c, offset, increment) arrays: the vectorised form the MPC builds its
        prediction with."""
        import numpy as np

        table = self._lag_arrays
        if table is None:
            inv, cells, *columns = self.lag_table(1)
            table = self._lag_arrays = (inv, cells, *(np.array(c) for c in columns))
        inv, cells, ac, cc, rc, ae, ce, re = table
        pb = np.asarray(chamber_bar, dtype=float)
        modes = np.asarray(modes)
        x = np.clip(pb * inv, 0.0, float(cells))
        i = np.minimum(x.astype(int), cells - 1)
        f = x - i

        def at(col):
            return col[i] + f * (col[i + 1] - col[i])
        charge = (modes == CHARGE) | (modes == CHARGE_FULL)
        exhaust = (modes == EXHAUST) | (modes == EXHAUST_FULL)
        banded = (modes == CHARGE) | (modes == EXHAUST)
        a = np.where(modes == CHARGE, at(ac), np.where(modes == EXHAUST, at(ae), 1.0))
        c = np.where(modes == CHARGE, at(cc), np.where(modes == EXHAUST, at(ce), 0.0))
        offset = np.where(banded & charge, self.charge_deadband,
                          np.where(banded & exhaust, -self.exhaust_deadband, 0.0))
        increment = np.where(modes == CHARGE_FULL, self.charge_band * at(rc),
                             np.where(modes == EXHAUST_FULL, -self.exhaust_band * at(re),
                                      0.0))
        return a, c, offset, increment

    def band_coefficients(self, chamber_bar: Sequence[float], charge: Sequence[bool]
                          ) -> tuple[list[float], list[float]]:
        """(a, c) of :meth:`coefficients` for every sample of a schedule in a
        proportional band, the inlet's where ``charge`` is true, the exhaust's elsewhere
        (the offset is delta_c or -delta_e, the increment 0): the form the MPC's QP
        models every sample in, as lists, without a numpy call per column."""
        inv, cells, ac, cc, _rc, ae, ce, _re = self.lag_table(1)
        last = cells - 1
        a_out, c_out = [], []
        for pb, up in zip(chamber_bar, charge):
            x = pb * inv
            if x <= 0.0:
                i, f = 0, 0.0
            elif x >= cells:
                i, f = last, 1.0
            else:
                i = int(x)
                f = x - i
            ta, tc = (ac, cc) if up else (ae, ce)
            a_out.append(ta[i] + f * (ta[i + 1] - ta[i]))
            c_out.append(tc[i] + f * (tc[i + 1] - tc[i]))
        return a_out, c_out

    def lag_table(self, substeps: int) -> tuple:
        """The lag's per-sub-step coefficients on a uniform pressure grid (cached):
        (1/spacing, cells, a_c, c_c, r_c, a_e, c_e, r_e) with a = exp(-h/tau),
        c = 1 - (tau/h)(1 - a) and r = h/tau (the saturated step over the band); tau of
        a and c the time constant at the sub-step's start, of r with
        ``travel_matched_lag`` the one of the chamber's whole travel over the sub-step
        (:meth:`saturated_time_constants`).

        Only the saturated step is matched: in a proportional band the travel depends on
        the lead, and matched at full lead it would make the small leads of a landing
        near 0.49 bar a sample too fast (measured: the 0.5 bar hold of ramps_slow 0.028
        -> 0.042 bar off, doc/mpc.md 12.8)."""
        table = self._lag_tables.get(substeps)
        if table is None:
            h = self.sample_time_s / substeps
            top = self.points[-1]
            cells = max(int(round(top / _LAG_GRID_BAR)), 1)
            spacing = top / cells
            grid = [i * spacing for i in range(cells + 1)]
            columns: list[list[float]] = []
            start = [self.time_constants(p) for p in grid]
            matched = (self.saturated_time_constants(grid, h)
                       if self.params.travel_matched_lag else (None, None))
            for k, saturated in enumerate(matched):
                taus = [t[k] for t in start]
                saturated = taus if saturated is None else saturated
                a = [math.exp(-h / tau) for tau in taus]
                columns += [a, [1.0 - tau / h * (1.0 - ai) for tau, ai in zip(taus, a)],
                            [h / tau for tau in saturated]]
            table = (1.0 / spacing, cells, *columns)
            self._lag_tables[substeps] = table
        return table

    def with_speed(self, charge_speed: float, exhaust_speed: float) -> "RelayChamberModel":
        """A copy of this model whose chamber is ``charge_speed`` (``exhaust_speed``)
        times as fast: every charge (exhaust) time constant divided by the factor, the
        schedule's shape kept (a chamber of another volume fills and vents faster or
        slower by the same factor at every pressure, ``doc/mpc.md`` 12.9).

        The copy's one-sub-step table is derived from this one's: with
        :math:`\\ln a = -h/\\tau`, :math:`a' = e^{\\kappa \\ln a}`,
        :math:`c' = 1 - (1 - a')/(-\\kappa \\ln a)`, and the matched saturated step
        the travel of this schedule over :math:`\\kappa h`: the same table as one built
        from the scaled time constants, to rounding, in a tenth of its time (the MPC
        switches tables while it runs). The dead bands are this model's (learnt ones
        too)."""
        import numpy as np

        self._travel_tables()   # built on this model, shared by its copies
        out = copy.copy(self)
        kc, ke = float(charge_speed), float(exhaust_speed)
        out._tc = [t / kc for t in self._tc]
        out._te = [t / ke for t in self._te]
        inv, cells, *columns = self.lag_table(1)
        h = self.sample_time_s
        scaled = []
        for side, (a, _c, r), k in ((0, columns[:3], kc), (1, columns[3:], ke)):
            if k == 1.0:
                scaled += [a, _c, r]
                continue
            log_a = np.log(np.array(a))
            a_new = np.exp(k * log_a)
            c_new = 1.0 - (1.0 - a_new) / (-k * log_a)
            if self.params.travel_matched_lag:
                # the saturated step B h / tau' is this schedule's travel over k h (it is
                # crossed k times as fast): saturated_time_constants' arithmetic
                grid, start, elapsed, begun, band, sign, tau0 = self._travel_tables()[side]
                travel = np.abs(np.interp(begun + sign * k * h, elapsed, grid) - start)
                r_new = np.where(travel > 0.0, travel / band, k * h / tau0)
            else:
                r_new = k * np.array(r)
            scaled += [a_new.tolist(), c_new.tolist(), r_new.tolist()]
        out._lag_tables = {1: (inv, cells, *scaled)}
        out._lag_arrays = None
        return out

    def _travel_tables(self) -> tuple:
        """Per side (charge, exhaust) what :meth:`with_speed` needs of the saturated
        lag's travel (cached): the travel grid, the lag table's pressures, the time the
        saturated lag takes to each of them, the band, the direction, tau there."""
        import numpy as np

        cached = getattr(self, "_travel_cache", None)
        if cached is None:
            inv, cells, *_columns = self.lag_table(1)
            pts = np.array(self.points)
            start = np.array([i / inv for i in range(cells + 1)])
            grid = np.arange(pts[0] - 2.0, pts[-1] + 2.0, _TRAVEL_GRID_BAR)
            cached = []
            for values, band, sign in ((self._tc, self.charge_band, 1.0),
                                       (self._te, self.exhaust_band, -1.0)):
                tau_grid = np.interp(grid, pts, np.array(values))
                elapsed = np.concatenate(([0.0], np.cumsum(
                    0.5 * (tau_grid[1:] + tau_grid[:-1]) * np.diff(grid)))) / band
                cached.append((grid, start, elapsed, np.interp(start, grid, elapsed), band,
                               sign, np.interp(start, pts, np.array(values))))
            self._travel_cache = cached
        return cached

    def saturated_time_constants(self, chamber_bar: Sequence[float], duration_s: float
                                ) -> tuple[list[float], list[float]]:
        """(tau_c, tau_e) of a fully open port over a sub-step of ``duration_s`` from
        each pressure of ``chamber_bar``: the time constant whose saturated step
        B h / tau is the chamber's travel through the schedule over the sub-step (the
        time the lag takes is the integral of tau(p) / B, upwards on a charge,
        downwards on an exhaust).

        Where the schedule is flat it is tau(p_b) itself. In the sub-step that crosses
        the end of the push rod's stroke (tau_c 0.38 -> 0.06 s within 5 mbar at
        0.49 bar) it is the faster lag of the part after the crossing, which the time
        constant at the sub-step's start leaves out: the MPC, one sub-step per sample,
        saw the chamber leave the stroke a sample late and vented the pilot's lead too
        late (the 0 -> 1 bar charges' 2.6 % overshoot, doc/mpc.md 12.8); the same at the
        stroke's start, slower, and at the exhaust's breaks."""
        import numpy as np

        pts = np.array(self.points)
        start = np.asarray(chamber_bar, dtype=float)
        # the time the saturated lag takes from 0 to p: int tau(q) dq / B, on a grid
        # fine enough (0.1 mbar) for the trapezoids to be the exact integral of the
        # piecewise-linear schedule, reaching past the design points (end values there)
        grid = np.arange(pts[0] - 2.0, pts[-1] + 2.0, _TRAVEL_GRID_BAR)
        out = []
        for values, band, sign in ((self._tc, self.charge_band, 1.0),
                                   (self._te, self.exhaust_band, -1.0)):
            tau_grid = np.interp(grid, pts, np.array(values))
            tau0 = np.interp(start, pts, np.array(values))
            elapsed = np.concatenate(([0.0], np.cumsum(
                0.5 * (tau_grid[1:] + tau_grid[:-1]) * np.diff(grid)))) / band
            end = np.interp(np.interp(start, grid, elapsed) + sign * duration_s,
                            elapsed, grid)
            travel = np.abs(end - start)
            out.append([float(v) for v in np.where(
                travel > 0.0, band * duration_s / np.maximum(travel, 1e-300), tau0)])
        return out[0], out[1]

    def advance(self, chamber_bar: float, pilot_start_bar: float, pilot_end_bar: float,
                duration_s: float, disturbance_bar_per_s: float = 0.0) -> float:
        """The chamber pressure ``duration_s`` later (a part of a sample: the delay of a
        command), the pilot ramping linearly from ``pilot_start_bar`` to
        ``pilot_end_bar`` over it: one sub-step of :meth:`step`'s arithmetic, of that
        length, with the lag's coefficients computed at the chamber pressure."""
        h = float(duration_s)
        pb = chamber_bar + disturbance_bar_per_s * h
        if h <= 0.0:
            return chamber_bar
        dc, de = self.charge_deadband, self.exhaust_deadband
        dq = pilot_end_bar - pilot_start_bar
        lead = pilot_start_bar + 0.5 * dq - pb
        if lead > dc or lead < -de:
            tc, te = self.time_constants(pb)
            tau, offset, band = (tc, dc, self.charge_band) if lead > dc else (
                te, -de, self.exhaust_band)
            if abs(lead) - abs(offset) >= band:
                pb += math.copysign(band * h / tau, lead)
            else:
                a = math.exp(-h / tau)
                pb = (a * pb + (1.0 - a) * (pilot_start_bar - offset)
                      + (1.0 - tau / h * (1.0 - a)) * dq)
        return pb

    def step(self, chamber_bar: float, pilot_start_bar: float, pilot_end_bar: float,
             substeps: int = 1, disturbance_bar_per_s: float = 0.0) -> float:
        """The chamber pressure one sample later, the pilot ramping linearly from
        ``pilot_start_bar`` to ``pilot_end_bar``: the nonlinear model (dead band,
        saturation, the mode taken at the middle of each sub-step), the lag's
        coefficients interpolated on a 1 mbar grid of the chamber pressure, plus the drift
        ``disturbance_bar_per_s`` (the estimator's heat-exchange state)."""
        table = self._lag_tables.get(substeps) or self.lag_table(substeps)
        inv, cells, ac, cc, rc, ae, ce, re = table
        pb = chamber_bar
        dc, de = self.charge_deadband, self.exhaust_deadband
        bc, be = self.charge_band, self.exhaust_band
        q0 = pilot_start_bar
        dq = (pilot_end_bar - pilot_start_bar) / substeps
        drift = disturbance_bar_per_s * self.sample_time_s / substeps
        for _ in range(substeps):
            pb += drift
            lead = q0 + 0.5 * dq - pb
            if lead > dc or lead < -de:
                x = pb * inv
                if x <= 0.0:
                    i, f = 0, 0.0
                elif x >= cells:
                    i, f = cells - 1, 1.0
                else:
                    i = int(x)
                    f = x - i
                if lead > dc:
                    if lead - dc >= bc:
                        pb += bc * (rc[i] + f * (rc[i + 1] - rc[i]))
                    else:
                        a = ac[i] + f * (ac[i + 1] - ac[i])
                        pb = (a * pb + (1.0 - a) * (q0 - dc)
                              + (cc[i] + f * (cc[i + 1] - cc[i])) * dq)
                elif lead + de <= -be:
                    pb -= be * (re[i] + f * (re[i + 1] - re[i]))
                else:
                    a = ae[i] + f * (ae[i + 1] - ae[i])
                    pb = (a * pb + (1.0 - a) * (q0 + de)
                          + (ce[i] + f * (ce[i + 1] - ce[i])) * dq)
            q0 += dq
        return pb
