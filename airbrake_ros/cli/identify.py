"""``airbrake identify``: PRBS experiments at several pressures, q-Markov models, LPV model.

Runs the experiments (:mod:`airbrake_ros.runner.identification`) or reads earlier bags
(``--from-bag``), identifies and validates each point
(:mod:`airbrake_ros.analysis.identification`) and writes the report, the validation plot
and the LPV model. Nothing is written half: every output is written to a temporary file and
renamed, and the LPV file only when every point succeeded.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from airbrake_ros.analysis import identification as ident
from airbrake_ros.core.ident.prbs import PrbsParameters
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.runner.identification import POINT_DEFAULTS, Analysis, run_experiments
from airbrake_ros.runner.session import BenchError
from airbrake_ros.system import config as config_files
from airbrake_ros.system import lpv_file
from airbrake_ros.system.atomic_file import write_text_atomically


def _experiments(args: argparse.Namespace, plant: PlantParameters) -> list:
    supply_bar = plant.supply_pressure_gauge_pa / PA_PER_BAR
    experiments = []
    for point in args.pressures:
        if not 0.0 < point < supply_bar:
            raise BenchError(f"--pressures {point}: outside (0, supply {supply_bar:g} bar)")
        exp = ident.PointExperiment(
            operating_point_gauge_bar=point, kp_per_bar=args.kp_per_bar,
            settling_s=args.settling_s, preroll_s=args.preroll_s,
            excitation_periods=args.periods, prbs_order=args.prbs_order,
            prbs_magnitude=args.prbs_magnitude, prbs_period_s=args.prbs_period_s,
            output_period_s=args.output_period_s, prbs_variant=args.prbs_variant,
            prbs_seed=args.prbs_seed)
        exp.prbs  # validates the PRBS settings before anything runs
        experiments.append(exp)
    return experiments


def _print_result(result) -> None:
    point = result.experiment.operating_point_gauge_bar
    print(f"identify: {point:g} bar: theta = "
          + ", ".join(f"{v:.6g}" for v in result.model.theta)
          + f"; fit {result.fit_prbs_percent:.1f} % (PRBS), "
          f"{result.fit_steps_percent:.1f} % (steps), ceiling of any second-order "
          f"model {result.fit_ceiling_percent:.1f} %; q-Markov {result.identify_s:.3f} s",
          flush=True)
    for w in result.warnings:
        print(f"identify: warning ({point:g} bar): {w}", flush=True)


def run(args: argparse.Namespace) -> int:
    """The ``airbrake identify`` command (see ``airbrake identify --help``)."""
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    user_files = [str(Path(f).resolve()) for f in args.params_file]
    plant_files = [str(config_files.path("plant.yaml"))] + user_files
    plant = load(PlantParameters, plant_files, "plant_sim")
    timings: dict[str, str] = {}
    if args.from_bag:
        bag_dirs = [Path(b).resolve() for b in args.from_bag]
        results = ident.identify_bags(bag_dirs, plant, order=args.order, q=args.q)
    else:
        if args.bench != "sim":
            raise BenchError(f"--bench {args.bench}: only the simulator bench exists so far")
        # each point identified in its experiment's process, as soon as its bag is closed
        bag_dirs, timings, results = run_experiments(
            _experiments(args, plant), out, plant_files, domain_id=args.domain_id,
            parallel=args.parallel, compose=not args.separate_processes,
            analysis=Analysis(plant, order=args.order, q=args.q))
        results.sort(key=lambda r: r.experiment.operating_point_gauge_bar)
    for result in results:
        _print_result(result)
    model = ident.lpv_from_results(results, bag_dirs)
    paper = lpv_file.load_paper_lpv()
    write_text_atomically(out / "report.md", ident.report_markdown(results, paper, timings))
    ident.plot_validation(results, plant, out / "validation.png")
    lpv_file.save_lpv(model, out / "lpv_identified.yaml")
    if args.config_out:
        lpv_file.save_lpv(model, Path(args.config_out))
    print(f"identify: report {out / 'report.md'}\nidentify: model {out / 'lpv_identified.yaml'}"
          + (f"\nidentify: installed {args.config_out}" if args.config_out else ""))
    return 0


def add_arguments(parser) -> None:
    d = PrbsParameters()
    parser.add_argument("--bench", choices=("sim", "can"), default="sim",
                        help="where the experiments run (only sim so far)")
    parser.add_argument("--pressures", type=float, nargs="+", default=[2.0, 3.0, 4.0],
                        help="operating points, bar gauge")
    parser.add_argument("--out", required=True,
                        help="directory for the bags, report.md, validation.png and the "
                             "LPV model")
    parser.add_argument("--from-bag", nargs="+", default=None,
                        help="identify from these recorded bags instead of running")
    parser.add_argument("--params-file", action="append", default=[],
                        help="extra ROS 2 parameter file of plant_sim (repeatable)")
    parser.add_argument("--config-out", default=None,
                        help="also write the LPV model here (e.g. config/lpv_identified.yaml)")
    parser.add_argument("--kp-per-bar", type=float, default=POINT_DEFAULTS["kp_per_bar"],
                        help="P gain holding the point (0.3: the best-fitting with the "
                             "paper's 0.8 PRBS on this plant, see doc/identification.md)")
    parser.add_argument("--settling-s", type=float, default=POINT_DEFAULTS["settling_s"],
                        help="time to settle at the point before anything is recorded")
    parser.add_argument("--preroll-s", type=float, default=POINT_DEFAULTS["preroll_s"],
                        help="PRBS run before the identified part (its transient)")
    parser.add_argument("--periods", type=int, default=POINT_DEFAULTS["excitation_periods"],
                        help="PRBS periods identified")
    parser.add_argument("--prbs-order", type=int, default=d.prbs_order,
                        help="PRBS shift-register order (period 2^n - 1 bits)")
    parser.add_argument("--prbs-magnitude", type=float, default=d.prbs_magnitude,
                        help="PRBS amplitude added to the valve command")
    parser.add_argument("--prbs-period-s", type=float, default=d.prbs_period_s,
                        help="how long each PRBS bit is held")
    parser.add_argument("--output-period-s", type=float, default=d.output_period_s,
                        help="sample time of the identified model")
    parser.add_argument("--prbs-variant", default=d.prbs_variant,
                        help="inverse_repeat (the paper's), negated_repeat or mls (the "
                             "plain maximum-length sequence)")
    parser.add_argument("--prbs-seed", type=int, default=d.prbs_seed,
                        help="initial state of the shift register")
    parser.add_argument("--order", type=int, default=2,
                        help="order of the identified model (Eq. 3: 2)")
    parser.add_argument("--q", type=int, default=None,
                        help="Markov parameters matched by the q-Markov Cover (default: "
                             "from the order)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the first experiment (the others follow)")
    parser.add_argument("--separate-processes", action="store_true",
                        help="each node of an experiment in its own process (default: "
                             "plant_sim and prbs_exciter composed in one bench_container, "
                             "the recorder in its own; the same samples either way)")
    parser.add_argument("--parallel", type=int, default=3,
                        help="experiments run at the same time (each its own domain)")
