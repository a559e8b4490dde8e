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
           "fit_preset", "fmvss_timings", "table1_experiment_swing", "PARETO_GRID",
           "relay_band_opening_m", "pareto_plants", "ParetoRow", "pareto_row", "mark_pareto",
           "pareto_sweep", "TABLE1_PATH_VALUES", "linearised_path", "table1_path"]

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


# ------------------------------------------------- why the preset cannot reach every goal

def table1_experiment_swing(paper_models: Sequence[SecondOrderModel], *, kp_per_bar: float,
                            prbs_magnitude: float) -> list[tuple[float, float, float, float]]:
    """Table 1's own models in the paper's experiment (section 3.2): the chamber pressure
    range (bar gauge) each linear model would run through in the P loop, over one whole
    period of the PRBS after one period of settling, with the command clamped to -1..1 and
    the PWM dead band of section 2.2 (the loop of the identification's validation).

    A physical chamber stays between atmosphere (0 bar gauge) and the supply: where this
    range leaves [0, supply], no plant can answer the experiment as Table 1's model does,
    whatever its parameters (doc/paper_reproduction.md section 2.4). The fastest change of
    the pressure (bar/s) is what the relay must deliver inside its proportional band.
    Returns [(point, lowest, highest, fastest rate)] in bar gauge and bar/s."""
    from airbrake_ros.core.ident.prbs import PrbsSignal

    out = []
    for model in paper_models:
        point = model.operating_point_gauge_bar
        exp = paper_experiment(point, kp_per_bar=kp_per_bar, prbs_magnitude=prbs_magnitude)
        signal = PrbsSignal(exp.prbs)
        n = signal.period_samples
        excitation = np.tile(np.repeat(signal.values, signal.hold_samples), 2)
        y = ident._linear_closed_loop(model, kp_per_bar, excitation, np.zeros(2 * n))[n:]
        rate = float(np.abs(np.diff(y)).max()) / exp.output_period_s
        out.append((point, point + float(y.min()), point + float(y.max()), rate))
    return out


#: The grid of :func:`pareto_sweep`: the relay's proportional band (both seats, bar of
#: pilot-chamber difference at full opening), its seat areas (inlet, exhaust) and the pilot
#: volume, each over its plausible range (FIT_PARAMETERS), around the preset.
PARETO_GRID: dict[str, tuple] = {
    "relay_band_bar": (0.5, 1.5, 3.8),
    "relay_areas_mm2": ((12.0, 20.0), (25.0, 40.0)),
    "pilot_volume_cm3": (3.4, 10.0),
}


#: Over the preset: the relay and pilot that make the linearised path Table 1's
#: (:func:`linearised_path`): a 3.75 bar proportional band on both seats (4 mm of spool
#: travel at the default spring and diaphragm; the stops moved to 4.2 mm) with 25 / 40 mm²
#: seats (5.6 / 7.1 mm equivalent orifices) on the preset's 0.94 L: a 0.11 s lag on both
#: sides; a 10 cm³ pilot: 47 / 28 bar/s per unit duty (Table 1: 0.12-0.13 s, 37-46 bar/s).
#: doc/paper_reproduction.md section 2.4: small-signal it identifies Table 1's 3 bar
#: numerator; under the 0.8 PRBS it does not.
TABLE1_PATH_VALUES: dict[str, float] = {
    "relay_inlet_full_opening_m": 4.0e-3, "relay_exhaust_full_opening_m": 4.0e-3,
    "spool_stroke_limit_m": 4.2e-3, "relay_inlet_area_m2": 25e-6,
    "relay_exhaust_area_m2": 40e-6, "pilot_volume_m3": 10e-6}


def relay_band_opening_m(plant: PlantParameters, band_bar: float) -> float:
    """The full opening (m) that gives the relay a proportional band of ``band_bar``:
    k_s (x_full - x_ov) / A_d = band (doc/plant_model.md section 3.5)."""
    return (band_bar * 1e5 * plant.relay_diaphragm_area_m2 / plant.spool_spring_rate_n_per_m
            + plant.relay_overlap_m)


def pareto_plants(start: PlantParameters, grid: dict[str, tuple] = PARETO_GRID
                  ) -> list[tuple[str, PlantParameters]]:
    """``start`` (labelled 'preset') and every combination of :data:`PARETO_GRID` over it."""
    import itertools

    out = [("preset", start)]
    for band, (a_in, a_ex), v_p in itertools.product(
            grid["relay_band_bar"], grid["relay_areas_mm2"], grid["pilot_volume_cm3"]):
        x = relay_band_opening_m(start, band)
        values = {"relay_inlet_full_opening_m": x, "relay_exhaust_full_opening_m": x,
                  "relay_inlet_area_m2": a_in * 1e-6, "relay_exhaust_area_m2": a_ex * 1e-6,
                  "pilot_volume_m3": v_p * 1e-6}
        out.append((f"band {band:g} bar, {a_in:g}/{a_ex:g} mm2, V_p {v_p:g} cm3",
                    with_values(start, values)))
    return out


@dataclass
class ParetoRow:
    label: str
    prbs_magnitude: float
    slow_pole_error_3bar: float    # |slowest identified pole - 0.9866| at 3 bar
    max_pole_error: float          # over 3 and 4 bar, as the fit scores it
    theta1_ratio: float            # mean over 2, 3, 4 bar of theta1 / Table 1's theta1
    max_step_nrmse: float          # over 2, 3, 4 bar
    cost: float                    # the fit's objective (sum of squared residuals)
    theta: tuple = ()              # per point: theta1..theta4
    step_nrmse: tuple = ()         # per point (2, 3, 4 bar)
    pareto: bool = False


def pareto_row(label: str, magnitude: float, models: Sequence[SecondOrderModel],
               paper_models: Sequence[SecondOrderModel]) -> ParetoRow:
    """The figures of one sweep point (see :class:`ParetoRow`)."""
    paper = {round(m.operating_point_gauge_bar, 6): m for m in paper_models}
    scores = score_models(models, paper_models)
    by_point = {round(m.operating_point_gauge_bar, 6): m for m in models}
    slow = _sorted_poles(by_point[3.0])[0] if 3.0 in by_point else math.nan
    ratio = float(np.mean([m.theta[0] / paper[p].theta[0] for p, m in by_point.items()]))
    r = residuals(scores)
    return ParetoRow(label, magnitude,
                     float(abs(slow - _sorted_poles(paper[3.0])[0])),
                     float(np.nanmax([s.pole_error for s in scores])), ratio,
                     float(max(s.step_nrmse for s in scores)), float(r @ r),
                     tuple(tuple(round(v, 6) for v in m.theta) for m in models),
                     tuple(round(s.step_nrmse, 4) for s in scores))


def mark_pareto(rows: Sequence[ParetoRow]) -> list[ParetoRow]:
    """Flags the rows no other row of the same PRBS magnitude beats in all three of: the
    3 bar slow pole error, |log theta1 ratio| (a tenfold theta1 counts as much as a tenth;
    a theta1 of the wrong sign, a zero outside the unit circle on the wrong side, counts
    as infinitely far) and the largest step NRMSE."""
    def key(r):
        ratio = abs(math.log(r.theta1_ratio)) if r.theta1_ratio > 0 else math.inf
        return (r.slow_pole_error_3bar, ratio, r.max_step_nrmse)
    for r in rows:
        mine = key(r)
        r.pareto = not any(
            o is not r and o.prbs_magnitude == r.prbs_magnitude
            and all(a <= b for a, b in zip(key(o), mine)) and key(o) != mine for o in rows)
    return list(rows)


def _pareto_job(args):
    label, plant, magnitude, paper_models = args
    try:
        models = identify_preset(plant, prbs_magnitude=magnitude)
    except (ValueError, FloatingPointError, ArithmeticError) as exc:
        return label, magnitude, exc
    return label, magnitude, pareto_row(label, magnitude, models, paper_models)


def pareto_sweep(start: PlantParameters, paper_models: Sequence[SecondOrderModel], *,
                 magnitudes: Sequence[float] = (0.8,), grid: dict[str, tuple] = PARETO_GRID,
                 workers: int = 2, log: Callable[[str], None] = print) -> list[ParetoRow]:
    """The paper's experiment (P 0.3 /bar) at each PRBS magnitude on every plant of
    :func:`pareto_plants`, scored with :func:`pareto_row`, the front marked."""
    jobs = [(label, plant, mag, paper_models)
            for mag in magnitudes for label, plant in pareto_plants(start, grid)]
    rows = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for label, mag, row in pool.map(_pareto_job, jobs):
            if isinstance(row, Exception):
                log(f"pareto: {label}, PRBS {mag:g}: {row}")
                continue
            log(f"pareto: {label}, PRBS {mag:g}: slow pole error {row.slow_pole_error_3bar:.4f},"
                f" theta1 x{row.theta1_ratio:.2f}, NRMSE {100 * row.max_step_nrmse:.0f} %")
            rows.append(row)
    return mark_pareto(rows)


def linearised_path(plant: PlantParameters, point_bar: float) -> dict[str, float]:
    """The plant's command-to-chamber path near ``point_bar`` (bar gauge), regime 3, as the
    two lags of a relative-degree-2 model (doc/paper_reproduction.md section 2.4):

    * the pilot integrates the solenoid flow: its rate per unit duty (bar/s) on the supply
      side, R T_a q(Cd A_s; p_s -> p) / V_p, and on the exhaust side (to atmosphere);
    * the relay makes the chamber follow the pilot with a first-order lag while
      |p_p - p_b| is inside its proportional band B: tau = V B / (gamma R T q_full), with
      q_full the flow of the fully open seat at the point (supply -> chamber for the
      inlet, chamber -> atmosphere for the exhaust), T the supply temperature on charging
      and the wall temperature on venting;
    * beyond the band the chamber slews at its fully open rate, gamma R T q_full / V
      (bar/s), which is B / tau.

    Table 1's models are this structure with a pilot rate of 35-41 bar/s per unit command
    and a lag of 0.13 s (its fast pole, 0.925 at 10 ms) on both sides."""
    from airbrake_ros.core.plant import orifice_mass_flow

    kw = dict(gamma=plant.heat_capacity_ratio, gas_constant=plant.gas_constant_j_per_kg_k,
              laminar_pressure_ratio=plant.laminar_pressure_ratio)
    p = plant.atmospheric_pressure_pa + point_bar * 1e5
    ps, pa = plant.supply_pressure_pa, plant.atmospheric_pressure_pa
    ts, ta = plant.supply_temperature_k, plant.ambient_temperature_k
    r, gamma = plant.gas_constant_j_per_kg_k, plant.heat_capacity_ratio
    pilot_scale = r * ta / plant.pilot_volume_m3 / 1e5
    supply = orifice_mass_flow(plant.supply_solenoid_discharge_coefficient
                               * plant.supply_solenoid_area_m2, ps, ts, p, ta, **kw)
    exhaust = orifice_mass_flow(plant.exhaust_solenoid_discharge_coefficient
                                * plant.exhaust_solenoid_area_m2, p, ta, pa, ta, **kw)
    inlet = orifice_mass_flow(plant.relay_inlet_discharge_coefficient
                              * plant.relay_inlet_area_m2, ps, ts, p, ts, **kw)
    vent = orifice_mass_flow(plant.relay_exhaust_discharge_coefficient
                             * plant.relay_exhaust_area_m2, p, ta, pa, ta, **kw)
    volume = plant.chamber_full_stroke_volume_m3
    slew_in = gamma * r * ts * inlet / volume / 1e5
    slew_ex = gamma * r * ta * vent / volume / 1e5
    k_over_a = plant.spool_spring_rate_n_per_m / plant.relay_diaphragm_area_m2 / 1e5
    band_in = k_over_a * (plant.relay_inlet_full_opening_m - plant.relay_overlap_m)
    band_ex = k_over_a * (plant.relay_exhaust_full_opening_m - plant.relay_overlap_m)
    return {"pilot_rate_supply_bar_s": pilot_scale * supply,
            "pilot_rate_exhaust_bar_s": pilot_scale * exhaust,
            "relay_band_inlet_bar": band_in, "relay_band_exhaust_bar": band_ex,
            "relay_lag_charge_s": band_in / slew_in, "relay_lag_vent_s": band_ex / slew_ex,
            "chamber_slew_charge_bar_s": slew_in, "chamber_slew_vent_bar_s": slew_ex}


def table1_path(model: SecondOrderModel) -> dict[str, float]:
    """Table 1's row read as that structure: the lag from its fast pole (s) and the pilot
    rate from (theta1 + theta2) / (1 - fast pole) per sample (bar/s per unit command)."""
    poles = _sorted_poles(model)
    fast = float(poles[-1].real)
    ts = model.sample_time_s
    return {"relay_lag_s": -ts / math.log(fast),
            "pilot_rate_bar_s": (model.theta[0] + model.theta[1]) / (1.0 - fast) / ts}
