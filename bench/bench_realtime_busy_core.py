#!/usr/bin/env python3
"""The realtime GS-MPC paper-steps run with one core kept busy by another job (issue 14).

Runs ``airbrake bench --scenario paper_steps --controller gs_mpc --clock realtime``
(separate processes, the default configuration; ``--rt-priority N`` for SCHED_FIFO N and
locked memory of the loop's nodes) twice: quiet, then with a competing load that this
script starts itself (``--busy N``: N processes spinning in a Python loop at normal
priority, nice 0, for one core: 1), and compares:

* every period kept: each chamber-pressure sample in the bag answered by a valve
  command (paired by the sample's stamp, as ``bench_realtime_loop.py``) that the valve
  side had applied when it took the next sample (the ``last_command_sequence`` of the
  valve state stamped with the next sample: the plant's own view, not the recorder's
  receive times) -- ``missed`` counts the others -- and no sensor tick later than 1.5
  periods after the one before (``late ticks``);
* the step metrics (``metrics.json``): rise time, IAE and overshoot of every step of the
  busy run against the quiet run's: within ``--tolerance`` (10 %) of the quiet value
  (the overshoot, a few percent, within 10 % or 0.5 percentage points).

Before it runs it says whether SCHED_FIFO and mlockall are permitted here (it tries them
on itself and undoes the policy). The load average is printed with every run: on a
shared machine the quiet run is only as quiet as the others let it be.

Run: ``.venv/bin/python bench/bench_realtime_busy_core.py [--rt-priority 50] [--busy 1]
[--domain-id 90] [--keep DIR]``; about 2 x 40 s. Prints a table and one JSON line; exit 1
with ``--strict`` if a goal is missed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PERIOD_S = 0.01
SPIN = "import os\nos.nice(0)\nwhile True:\n    pass\n"


def loadavg() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def realtime_permitted(priority: int) -> str:
    """What this machine permits: SCHED_FIFO (tried on this process and undone) and
    mlockall (tried in a child, which then ends)."""
    if priority <= 0:
        return "not asked (--rt-priority 0)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        fifo = f"SCHED_FIFO {priority} permitted"
    except (OSError, AttributeError) as exc:
        fifo = f"SCHED_FIFO not permitted ({exc})"
    lock = subprocess.run(
        [sys.executable, "-c", "import ctypes; l = ctypes.CDLL('libc.so.6', use_errno=True);"
         " print('mlockall permitted' if l.mlockall(3) == 0 else"
         " 'mlockall not permitted (errno %d)' % ctypes.get_errno())"],
        capture_output=True, text=True).stdout.strip()
    return f"{fifo}; {lock}"


def run_bench(out: Path, domain_id: int, rt_priority: int) -> dict:
    argv = [str(Path(sys.executable).parent / "airbrake"), "bench", "--scenario",
            "paper_steps", "--controller", "gs_mpc", "--clock", "realtime", "--out", str(out),
            "--overwrite", "--domain-id", str(domain_id)]
    if rt_priority:
        argv += ["--rt-priority", str(rt_priority)]
    load = loadavg()
    t0 = time.monotonic()
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    return {"metrics": metrics, "periods": periods_kept(out / "bag"), "loadavg_before": load,
            "loadavg_after": loadavg(), "wall_s": round(time.monotonic() - t0, 1)}


def periods_kept(bag: Path) -> dict:
    """Samples, missed periods and late ticks of a realtime bag (module docstring)."""
    from airbrake_ros.bag.reader import read_messages
    from airbrake_ros.interface import topics

    pressure, command, state = (topics.resolve(t) for t in (
        topics.CHAMBER_PRESSURE, topics.VALVE_COMMAND, topics.VALVE_STATE))
    samples: list[int] = []                # stamps
    answer: dict[int, int] = {}            # sample stamp -> sequence of its command
    applied: dict[int, int] = {}           # sample stamp -> last command applied by then
    for topic, _type, _log, msg in read_messages(str(bag), topics=[pressure, command, state]):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if topic == pressure:
            samples.append(stamp)
        elif topic == command:
            answer.setdefault(stamp, msg.sequence)
        else:
            applied[stamp] = msg.last_command_sequence
    samples.sort()
    # the loop's window: from the first sample at which the valve side had applied a
    # command (it samples from its configuration on, before it is armed for the
    # controller) to the last answered one (the controller stops first)
    first = next((i for i, stamp in enumerate(samples) if applied.get(stamp, 0) > 0), None)
    last = max((i for i, stamp in enumerate(samples) if stamp in answer), default=None)
    samples = samples[first:last + 1] if first is not None and last is not None else []
    unanswered = late = 0
    for stamp, next_stamp in zip(samples, samples[1:]):
        if stamp not in answer:
            unanswered += 1
        elif applied.get(next_stamp, -1) < answer[stamp]:
            late += 1      # the valve side had not applied it when it sampled again
    gaps = [b - a for a, b in zip(samples, samples[1:])]
    return {"samples": len(samples), "missed": int(unanswered + late),
            "unanswered": int(unanswered), "answered_late": int(late),
            "late_ticks": int(sum(g > 1.5 * PERIOD_S * 1e9 for g in gaps)),
            "max_tick_gap_ms": round(max(gaps, default=0) / 1e6, 2)}


def compare(quiet: dict, busy: dict, tolerance: float) -> list[dict]:
    rows = []
    busy_steps = {b["index"]: b for b in busy["metrics"]["steps"]}
    for q in quiet["metrics"]["steps"]:
        b = busy_steps.get(q["index"], {})
        for key, floor in (("rise_time_s", 0.0), ("iae_bar_s", 0.0),
                           ("overshoot_percent", 0.5)):
            qv, bv = q.get(key), b.get(key)
            if qv is None or bv is None:
                ok = qv is None and bv is None
            else:
                ok = abs(bv - qv) <= max(tolerance * abs(qv), floor)
            rows.append({"step": q["index"], "direction": q["direction"], "metric": key,
                         "quiet": qv, "busy": bv, "ok": bool(ok)})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rt-priority", type=int, default=50,
                        help="SCHED_FIFO priority of the loop's nodes (0: normal scheduling)")
    parser.add_argument("--busy", type=int, default=1, help="spinning processes (cores)")
    parser.add_argument("--tolerance", type=float, default=0.10)
    parser.add_argument("--domain-id", type=int, default=90)
    parser.add_argument("--keep", default="", help="keep the two runs' outputs here")
    parser.add_argument("--strict", action="store_true")
    args = parser.parse_args()
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_busy_"))
    print(f"realtime here: {realtime_permitted(args.rt_priority)}")
    quiet = run_bench(root / "quiet", args.domain_id, args.rt_priority)
    spinners = [subprocess.Popen([sys.executable, "-c", SPIN], process_group=0)
                for _ in range(args.busy)]
    try:
        time.sleep(1.0)
        busy = run_bench(root / "busy", args.domain_id + 1, args.rt_priority)
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    rows = compare(quiet, busy, args.tolerance)
    label = f"FIFO{args.rt_priority}" if args.rt_priority else "normal"
    print(f"\n{'run':<7}{'samples':>8}{'missed':>7}{'late':>6}{'max gap':>9}  load before/after")
    for name, r in (("quiet", quiet), ("busy", busy)):
        p = r["periods"]
        print(f"{name:<7}{p['samples']:>8}{p['missed']:>7}{p['late_ticks']:>6}"
              f"{p['max_tick_gap_ms']:>7.1f}ms  {r['loadavg_before']} / {r['loadavg_after']}")
    print(f"\n{'step':<5}{'dir':<10}{'metric':<19}{'quiet':>9}{'busy':>9}  within")
    def fmt(v):
        return f"{v:>9.3f}" if v is not None else f"{'n/a':>9}"

    for row in rows:
        print(f"{row['step']:<5}{row['direction']:<10}{row['metric']:<19}{fmt(row['quiet'])}"
              f"{fmt(row['busy'])}  {'yes' if row['ok'] else 'NO'}")
    ok = busy["periods"]["missed"] == 0 and all(r["ok"] for r in rows)
    print(f"\nbusy core ({args.busy} spinning), {label}: "
          f"{'every period kept, metrics within tolerance' if ok else 'goal MISSED'}")
    print(json.dumps({"bench": "realtime_busy_core", "scheduling": label, "busy": args.busy,
                      "quiet": {k: v for k, v in quiet.items() if k != "metrics"},
                      "busy_run": {k: v for k, v in busy.items() if k != "metrics"},
                      "comparison": rows, "ok": ok}))
    return 1 if args.strict and not ok else 0


if __name__ == "__main__":
    raise SystemExit(main())
