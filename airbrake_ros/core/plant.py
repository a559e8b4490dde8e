"""ROS-free nonlinear simulator of the electro-pneumatic valve and the brake chamber.

The plant of Hu, Li, Deng (2021), sections 2.1, 2.2 and 3.1: an SMC ITV-class
electro-pneumatic proportional valve whose electronics are removed (the two pilot
solenoids are driven directly by PWM) feeding a brake chamber. Built from first principles
because the authors' full model (their reference [26]) is not available; the equations,
the integration scheme and the calibration are in ``doc/plant_model.md``.

Structure (one flow law, :func:`orifice_mass_flow`, for every orifice)::

    supply --[supply solenoid]--> pilot chamber --[exhaust solenoid]--> atmosphere
                                       |--[bleed orifice, always open; 0 by default]--> atm
                                       |  pilot pressure on top of the relay diaphragm
                                       v
                      spool (mass, spring, damper, end stops), chamber pressure below
                      x > overlap: inlet opens    supply  --> brake chamber
                      x < -overlap: exhaust opens brake chamber --> atmosphere
    brake chamber: mass + energy balance, volume from a preloaded return spring (Eq. 2's
    three regimes)

Pressures are absolute (Pa) inside the model; user settings given as gauge say so in their
name. Everything here is pure-Python scalar arithmetic (``math``), which for a handful of
states is much faster than numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Sequence

from .parameters import ParameterError, param
from .pwm import duties_from_u
from .units import AtmosphereParameters

__all__ = [
    "PlantParameters", "PlantState", "ValvePlant", "critical_pressure_ratio",
    "orifice_mass_flow", "flow_law", "chamber_pressure_rate", "paper_eq2_pressure_rate",
    "ANR_DENSITY_KG_M3",
]

#: Density of air at the ANR reference (20 degC, 101.3 kPa, 65 % RH), used to quote flows
#: in L/min (ANR) as valve catalogues do.
ANR_DENSITY_KG_M3 = 1.204


# Step guard of the linearly-implicit updates: a step that lowers a pressure (or the
# chamber mass) by more than this fraction, or raises a pressure by more than it and above
# the supply, is redone in halves, at most MAX_HALVINGS deep.
MAX_REL_CHANGE = 0.25
MAX_HALVINGS = 12


# ----------------------------------------------------------------------------- parameters

@dataclass(frozen=True)
class PlantParameters(AtmosphereParameters):
    """Physical parameters of valve and brake chamber (sources in ``config/plant.yaml``).

    Dimensionless quantities (coefficients, ratios) carry no unit suffix; everything else
    is SI with the unit in the name. Pressures the user sets are gauge and say so. The
    ambient pressure ``atmospheric_pressure_pa`` (the exhaust) comes first, from
    :class:`~airbrake_ros.core.units.AtmosphereParameters`.
    """

    # --- gas and environment
    supply_pressure_gauge_pa: float = param(
        5.8e5, "supply reservoir pressure above atmosphere (constant, infinite reservoir)",
        low=0.0, high=2.0e6, low_open=True)
    supply_temperature_k: float = param(
        293.15, "temperature of the supply air (T0 of Eq. 2)", low=200.0, high=400.0)
    ambient_temperature_k: float = param(
        293.15, "ambient / wall temperature (initial gas temperature, heat sink)",
        low=200.0, high=400.0)
    heat_capacity_ratio: float = param(
        1.4, "ratio of specific heats gamma of the gas", low=1.0, high=1.67, low_open=True)
    gas_constant_j_per_kg_k: float = param(
        287.05, "specific gas constant R of the gas", low=100.0, high=5000.0)
    laminar_pressure_ratio: float = param(
        0.999, "downstream/upstream pressure ratio above which orifice flow is blended "
        "linearly to zero (keeps a finite slope at equal pressures)",
        low=0.9, high=1.0, high_open=True)

    # --- pilot solenoids (driven directly by PWM)
    supply_solenoid_time_constant_s: float = param(
        0.003, "first-order lag from PWM duty to opening fraction, supply solenoid",
        low=0.0, high=0.1, low_open=True)
    exhaust_solenoid_time_constant_s: float = param(
        0.003, "first-order lag from PWM duty to opening fraction, exhaust solenoid",
        low=0.0, high=0.1, low_open=True)
    supply_solenoid_area_m2: float = param(
        5.0e-7, "flow area of the supply solenoid orifice when fully open",
        low=0.0, high=1.0e-4, low_open=True)
    exhaust_solenoid_area_m2: float = param(
        5.0e-7, "flow area of the exhaust solenoid orifice when fully open",
        low=0.0, high=1.0e-4, low_open=True)
    supply_solenoid_discharge_coefficient: float = param(
        0.7, "discharge coefficient of the supply solenoid orifice", low=0.0, high=1.0,
        low_open=True)
    exhaust_solenoid_discharge_coefficient: float = param(
        0.7, "discharge coefficient of the exhaust solenoid orifice", low=0.0, high=1.0,
        low_open=True)

    # --- pilot chamber
    pilot_volume_m3: float = param(
        5.0e-6, "pilot chamber volume (isothermal, constant)", low=0.0, high=1.0e-3,
        low_open=True)
    pilot_bleed_effective_area_m2: float = param(
        0.0, "effective area Cd*A of an always-open bleed orifice from the pilot chamber to "
        "atmosphere (0: the pilot holds its pressure with both solenoids closed)",
        low=0.0, high=1.0e-5)

    # --- relay stage (diaphragm + spool/poppet)
    relay_diaphragm_area_m2: float = param(
        3.14e-4, "effective area of the relay diaphragm (pilot above, output below)",
        low=0.0, high=1.0e-2, low_open=True)
    spool_mass_kg: float = param(
        0.015, "moving mass of diaphragm, spool and poppet", low=0.0, high=1.0,
        low_open=True)
    spool_spring_rate_n_per_m: float = param(
        3.0e4, "combined rate of the centring and valve springs", low=0.0, high=1.0e7,
        low_open=True)
    spool_damping_n_s_per_m: float = param(
        30.0, "viscous damping of the spool", low=0.0, high=1.0e5)
    spool_stroke_limit_m: float = param(
        2.0e-3, "end stops at +/- this displacement from the centre (inelastic)",
        low=0.0, high=0.02, low_open=True)
    relay_overlap_m: float = param(
        2.0e-5, "displacement from the centre before a port starts to open (deadband)",
        low=0.0, high=0.01)
    relay_inlet_full_opening_m: float = param(
        1.5e-3, "displacement (down, from the centre) at which the inlet is fully open",
        low=0.0, high=0.02, low_open=True)
    relay_exhaust_full_opening_m: float = param(
        5.0e-4, "displacement (up, from the centre) at which the exhaust is fully open",
        low=0.0, high=0.02, low_open=True)
    relay_inlet_area_m2: float = param(
        1.2e-5, "maximum flow area of the inlet (supply -> chamber)", low=0.0, high=1.0e-3,
        low_open=True)
    relay_exhaust_area_m2: float = param(
        3.0e-5, "maximum flow area of the exhaust (chamber -> atmosphere)", low=0.0,
        high=1.0e-3, low_open=True)
    relay_inlet_discharge_coefficient: float = param(
        0.7, "discharge coefficient of the relay inlet", low=0.0, high=1.0, low_open=True)
    relay_exhaust_discharge_coefficient: float = param(
        0.7, "discharge coefficient of the relay exhaust", low=0.0, high=1.0,
        low_open=True)

    # --- brake chamber (Eq. 2)
    chamber_diaphragm_area_m2: float = param(
        0.0155, "effective diaphragm area A_b (type 24: 24 in^2)", low=0.0, high=0.1,
        low_open=True)
    chamber_dead_volume_m3: float = param(
        1.0e-4, "volume V01 with the push rod retracted (incl. port and hose)",
        low=0.0, high=0.01, low_open=True)
    chamber_full_stroke_volume_m3: float = param(
        6.9e-4, "volume V02 at full stroke (V01 + A_b * x_b,max)", low=0.0, high=0.02,
        low_open=True)
    chamber_spring_preload_n: float = param(
        230.0, "return spring preload F0 (push rod starts at F0 / A_b gauge)",
        low=0.0, high=1.0e5)
    chamber_spring_rate_n_per_m: float = param(
        1.4e4, "return spring rate k_b (lumped with the brake mechanism)", low=0.0,
        high=1.0e7, low_open=True)
    chamber_heat_transfer_coefficient_w_per_m2_k: float = param(
        20.0, "convective heat transfer coefficient gas-wall (0: adiabatic)",
        low=0.0, high=1.0e4)
    chamber_wall_area_m2: float = param(
        0.05, "wetted wall area of the pressure side of the chamber", low=0.0, high=10.0,
        low_open=True)

    # --- numerics
    integration_substeps: int = param(
        2, "internal sub-steps per simulation step dt", low=1, high=1000)

    def validate(self) -> None:
        """Relations between fields (each field's range is checked at construction)."""
        if self.chamber_full_stroke_volume_m3 <= self.chamber_dead_volume_m3:
            raise ParameterError(
                "chamber_full_stroke_volume_m3",
                f"V02 = {self.chamber_full_stroke_volume_m3!r} must exceed "
                f"chamber_dead_volume_m3 V01 = {self.chamber_dead_volume_m3!r}")
        for name in ("relay_inlet_full_opening_m", "relay_exhaust_full_opening_m"):
            value = getattr(self, name)
            if value <= self.relay_overlap_m:
                raise ParameterError(
                    name, f"{value!r} must exceed relay_overlap_m = {self.relay_overlap_m!r}")
            if value > self.spool_stroke_limit_m:
                raise ParameterError(
                    name, f"{value!r} is beyond spool_stroke_limit_m = "
                    f"{self.spool_stroke_limit_m!r}: the port could never open fully")

    # --- derived quantities
    @property
    def supply_pressure_pa(self) -> float:
        """Absolute supply pressure P0."""
        return self.atmospheric_pressure_pa + self.supply_pressure_gauge_pa

    @property
    def chamber_full_stroke_m(self) -> float:
        """x_b,max = (V02 - V01) / A_b."""
        return ((self.chamber_full_stroke_volume_m3 - self.chamber_dead_volume_m3)
                / self.chamber_diaphragm_area_m2)

    @property
    def chamber_compliance_m3_per_pa(self) -> float:
        """dV/dp = A_b^2 / k_b while the push rod strokes (regime 2)."""
        return self.chamber_diaphragm_area_m2 ** 2 / self.chamber_spring_rate_n_per_m

    @property
    def stroke_start_pressure_pa(self) -> float:
        """Absolute pressure at which the push rod starts to move (x_b = 0)."""
        return self.atmospheric_pressure_pa + (self.chamber_spring_preload_n
                                               / self.chamber_diaphragm_area_m2)

    @property
    def full_stroke_pressure_pa(self) -> float:
        """Absolute pressure at which the push rod reaches full stroke (x_b = x_b,max)."""
        return self.atmospheric_pressure_pa + (
            (self.chamber_spring_preload_n
             + self.chamber_spring_rate_n_per_m * self.chamber_full_stroke_m)
            / self.chamber_diaphragm_area_m2)


# ------------------------------------------------------------------------- orifice flow

def critical_pressure_ratio(gamma: float = 1.4) -> float:
    """(2 / (gamma + 1)) ** (gamma / (gamma - 1)); 0.5283 for gamma = 1.4."""
    return (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))


def _make_flow_law(gamma: float, gas_constant: float, laminar_ratio: float):
    """The isentropic orifice law for one gas, as a fast closure.

    ``flow(cda, p1, t1, p2, t2) -> (q, dq/dp1, dq/dp2)``: mass flow (kg/s) from side 1 to
    side 2 (negative when p2 > p1) through an orifice of effective area ``cda`` = Cd * A,
    and its partial derivatives with respect to the two pressures (temperatures fixed).
    The upstream side is the side of higher pressure; its temperature sets the flow.
    """
    rc = critical_pressure_ratio(gamma)
    e1 = 2.0 / gamma
    e2 = (gamma + 1.0) / gamma
    c_choked = math.sqrt(gamma / gas_constant
                         * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (gamma - 1.0)))
    c_sub = math.sqrt(2.0 * gamma / ((gamma - 1.0) * gas_constant))
    rl = laminar_ratio
    phi_l = math.sqrt(rl ** e1 - rl ** e2)
    c_lam = c_sub * phi_l / (1.0 - rl)      # q = cda * c_lam * (pu - pd) / sqrt(tu)
    sqrt = math.sqrt

    def forward(cda, pu, tu, pd):
        # pu >= pd > 0: returns (q >= 0, dq/dpu, dq/dpd)
        k = cda / sqrt(tu)
        r = pd / pu
        if r <= rc:
            q = k * c_choked * pu
            return q, q / pu, 0.0
        if r < rl:
            a = r ** e1
            b = r ** e2
            phi = sqrt(a - b)
            dphi = (e1 * a - e2 * b) / (2.0 * r * phi)
            kc = k * c_sub
            return kc * pu * phi, kc * (phi - r * dphi), kc * dphi
        kl = k * c_lam
        return kl * (pu - pd), kl, -kl

    def flow(cda, p1, t1, p2, t2):
        if cda <= 0.0:
            return 0.0, 0.0, 0.0
        if p1 >= p2:
            return forward(cda, p1, t1, p2)
        q, du, dd = forward(cda, p2, t2, p1)
        return -q, -dd, -du

    return flow


def flow_law(params: PlantParameters):
    """The orifice law of the gas of ``params`` as the fast closure the plant integrates
    with: ``flow(cda, p1, t1, p2, t2) -> (q, dq/dp1, dq/dp2)`` (:func:`_make_flow_law`)."""
    return _make_flow_law(params.heat_capacity_ratio, params.gas_constant_j_per_kg_k,
                          params.laminar_pressure_ratio)


def orifice_mass_flow(cd_area_m2: float, p1_pa: float, t1_k: float, p2_pa: float,
                      t2_k: float, *, gamma: float = 1.4, gas_constant: float = 287.05,
                      laminar_pressure_ratio: float = 0.999) -> float:
    """Mass flow (kg/s) from side 1 to side 2 through an orifice of effective area Cd*A.

    Quasi-steady isentropic nozzle flow: choked (independent of the downstream pressure)
    for p_down/p_up <= the critical ratio, subsonic above it, blended linearly to zero
    for ratios above ``laminar_pressure_ratio``; continuous everywhere, zero at equal
    pressures, negative when p2 > p1 (the upstream temperature is then t2).
    """
    flow = _make_flow_law(gamma, gas_constant, laminar_pressure_ratio)
    return flow(cd_area_m2, p1_pa, t1_k, p2_pa, t2_k)[0]


# ------------------------------------------------------------------ chamber energy balance

def chamber_pressure_rate(pressure_pa: float, volume_m3: float,
                          compliance_m3_per_pa: float, inflow_kg_s: float,
                          inflow_temperature_k: float, outflow_kg_s: float,
                          outflow_temperature_k: float, heat_flow_w: float = 0.0, *,
                          gamma: float = 1.4, gas_constant: float = 287.05) -> float:
    """dp/dt of a chamber from its mass and energy balance (ideal gas, cp, cv constant).

    d(m cv T)/dt = cp T_in q_in - cp T_out q_out + Q - p dV/dt with pV = mRT and
    dV/dt = C dp/dt give  (V + gamma p C) dp/dt = gamma R (T_in q_in - T_out q_out)
    + (gamma - 1) Q.  Each stream carries the stagnation temperature of its upstream side:
    an outflow leaves at the chamber temperature, an inflow enters at the temperature of
    its source (flows may be negative; pass the matching upstream temperature).
    ``compliance_m3_per_pa`` is dV/dp (A_b^2 / k_b while the push rod strokes, else 0);
    ``heat_flow_w`` is the heat flow into the gas.
    """
    num = (gamma * gas_constant * (inflow_temperature_k * inflow_kg_s
                                   - outflow_temperature_k * outflow_kg_s)
           + (gamma - 1.0) * heat_flow_w)
    return num / (volume_m3 + gamma * pressure_pa * compliance_m3_per_pa)


def paper_eq2_pressure_rate(pressure_pa: float, net_mass_flow_kg_s: float, regime: int,
                            params: PlantParameters, volume_m3: float | None = None) -> float:
    """The paper's Eq. 2, evaluated literally (for checking the model against it).

    ``regime`` 1: x_b <= 0 (volume V01); 2: 0 < x_b < x_b,max (volume V_b, default the
    model's volume at ``pressure_pa``); 3: x_b = x_b,max (volume V02). P0, T0 are the
    supply pressure and temperature, ``net_mass_flow_kg_s`` is delta q_m2.
    """
    g = params.heat_capacity_ratio
    R = params.gas_constant_j_per_kg_k
    T0 = params.supply_temperature_k
    P0 = params.supply_pressure_pa
    Pb = pressure_pa
    dq = net_mass_flow_kg_s
    k = (g - 1.0) / g
    if regime == 1:
        return dq * g * R * T0 * Pb ** k / (params.chamber_dead_volume_m3 * P0 ** k)
    if regime == 3:
        return dq * g * R * T0 * Pb ** k / (params.chamber_full_stroke_volume_m3 * P0 ** k)
    if regime == 2:
        Vb = volume_m3 if volume_m3 is not None else _ChamberGeometry(params).volume(Pb)
        Ab = params.chamber_diaphragm_area_m2
        kb = params.chamber_spring_rate_n_per_m
        return dq / (Vb * P0 ** k / (g * R * T0 * Pb ** k)
                     + Ab ** 2 * Pb ** (1.0 / g) * P0 ** k / (R * T0 * kb))
    raise ValueError(f"regime must be 1, 2 or 3, got {regime!r}")


class _ChamberGeometry:
    """Quasi-static diaphragm against a preloaded spring: V(p), dV/dp, regime."""

    __slots__ = ("v01", "v02", "area", "p1", "p2", "comp", "patm")

    def __init__(self, p: PlantParameters):
        self.v01 = p.chamber_dead_volume_m3
        self.v02 = p.chamber_full_stroke_volume_m3
        self.area = p.chamber_diaphragm_area_m2
        self.p1 = p.stroke_start_pressure_pa
        self.p2 = p.full_stroke_pressure_pa
        self.comp = p.chamber_compliance_m3_per_pa
        self.patm = p.atmospheric_pressure_pa

    def regime(self, pressure: float) -> int:
        if pressure <= self.p1:
            return 1
        if pressure >= self.p2:
            return 3
        return 2

    def volume(self, pressure: float) -> float:
        if pressure <= self.p1:
            return self.v01
        if pressure >= self.p2:
            return self.v02
        return self.v01 + self.comp * (pressure - self.p1)

    def compliance(self, pressure: float) -> float:
        return self.comp if self.p1 < pressure < self.p2 else 0.0


# ------------------------------------------------------------------------------ the plant

@dataclass(frozen=True)
class PlantState:
    """An immutable copy of the full state of a :class:`ValvePlant`."""

    time_s: float
    supply_opening: float
    exhaust_opening: float
    spool_position_m: float
    spool_velocity_m_per_s: float
    pilot_pressure_pa: float
    chamber_pressure_pa: float
    chamber_mass_kg: float
    mass_in_kg: float
    mass_out_kg: float

    def ode_vector(self) -> tuple[float, ...]:
        """(a_s, a_e, x, v, p_pilot, m_chamber, p_chamber), the order of ``rhs``."""
        return (self.supply_opening, self.exhaust_opening, self.spool_position_m,
                self.spool_velocity_m_per_s, self.pilot_pressure_pa, self.chamber_mass_kg,
                self.chamber_pressure_pa)


def _check_duty(name: str, duty: float) -> float:
    try:
        duty = float(duty)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {duty!r}") from None
    if not (0.0 <= duty <= 1.0):          # also rejects NaN
        raise ValueError(f"{name} must be in [0, 1], got {duty!r}")
    return duty


class ValvePlant:
    """Valve + brake chamber, advanced in fixed steps ``dt_s`` (1 ms by default).

    Inputs are the two PWM duties in [0, 1] (use :func:`duties_from_u` for the paper's
    rule, or :meth:`make_step`). Per internal step h (= dt / integration_substeps), by
    operator splitting: exact exponential solenoid lags; linearly-implicit Euler of the
    pilot pressure; backward Euler of the spool (pressure forces held) then the end
    stops; linearly-implicit Euler of the chamber pressure with an explicit mass balance
    using the same (linearised) flows, split at the regime breakpoints of Eq. 2.
    """

    def __init__(self, params: PlantParameters | None = None, dt_s: float = 0.001):
        if params is None:
            params = PlantParameters()
        if not isinstance(params, PlantParameters):
            raise TypeError("params must be a PlantParameters instance")
        dt_s = float(dt_s)
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive finite number, got {dt_s!r}")
        self._params = params
        self._dt = dt_s
        self._geom = _ChamberGeometry(params)
        p = params
        self._flow = flow_law(p)
        h = dt_s / p.integration_substeps
        self._h = h
        self._nsub = p.integration_substeps
        self._dec_s = math.exp(-h / p.supply_solenoid_time_constant_s)
        self._dec_e = math.exp(-h / p.exhaust_solenoid_time_constant_s)
        # mean of the exact exponential response over one step (see the model note)
        self._avg_s = p.supply_solenoid_time_constant_s / h * (1.0 - self._dec_s)
        self._avg_e = p.exhaust_solenoid_time_constant_s / h * (1.0 - self._dec_e)
        self._chamber_sub = self._make_chamber_sub()
        self._k = self._make_constants()
        self.reset()

    # ------------------------------------------------------------------ state handling
    def reset(self, chamber_pressure_pa: float | None = None,
              pilot_pressure_pa: float | None = None) -> None:
        """Time 0, solenoids closed, spool centred at rest, gas at ambient temperature.

        The chamber (absolute) pressure defaults to atmospheric; the pilot pressure to the
        chamber pressure, so that the relay is balanced and the state is a hold.
        """
        p = self._params
        pc = p.atmospheric_pressure_pa if chamber_pressure_pa is None else float(
            chamber_pressure_pa)
        pp = pc if pilot_pressure_pa is None else float(pilot_pressure_pa)
        for name, value in (("chamber_pressure_pa", pc), ("pilot_pressure_pa", pp)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive absolute pressure, got {value!r}")
        self._t0 = 0.0
        self._n = 0
        self._as = 0.0
        self._ae = 0.0
        self._x = 0.0
        self._v = 0.0
        self._pp = pp
        self._p = pc
        self._m = pc * self._geom.volume(pc) / (p.gas_constant_j_per_kg_k
                                                * p.ambient_temperature_k)
        self._min = 0.0
        self._mout = 0.0

    def snapshot(self) -> PlantState:
        return PlantState(
            time_s=self.time_s, supply_opening=self._as, exhaust_opening=self._ae,
            spool_position_m=self._x, spool_velocity_m_per_s=self._v,
            pilot_pressure_pa=self._pp, chamber_pressure_pa=self._p, chamber_mass_kg=self._m,
            mass_in_kg=self._min, mass_out_kg=self._mout)

    def restore(self, state: PlantState) -> None:
        if not isinstance(state, PlantState):
            raise TypeError("restore() needs a PlantState from snapshot()")
        for f in fields(PlantState):
            if not math.isfinite(getattr(state, f.name)):
                raise ValueError(f"state field {f.name} is not finite")
        if state.chamber_pressure_pa <= 0 or state.pilot_pressure_pa <= 0 \
                or state.chamber_mass_kg <= 0:
            raise ValueError("pressures and chamber mass must be positive")
        if not (0.0 <= state.supply_opening <= 1.0 and 0.0 <= state.exhaust_opening <= 1.0):
            raise ValueError("solenoid openings must be in [0, 1]")
        self._t0 = state.time_s
        self._n = 0
        self._as = state.supply_opening
        self._ae = state.exhaust_opening
        self._x = state.spool_position_m
        self._v = state.spool_velocity_m_per_s
        self._pp = state.pilot_pressure_pa
        self._p = state.chamber_pressure_pa
        self._m = state.chamber_mass_kg
        self._min = state.mass_in_kg
        self._mout = state.mass_out_kg

    def copy(self) -> "ValvePlant":
        other = ValvePlant(self._params, self._dt)
        other.restore(self.snapshot())
        return other

    # ------------------------------------------------------------------------- stepping
    def step(self, supply_duty: float, exhaust_duty: float) -> None:
        """Advance one step dt with the given PWM duties (each in [0, 1])."""
        self._run(_check_duty("supply_duty", supply_duty),
                  _check_duty("exhaust_duty", exhaust_duty), 1)

    def advance(self, supply_duty: float, exhaust_duty: float, duration_s: float) -> None:
        """Advance ``duration_s`` (a whole number of steps dt, to within 1e-9 s)."""
        ds = _check_duty("supply_duty", supply_duty)
        de = _check_duty("exhaust_duty", exhaust_duty)
        duration_s = float(duration_s)
        if not math.isfinite(duration_s) or duration_s < 0.0:
            raise ValueError(f"duration_s must be finite and >= 0, got {duration_s!r}")
        n = round(duration_s / self._dt)
        if abs(n * self._dt - duration_s) > 1e-9:
            raise ValueError(f"duration_s = {duration_s!r} is not a multiple of "
                             f"dt_s = {self._dt!r}")
        if n:
            self._run(ds, de, n)

    def make_step(self, u: float, duration_s: float) -> float:
        """Apply the PWM rule to controller output ``u``, advance ``duration_s``; return
        the (absolute) chamber pressure."""
        self.advance(*duties_from_u(u), duration_s)
        return self._p

    def _make_chamber_sub(self):
        """Linearly-implicit Euler sub-step of the chamber (mass + energy balance)."""
        p = self._params
        flow = self._flow
        geom = self._geom
        g = p.heat_capacity_ratio
        R = p.gas_constant_j_per_kg_k
        gR = g * R
        gm1 = g - 1.0
        ps = p.supply_pressure_pa
        ts = p.supply_temperature_k
        patm = p.atmospheric_pressure_pa
        tamb = p.ambient_temperature_k
        ha = p.chamber_heat_transfer_coefficient_w_per_m2_k * p.chamber_wall_area_m2

        volume = geom.volume

        def sub(h, pc, m, cda_in, cda_ex, comp, depth=0):
            vol = volume(pc)
            t = pc * vol / (m * R)
            qi, _, dqi = flow(cda_in, ps, ts, pc, t)
            qe, dqe, _ = flow(cda_ex, pc, t, patm, tamb)
            ti = ts if qi >= 0.0 else t
            te = t if qe >= 0.0 else tamb
            den = vol + g * pc * comp
            num = gR * (ti * qi - te * qe) + gm1 * ha * (tamb - t)
            jac = (gR * (ti * dqi - te * dqe) - gm1 * ha * (vol + pc * comp) / (m * R)) / den
            dp = h * num / den / (1.0 - h * jac)
            qi += dqi * dp
            qe += dqe * dp
            mn = m + h * (qi - qe)
            if (-dp <= MAX_REL_CHANGE * pc and mn >= (1.0 - MAX_REL_CHANGE) * m
                    and (dp <= MAX_REL_CHANGE * pc or pc + dp <= ps)):
                return pc + dp, mn, h * qi, h * qe
            # Guard, not reached with the defaults at 1 ms: a choked flow does not feel
            # the chamber pressure, so a huge orifice on a tiny volume could overshoot in
            # one linearly-implicit step; halve the step until each change is moderate.
            if depth >= MAX_HALVINGS:
                raise FloatingPointError(
                    "chamber step does not converge: parameters far too stiff for dt")
            h2 = 0.5 * h
            pa, ma, ia, oa = sub(h2, pc, m, cda_in, cda_ex, comp, depth + 1)
            pb, mb, ib, ob = sub(h2, pa, ma, cda_in, cda_ex, comp, depth + 1)
            return pb, mb, ia + ib, oa + ob

        return sub

    def _pilot_substeps(self, h: float, pp: float, cda_s: float, cda_e: float) -> float:
        """The pilot update of one step done in halved steps (guard, like the chamber's)."""
        p = self._params
        flow = self._flow
        ps, ts = p.supply_pressure_pa, p.supply_temperature_k
        patm, tamb = p.atmospheric_pressure_pa, p.ambient_temperature_k
        kpil = p.gas_constant_j_per_kg_k * tamb / p.pilot_volume_m3
        for depth in range(1, MAX_HALVINGS + 1):
            n = 2 ** depth
            hh = h / n
            q = pp
            for _ in range(n):
                qs, _, dqs = flow(cda_s, ps, ts, q, tamb)
                qx, dqx, _ = flow(cda_e, q, tamb, patm, tamb)
                dq = hh * kpil * (qs - qx) / (1.0 - hh * kpil * (dqs - dqx))
                lim = MAX_REL_CHANGE * q
                if not (-dq <= lim and (dq <= lim or q + dq <= ps)):
                    break
                q += dq
            else:
                return q
        raise FloatingPointError("pilot step does not converge: parameters far too stiff")

    def _make_constants(self) -> tuple:
        """Everything the step loop needs, computed once (unpacked as locals per call)."""
        p = self._params
        geom = self._geom
        h = self._h
        xov = p.relay_overlap_m
        h_m = h / p.spool_mass_kg
        return (
            self._flow, self._chamber_sub, geom.p1, geom.p2, geom.comp, h, self._nsub,
            p.supply_pressure_pa, p.supply_temperature_k, p.atmospheric_pressure_pa,
            p.ambient_temperature_k,
            p.gas_constant_j_per_kg_k * p.ambient_temperature_k / p.pilot_volume_m3,
            p.supply_solenoid_discharge_coefficient * p.supply_solenoid_area_m2,
            p.exhaust_solenoid_discharge_coefficient * p.exhaust_solenoid_area_m2,
            self._dec_s, self._dec_e, self._avg_s, self._avg_e,
            p.relay_diaphragm_area_m2, h_m, p.spool_spring_rate_n_per_m,
            1.0 + h_m * p.spool_damping_n_s_per_m + h * h_m * p.spool_spring_rate_n_per_m,
            p.spool_stroke_limit_m, xov,
            p.relay_inlet_discharge_coefficient * p.relay_inlet_area_m2,
            p.relay_exhaust_discharge_coefficient * p.relay_exhaust_area_m2,
            1.0 / (p.relay_inlet_full_opening_m - xov),
            1.0 / (p.relay_exhaust_full_opening_m - xov),
            p.pilot_bleed_effective_area_m2)

    def _run(self, ds: float, de: float, n: int) -> None:
        (flow, sub, p1, p2, comp2, h, nsub, ps, ts, patm, tamb, kpil, cda_s_max, cda_e_max,
         dec_s, dec_e, avg_s, avg_e, ad, h_m, ks, den_sp, xs, xov, cda_in_max, cda_ex_max,
         inv_in, inv_ex, cda_bleed) = self._k
        nsteps = n * nsub

        a_s, a_e, x, v = self._as, self._ae, self._x, self._v
        pp, pc, m, m_in, m_out = self._pp, self._p, self._m, self._min, self._mout
        for _ in range(nsteps):
            # 1. solenoids: exact exponential; mean opening over the step drives the flow
            cda_s = cda_s_max * (ds + (a_s - ds) * avg_s)
            # the bleed discharges to atmosphere like the exhaust solenoid, and the orifice
            # law is linear in Cd*A: the two are one orifice of the summed area (exact)
            cda_e = cda_e_max * (de + (a_e - de) * avg_e) + cda_bleed
            a_s = ds + (a_s - ds) * dec_s
            a_e = de + (a_e - de) * dec_e
            # 2. pilot chamber: isothermal mass balance, linearly-implicit Euler
            if cda_s > 0.0 or cda_e > 0.0:
                qs, _, dqs = flow(cda_s, ps, ts, pp, tamb)
                qx, dqx, _ = flow(cda_e, pp, tamb, patm, tamb)
                dpp = h * kpil * (qs - qx) / (1.0 - h * kpil * (dqs - dqx))
                lim = MAX_REL_CHANGE * pp
                if -dpp <= lim and (dpp <= lim or pp + dpp <= ps):
                    pp += dpp
                else:
                    pp = self._pilot_substeps(h, pp, cda_s, cda_e)
            # 3. spool: backward Euler with the pressure forces held, then the stops
            v = (v + h_m * (ad * (pp - pc) - ks * x)) / den_sp
            x += h * v
            if x > xs:
                x = xs
                if v > 0.0:
                    v = 0.0
            elif x < -xs:
                x = -xs
                if v < 0.0:
                    v = 0.0
            # 4. relay openings
            if x > xov:
                f = (x - xov) * inv_in
                cda_in = cda_in_max if f >= 1.0 else cda_in_max * f
                cda_ex = 0.0
            elif x < -xov:
                f = (-x - xov) * inv_ex
                cda_ex = cda_ex_max if f >= 1.0 else cda_ex_max * f
                cda_in = 0.0
            else:
                cda_in = cda_ex = 0.0
            # 5. brake chamber, split at the breakpoints of Eq. 2
            reg = 1 if pc <= p1 else (3 if pc >= p2 else 2)
            rem = h
            for _k in range(4):
                pn, mn, din, dout = sub(rem, pc, m, cda_in, cda_ex,
                                        comp2 if reg == 2 else 0.0)
                rn = 1 if pn <= p1 else (3 if pn >= p2 else 2)
                if rn == reg or _k == 3:
                    pc, m = pn, mn
                    m_in += din
                    m_out += dout
                    break
                if rn > reg:
                    pb = p1 if reg == 1 else p2
                    nxt = reg + 1
                else:
                    pb = p2 if reg == 3 else p1
                    nxt = reg - 1
                theta = (pb - pc) / (pn - pc)
                hp = rem * (0.0 if theta < 0.0 else (1.0 if theta > 1.0 else theta))
                pc, m, din, dout = sub(hp, pc, m, cda_in, cda_ex,
                                       comp2 if reg == 2 else 0.0)
                m_in += din
                m_out += dout
                rem -= hp
                # normally pc now sits on the breakpoint (either side of it by rounding):
                # continue in the next regime; if the partial step went further, follow it
                rp = 1 if pc <= p1 else (3 if pc >= p2 else 2)
                reg = nxt if rp == reg else rp
        if not (math.isfinite(pc) and math.isfinite(pp) and math.isfinite(x)
                and m > 0.0 and pc > 0.0 and pp > 0.0):
            raise FloatingPointError(
                f"plant state became invalid (p={pc!r}, m={m!r}, p_pilot={pp!r}, x={x!r})")
        self._as, self._ae, self._x, self._v = a_s, a_e, x, v
        self._pp, self._p, self._m, self._min, self._mout = pp, pc, m, m_in, m_out
        self._n += n

    # --------------------------------------------------------------- continuous model
    def rhs(self, state: Sequence[float], supply_duty: float,
            exhaust_duty: float) -> tuple[float, ...]:
        """Time derivative of (a_s, a_e, x, v, p_pilot, m_chamber, p_chamber).

        The continuous-time model that :meth:`step` discretises, without the end stops
        (a hybrid integrator must handle those); used to check the integrator against a
        reference ODE solver.
        """
        p = self._params
        a_s, a_e, x, v, pp, m, pc = state
        flow = self._flow
        ps = p.supply_pressure_pa
        ts = p.supply_temperature_k
        patm = p.atmospheric_pressure_pa
        tamb = p.ambient_temperature_k
        g = p.heat_capacity_ratio
        R = p.gas_constant_j_per_kg_k
        das = (supply_duty - a_s) / p.supply_solenoid_time_constant_s
        dae = (exhaust_duty - a_e) / p.exhaust_solenoid_time_constant_s
        cda_s = p.supply_solenoid_discharge_coefficient * p.supply_solenoid_area_m2 * a_s
        cda_e = (p.exhaust_solenoid_discharge_coefficient * p.exhaust_solenoid_area_m2 * a_e
                 + p.pilot_bleed_effective_area_m2)
        qs = flow(cda_s, ps, ts, pp, tamb)[0]
        qx = flow(cda_e, pp, tamb, patm, tamb)[0]
        dpp = p.gas_constant_j_per_kg_k * tamb / p.pilot_volume_m3 * (qs - qx)
        dv = (p.relay_diaphragm_area_m2 * (pp - pc) - p.spool_spring_rate_n_per_m * x
              - p.spool_damping_n_s_per_m * v) / p.spool_mass_kg
        cda_in, cda_ex = self.relay_areas(x)
        vol = self._geom.volume(pc)
        t = pc * vol / (m * R)
        qi = flow(cda_in, ps, ts, pc, t)[0]
        qe = flow(cda_ex, pc, t, patm, tamb)[0]
        heat = (p.chamber_heat_transfer_coefficient_w_per_m2_k * p.chamber_wall_area_m2
                * (tamb - t))
        # each stream carries the enthalpy of its upstream side
        dpc = chamber_pressure_rate(
            pc, vol, self._geom.compliance(pc), qi, ts if qi >= 0.0 else t,
            qe, t if qe >= 0.0 else tamb, heat, gamma=g, gas_constant=R)
        return das, dae, v, dv, dpp, qi - qe, dpc

    def relay_areas(self, spool_position_m: float) -> tuple[float, float]:
        """Effective areas Cd*A (m^2) of the relay inlet and exhaust at a spool position."""
        p = self._params
        x = spool_position_m
        xov = p.relay_overlap_m
        if x > xov:
            f = min((x - xov) / (p.relay_inlet_full_opening_m - xov), 1.0)
            return p.relay_inlet_discharge_coefficient * p.relay_inlet_area_m2 * f, 0.0
        if x < -xov:
            f = min((-x - xov) / (p.relay_exhaust_full_opening_m - xov), 1.0)
            return 0.0, p.relay_exhaust_discharge_coefficient * p.relay_exhaust_area_m2 * f
        return 0.0, 0.0

    # ------------------------------------------------------------------- read-only view
    @property
    def params(self) -> PlantParameters:
        return self._params

    @property
    def dt_s(self) -> float:
        return self._dt

    @property
    def time_s(self) -> float:
        return self._t0 + self._n * self._dt

    @property
    def supply_pressure_pa(self) -> float:
        """Absolute supply pressure (set through the parameters only)."""
        return self._params.supply_pressure_pa

    @property
    def atmospheric_pressure_pa(self) -> float:
        return self._params.atmospheric_pressure_pa

    @property
    def chamber_pressure_pa(self) -> float:
        """Absolute brake chamber pressure."""
        return self._p

    @property
    def chamber_pressure_gauge_pa(self) -> float:
        return self._p - self._params.atmospheric_pressure_pa

    @property
    def pilot_pressure_pa(self) -> float:
        """Absolute pilot chamber pressure."""
        return self._pp

    @property
    def pilot_pressure_gauge_pa(self) -> float:
        """Pilot pressure, gauge: what the valve electronics' pilot sensor measures (the
        holding loop's inner loop, core.safety.HoldLoop)."""
        return self._pp - self._params.atmospheric_pressure_pa

    @property
    def spool_position_m(self) -> float:
        """Spool displacement from the centre; > 0 towards opening the inlet."""
        return self._x

    @property
    def spool_velocity_m_per_s(self) -> float:
        return self._v

    @property
    def supply_opening(self) -> float:
        """Opening fraction (0..1) of the supply solenoid."""
        return self._as

    @property
    def exhaust_opening(self) -> float:
        """Opening fraction (0..1) of the exhaust solenoid."""
        return self._ae

    @property
    def relay_inlet_opening(self) -> float:
        """Opening fraction (0..1) of the relay inlet (supply -> chamber)."""
        cda = self.relay_areas(self._x)[0]
        p = self._params
        return cda / (p.relay_inlet_discharge_coefficient * p.relay_inlet_area_m2)

    @property
    def relay_exhaust_opening(self) -> float:
        """Opening fraction (0..1) of the relay exhaust (chamber -> atmosphere)."""
        cda = self.relay_areas(self._x)[1]
        p = self._params
        return cda / (p.relay_exhaust_discharge_coefficient * p.relay_exhaust_area_m2)

    @property
    def chamber_volume_m3(self) -> float:
        return self._geom.volume(self._p)

    @property
    def chamber_mass_kg(self) -> float:
        return self._m

    @property
    def chamber_temperature_k(self) -> float:
        return self._p * self._geom.volume(self._p) / (self._m
                                                       * self._params.gas_constant_j_per_kg_k)

    @property
    def pushrod_stroke_m(self) -> float:
        return (self._geom.volume(self._p) - self._geom.v01) / self._geom.area

    @property
    def regime(self) -> int:
        """1: push rod retracted (x_b <= 0), 2: stroking, 3: full stroke (Eq. 2)."""
        return self._geom.regime(self._p)

    @property
    def mass_in_kg(self) -> float:
        """Net mass that entered the chamber through the relay inlet since reset."""
        return self._min

    @property
    def mass_out_kg(self) -> float:
        """Net mass that left the chamber through the relay exhaust since reset."""
        return self._mout
