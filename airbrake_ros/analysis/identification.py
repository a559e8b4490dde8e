"""The analysis of ``airbrake identify``: q-Markov models and their validation from PRBS records.

For each operating point (paper section 3.2):

1. an experiment on the bench: ``prbs_exciter`` holds the chamber at the point with a P
   controller and adds the held PRBS to its output; the run is recorded to a bag whose
   ``metadata.yaml`` ``custom_data`` describes the excitation, so that the identification
   can be redone from the bag alone (``--from-bag``);
2. from the bag, the whole PRBS periods after settling and pre-roll: the excitation e(k)
   and the chamber pressure deviation y(k) (bar, mean removed), checked for saturation;
3. the multirate q-Markov Cover of the closed loop e -> y and the open-loop plant
   recovered with the known P gain (``airbrake_ros.core.ident.qmarkov``), giving Eq. 3;
4. validation against the nonlinear plant, offline: the identified model and the plant in
   the same P loop, on a fresh PRBS (another seed, order 7) and on steps of the
   excitation (+m, 0, -m, 0 for a second each): NRMSE fit in percent.

The models are assembled into the LPV model (``airbrake_ros.core.models.lpv``), written with its
report. Nothing is written half: every output is written to a temporary file and renamed,
and the LPV file is only written when every point succeeded, so a failed identification
leaves the previous parameter file untouched.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from airbrake_ros.core.closed_loop import simulate
from airbrake_ros.core.ident import qmarkov
from airbrake_ros.core.ident.arx import arx_least_squares
from airbrake_ros.core.ident.fit import nrmse_fit_percent
from airbrake_ros.core.ident.prbs import PrbsParameters, PrbsSignal
from airbrake_ros.core.models import lpv
from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.parameters import build
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics


@dataclass
class PointExperiment:
    """Everything the identification needs to know about one recorded experiment."""

    operating_point_gauge_bar: float
    kp_per_bar: float
    settling_s: float
    preroll_s: float
    excitation_periods: int
    prbs_order: int
    prbs_magnitude: float
    prbs_period_s: float
    output_period_s: float
    prbs_variant: str
    prbs_seed: int

    @property
    def prbs(self) -> PrbsParameters:
        return build(PrbsParameters, {k: getattr(self, k) for k in (
            "prbs_order", "prbs_magnitude", "prbs_period_s", "output_period_s",
            "prbs_variant", "prbs_seed")})

    @property
    def duration_s(self) -> float:
        period_s = PrbsSignal(self.prbs).period_s
        return self.settling_s + self.preroll_s + self.excitation_periods * period_s

    def exciter_args(self) -> list[str]:
        args = []
        for key, value in asdict(self).items():
            args += ["-p", f"{key}:={value}"]
        return args

    def custom_data(self) -> list[str]:
        return [f"airbrake.identification.{k}={v}" for k, v in asdict(self).items()]

    @classmethod
    def from_custom_data(cls, data: dict[str, str], where: str) -> "PointExperiment":
        prefix = "airbrake.identification."
        values = {k[len(prefix):]: v for k, v in data.items() if k.startswith(prefix)}
        kwargs = {}
        for name, field_type in cls.__annotations__.items():
            if name not in values:
                raise qmarkov.IdentificationError(
                    f"{where}: metadata.yaml custom_data has no '{prefix}{name}': not a bag "
                    "recorded by 'airbrake identify' (record one, or pass the experiment)")
            kind = {"float": float, "int": int, "str": str}[field_type]
            kwargs[name] = kind(values[name])
        return cls(**kwargs)


@dataclass
class PointRecord:
    """Whole excitation periods of one experiment, sample k = 0 .. n-1."""

    experiment: PointExperiment
    excitation: np.ndarray          # e(k), the PRBS added to u
    pressure_gauge_bar: np.ndarray  # y(k), chamber pressure
    u: np.ndarray                   # valve command actually sent (clamped)

    @property
    def output_deviation_bar(self) -> np.ndarray:
        """y(k) minus its mean over the whole periods (the identification's output)."""
        return self.pressure_gauge_bar - self.pressure_gauge_bar.mean()


def load_point_record(bag_dir: Path) -> PointRecord:
    """The whole excitation periods of an identification bag, from ControllerStatus.

    Each status carries the sample it answered (measured and reference pressure), the
    excitation and the unclamped command, so input and output are aligned by construction.
    """
    from airbrake_ros.bag.reader import bag_summary, read_messages

    summary = bag_summary(bag_dir)
    exp = PointExperiment.from_custom_data(summary["custom_data"], str(bag_dir))
    ts = exp.output_period_s
    first = round(exp.settling_s / ts) + round(exp.preroll_s / ts)
    n = exp.excitation_periods * PrbsSignal(exp.prbs).period_samples
    rows: dict[int, tuple[float, float, float]] = {}
    for _topic, _type, _t, msg in read_messages(str(bag_dir),
                                                 topics=[topics.resolve(topics.CONTROLLER_STATUS)]):
        if msg.controller != "prbs":
            continue
        k = msg.sequence - 1 - first
        if 0 <= k < n:
            deviation = (msg.measured_pressure_pa - msg.reference_pa) / PA_PER_BAR
            rows[k] = (exp.operating_point_gauge_bar + deviation, msg.excitation,
                       min(max(msg.u_unclamped, -1.0), 1.0))
    missing = [k for k in range(n) if k not in rows]
    if missing:
        raise qmarkov.IdentificationError(
            f"{bag_dir}: {len(missing)} of {n} excitation samples are missing (first k="
            f"{missing[0]}): the record is shorter than {exp.excitation_periods} whole PRBS "
            f"period(s); record longer or use a lower PRBS order")
    data = np.array([rows[k] for k in range(n)])
    return PointRecord(experiment=exp, pressure_gauge_bar=data[:, 0], excitation=data[:, 1],
                       u=data[:, 2])


def simulate_point_record(plant: PlantParameters, exp: PointExperiment) -> PointRecord:
    """The experiment of ``exp`` on the offline plant (no ROS): same loop as the exciter.

    The ROS-free twin of a recorded experiment, sample for sample the arithmetic of
    ``prbs_exciter`` in lockstep, used by tests and to design experiments quickly.
    """
    signal = PrbsSignal(exp.prbs)
    ts = exp.output_period_s
    first = round(exp.settling_s / ts) + round(exp.preroll_s / ts)
    preroll = round(exp.preroll_s / ts)
    n = exp.excitation_periods * signal.period_samples
    op_pa = exp.operating_point_gauge_bar * PA_PER_BAR
    excitation = np.zeros(first + n)

    def controller(t, r, y):
        step = round(t / ts)
        k = step - first
        e = signal(k) if -preroll <= k < n else 0.0
        excitation[step] = e
        return min(max(exp.kp_per_bar * (r - y) / PA_PER_BAR + e, -1.0), 1.0)
    rec = simulate(plant, controller, lambda t: op_pa, (first + n - 1) * ts,
                   control_period_s=ts, initial_gauge_pa=op_pa)
    return PointRecord(experiment=exp, excitation=excitation[first:],
                       pressure_gauge_bar=rec.pressure_pa[first:] / PA_PER_BAR, u=rec.u[first:])


@dataclass
class PointResult:
    experiment: PointExperiment
    model: SecondOrderModel
    identification: object          # qmarkov.IdentificationResult
    arx_theta: tuple                # the independent least-squares ARX estimate
    warnings: list
    fit_prbs_percent: float = math.nan
    fit_steps_percent: float = math.nan
    fit_ceiling_percent: float = math.nan   # best any Eq. 3 model does on the same data
    identify_s: float = math.nan
    validation: object = None       # its ValidationData (the plot shows its beginning)


def identify_point(record: PointRecord, *, order: int = 2, q: int | None = None
                   ) -> PointResult:
    """q-Markov Cover of the closed loop, open-loop Eq. 3 model, saturation checks."""
    exp = record.experiment
    prbs = exp.prbs
    signal = PrbsSignal(prbs)
    warnings = list(qmarkov.check_saturation(
        record.u, record.pressure_gauge_bar, u_limits=(-1.0, 1.0),
        y_limits=(0.0, None)))
    start = time.perf_counter()
    result = qmarkov.identify(
        record.excitation, record.output_deviation_bar, hold_samples=signal.hold_samples,
        sequence_period=signal.values.size, order=order, q=q,
        feedback_gain=exp.kp_per_bar, sample_time_s=prbs.output_period_s)
    elapsed = time.perf_counter() - start
    theta = tuple(float(v) for v in result.theta)
    model = SecondOrderModel(*theta, sample_time_s=prbs.output_period_s,
                             operating_point_gauge_pa=exp.operating_point_gauge_bar * PA_PER_BAR)
    num, den = arx_least_squares(record.u, record.output_deviation_bar)
    return PointResult(experiment=exp, model=model, identification=result,
                       arx_theta=tuple(float(v) for v in (*num[1:], *den[1:])),
                       identify_s=elapsed,
                       warnings=warnings + list(result.warnings))


def _linear_closed_loop(model, kp: float, excitation, reference_dev_bar,
                        pwm_deadband: float = 0.1) -> np.ndarray:
    """y(k) of the linear model in the P loop u = clamp(kp (r - y) + e).

    The PWM rule's dead band (section 2.2: |u| <= 0.1 closes both solenoids) is part of
    the known actuator, not of the identified dynamics, so it is applied here too.
    Plain floats: the loop runs thousands of times inside the fit-ceiling search.
    """
    ss = model.to_state_space()
    (a11, a12), (a21, a22) = ss.A.tolist()
    b1, b2 = ss.B.ravel().tolist()
    c1, c2 = ss.C.ravel().tolist()
    x1 = x2 = 0.0
    out = []
    for e, r in zip(np.asarray(excitation, dtype=float).tolist(),
                    np.asarray(reference_dev_bar, dtype=float).tolist()):
        y = c1 * x1 + c2 * x2
        out.append(y)
        u = kp * (r - y) + e
        u = -1.0 if u < -1.0 else (1.0 if u > 1.0 else u)
        if -pwm_deadband <= u <= pwm_deadband:
            u = 0.0
        x1, x2 = a11 * x1 + a12 * x2 + b1 * u, a21 * x1 + a22 * x2 + b2 * u
    return np.array(out)


@dataclass
class ValidationData:
    """The nonlinear plant's answers to the two validation inputs, in the P loop."""

    kp_per_bar: float
    prbs_excitation: np.ndarray   # fresh PRBS (pre-roll included)
    prbs_measured_bar: np.ndarray  # y over the scored part (after the pre-roll)
    preroll: int
    step_excitation: np.ndarray   # +m, 0, -m, 0 for a second each
    step_measured_bar: np.ndarray  # y - operating point


def validation_data(plant: PlantParameters, exp: PointExperiment) -> ValidationData:
    """Run the validation inputs on the nonlinear plant (offline twin of the bench)."""
    fresh = PrbsSignal(build(PrbsParameters, {
        "prbs_order": 7, "prbs_magnitude": exp.prbs_magnitude,
        "prbs_period_s": exp.prbs_period_s, "output_period_s": exp.output_period_s,
        "prbs_variant": "inverse_repeat", "prbs_seed": 5}))
    ts = exp.output_period_s
    op_pa = exp.operating_point_gauge_bar * PA_PER_BAR
    kp = exp.kp_per_bar
    preroll = round(exp.preroll_s / ts)

    def prbs_controller(t, r, y):
        k = round(t / ts) - preroll
        return min(max(kp * (r - y) / PA_PER_BAR + fresh(k), -1.0), 1.0)
    n = preroll + fresh.period_samples
    rec = simulate(plant, prbs_controller, lambda t: op_pa, (n - 1) * ts,
                   control_period_s=ts, initial_gauge_pa=op_pa)
    prbs_measured = rec.pressure_pa[preroll:] / PA_PER_BAR
    e = np.array([fresh(k) for k in range(-preroll, fresh.period_samples)])
    second = round(1.0 / ts)
    pattern = np.concatenate([np.full(second, v) for v in
                              (0.0, exp.prbs_magnitude, 0.0, -exp.prbs_magnitude, 0.0)])
    rec = simulate(plant, lambda t, r, y: min(max(
        kp * (r - y) / PA_PER_BAR + pattern[min(round(t / ts), pattern.size - 1)], -1.0), 1.0),
        lambda t: op_pa, (pattern.size - 1) * ts, control_period_s=ts,
        initial_gauge_pa=op_pa)
    return ValidationData(kp_per_bar=kp, prbs_excitation=e, prbs_measured_bar=prbs_measured,
                          preroll=preroll, step_excitation=pattern,
                          step_measured_bar=(rec.pressure_pa - op_pa) / PA_PER_BAR)


def _prbs_residual(model, data: ValidationData) -> np.ndarray:
    predicted = _linear_closed_loop(model, data.kp_per_bar, data.prbs_excitation,
                                    np.zeros(data.prbs_excitation.size))[data.preroll:]
    measured = data.prbs_measured_bar
    return (measured - measured.mean()) - (predicted - predicted.mean())


def fit_percent(model, data: ValidationData) -> tuple[float, float]:
    """NRMSE fit (%) of ``model`` on the fresh PRBS and on the excitation steps."""
    measured = data.prbs_measured_bar
    fit_prbs = 100.0 * (1.0 - np.linalg.norm(_prbs_residual(model, data))
                        / np.linalg.norm(measured - measured.mean()))
    predicted = _linear_closed_loop(model, data.kp_per_bar, data.step_excitation,
                                    np.zeros(data.step_excitation.size))
    fit_steps = nrmse_fit_percent(data.step_measured_bar, predicted)
    return float(fit_prbs), float(fit_steps)


def validate_point(model, plant: PlantParameters, exp: PointExperiment) -> tuple[float, float]:
    """NRMSE fit (%) of model vs nonlinear plant: fresh PRBS, and excitation steps."""
    return fit_percent(model, validation_data(plant, exp))


def fit_ceiling_percent(model, data: ValidationData, max_evaluations: int = 1500) -> float:
    """The best PRBS fit any Eq. 3 model reaches on this validation data.

    Output-error least squares of theta1..theta4 on the validation record itself, started
    from ``model``: an upper bound on what identification can achieve with a second-order
    linear model on this plant and input (the rest is nonlinearity), not a model to use.
    """
    from scipy.optimize import least_squares

    ts, op = model.sample_time_s, model.operating_point_gauge_pa

    def residual(theta):
        try:
            candidate = SecondOrderModel(*theta, sample_time_s=ts,
                                         operating_point_gauge_pa=op)
            r = _prbs_residual(candidate, data)
        except (ValueError, OverflowError, FloatingPointError):
            return np.full(data.prbs_measured_bar.size, 1e3)
        return r if np.isfinite(r).all() else np.full(r.size, 1e3)
    with np.errstate(all="ignore"):
        best = least_squares(residual, np.array(model.theta), method="trf", x_scale="jac",
                             max_nfev=max_evaluations)
    measured = data.prbs_measured_bar
    ceiling = 100.0 * (1.0 - np.linalg.norm(best.fun) / np.linalg.norm(
        measured - measured.mean()))
    return float(max(ceiling, fit_percent(model, data)[0]))


def report_markdown(results: list[PointResult], paper: "lpv.LpvModel",
                    timings: dict) -> str:
    lines = ["# Identification report", "",
             "Multirate q-Markov Cover of the P-controlled loop, open-loop plant recovered "
             "with the known P gain (doc/identification.md).", "",
             "| point (bar) | theta1 | theta2 | theta3 | theta4 | poles | DC gain | q | "
             "D_q PSD | Markov err | response err | fit PRBS % | fit steps % | "
             "ceiling % | t (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        m, ident = r.model, r.identification
        poles = ", ".join(f"{p:.4f}" if abs(p.imag) < 1e-12 else f"{p:.4f}"
                          for p in np.asarray(m.poles))
        lines.append(
            f"| {r.experiment.operating_point_gauge_bar:g} | {m.theta1:.6g} | {m.theta2:.6g} "
            f"| {m.theta3:.6g} | {m.theta4:.6g} | {poles} | {m.dc_gain:.4g} | {ident.q} | "
            f"{'yes' if ident.dq_psd else 'no'} | {ident.markov_error:.3g} | "
            f"{ident.response_error:.3g} | {r.fit_prbs_percent:.1f} | "
            f"{r.fit_steps_percent:.1f} | {r.fit_ceiling_percent:.1f} | "
            f"{r.identify_s:.3f} |")
    lines += ["", "## Independent estimate: least-squares ARX on (u, y)", "",
              "| point (bar) | theta1 | theta2 | theta3 | theta4 |", "|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.experiment.operating_point_gauge_bar:g} | "
                     + " | ".join(f"{v:.6g}" for v in r.arx_theta) + " |")
    lines += ["", "## Eq. 4: the ratios and the scheduling functions", "",
              "The paper's simplification rests on theta1/theta3 ~ -0.0078 and "
              "theta4/theta3 ~ -0.48 at every point; alpha1(p) = theta3(p), "
              "alpha2(p) = theta2(p), piecewise linear between the points (Eq. 5).", "",
              "| point (bar) | theta1/theta3 | theta4/theta3 | alpha1 | alpha2 | "
              "Eq. 4 model poles |", "|---|---|---|---|---|---|"]
    for r in results:
        m = r.model
        ratio1, ratio4 = lpv.eq4_ratios(m)
        poles = ", ".join(f"{p:.4f}" for p in np.asarray(lpv.simplified(m).poles))
        lines.append(f"| {r.experiment.operating_point_gauge_bar:g} | {ratio1:.4f} | "
                     f"{ratio4:.4f} | {m.theta3:.6g} | {m.theta2:.6g} | {poles} |")
    lines += ["", "## The paper's Table 1 (config/lpv_paper.yaml)", "",
              "| point (bar) | theta1 | theta2 | theta3 | theta4 | poles | DC gain |",
              "|---|---|---|---|---|---|---|"]
    for m in paper.models:
        poles = ", ".join(f"{p:.4f}" for p in np.asarray(m.poles))
        lines.append(f"| {m.operating_point_gauge_pa / PA_PER_BAR:g} | {m.theta1:g} | {m.theta2:g} "
                     f"| {m.theta3:g} | {m.theta4:g} | {poles} | {m.dc_gain:.4g} |")
    lines += ["", "## Warnings", ""]
    any_warning = False
    for r in results:
        for w in r.warnings:
            any_warning = True
            lines.append(f"- {r.experiment.operating_point_gauge_bar:g} bar: {w}")
    if not any_warning:
        lines.append("none")
    lines += ["", "## Timings", ""] + [f"- {k}: {v}" for k, v in timings.items()]
    return "\n".join(lines) + "\n"


def plot_validation(results, plant, path: Path) -> None:
    """Nonlinear plant vs identified model in the P loop, per point (fresh PRBS)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 1, figsize=(10, 2.6 * len(results)), squeeze=False)
    for ax, r in zip(axes[:, 0], results):
        exp = r.experiment
        ts, kp = exp.output_period_s, exp.kp_per_bar
        data = r.validation if r.validation is not None else validation_data(plant, exp)
        # the beginning of the validation run (the plant's answer to a prefix of the
        # input is the prefix of its answer: no second simulation)
        preroll = data.preroll
        n = preroll + min(data.prbs_measured_bar.size, 1000)
        lin = _linear_closed_loop(r.model, kp, data.prbs_excitation[:n], np.zeros(n))
        measured = data.prbs_measured_bar[:n - preroll]
        t = np.arange(n - preroll) * ts
        ax.plot(t, measured, "C0", lw=1.2, label="nonlinear plant")
        ax.plot(t, lin[preroll:] - lin[preroll:].mean() + measured.mean(), "C1--", lw=1.0,
                label=f"identified model (fit {r.fit_prbs_percent:.1f} %)")
        ax.set_ylabel(f"{exp.operating_point_gauge_bar:g} bar point\n[bar gauge]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s] (fresh order-7 PRBS, P loop)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def identify_bags(bag_dirs, plant: PlantParameters, *, order: int = 2,
                  q: int | None = None) -> list[PointResult]:
    """Identify every recorded point and validate it against the nonlinear plant; the
    results sorted by operating point."""
    results = [identify_bag(bag_dir, plant, order=order, q=q) for bag_dir in bag_dirs]
    results.sort(key=lambda r: r.experiment.operating_point_gauge_bar)
    return results


def identify_bag(bag_dir, plant: PlantParameters, *, order: int = 2,
                 q: int | None = None) -> PointResult:
    """Identify one recorded point and validate it against the nonlinear plant (what
    ``airbrake identify`` does in each experiment's process once its bag is closed)."""
    record = load_point_record(Path(bag_dir))
    result = identify_point(record, order=order, q=q)
    data = validation_data(plant, record.experiment)
    result.fit_prbs_percent, result.fit_steps_percent = fit_percent(result.model, data)
    result.fit_ceiling_percent = fit_ceiling_percent(result.model, data)
    result.validation = data
    return result


def lpv_from_results(results: list[PointResult], bag_dirs) -> "lpv.LpvModel":
    """The LPV model of the identified points, with the fits and the bags as metadata."""
    return lpv.LpvModel(
        models=[r.model for r in results], source="identified by airbrake identify "
        f"(q-Markov Cover, {time.strftime('%Y-%m-%d %H:%M:%S')})",
        metadata={"fit_prbs_percent": [r.fit_prbs_percent for r in results],
                  "fit_ceiling_percent": [r.fit_ceiling_percent for r in results],
                  "fit_steps_percent": [r.fit_steps_percent for r in results],
                  "q": [int(r.identification.q) for r in results],
                  "bags": [str(b) for b in bag_dirs]})
