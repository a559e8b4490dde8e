"""How the robustness campaign's wall time scales with Dask workers (issue 11, section 5).

Usage::

    nice -n 10 python bench/bench_robustness_scaling.py [--samples 6]
        [--scenario paper_steps --scenario complex_profile] [--workers 1 2] [--repeat 1]

Runs the same small campaign (``analysis.campaign.run_campaign``: ``--samples`` plants of
``config/robustness.yaml`` x the scenarios x pid and gs_mpc on the offline twin) three
ways and times each:

* serially in this process (``workers=0``): the floor, no Dask at all;
* on a local cluster of K worker processes, as ``airbrake robustness --samples`` runs it:
  the whole call (cluster start, the workers' imports, the runs, shutdown) -- "total";
* on an already running local cluster of K workers (``scheduler=`` its address): the
  runs alone plus the per-campaign check of the workers' sources -- "on a warm cluster".

Reports each wall time and its ratio to the serial one (speed-up = serial / distributed),
checks that every distributed run equals the serial one, and prints a JSON line. The
machine of this project has 2 cores shared with other sessions: run it under ``nice`` and
read the figures as indicative.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from airbrake_ros.analysis import campaign  # noqa: E402


def _same(a: dict, b: dict) -> bool:
    return all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
               for x, y in zip(a.values(), b.values())) and a.keys() == b.keys()


def _timed(**kwargs) -> tuple[float, campaign.Campaign]:
    t0 = time.perf_counter()
    result = campaign.run_campaign(**kwargs)
    return time.perf_counter() - t0, result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=6, help="plant samples of the campaign")
    ap.add_argument("--scenario", action="append", default=None,
                    help="scenarios (repeatable; default paper_steps, complex_profile)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2],
                    help="local cluster sizes to time")
    ap.add_argument("--repeat", type=int, default=1, help="repetitions; the best counts")
    args = ap.parse_args()
    scenarios = args.scenario or ["paper_steps", "complex_profile"]
    common = dict(scenarios=scenarios, controllers=("pid", "gs_mpc"), samples=args.samples,
                  distribution=campaign.load_distribution())
    runs = args.samples * len(scenarios) * 2
    print(f"campaign: {args.samples} samples x {len(scenarios)} scenarios "
          f"({', '.join(scenarios)}) x 2 controllers = {runs} runs; {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f} (shared machine: indicative only)")

    serial_s, reference = min((_timed(workers=0, **common) for _ in range(args.repeat)),
                              key=lambda x: x[0])
    print(f"serial, in process:            {serial_s:7.1f} s   (1.00)")
    report = {"samples": args.samples, "scenarios": scenarios, "runs": runs,
              "cpus": os.cpu_count(), "serial_s": serial_s, "workers": {}}
    from distributed import Client, LocalCluster
    for k in args.workers:
        total_s, result = min((_timed(workers=k, **common) for _ in range(args.repeat)),
                              key=lambda x: x[0])
        equal = all(_same(r, result.results[key]) for key, r in reference.results.items())
        with LocalCluster(n_workers=k, threads_per_worker=1, host="127.0.0.1",
                          scheduler_port=0, dashboard_address="127.0.0.1:0",
                          silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            client.wait_for_workers(k)
            warm_s, warm = min((_timed(scheduler=cluster.scheduler_address, **common)
                                for _ in range(args.repeat)), key=lambda x: x[0])
        equal = equal and all(_same(r, warm.results[key])
                              for key, r in reference.results.items())
        print(f"{k} worker(s), total:           {total_s:7.1f} s   "
              f"(speed-up {serial_s / total_s:.2f})")
        print(f"{k} worker(s), on a warm cluster: {warm_s:7.1f} s   "
              f"(speed-up {serial_s / warm_s:.2f}); results equal the serial run: {equal}")
        report["workers"][k] = {"total_s": total_s, "warm_s": warm_s,
                                "speedup_total": serial_s / total_s,
                                "speedup_warm": serial_s / warm_s, "equal_to_serial": equal}
    report["load_average_end"] = os.getloadavg()[0]
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
