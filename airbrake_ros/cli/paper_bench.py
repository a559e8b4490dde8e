"""``airbrake paper-bench``: the plant preset that behaves like the paper's bench
(``config/plant_paper_bench.yaml``, issue 15; doc/paper_reproduction.md).

The same first-principles plant as config/plant.yaml; a few of its parameters (pilot
volume and bleed, relay bands and areas, chamber volumes: ``--names``, bounds in
``airbrake_ros.analysis.paper_bench.FIT_PARAMETERS``) are searched so that the paper's
identification experiment (section 3.2, on the offline twin of the bench) gives back
Table 1's poles at 3 and 4 bar and its step responses at 2, 3 and 4 bar::

    nice -n 10 airbrake paper-bench fit --start config/plant_paper_bench.yaml
    airbrake paper-bench evaluate config/plant_paper_bench.yaml
    nice -n 10 airbrake paper-bench tune-pid          # prints the gains
    airbrake paper-bench identify --out config/lpv_paper_bench_identified.yaml
    airbrake paper-bench compare --out out/paper_bench
    nice -n 10 airbrake paper-bench pareto --magnitudes 0.8 0.3   # why not every goal

``fit`` prints every evaluation, then the best values (to copy into the YAML, with their
justification) and the score table; ``compare`` runs the paper's steps and the complex
profile with the PID tuned for the preset, the published GS-MPC (Table 1/2) and the GS-MPC
on the models identified from the preset, on the offline twin (sample for sample the
lockstep bench), and writes the tables and the Fig. 6 / Fig. 10 style plots.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from airbrake_ros.analysis import comparison
from airbrake_ros.analysis import paper_bench as pb
from airbrake_ros.core.control.pid import PidParameters
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.system import config as config_files
from airbrake_ros.system.lpv_file import load_paper_lpv, save_lpv

CONTROLLERS = ["pid:pid_paper_bench.yaml", "gs_mpc:gs_mpc_paper_bench.yaml",
               "gs_mpc:gs_mpc_paper_bench_identified.yaml"]


def _preset() -> Path:
    return config_files.path("plant_paper_bench.yaml")


def _log(message: str) -> None:
    print(message, flush=True)


def _plant(files) -> PlantParameters:
    return load(PlantParameters, [str(config_files.path("plant.yaml"))] + list(files),
                "plant_sim")


def _print_scores(scores, plant) -> None:
    print("| point | poles (identified) | poles (Table 1) | max pole error | step NRMSE |")
    print("|---|---|---|---|---|")
    for s in scores:
        fmt = ", ".join(f"{p.real:.4f}" + (f"{p.imag:+.4f}j" if abs(p.imag) > 1e-9 else "")
                        for p in s.poles)
        ref = ", ".join(f"{p.real:.4f}" for p in s.paper_poles)
        err = "-" if s.pole_error != s.pole_error else f"{s.pole_error:.4f}"
        print(f"| {s.point_bar:g} | {fmt} | {ref} | {err} | {100 * s.step_nrmse:.1f} % |")
    for k, v in pb.fmvss_timings(plant).items():
        print(f"{k}: {v:.3f}")


def cmd_fit(args) -> int:
    start = _plant(args.start)
    paper = load_paper_lpv().models
    experiment = {} if args.prbs_magnitude is None else {"prbs_magnitude": args.prbs_magnitude}
    if args.samples:
        ranked = pb.sample_preset(start, paper, names=args.names, samples=args.samples,
                                  spread=args.spread, seed=args.seed, workers=args.workers,
                                  log=_log, **experiment)
        start = ranked[0][1]
    if args.max_evaluations:
        plant, scores = pb.fit_preset(start, paper, names=args.names, workers=args.workers,
                                      max_evaluations=args.max_evaluations, log=_log,
                                      **experiment)
    else:
        plant, scores = start, ranked[0][2]
    print("\nbest values:")
    for name in list(args.names) + ["spool_stroke_limit_m"]:
        print(f"    {name}: {getattr(plant, name):.4g}")
    _print_scores(scores, plant)
    return 0


def cmd_evaluate(args) -> int:
    plant = _plant(args.files or [_preset()])
    models = pb.identify_preset(plant, workers=args.workers)
    for m in models:
        print(f"{m.operating_point_gauge_bar:g} bar: theta = "
              + ", ".join(f"{v:.6g}" for v in m.theta))
    _print_scores(pb.score_models(models, load_paper_lpv().models), plant)
    return 0


def cmd_tune_pid(args) -> int:
    start = load(PidParameters, [config_files.path("pid_paper.yaml")], "pid_controller")
    best, value = pb.tune_pid(_plant([_preset()]), start, max_evaluations=args.max_evaluations,
                              log=_log)
    print(f"\nbest objective {value:.4f}:")
    for name in pb.PID_SEARCH:
        print(f"    {name}: {getattr(best, name):.4g}")
    return 0


def cmd_identify(args) -> int:
    model = pb.identified_lpv(_plant([_preset()]), workers=args.workers)
    save_lpv(model, Path(args.out), header=(
        "Identified from config/plant_paper_bench.yaml with the paper's experiment "
        "(section 3.2) on the offline twin:\n  airbrake paper-bench identify "
        "--out config/lpv_paper_bench_identified.yaml\n(doc/paper_reproduction.md)"))
    for m in model.models:
        print(f"{m.operating_point_gauge_bar:g} bar: theta = "
              + ", ".join(f"{v:.6g}" for v in m.theta))
    print(f"identify: {args.out}")
    return 0


def cmd_compare(args) -> int:
    plant = _plant([_preset()])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {}
    for scenario in args.scenarios:
        rows, records = pb.run_comparison(plant, args.controllers, scenario)
        title = f"{scenario} on plant_paper_bench: " + " vs ".join(rows)
        table = comparison.side_by_side(rows, title) + "\n" + comparison.tracking_errors(
            records)
        print("\n" + table)
        (out / f"{scenario}.txt").write_text(table + "\n")
        (out / f"{scenario}.md").write_text(comparison.markdown_side_by_side(rows) + "\n")
        comparison.plot_comparison(records, out / f"{scenario}.png", title)
        labels = list(rows)
        summary[scenario] = {
            label: {"steps": [r.to_dict() for r in rows[label]],
                    "summary": comparison.summarize(rows[label], records[label])}
            for label in labels}
        for label in labels:
            print(f"{label}: hold ripple (peak-to-peak, last 0.4 s of each hold) "
                  f"{comparison.hold_ripple_bar(records[label]):.3f} bar")
        for label in labels[1:]:
            print(f"{label} faster than {labels[0]}:")
            for row in pb.faster_per_step(rows[labels[0]], rows[label]):
                print(f"  {row['step']}: {row['baseline_s']:.3f} / {row['candidate_s']:.3f} s"
                      f" -> {'faster' if row['faster'] else 'NOT faster'}")
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"compare: {out}")
    return 0


def cmd_pareto(args) -> int:
    paper = load_paper_lpv().models
    supply = _plant([_preset()]).supply_pressure_gauge_pa / 1e5
    print(f"Table 1's models in the experiment's P loop (chamber range, bar gauge; a "
          f"physical chamber stays in [0, {supply:g}]; its fastest rate):")
    print("| P gain (/bar) | PRBS | " + " | ".join(f"{p:g} bar" for p in pb.PAPER_POINTS_BAR)
          + " |")
    print("|---|---|" + "---|" * len(pb.PAPER_POINTS_BAR))
    for kp in args.kp:
        for mag in args.magnitudes:
            swing = pb.table1_experiment_swing(paper, kp_per_bar=kp, prbs_magnitude=mag)
            cells = [f"{lo:+.2f} .. {hi:+.2f}" + (" (out)" if lo < 0 or hi > supply else "")
                     + f", {rate:.0f} bar/s" for _p, lo, hi, rate in swing]
            print(f"| {kp:g} | {mag:g} | " + " | ".join(cells) + " |")
    if args.swing_only:
        return 0
    rows = pb.pareto_sweep(_plant([_preset()]), paper, magnitudes=args.magnitudes,
                           workers=args.workers, log=_log)
    print("\n| plant | PRBS | 3 bar slow pole error | max pole error 3/4 bar | theta1 / "
          "Table 1 | step NRMSE 2/3/4 bar | cost | front |")
    print("|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r.prbs_magnitude, r.cost), reverse=False):
        print(f"| {r.label} | {r.prbs_magnitude:g} | {r.slow_pole_error_3bar:.4f} | "
              f"{r.max_pole_error:.4f} | {r.theta1_ratio:.2f} | "
              + " / ".join(f"{100 * v:.0f}" for v in r.step_nrmse)
              + f" % | {r.cost:.0f} | {'yes' if r.pareto else ''} |")
    if args.out:
        from dataclasses import asdict
        Path(args.out).write_text(json.dumps([asdict(r) for r in rows], indent=1))
        print(f"pareto: {args.out}")
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="paper_bench_command", required=True)
    fit = sub.add_parser("fit", help="search the preset's parameters")
    fit.add_argument("--start", action="append", default=[],
                     help="plant_sim parameter file(s) over config/plant.yaml to start from")
    fit.add_argument("--names", nargs="+", default=list(pb.FIT_PARAMETERS),
                     help="the plant_sim parameters searched (default: "
                          + ", ".join(pb.FIT_PARAMETERS) + ")")
    fit.add_argument("--max-evaluations", type=int, default=40,
                     help="local stage: least-squares evaluations (0: none)")
    fit.add_argument("--samples", type=int, default=0,
                     help="global stage first: this many Latin-hypercube samples")
    fit.add_argument("--spread", type=float, default=1.0,
                     help="global stage: log-uniform within e^spread of the start")
    fit.add_argument("--seed", type=int, default=1, help="seed of the global stage")
    fit.add_argument("--prbs-magnitude", type=float, default=None,
                     help="PRBS magnitude of the experiment (default: the paper's 0.8; "
                          "section 2.4 of doc/paper_reproduction.md uses 0.3 to probe the "
                          "small-signal dynamics)")
    fit.add_argument("--workers", type=int, default=3,
                     help="processes identifying the three points in parallel")
    ev = sub.add_parser("evaluate", help="score plant_sim files (over plant.yaml)")
    ev.add_argument("files", nargs="*",
                    help="plant_sim parameter files over config/plant.yaml (default: the "
                         "preset)")
    ev.add_argument("--workers", type=int, default=3,
                    help="processes identifying the three points in parallel")
    tp = sub.add_parser("tune-pid", help="Eq. 1 PID for the preset on the paper's steps")
    tp.add_argument("--max-evaluations", type=int, default=150,
                    help="Nelder-Mead evaluations of the paper's steps")
    idn = sub.add_parser("identify", help="the pipeline's LPV model of the preset")
    idn.add_argument("--out", required=True, help="the LPV model file to write")
    idn.add_argument("--workers", type=int, default=3,
                     help="processes identifying the three points in parallel")
    par = sub.add_parser("pareto", help="why the preset cannot reach every goal: Table 1 "
                         "in the experiment, and a sweep of the relay and pilot")
    par.add_argument("--magnitudes", nargs="+", type=float, default=[0.8],
                     help="PRBS magnitudes of the sweep (the paper's is 0.8)")
    par.add_argument("--kp", nargs="+", type=float, default=[0.3, 0.6, 1.0],
                     help="P gains (/bar) of the Table 1 swing table (the sweep uses 0.3)")
    par.add_argument("--swing-only", action="store_true",
                     help="only the Table 1 swing table (instant)")
    par.add_argument("--workers", type=int, default=2, help="processes of the sweep")
    par.add_argument("--out", help="JSON file of the sweep's rows")
    cmp_ = sub.add_parser("compare", help="PID vs the GS-MPCs on the preset")
    cmp_.add_argument("--out", required=True, help="directory of the tables and plots")
    cmp_.add_argument("--controllers", nargs="+", default=CONTROLLERS,
                      help="controllers with their parameter files; the first is the "
                           "baseline (default: " + " ".join(CONTROLLERS) + ")")
    cmp_.add_argument("--scenarios", nargs="+", default=["paper_steps", "complex_profile"],
                      help="scenarios in config/scenarios/ (default: the paper's two)")


def run(args: argparse.Namespace) -> int:
    return {"fit": cmd_fit, "evaluate": cmd_evaluate, "tune-pid": cmd_tune_pid,
            "identify": cmd_identify, "compare": cmd_compare,
            "pareto": cmd_pareto}[args.paper_bench_command](args)
