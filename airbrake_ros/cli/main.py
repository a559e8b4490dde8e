"""``airbrake``: the bench engineer's command line.

``airbrake bench --scenario paper_steps --controller pid --out DIR`` runs one experiment:
every node in its own process (the same executables and ``--ros-args`` a user would type),
Fast DDS on loopback with a private domain id, all publishers and subscribers matched
before the clock starts, every process stopped at the end (also on Ctrl-C or failure), and
in DIR the bag, ``metrics.json`` and ``plot.png``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from airbrake_ros.system import config as config_files
from airbrake_ros.bag.reader import BagReadError
from airbrake_ros.runner.session import (BenchError, NodeSpec, choose_domain_id,
                                        run_session)

# The nodes that make up each controller option: (process name, executable).
CONTROLLERS = {
    "pid": [("pid_controller", "pid_controller")],
    "gs_mpc": [("kalman_estimator", "kalman_estimator"), ("gs_mpc", "gs_mpc")],
}

# Topics the recorder must have matched before the experiment may start.
RECORDED_TOPICS = ("/brake/chamber_pressure", "/brake/supply_pressure",
                   "/brake/valve_state", "/brake/valve_command",
                   "/brake/controller_status", "/brake/reference_pressure", "/clock")


def _prepare_out(out: Path, overwrite: bool) -> Path:
    bag_dir = out / "bag"
    if bag_dir.exists():
        if not overwrite:
            raise BenchError(f"{bag_dir} exists: choose another --out or pass --overwrite")
        shutil.rmtree(bag_dir)
    out.mkdir(parents=True, exist_ok=True)
    return bag_dir


def _user_files(paths: list[str]) -> list[str]:
    files = [str(Path(f).resolve()) for f in paths]
    for f in files:
        if not Path(f).is_file():
            raise BenchError(f"--params-file {f}: no such file")
    return files


def run_bench(args: argparse.Namespace) -> int:
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters
    from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters

    from airbrake_ros.runner.can_bench import ValveSide

    out = Path(args.out).resolve()
    user_files = _user_files(args.params_file)
    valve = ValveSide(args.bench)           # sim: plant_sim; can: can_bridge + emulator
    base_files = [str(config_files.path(f)) for f in ("plant.yaml", "pid.yaml", "gs_mpc.yaml")]
    base_files.append(str(config_files.scenario(args.scenario)))
    base_files += valve.params_files        # the bench file (+ can_bridge/valve_emulator)
    all_files = base_files + user_files
    plant_params = load(PlantParameters, all_files, "plant_sim")
    duration_s = ReferenceProfile.from_parameters(
        load(ScenarioParameters, all_files, "reference_generator")).duration_s
    bag_dir = _prepare_out(out, args.overwrite)
    args.clock = valve.clock_mode(args.clock)   # the CAN bench runs in realtime
    lockstep = args.clock == "lockstep"
    domain = choose_domain_id(args.domain_id)
    plant_args = ["-p", f"clock_mode:={args.clock}"]
    if lockstep:
        plant_args += ["-p", "autostart:=false", "-p", "start_min_subscribers:=2"]
    print(f"bench: domain {domain}, {args.clock} clock, scenario {args.scenario} "
          f"({duration_s:.1f} s), controller {args.controller}", flush=True)
    try:
        with valve.running(out / "logs"):    # starts/stops the CAN bench's loopback hub
            nodes = valve.nodes(plant_args)  # [plant_sim] or [can_bridge, valve_emulator]
            nodes += [NodeSpec(name, exe) for name, exe in CONTROLLERS[args.controller]]
            nodes.append(NodeSpec("reference_generator", "reference_generator",
                                  [] if lockstep else ["-p", "autostart:=false"]))
            session = run_session(
                nodes, out=out, bag_dir=bag_dir, params_files=all_files, lockstep=lockstep,
                duration_s=duration_s,
                recorded_topics=[t for t in RECORDED_TOPICS if lockstep or t != "/clock"],
                start_service="/plant_sim/start" if lockstep else "/reference_generator/start",
                domain_id=domain, startup_timeout_s=args.startup_timeout_s,
                timeout_factor=args.timeout_factor, log=lambda m: print(m, flush=True))
    except BenchError as exc:
        print(f"bench: error: {exc}", file=sys.stderr)
        return 1
    if session.interrupted:
        return 130

    from airbrake_ros.analysis import record as experiment
    record = experiment.load_record(bag_dir, plant_params.atmospheric_pressure_pa)
    rows = experiment.analyse(record, plant_params)
    sim_s = float(record.t_s[-1] - record.t_s[0])
    wall_s = session.wall_s
    info = {"scenario": args.scenario, "controller": args.controller,
            "bench": valve.name, "clock_mode": args.clock, "domain_id": domain,
            "supply_pressure_gauge_bar": plant_params.supply_pressure_gauge_pa / 1e5,
            "params_files": all_files,
            "samples": int(record.t_s.size), "simulated_s": sim_s, "wall_s": wall_s,
            # in realtime mode the plant runs before the start too: no meaningful factor
            "real_time_factor": sim_s / wall_s if lockstep and wall_s > 0 else None}
    experiment.write_metrics(out / "metrics.json", rows, info)
    experiment.plot(record, out / "plot.png",
                    f"{args.scenario}: {args.controller}, {args.clock}, supply "
                    f"{info['supply_pressure_gauge_bar']:.1f} bar")
    print(experiment.format_table(rows, f"metrics ({args.controller}, {args.scenario}):"))
    if lockstep:
        print(f"bench: {record.t_s.size} samples, {sim_s:.2f} s simulated in {wall_s:.2f} s "
              f"wall (real-time factor {info['real_time_factor']:.1f})")
    else:
        print(f"bench: {record.t_s.size} samples over {sim_s:.2f} s (realtime)")
    print(f"bench: bag {bag_dir}\nbench: metrics {out / 'metrics.json'}\n"
          f"bench: plot {out / 'plot.png'}")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    """The same scenario once per controller on the bench, then side by side."""
    from airbrake_ros.analysis import comparison
    from airbrake_ros.analysis import record as experiment
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters

    out = Path(args.out).resolve()
    rows, records = {}, {}
    for controller in args.controllers:
        bench_args = argparse.Namespace(**vars(args))
        bench_args.controller = controller
        bench_args.out = str(out / controller)
        code = run_bench(bench_args)
        if code != 0:
            return code
        info = json.loads((out / controller / "metrics.json").read_text())
        plant = load(PlantParameters, info["params_files"], "plant_sim")
        records[controller] = experiment.load_record(out / controller / "bag",
                                                     plant.atmospheric_pressure_pa)
        rows[controller] = experiment.analyse(records[controller], plant)
    title = (f"{args.scenario}: " + " vs ".join(args.controllers) +
             f", supply {plant.supply_pressure_gauge_pa / 1e5:.1f} bar")
    table = comparison.side_by_side(rows, title) + "\n" + comparison.tracking_errors(records)
    print("\n" + table)
    (out / "comparison.txt").write_text(table + "\n")
    (out / "comparison.md").write_text(comparison.markdown_side_by_side(rows) + "\n")
    comparison.plot_comparison(records, out / "comparison.png", title)
    print(f"compare: {out / 'comparison.txt'}, {out / 'comparison.md'}, "
          f"{out / 'comparison.png'}")
    return 0


def run_robustness(args: argparse.Namespace) -> int:
    """Both controllers on the ROS-free twin of the bench, for plant variants."""
    from airbrake_ros.analysis import comparison
    results = comparison.robustness(args.scenario, args.controllers)
    print(f"robustness ({args.scenario}, offline twin of the lockstep bench):")
    print(comparison.format_robustness(results))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        comparison.write_json(out / "robustness.json", results)
        print(f"robustness: {out / 'robustness.json'}")
    bad = [r for r in results if r["controller"] == "gs_mpc" and (
        r["unsettled_steps"] or not r["max_overshoot_percent"]
        < comparison.ROBUST_OVERSHOOT_PERCENT)]
    for r in bad:
        print(f"robustness: gs_mpc outside the goal in '{r['variant']}' (overshoot "
              f"{r['max_overshoot_percent']:.2f} %, {r['unsettled_steps']} unsettled steps)")
    return 0


def _add_bench_arguments(bench: argparse.ArgumentParser) -> None:
    bench.add_argument("--scenario", default="paper_steps",
                       help="a name in config/scenarios/ or a scenario parameter file")
    bench.add_argument("--params-file", action="append", default=[],
                       help="extra ROS 2 parameter file overriding any node's parameters "
                            "(repeatable, later files win)")
    bench.add_argument("--out", required=True, help="directory for bag, metrics, plot")
    bench.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    bench.add_argument("--bench", default="sim",
                       help="valve side: sim (plant_sim, config/bench_sim.yaml), can "
                            "(can_bridge + valve_emulator on a loopback CAN bus, "
                            "config/bench_can.yaml; realtime) or a bench parameter file")
    bench.add_argument("--domain-id", type=int, default=None)
    bench.add_argument("--overwrite", action="store_true",
                       help="replace a bag already in --out")
    bench.add_argument("--startup-timeout-s", type=float, default=60.0)
    bench.add_argument("--timeout-factor", type=float, default=20.0,
                       help="lockstep: give up after this many times the scenario "
                            "duration of wall time (plus 60 s)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="airbrake", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="run one experiment on the bench")
    bench.add_argument("--controller", choices=sorted(CONTROLLERS), default="pid")
    _add_bench_arguments(bench)
    compare = sub.add_parser("compare", help="the same scenario with each controller, "
                             "side by side (paper Fig. 6 / Fig. 10)")
    compare.add_argument("--controllers", nargs="+", choices=sorted(CONTROLLERS),
                         default=["pid", "gs_mpc"])
    _add_bench_arguments(compare)
    robust = sub.add_parser("robustness", help="both controllers on the offline twin "
                            "for supply, chamber volume and sensor noise variants")
    robust.add_argument("--scenario", default="paper_steps")
    robust.add_argument("--controllers", nargs="+", choices=sorted(CONTROLLERS),
                        default=["pid", "gs_mpc"])
    robust.add_argument("--out", default=None, help="directory for robustness.json")
    from airbrake_ros.analysis import identification
    ident = sub.add_parser("identify", help="PRBS experiments and q-Markov LPV model")
    identification.add_arguments(ident)
    from airbrake_ros.cli import bag as bag_cli
    bag_cli.add_subcommands(sub)
    args = parser.parse_args(argv)
    try:
        code = bag_cli.dispatch(args)
        if code is not None:
            return code
        if args.command == "bench":
            return run_bench(args)
        if args.command == "compare":
            return run_compare(args)
        if args.command == "robustness":
            return run_robustness(args)
        if args.command == "identify":
            return identification.run_identify(args)
    except (BenchError, BagReadError, FileNotFoundError, ValueError) as exc:
        print(f"airbrake: error: {exc}", file=sys.stderr)
        return 1
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
