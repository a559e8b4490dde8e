"""The paper-bench plant preset: identified with the paper's experiment, scored against Table 1.

``config/plant_paper_bench.yaml`` is a parameter set of the same first-principles plant
(:mod:`airbrake_ros.core.plant`) chosen so that the paper's own identification experiment
(section 3.2: order-10 inverse-repeat PRBS, bits held 0.12 s, magnitude 0.8, output every
0.01 s, a P controller holding 2, 3 and 4 bar, 5.8 bar supply), run on the ROS-free twin
of ``prbs_exciter`` (:func:`airbrake_ros.analysis.identification.simulate_point_record`)
and identified with the project's multirate q-Markov Cover, gives back the dynamics of the
paper's Table 1 (``config/lpv_paper.yaml``). The score (:func:`score_models`):

* at 3 and 4 bar, the poles of the identified Eq. 3 model against Table 1's (goal: within
  0.01 each);
* at every point, the unit step response of the identified model over 1 s against
  Table 1's, as a normalised RMS error ``||y_id - y_paper|| / ||y_paper - mean||`` (goal:
  below 10 %). At 2 bar that is the only goal: Table 1's 2 bar model has a pole at 1.0049
  that its four printed digits cannot pin down (paper README).

:func:`fit_preset` searches a few physically meaningful plant parameters (pilot volume and
bleed, relay bands and areas, chamber volume) for the smallest score; ``airbrake paper-bench``
runs it and prints the YAML values; doc/paper_reproduction.md gives the result.
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from airbrake_ros.analysis import identification as ident
from airbrake_ros.core.ident.prbs import PrbsParameters
from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.plant import PlantParameters

__all__ = ["PAPER_POINTS_BAR", "POLE_POINTS_BAR", "POLE_TOLERANCE", "NRMSE_GOAL",
           "STEP_SAMPLES", "FIT_PARAMETERS", "paper_experiment", "identify_preset",
           "pole_errors", "step_nrmse", "PointScore", "score_models", "with_values",
           "fit_preset", "fmvss_timings"]

#: The paper's operating points (bar gauge) and the ones whose poles are scored.
PAPER_POINTS_BAR = (2.0, 3.0, 4.0)
POLE_POINTS_BAR = (3.0, 4.0)
POLE_TOLERANCE = 0.01
NRMSE_GOAL = 0.10
#: 1 s of step response at the models' 0.01 s (samples 0 .. 100).
STEP_SAMPLES = 101

#: The parameters the fit moves, each with its plausible range (the search is in log
#: space inside it; doc/paper_reproduction.md justifies the bounds).
FIT_PARAMETERS: dict[str, tuple[float, float]] = {
    "pilot_volume_m3": (2.0e-6, 2.0e-5),              # 2-20 cm^3 above the diaphragm
    "relay_inlet_full_opening_m": (0.5e-3, 4.0e-3),   # inlet band 0.5-3.8 bar
    "relay_exhaust_full_opening_m": (0.2e-3, 4.0e-3),  # exhaust band 0.2-3.8 bar
    "relay_inlet_area_m2": (3.0e-6, 3.0e-5),          # 2-6 mm equivalent orifice
    "relay_exhaust_area_m2": (3.0e-6, 5.0e-5),        # 2-8 mm equivalent orifice
    "chamber_full_stroke_volume_m3": (0.4e-3, 2.0e-3),  # type 16-36 chamber plus hose
    "chamber_dead_volume_m3": (0.05e-3, 0.35e-3),     # clearance, port and hose
    # Cd*A of an always-open pilot bleed to atmosphere: 0.005-0.2 mm^2, a 0.1-0.6 mm
    # orifice (0 on the default plant; the log-space search starts at the lower bound)
    "pilot_bleed_effective_area_m2": (5.0e-9, 2.0e-7),
}


def paper_experiment(point_bar: float, **overrides) -> ident.PointExperiment:
    """Section 3.2's experiment at ``point_bar`` as ``airbrake identify`` runs it by
    default (P gain 0.3 /bar, 2 s settling, 3 s PRBS pre-roll, one whole period of the
    order-10 inverse-repeat PRBS, magnitude 0.8, bits of 0.12 s, output 0.01 s)."""
    prbs = PrbsParameters()
    values = dict(kp_per_bar=0.3, settling_s=2.0, preroll_s=3.0, excitation_periods=1,
                  prbs_order=prbs.prbs_order, prbs_magnitude=prbs.prbs_magnitude,
                  prbs_period_s=prbs.prbs_period_s, output_period_s=prbs.output_period_s,
                  prbs_variant=prbs.prbs_variant, prbs_seed=prbs.prbs_seed)
    values.update(overrides)
    return ident.PointExperiment(operating_point_gauge_bar=point_bar, **values)


def _identify_one(args) -> SecondOrderModel:
    plant, exp = args
    return ident.identify_point(ident.simulate_point_record(plant, exp)).model


def identify_preset(plant: PlantParameters, points_bar: Sequence[float] = PAPER_POINTS_BAR,
                    *, workers: int = 1, **experiment) -> list[SecondOrderModel]:
    """The Eq. 3 model identified at each point with the paper's experiment (on the
    offline twin of the bench); ``workers`` > 1 runs the points in parallel processes."""
    jobs = [(plant, paper_experiment(p, **experiment)) for p in points_bar]
    if workers <= 1:
        return [_identify_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return list(pool.map(_identify_one, jobs))


def _sorted_poles(model: SecondOrderModel) -> np.ndarray:
    return np.array(sorted(np.asarray(model.poles, dtype=complex),
                           key=lambda p: (-p.real, -p.imag)))


def pole_errors(model: SecondOrderModel, paper: SecondOrderModel) -> np.ndarray:
    """|pole - paper pole| for the two poles, matched in the order that fits best."""
    a, b = _sorted_poles(model), _sorted_poles(paper)
    straight = np.abs(a - b)
    crossed = np.abs(a[::-1] - b)
    return straight if straight.max() <= crossed.max() else crossed


def step_nrmse(model: SecondOrderModel, paper: SecondOrderModel,
               samples: int = STEP_SAMPLES) -> float:
    """NRMSE of the unit step response over ``samples`` (1 s): ``||y - y_p|| /
    ||y_p - mean(y_p)||`` (the fit of the identification toolbox, as a fraction off 1)."""
    y = model.step_response(samples)
    y_p = paper.step_response(samples)
    return float(np.linalg.norm(y - y_p) / np.linalg.norm(y_p - y_p.mean()))


@dataclass
class PointScore:
    point_bar: float
    poles: np.ndarray
    paper_poles: np.ndarray
    pole_error: float       # max over the two poles; nan where not scored
    step_nrmse: float

    @property
    def meets_goals(self) -> bool:
        poles_ok = math.isnan(self.pole_error) or self.pole_error <= POLE_TOLERANCE
        return poles_ok and self.step_nrmse <= NRMSE_GOAL


def score_models(models: Sequence[SecondOrderModel], paper_models: Sequence[SecondOrderModel]
                 ) -> list[PointScore]:
    """Per point: poles, the pole error (3 and 4 bar) and the step NRMSE against Table 1."""
    paper = {round(m.operating_point_gauge_bar, 6): m for m in paper_models}
    out = []
    for m in models:
        point = round(m.operating_point_gauge_bar, 6)
        p = paper[point]
        err = float(pole_errors(m, p).max()) if point in POLE_POINTS_BAR else math.nan
        out.append(PointScore(point, _sorted_poles(m), _sorted_poles(p), err,
                              step_nrmse(m, p)))
    return out


def residuals(scores: Sequence[PointScore]) -> np.ndarray:
    """The fit's residual vector: pole errors in units of the tolerance and step NRMSEs in
    units of the goal (each goal met means every entry below 1)."""
    r = []
    for s in scores:
        if not math.isnan(s.pole_error):
            r.append(s.pole_error / POLE_TOLERANCE)
        r.append(s.step_nrmse / NRMSE_GOAL)
    return np.array(r)


def with_values(plant: PlantParameters, values: dict[str, float]) -> PlantParameters:
    """``plant`` with ``values``; the spool's end stops moved out beyond the longer full
    opening when the bands widen (the stops must lie beyond both full openings)."""
    values = dict(values)
    longest = max(values.get("relay_inlet_full_opening_m", plant.relay_inlet_full_opening_m),
                  values.get("relay_exhaust_full_opening_m",
                             plant.relay_exhaust_full_opening_m))
    values.setdefault("spool_stroke_limit_m", max(plant.spool_stroke_limit_m, 1.05 * longest))
    return replace(plant, **values)


def fit_preset(start: PlantParameters, paper_models: Sequence[SecondOrderModel], *,
               names: Sequence[str] = tuple(FIT_PARAMETERS), workers: int = 3,
               max_evaluations: int = 60, log: Callable[[str], None] = print,
               **experiment) -> tuple[PlantParameters, list[PointScore]]:
    """Least squares (trust region, in log space within :data:`FIT_PARAMETERS`' bounds)
    of :func:`residuals` over the parameters ``names``, from ``start``."""
    from scipy.optimize import least_squares

    bounds = np.log([FIT_PARAMETERS[n] for n in names]).T
    with np.errstate(divide="ignore"):
        x0 = np.clip(np.log([getattr(start, n) for n in names]), bounds[0] + 1e-9,
                     bounds[1] - 1e-9)
    best: dict = {"cost": math.inf}

    def fun(x):
        plant = with_values(start, dict(zip(names, np.exp(x).tolist())))
        try:
            scores = score_models(identify_preset(plant, workers=workers, **experiment),
                                  paper_models)
            r = residuals(scores)
        except (ValueError, FloatingPointError, ArithmeticError) as exc:
            log(f"fit: {exc}")
            return np.full(5, 1e2)
        cost = float(r @ r)
        if cost < best["cost"]:
            best.update(cost=cost, plant=plant, scores=scores)
        log("fit: " + ", ".join(f"{n}={v:.4g}" for n, v in zip(names, np.exp(x)))
            + f" -> cost {cost:.3f} (max {r.max():.2f})")
        return r
    least_squares(fun, x0, bounds=bounds, diff_step=0.03, max_nfev=max_evaluations,
                  x_scale=1.0)
    return best["plant"], best["scores"]


def _sample_cost(args):
    plant, paper_models, experiment = args
    try:
        scores = score_models(identify_preset(plant, **experiment), paper_models)
    except (ValueError, FloatingPointError, ArithmeticError):
        return math.inf, None
    r = residuals(scores)
    return float(r @ r), scores


def sample_preset(start: PlantParameters, paper_models: Sequence[SecondOrderModel], *,
                  names: Sequence[str] = tuple(FIT_PARAMETERS), samples: int = 30,
                  spread: float = 1.0, seed: int = 1, workers: int = 3,
                  log: Callable[[str], None] = print, **experiment):
    """The global stage of the fit: a Latin hypercube (``scipy.stats.qmc``) of ``samples``
    parameter sets, log-uniform within a factor e^``spread`` of ``start`` (clipped to
    :data:`FIT_PARAMETERS`), scored in ``workers`` processes. The objective is rough (the
    0.8 PRBS drives the plant over its whole range; small changes can flip an identified
    pole pair from real to complex), so a gradient-free global stage comes first.
    Returns [(cost, plant, scores)] sorted by cost, ``start`` included."""
    from scipy.stats import qmc

    bounds = np.log([FIT_PARAMETERS[n] for n in names]).T
    with np.errstate(divide="ignore"):
        x0 = np.clip(np.log([getattr(start, n) for n in names]), bounds[0], bounds[1])
    unit = qmc.LatinHypercube(d=len(names), seed=seed).random(samples)
    xs = np.clip(x0 + spread * (2.0 * unit - 1.0), bounds[0], bounds[1])
    plants = [start] + [with_values(start, dict(zip(names, np.exp(x).tolist()))) for x in xs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        costs = list(pool.map(_sample_cost, [(p, paper_models, experiment) for p in plants]))
    out = sorted(((c, p, s) for (c, s), p in zip(costs, plants)), key=lambda t: t[0])
    for cost, plant, _s in out[:5]:
        log("sample: " + ", ".join(f"{n}={getattr(plant, n):.4g}" for n in names)
            + f" -> cost {cost:.3f}")
    return out


def fmvss_timings(plant: PlantParameters) -> dict[str, float]:
    """The timings of doc/plant_model.md section 6 with the valve fully open (s):
    0 -> 4.1 bar gauge (FMVSS 121 S5.3.3: 0.45 s), the 10-90 % time of 0 -> 4 bar, and
    the release 5.8 -> 0.345 bar gauge (FMVSS 121 S5.3.4: 0.55 s)."""
    from airbrake_ros.core.plant import ValvePlant
    from airbrake_ros.core.units import PA_PER_BAR

    valve = ValvePlant(plant, dt_s=0.001)
    valve.reset()
    gauge = []
    for _ in range(3000):
        valve.step(1.0, 0.0)
        gauge.append(valve.chamber_pressure_gauge_pa / PA_PER_BAR)
    g = np.array(gauge)
    t = (np.arange(g.size) + 1) * valve.dt_s

    def first(mask):
        return float(t[np.argmax(mask)]) if mask.any() else math.inf
    apply_s = first(g >= 4.1)
    rise_s = first(g >= 3.6) - first(g >= 0.4)
    valve.reset(plant.atmospheric_pressure_pa + plant.supply_pressure_gauge_pa)
    gauge = []
    for _ in range(3000):
        valve.step(0.0, 1.0)
        gauge.append(valve.chamber_pressure_gauge_pa / PA_PER_BAR)
    release_s = first(np.array(gauge) < 0.345)
    return {"apply_0_to_4p1_bar_s": apply_s, "rise_10_90_0_to_4_bar_s": rise_s,
            "release_5p8_to_0p345_bar_s": release_s}


#: The gains of the Eq. 1 PID searched by :func:`tune_pid` (log space within the bounds).
PID_SEARCH: dict[str, tuple[float, float]] = {
    "kp_per_bar": (0.05, 5.0), "ki_per_bar_s": (0.01, 20.0), "kd_s_per_bar": (1e-4, 0.5),
    "integral_band_bar": (0.05, 2.0)}


def pid_objective(rows) -> float:
    """What the PID is tuned for on the paper's steps: the IAE of every step (bar s) plus
    five times each overshoot (bar) beyond 2 % of the step (a fast but clean answer)."""
    total = 0.0
    for r in rows:
        step = abs(r.target_bar - r.start_pressure_bar)
        over = 0.0 if math.isnan(r.overshoot_bar) else max(0.0, r.overshoot_bar - 0.02 * step)
        total += r.iae_bar_s + 5.0 * over
    return total


def tune_pid(plant: PlantParameters, start, *, scenario: str = "paper_steps",
             max_evaluations: int = 150, log: Callable[[str], None] = print):
    """Nelder-Mead of :func:`pid_objective` over :data:`PID_SEARCH` from the PID
    parameters ``start`` (a :class:`~airbrake_ros.core.control.pid.PidParameters`), on the
    offline twin with ``plant``; the paper's PID of section 5 ("tuned with the
    optimization parameters"), here for this plant. Returns (best parameters, objective)."""
    from scipy.optimize import minimize

    from airbrake_ros.analysis.comparison import offline_run
    from airbrake_ros.core.control.pid import PidController
    from airbrake_ros.core.units import PA_PER_BAR

    names = list(PID_SEARCH)
    lo, hi = np.log([PID_SEARCH[n] for n in names]).T

    def params_of(x):
        values = np.exp(np.clip(x, lo, hi))
        return replace(start, **dict(zip(names, values.tolist())))

    def fun(x):
        pid = PidController(params_of(x))
        _rec, rows = offline_run(
            lambda t, r, y: pid.make_step(y / PA_PER_BAR, r / PA_PER_BAR), scenario, plant)
        value = pid_objective(rows) + 10.0 * float(np.sum(np.maximum(0, x - hi)
                                                          + np.maximum(0, lo - x)))
        log("pid: " + ", ".join(f"{n}={v:.4g}" for n, v in zip(names, np.exp(x)))
            + f" -> {value:.4f}")
        return value
    x0 = np.clip(np.log([max(getattr(start, n), 1e-4) for n in names]), lo, hi)
    best = minimize(fun, x0, method="Nelder-Mead",
                    options={"maxfev": max_evaluations, "xatol": 1e-3, "fatol": 1e-4,
                             "initial_simplex": np.vstack([x0] + [x0 + 0.5 * np.eye(len(x0))[i]
                                                                  for i in range(len(x0))])})
    return params_of(best.x), float(best.fun)


def identified_lpv(plant: PlantParameters, *, workers: int = 1, **experiment):
    """The project's own pipeline on the preset: the paper's experiment at 2, 3 and 4 bar
    on the offline twin, the q-Markov models at full precision, as an LPV model."""
    from airbrake_ros.core.models import lpv

    models = identify_preset(plant, workers=workers, **experiment)
    exp = paper_experiment(PAPER_POINTS_BAR[0], **experiment)
    return lpv.LpvModel(
        models=list(models),
        source="identified from config/plant_paper_bench.yaml on the offline twin "
        "(analysis.paper_bench.identified_lpv, q-Markov Cover)",
        metadata={"kp_per_bar": exp.kp_per_bar, "prbs_order": exp.prbs_order,
                  "prbs_magnitude": exp.prbs_magnitude, "prbs_period_s": exp.prbs_period_s,
                  "supply_pressure_gauge_bar": plant.supply_pressure_gauge_pa / 1e5})


def run_comparison(plant: PlantParameters, controllers: Sequence[str], scenario: str):
    """Each controller spec (``pid:pid_paper_bench.yaml``, ...) on ``scenario`` around the
    offline twin with ``plant``: ({label: step metrics}, {label: loop record})."""
    from airbrake_ros.analysis import comparison

    rows, records = {}, {}
    for spec in controllers:
        label = comparison.controller_label(spec)
        records[label], rows[label] = comparison.offline_run(spec, scenario, plant)
    return rows, records


def faster_per_step(baseline, candidate) -> list[dict]:
    """Step by step: the 10-90 % rise (charge) or fall (discharge) time of ``baseline``
    (the PID) and ``candidate`` (the MPC), and whether the candidate is faster (the
    paper's claim of section 5, Fig. 6)."""
    out = []
    for b, c in zip(baseline, candidate):
        out.append({"step": f"{b.direction} {b.start_pressure_bar:.1f}->{b.target_bar:.1f}",
                    "baseline_s": b.rise_time_s, "candidate_s": c.rise_time_s,
                    "faster": bool(c.rise_time_s < b.rise_time_s)})
    return out
