"""Plant variants drawn from configured distributions (``airbrake robustness --samples``).

A robustness campaign varies the plant the way a population of real benches varies:
supply pressure, chamber volumes and return spring, valve orifice areas and discharge
coefficients, solenoid lags, and the pressure sensor's noise and offset. Each of these
*variables* (:data:`VARIABLES`) has a distribution (:class:`Distribution`: fixed, uniform,
normal or truncated normal) and a physical domain; a distribution whose support leaves
the domain (a normal on a pressure, a uniform reaching a negative area) is rejected when
the configuration is read, not when a sample happens to fall outside.

Sample ``i`` of a campaign is drawn from its own generator, seeded by ``(seed, i)``, with
one uniform number per variable in the fixed order of :data:`VARIABLES` (inverse
transform sampling): a sample does not depend on how many samples are drawn or on the
order of the variables in the file, and the same seed draws the same plants on every
machine.

How each variable acts on :class:`~airbrake_ros.core.plant.PlantParameters` is in its
description. ``chamber_volume_factor`` scales both chamber volumes and divides the return
spring rate by the same factor, so the push rod strokes between the same pressures (the
"chamber volume +/- 25 %" variants of ``analysis.comparison``); the spring itself varies
by ``chamber_spring_rate_factor`` and ``chamber_spring_preload_factor`` on top. The two
sensor variables are not plant parameters: the controller sees the chamber pressure plus
the offset plus white noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Mapping

import numpy as np
from scipy.special import ndtr, ndtri

from .plant import PlantParameters
from .units import PA_PER_BAR

__all__ = ["Distribution", "Variable", "VARIABLES", "PlantSample", "PlantDistribution",
           "DistributionError"]

DISTRIBUTION_KINDS = ("fixed", "uniform", "normal", "truncated_normal")
#: The keys each kind of distribution takes (all of them required).
_KEYS = {"fixed": ("value",), "uniform": ("low", "high"), "normal": ("mean", "std"),
         "truncated_normal": ("mean", "std", "low", "high")}


class DistributionError(ValueError):
    """A robustness configuration that cannot be sampled; the message names the entry."""


@dataclass(frozen=True)
class Distribution:
    """One variable's distribution; ``low``/``high`` bound the uniform and the truncated
    normal (the truncated normal is the normal conditioned on ``[low, high]``)."""

    kind: str
    value: float = math.nan
    low: float = -math.inf
    high: float = math.inf
    mean: float = math.nan
    std: float = math.nan

    @classmethod
    def from_mapping(cls, name: str, spec: Mapping) -> "Distribution":
        """From ``{distribution: uniform, low: 0.9, high: 1.1}`` and the like."""
        if not isinstance(spec, Mapping):
            raise DistributionError(f"{name}: expected a mapping with 'distribution' and "
                                    f"its parameters, got {spec!r}")
        kind = spec.get("distribution")
        if kind not in DISTRIBUTION_KINDS:
            raise DistributionError(f"{name}: distribution {kind!r} is not one of "
                                    + ", ".join(DISTRIBUTION_KINDS))
        wanted = _KEYS[kind]
        unknown = sorted(set(spec) - set(wanted) - {"distribution"})
        missing = [k for k in wanted if k not in spec]
        if unknown or missing:
            raise DistributionError(
                f"{name}: a {kind} distribution takes {', '.join(wanted)}"
                + (f"; unknown: {', '.join(unknown)}" if unknown else "")
                + (f"; missing: {', '.join(missing)}" if missing else ""))
        values = {}
        for k in wanted:
            v = spec[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DistributionError(f"{name}: {k} must be a finite number, got {v!r}")
            values[k] = float(v)
        dist = cls(kind, **values)
        dist._check(name)
        return dist

    def _check(self, name: str) -> None:
        if self.kind in ("uniform", "truncated_normal") and not self.low < self.high:
            raise DistributionError(f"{name}: low {self.low!r} must be below high "
                                    f"{self.high!r}")
        if self.kind in ("normal", "truncated_normal") and not self.std > 0.0:
            raise DistributionError(f"{name}: std must be > 0, got {self.std!r}")
        if self.kind == "truncated_normal" and self._mass() < 1e-9:
            raise DistributionError(f"{name}: [{self.low!r}, {self.high!r}] holds no "
                                    f"probability of a normal({self.mean!r}, {self.std!r})")

    def _mass(self) -> float:
        a, b = self._standard_bounds()
        return float(ndtr(b) - ndtr(a))

    def _standard_bounds(self) -> tuple[float, float]:
        return (self.low - self.mean) / self.std, (self.high - self.mean) / self.std

    @property
    def support(self) -> tuple[float, float]:
        """The smallest and largest value the distribution can draw."""
        if self.kind == "fixed":
            return self.value, self.value
        if self.kind == "normal":
            return -math.inf, math.inf
        return self.low, self.high

    def quantile(self, q: float) -> float:
        """The value below which a fraction ``q`` (0 < q < 1) of the draws lie."""
        if self.kind == "fixed":
            return self.value
        if self.kind == "uniform":
            return self.low + q * (self.high - self.low)
        if self.kind == "normal":
            return self.mean + self.std * float(ndtri(q))
        a, b = self._standard_bounds()
        fa, fb = float(ndtr(a)), float(ndtr(b))
        z = float(ndtri(fa + q * (fb - fa)))
        # rounding in the far tail can step a hair outside the bounds
        return min(max(self.mean + self.std * z, self.low), self.high)

    def to_dict(self) -> dict:
        return {"distribution": self.kind, **{k: getattr(self, k) for k in _KEYS[self.kind]}}


# ------------------------------------------------------------------------- the variables

@dataclass(frozen=True)
class Variable:
    """A quantity a campaign may vary: its physical domain and how it acts on the plant
    (``apply(plant, value) -> plant``; None for the sensor, which is not the plant)."""

    name: str
    description: str
    low: float
    high: float
    low_open: bool
    apply: Callable[[PlantParameters, float], PlantParameters] | None
    nominal: Callable[[PlantParameters], float]

    def check_support(self, dist: Distribution) -> None:
        lo, hi = dist.support
        below = lo <= self.low if self.low_open else lo < self.low
        if below or hi > self.high:
            bracket = "(" if self.low_open else "["
            raise DistributionError(
                f"{self.name}: the {dist.kind} distribution draws values in [{lo!r}, {hi!r}], "
                f"outside the physical range {bracket}{self.low!r}, {self.high!r}] "
                f"({self.description})"
                + ("; bound it with a truncated_normal" if dist.kind == "normal" else ""))


def _scale(*fields: str):
    def apply(p: PlantParameters, k: float) -> PlantParameters:
        return replace(p, **{f: getattr(p, f) * k for f in fields})
    return apply


def _set(field: str, factor: float = 1.0):
    def apply(p: PlantParameters, v: float) -> PlantParameters:
        return replace(p, **{field: v * factor})
    return apply


def _chamber_volume(p: PlantParameters, k: float) -> PlantParameters:
    # both volumes times k, the spring rate divided by k: the stroke (V02 - V01) / A_b
    # grows with k and the push rod still strokes between the same pressures
    return replace(p, chamber_dead_volume_m3=p.chamber_dead_volume_m3 * k,
                   chamber_full_stroke_volume_m3=p.chamber_full_stroke_volume_m3 * k,
                   chamber_spring_rate_n_per_m=p.chamber_spring_rate_n_per_m / k)


def _one(_p: PlantParameters) -> float:
    return 1.0


def _field(field: str, factor: float = 1.0):
    return lambda p: getattr(p, field) * factor


def _zero(_p: PlantParameters) -> float:
    return 0.0


def _variables() -> tuple[Variable, ...]:
    inf = math.inf
    out = [
        Variable("supply_pressure_gauge_bar", "supply reservoir pressure, bar gauge",
                 0.0, 20.0, True, _set("supply_pressure_gauge_pa", PA_PER_BAR),
                 _field("supply_pressure_gauge_pa", 1.0 / PA_PER_BAR)),
        Variable("chamber_volume_factor", "times both chamber volumes (dead and full "
                 "stroke), spring rate divided by it", 0.0, inf, True, _chamber_volume, _one),
        Variable("chamber_spring_rate_factor", "times the chamber return spring rate",
                 0.0, inf, True, _scale("chamber_spring_rate_n_per_m"), _one),
        Variable("chamber_spring_preload_factor", "times the chamber return spring preload",
                 0.0, inf, False, _scale("chamber_spring_preload_n"), _one),
        Variable("pilot_volume_factor", "times the pilot chamber volume", 0.0, inf, True,
                 _scale("pilot_volume_m3"), _one),
    ]
    for orifice in ("supply_solenoid", "exhaust_solenoid", "relay_inlet", "relay_exhaust"):
        out.append(Variable(f"{orifice}_area_factor", f"times the {orifice.replace('_', ' ')}"
                            " flow area", 0.0, inf, True, _scale(f"{orifice}_area_m2"), _one))
    for orifice in ("supply_solenoid", "exhaust_solenoid", "relay_inlet", "relay_exhaust"):
        name = f"{orifice}_discharge_coefficient"
        out.append(Variable(name, f"discharge coefficient of the {orifice.replace('_', ' ')}",
                            0.0, 1.0, True, _set(name), _field(name)))
    for solenoid in ("supply", "exhaust"):
        name = f"{solenoid}_solenoid_time_constant_s"
        out.append(Variable(name, f"lag of the {solenoid} solenoid, s", 0.0, 0.1, True,
                            _set(name), _field(name)))
    out += [
        Variable("sensor_noise_std_bar", "white noise on the measured pressure, bar",
                 0.0, 1.0, False, None, _zero),
        Variable("sensor_offset_bar", "offset of the measured pressure, bar", -inf, inf,
                 False, None, _zero),
    ]
    return tuple(out)


#: Every variable a campaign may vary, in the order each sample draws them.
VARIABLES = _variables()
_BY_NAME = {v.name: v for v in VARIABLES}


# --------------------------------------------------------------------------- sampling

@dataclass(frozen=True)
class PlantSample:
    """One drawn variant: the plant, the sensor it is measured with, what was drawn."""

    index: int
    values: dict
    plant: PlantParameters
    sensor_noise_std_bar: float
    sensor_offset_bar: float
    noise_seed: int

    @property
    def name(self) -> str:
        return f"sample {self.index}"


@dataclass(frozen=True)
class PlantDistribution:
    """The distributions of a campaign (variables not named stay nominal) and its seed."""

    distributions: dict
    seed: int

    @classmethod
    def from_mapping(cls, doc: Mapping, where: str = "robustness configuration"
                     ) -> "PlantDistribution":
        """From ``{seed: 7, distributions: {variable: {distribution: ..., ...}, ...}}``."""
        if not isinstance(doc, Mapping):
            raise DistributionError(f"{where}: expected a mapping with 'seed' and "
                                    f"'distributions', got {type(doc).__name__}")
        unknown = sorted(set(doc) - {"seed", "distributions", "description"})
        if unknown:
            raise DistributionError(f"{where}: unknown keys {', '.join(unknown)} (known: "
                                    "seed, distributions, description)")
        seed = doc.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise DistributionError(f"{where}: seed must be an integer >= 0, got {seed!r}")
        specs = doc.get("distributions")
        if not isinstance(specs, Mapping) or not specs:
            raise DistributionError(f"{where}: 'distributions' must name at least one "
                                    "variable; known: " + ", ".join(_BY_NAME))
        dists = {}
        for name, spec in specs.items():
            if name not in _BY_NAME:
                raise DistributionError(f"{where}: unknown variable {name!r}; known: "
                                        + ", ".join(_BY_NAME))
            try:
                dist = Distribution.from_mapping(name, spec)
                _BY_NAME[name].check_support(dist)
            except DistributionError as exc:
                raise DistributionError(f"{where}: {exc}") from None
            dists[name] = dist
        return cls(distributions=dists, seed=seed)

    def draw_values(self, index: int) -> dict:
        """The drawn value of every configured variable for sample ``index``."""
        rng = np.random.default_rng([self.seed, index])
        uniforms = rng.random(len(VARIABLES))   # one per known variable, used or not
        out = {}
        for var, q in zip(VARIABLES, uniforms):
            dist = self.distributions.get(var.name)
            if dist is not None:
                # q in [0, 1): keep it off 0 for the normal's quantile
                out[var.name] = dist.quantile(min(max(float(q), 1e-15), 1.0 - 1e-15))
        return out

    def sample(self, index: int, base: PlantParameters) -> PlantSample:
        """Sample ``index`` applied to the nominal plant ``base``."""
        values = self.draw_values(index)
        plant = base
        for var in VARIABLES:
            if var.name in values and var.apply is not None:
                plant = var.apply(plant, values[var.name])
        # the noise of sample i is its own stream too
        noise_seed = int(np.random.default_rng([self.seed, index, 1]).integers(2 ** 31))
        return PlantSample(index=index, values=values, plant=plant,
                           sensor_noise_std_bar=values.get("sensor_noise_std_bar", 0.0),
                           sensor_offset_bar=values.get("sensor_offset_bar", 0.0),
                           noise_seed=noise_seed)

    def samples(self, count: int, base: PlantParameters) -> list[PlantSample]:
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise DistributionError(f"the number of samples must be an integer >= 1, got "
                                    f"{count!r}")
        return [self.sample(i, base) for i in range(count)]

    def nominal_values(self, base: PlantParameters) -> dict:
        """Each configured variable's value on the nominal plant (for the report)."""
        return {name: _BY_NAME[name].nominal(base) for name in self.distributions}

    def to_dict(self) -> dict:
        return {"seed": self.seed,
                "distributions": {k: d.to_dict() for k, d in self.distributions.items()}}
