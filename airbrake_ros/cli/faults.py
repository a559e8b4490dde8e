"""``airbrake faults``: the fault campaign (issue 12; rows in doc/safety.md section 9).

``airbrake faults --out DIR [--bench sim|can] [--faults NAME ...] [--situations hold
step]`` runs each fault on a fresh realtime bench (every node its own process) and writes
``faults.md`` and ``faults.json`` into DIR; ``--list`` names the faults; ``--fast`` the
rows of ``make test``; ``--bench can`` the CAN bench's rows (the bridge and the CAN
module killed and restarted).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/faults", help="directory of the table")
    parser.add_argument("--faults", nargs="+", default=None,
                        help="faults to run (default: all; see --list)")
    parser.add_argument("--bench", choices=("sim", "can"), default="sim",
                        help="the valve side: plant_sim, or can_bridge with the CAN module "
                             "(valve_emulator) on the loopback hub; each bench has its own "
                             "rows by default")
    parser.add_argument("--fast", action="store_true",
                        help="only the fast rows that make test runs")
    parser.add_argument("--situations", nargs="+", choices=("hold", "step"),
                        default=["hold", "step"],
                        help="when each fault strikes: while holding a pressure, during "
                             "a step")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS_DOMAIN_ID of the benches (default: $ROS_DOMAIN_ID, else "
                             "a random one)")
    parser.add_argument("--dds-transport", choices=("udp_loopback", "rmw_default"),
                        default="udp_loopback",
                        help="every node's DDS transport: UDP on loopback (default), or "
                             "the rmw's with shared memory, where a stopped process stalls "
                             "its peers' publishes")
    parser.add_argument("--baseline-runs", type=int, default=3,
                        help="how often the fault-free row (none) runs in each situation: "
                             "the band of those runs is what a rogue sender's row is "
                             "compared with (default 3)")
    parser.add_argument("--list", action="store_true", help="print the faults and exit")


def run(args: argparse.Namespace) -> int:
    from airbrake_ros.runner import faults
    from airbrake_ros.runner.session import choose_domain_id
    if args.list:
        for name, what in faults.FAULTS.items():
            print(f"{name:26s} {what}")
        return 0
    names = list(faults.FAST_FAULTS) if args.fast else args.faults
    unknown = [n for n in names or () if n not in faults.FAULTS]
    if unknown:
        raise ValueError(f"unknown faults {unknown}; see airbrake faults --list")
    rows = faults.run_campaign(Path(args.out), names, tuple(args.situations),
                               choose_domain_id(args.domain_id),
                               log=lambda m: print(m, flush=True),
                               dds_transport=args.dds_transport, bench=args.bench,
                               baseline_runs=args.baseline_runs)
    print("\n" + faults.markdown(rows))
    print(f"faults: {Path(args.out) / 'faults.md'}, {Path(args.out) / 'faults.json'}")
    return 0
