"""``airbrake``: the bench engineer's command line.

``airbrake bench --scenario paper_steps --controller pid --out DIR`` runs one experiment:
every node in its own process (the same executables and ``--ros-args`` a user would type),
Fast DDS on loopback with a private domain id, all publishers and subscribers matched
before the clock starts, every process stopped at the end (also on Ctrl-C or failure), and
in DIR the bag, ``metrics.json`` and ``plot.png``.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib import metadata
from pathlib import Path

from airbrake_ros.bag.reader import BagReadError
from airbrake_ros.runner.experiment import CONTROLLERS, run_experiment
from airbrake_ros.runner.session import BenchError


def _experiment(args: argparse.Namespace, controller: str, out: Path,
                extra_files: list | None = None, scenario: str | None = None):
    return run_experiment(
        scenario or args.scenario, out, controller=controller, bench=args.bench or "sim",
        clock=args.clock,
        params_files=list(args.params_file) + [str(f) for f in extra_files or ()],
        domain_id=args.domain_id, overwrite=args.overwrite,
        startup_timeout_s=args.startup_timeout_s, timeout_factor=args.timeout_factor,
        namespace=args.namespace, compose=args.compose, rt_priority=args.rt_priority,
        log=lambda m: print(m, flush=True))


def run_bench(args: argparse.Namespace) -> int:
    from airbrake_ros.analysis.record import format_table
    result = _experiment(args, args.controller, Path(args.out))
    if result.interrupted:
        return 130
    info = result.info
    print(format_table(result.rows, f"metrics ({args.controller}, {args.scenario}):"))
    if info["real_time_factor"] is not None:
        print(f"bench: {info['samples']} samples, {info['simulated_s']:.2f} s simulated in "
              f"{info['wall_s']:.2f} s wall (real-time factor {info['real_time_factor']:.1f})")
    else:
        print(f"bench: {info['samples']} samples over {info['simulated_s']:.2f} s (realtime)")
    print(f"bench: bag {result.bag_dir}\nbench: metrics {result.out / 'metrics.json'}\n"
          f"bench: plot {result.out / 'plot.png'}")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    """The same scenario once per controller on the bench, then side by side."""
    from airbrake_ros.analysis import comparison
    if args.suite:
        return run_compare_suite(args)
    if args.twin_can_latency is not None:
        raise ValueError("--twin-can-latency is an option of the offline twin: with "
                         "--suite and without --bench")
    out = Path(args.out).resolve()
    rows, records = {}, {}
    for spec in args.controllers:
        # a controller with its own parameter file runs with it as one more --params-file
        name, files = comparison.controller_spec(spec)
        label = comparison.controller_label(spec)
        result = _experiment(args, name, out / label.replace(":", "_"), files)
        if result.interrupted:
            return 130
        rows[label], records[label] = result.rows, result.record
    title = (f"{args.scenario}: " + " vs ".join(rows) +
             f", supply {result.info['supply_pressure_gauge_bar']:.1f} bar")
    table = comparison.side_by_side(rows, title) + "\n" + comparison.tracking_errors(records)
    print("\n" + table)
    (out / "comparison.txt").write_text(table + "\n")
    (out / "comparison.md").write_text(comparison.markdown_side_by_side(rows) + "\n")
    comparison.plot_comparison(records, out / "comparison.png", title)
    print(f"compare: {out / 'comparison.txt'}, {out / 'comparison.md'}, "
          f"{out / 'comparison.png'}")
    return 0


def run_compare_suite(args: argparse.Namespace) -> int:
    """Every scenario of a suite with each controller, one scoreboard: on the offline twin,
    or with ``--bench`` on that bench (over DDS; ``--clock``, ``--params-file`` apply)."""
    from airbrake_ros.analysis import suite
    out = Path(args.out).resolve()

    def log(message: str) -> None:
        print(message, flush=True)
    if args.bench is None:
        if args.clock != "lockstep" or args.params_file:
            raise ValueError("--suite without --bench runs on the offline twin of the "
                             "lockstep sim bench: --clock and --params-file need --bench")
        board = suite.run_suite(args.suite, args.controllers, plot_dir=out / "plots",
                                log=log, can_path=_can_path_model(args.twin_can_latency))
    elif args.twin_can_latency is not None:
        raise ValueError("--twin-can-latency is an option of the offline twin: without "
                         "--bench")
    else:
        from airbrake_ros.runner.valve_side import ValveSide
        valve = ValveSide(args.bench)
        try:
            board = suite.run_suite(args.suite, args.controllers, plot_dir=out / "plots",
                                    log=log, run=_bench_suite_run(args, out),
                                    bench=f"{valve.name} bench over DDS, "
                                          f"{valve.clock_mode(args.clock)}")
        except _Interrupted:
            return 130
    print("\n" + suite.markdown(board))
    md, js = suite.write_scoreboard(board, out)
    print(f"compare: {md}, {js}, {out / 'plots'}")
    return 0


def _can_path_model(option: str | None):
    """``--twin-can-latency``: None, the measured defaults, or a parameter file's
    ``can_path_model`` section."""
    if option is None:
        return None
    from airbrake_ros.core.can.path_model import CanPathModel
    from airbrake_ros.core.parameters import load
    return load(CanPathModel, [] if option == "measured" else [option], "can_path_model")


class _Interrupted(Exception):
    """Ctrl-C during one run of a suite on the bench."""


def _bench_suite_run(args: argparse.Namespace, out: Path):
    """A suite's run on the bench: ``<out>/<scenario>/<controller>/`` holds its bag,
    metrics and plot, as ``airbrake bench`` writes them."""
    from airbrake_ros.analysis import comparison

    def run(spec: str, scenario: str):
        name, files = comparison.controller_spec(spec)
        where = out / scenario / comparison.controller_label(spec).replace(":", "_")
        result = _experiment(args, name, where, files, scenario=scenario)
        if result.interrupted:
            raise _Interrupted
        return result.record, result.rows
    return run


def run_robustness(args: argparse.Namespace) -> int:
    """Both controllers on the ROS-free twin of the bench: the six plant variants, or with
    --samples a campaign of sampled plants on a Dask cluster."""
    from airbrake_ros.analysis import comparison
    from airbrake_ros.cli.progress import Progress
    if args.samples is not None:
        return run_robustness_campaign(args)
    for option in ("suite", "workers", "scheduler", "config", "seed"):
        if getattr(args, option) is not None:
            raise ValueError(f"--{option} applies to a campaign: give --samples N")
    scenario = args.scenario or "paper_steps"
    for c in args.controllers:
        comparison.controller_spec(c)
    bar = Progress("robustness")
    try:
        results = comparison.robustness(scenario, args.controllers, progress=bar)
    finally:
        bar.close()
    print(f"robustness ({scenario}, offline twin of the lockstep bench):")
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


def run_robustness_campaign(args: argparse.Namespace) -> int:
    """``--samples N``: N sampled plants, the suite (or one scenario) with each controller
    on each, on a local Dask cluster or the one at --scheduler; percentiles, worst case."""
    from airbrake_ros.analysis import campaign, suite
    from airbrake_ros.cli.progress import Progress
    if args.out is None:
        raise ValueError("--samples needs --out DIR (for robustness.json and robustness.md)")
    if args.scenario and args.suite:
        raise ValueError("give --suite or --scenario, not both")
    if args.scheduler is not None and args.workers is not None:
        raise ValueError("--workers sizes the local cluster; with --scheduler the "
                         "cluster's own workers run the campaign")
    if args.scheduler is not None:
        campaign.check_scheduler_address(args.scheduler)
    scenarios = ([args.scenario] if args.scenario
                 else suite.load_suite(args.suite or "envelope").scenarios)
    distribution = campaign.load_distribution(args.config, seed=args.seed)
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    bar = Progress("robustness")
    try:
        result = campaign.run_campaign(scenarios, args.controllers, samples=args.samples,
                                       distribution=distribution, workers=workers,
                                       scheduler=args.scheduler, progress=bar)
    except (ConnectionError, RuntimeError) as exc:
        print(f"airbrake: error: {exc}", file=sys.stderr)
        return 1
    finally:
        bar.close()
    print(f"robustness: {campaign.describe(result)}")
    print(campaign.format_table(result))
    md, js = campaign.write(result, Path(args.out))
    print(f"robustness: {md}, {js}")
    return 0


def _add_controllers_argument(parser: argparse.ArgumentParser, baseline_of: str) -> None:
    parser.add_argument("--controllers", nargs="+", default=["pid", "gs_mpc"],
                        help=f"the controllers compared: {', '.join(sorted(CONTROLLERS))}, "
                             "each optionally with its own parameter file instead of its "
                             "default one (gs_mpc:gs_mpc_paper.yaml: a path or a name in "
                             f"config/); the first is the baseline of {baseline_of}")


def _add_robustness_arguments(robust: argparse.ArgumentParser) -> None:
    robust.add_argument("--scenario", default=None,
                        help="a name in config/scenarios/ or a scenario parameter file "
                             "(default paper_steps; with --samples: run only this one "
                             "instead of a suite)")
    _add_controllers_argument(robust, "the IAE ratios")
    robust.add_argument("--out", default=None,
                        help="directory for robustness.json (and robustness.md with "
                             "--samples, where it is required)")
    robust.add_argument("--samples", type=int, default=None,
                        help="a campaign: this many plant variants drawn from the "
                             "distributions of --config instead of the six fixed variants")
    robust.add_argument("--suite", default=None,
                        help="with --samples: a name in config/suites/ or a suite file "
                             "run on every variant (default envelope)")
    robust.add_argument("--config", default=None,
                        help="with --samples: the distributions, a file or a name in "
                             "config/ (default config/robustness.yaml)")
    robust.add_argument("--seed", type=int, default=None,
                        help="with --samples: the seed of the draws instead of the "
                             "config file's (the same seed draws the same plants)")
    robust.add_argument("--workers", type=int, default=None,
                        help="with --samples: worker processes of the local Dask cluster "
                             "on 127.0.0.1 (default: one per CPU; 0: no Dask, every run "
                             "in this process)")
    robust.add_argument("--scheduler", default=None,
                        help="with --samples: run on the existing Dask cluster whose "
                             "scheduler is at this address (tcp://host:port) instead of "
                             "a local one; its workers need this airbrake_ros and config/")


def _add_bench_arguments(bench: argparse.ArgumentParser) -> None:
    bench.add_argument("--scenario", default="paper_steps",
                       help="a name in config/scenarios/ or a scenario parameter file")
    bench.add_argument("--params-file", action="append", default=[],
                       help="extra ROS 2 parameter file overriding any node's parameters "
                            "(repeatable, later files win)")
    bench.add_argument("--out", required=True, help="directory for bag, metrics, plot")
    bench.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                       help="lockstep: the plant advances when every node has answered "
                            "(exact, as fast as the machine); realtime: wall-clock timers")
    bench.add_argument("--bench", default=None,
                       help="valve side: sim (plant_sim, config/bench_sim.yaml; the "
                            "default), can (can_bridge + valve_emulator on a loopback CAN "
                            "bus, config/bench_can.yaml; realtime) or a bench parameter "
                            "file; compare --suite runs on the offline twin unless it is "
                            "given")
    bench.add_argument("--domain-id", type=int, default=None,
                       help="ROS_DOMAIN_ID of every node (default: $ROS_DOMAIN_ID, else a "
                            "random one in 1..101)")
    bench.add_argument("--namespace", default="/",
                       help="run every node, topic and service under this namespace (two "
                            "benches in one domain), e.g. /bench2")
    bench.add_argument("--compose", action="store_true",
                       help="load the loop's nodes into one process (bench_container, "
                            "one executor; the recorder stays its own process): faster, "
                            "for campaigns; separate processes are the default and the "
                            "reference for timing")
    bench.add_argument("--rt-priority", type=int, default=0, metavar="N",
                       help="--clock realtime: SCHED_FIFO at N (1-99) and locked memory "
                            "for the loop's nodes, not the recorder (needs root or "
                            "CAP_SYS_NICE; each node's log says what it got)")
    bench.add_argument("--overwrite", action="store_true",
                       help="replace a bag already in --out")
    bench.add_argument("--startup-timeout-s", type=float, default=60.0,
                       help="give up when the nodes have not started and matched after "
                            "this long (default 60 s)")
    bench.add_argument("--timeout-factor", type=float, default=20.0,
                       help="lockstep: give up after this many times the scenario "
                            "duration of wall time (plus 60 s)")


def build_parser() -> argparse.ArgumentParser:
    """``airbrake`` and its subcommands, every option with its help text."""
    parser = argparse.ArgumentParser(prog="airbrake", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s {metadata.version('airbrake_ros')}")
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="run one experiment on the bench")
    bench.add_argument("--controller", choices=sorted(CONTROLLERS), default="pid",
                       help="the controller's nodes: pid (pid_controller) or gs_mpc "
                            "(kalman_estimator and gs_mpc)")
    _add_bench_arguments(bench)
    compare = sub.add_parser("compare", help="the same scenario with each controller, "
                             "side by side (paper Fig. 6 / Fig. 10)")
    _add_controllers_argument(compare, "a suite's ratios")
    compare.add_argument("--twin-can-latency", nargs="?", const="measured", default=None,
                         metavar="PARAMS_FILE",
                         help="with --suite on the offline twin: the loop of the CAN bench "
                              "(its sample-to-command latency, log-normal with the measured "
                              "median 2.1 ms and p99 4.8 ms, the pressure frames' 50 Pa, "
                              "the reference's phase), or as a parameter file's "
                              "can_path_model section says (core/can/path_model.py)")
    compare.add_argument("--suite", default=None,
                         help="a name in config/suites/ or a suite file: every scenario "
                              "of it on the offline twin, one scoreboard (--scenario unused)")
    _add_bench_arguments(compare)
    robust = sub.add_parser("robustness", help="the controllers on the offline twin for "
                            "plant variants: six fixed ones (supply, chamber volume, sensor "
                            "noise), or --samples N drawn from distributions, on Dask")
    _add_robustness_arguments(robust)
    from airbrake_ros.cli import identify as identify_cli
    ident = sub.add_parser("identify", help="PRBS experiments and q-Markov LPV model")
    identify_cli.add_arguments(ident)
    from airbrake_ros.cli import bag as bag_cli
    bag_cli.add_subcommands(sub)
    from airbrake_ros.cli import faults as faults_cli
    faults_cli.add_arguments(sub.add_parser(
        "faults", help="the fault campaign: each fault on a fresh realtime bench, who "
        "detected it, the safe state, excursion, recovery (doc/safety.md)"))
    from airbrake_ros.cli import live as live_cli
    live_cli.add_arguments(sub.add_parser(
        "live", help="the running bench in Foxglove (WebSocket on 127.0.0.1; layout "
        "config/foxglove/airbrake_bench.json)"))
    from airbrake_ros.cli import paper_bench as paper_bench_cli
    paper_bench_cli.add_arguments(sub.add_parser(
        "paper-bench", help="the plant preset that behaves like the paper's bench: fit, "
        "evaluate, PID, identification, comparison (doc/paper_reproduction.md)"))
    from airbrake_ros.cli import status as status_cli
    status_cli.add_arguments(sub.add_parser(
        "status", help="the running bench: every node's health, the valve's owner and "
        "arming, faults, the recorder (doc/safety.md)"))
    return parser


def main(argv: list[str] | None = None) -> int:
    from airbrake_ros.cli import bag as bag_cli
    from airbrake_ros.cli import faults as faults_cli
    from airbrake_ros.cli import identify as identify_cli
    from airbrake_ros.cli import live as live_cli
    from airbrake_ros.cli import status as status_cli
    args = build_parser().parse_args(argv)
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
            return identify_cli.run(args)
        if args.command == "live":
            return live_cli.run(args)
        if args.command == "status":
            return status_cli.run(args)
        if args.command == "faults":
            return faults_cli.run(args)
        if args.command == "paper-bench":
            from airbrake_ros.cli import paper_bench as paper_bench_cli
            return paper_bench_cli.run(args)
    except (BenchError, BagReadError, FileNotFoundError, ValueError) as exc:
        print(f"airbrake: error: {exc}", file=sys.stderr)
        return 1
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
