"""The identification experiments of ``airbrake identify`` (paper section 3.2), over DDS.

Per operating point, ``plant_sim`` in lockstep with ``prbs_exciter`` (a P controller
holding the point plus the held PRBS) and a recorder that takes the controller statuses,
each experiment with its own domain; the points run in parallel processes, because the
lockstep loops wait on each other's messages more than they compute. The analysis of the
bags is :mod:`airbrake_ros.analysis.identification`.

``plant_sim`` and ``prbs_exciter`` are composed into one ``bench_container`` by default
(the recorder in its own process, on the wall clock: it then does not take ``/clock``);
``plant_sim`` stops its clock at the experiment's end by itself (``lockstep_stop_s``), so
that the session takes no message of the loop, and each point is identified in its
experiment's process once its bag is closed. The three points' 250 s each took 45-49 s
of wall time so at load averages of 3.5-12 on two cores (main before: 88.5 s; 353 s
with a process per node in session 6), and give the same LPV model to the last digit
(lockstep is deterministic: the same samples either way; doc/performance.md, sections 8
and 12). ``compose=False`` (``airbrake identify --separate-processes``) runs a process
per node.
"""

from __future__ import annotations

import multiprocessing
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from airbrake_ros.analysis.identification import PointExperiment, PointResult, identify_bag
from airbrake_ros.core.ident.prbs import PrbsParameters
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics
from airbrake_ros.runner.bench_nodes import NodeSpec
from airbrake_ros.runner.session import choose_domain_id, run_session


@dataclass(frozen=True)
class Analysis:
    """How each point is identified and validated once its bag is closed, in the process
    of its experiment (the points' analyses then run beside the other experiments and
    each other, not one after the other at the end)."""

    plant: PlantParameters
    order: int = 2
    q: int | None = None


@dataclass(frozen=True)
class PointJob:
    """One operating point's experiment: what to run, where, with which files and domain."""

    experiment: PointExperiment
    out: Path
    plant_files: tuple[str, ...]
    domain_id: int
    compose: bool = True
    analysis: Analysis | None = None


#: The exciter's name in its commands: the valve side's owner in an identification.
EXCITER_OWNER = "prbs"

#: One point's experiment besides the PRBS (whose defaults are ``PrbsParameters``'): the
#: P gain holding the point (0.3: the best-fitting with the paper's 0.8 PRBS on this
#: plant, doc/identification.md), the settling and preroll before it, its periods.
POINT_DEFAULTS = {"kp_per_bar": 0.3, "settling_s": 2.0, "preroll_s": 3.0,
                  "excitation_periods": 1}


def point_experiment(point_bar: float, **overrides) -> PointExperiment:
    """The experiment at ``point_bar`` with the defaults, but ``overrides`` (not None)."""
    prbs = PrbsParameters()
    values = dict(POINT_DEFAULTS, **{k: getattr(prbs, k) for k in (
        "prbs_order", "prbs_magnitude", "prbs_period_s", "output_period_s", "prbs_variant",
        "prbs_seed")})
    values.update({k: v for k, v in overrides.items() if v is not None})
    return PointExperiment(operating_point_gauge_bar=point_bar, **values)


def point_nodes(exp: PointExperiment) -> list[NodeSpec]:
    """The nodes of one operating point's experiment besides the recorder (the
    identification launch file starts the same)."""
    return [
        NodeSpec("plant_sim", "plant_sim", [
            "-p", "clock_mode:=lockstep", "-p", "autostart:=false",
            "-p", "start_min_subscribers:=1",   # the exciter (the recorder takes statuses)
            "-p", f"initial_chamber_pressure_gauge_pa:="
            f"{exp.operating_point_gauge_bar * PA_PER_BAR}",
            "-p", "state_publish_every:=10",
            # the clock stops by itself at the end: the session takes nothing per period
            "-p", f"lockstep_stop_s:={exp.duration_s!r}"]),
        # the exciter runs on the samples' stamps alone: without sim time it does not
        # wake for every /clock message (one per sample), which lockstep waits for
        NodeSpec("prbs_exciter", "prbs_exciter",
                 exp.exciter_args() + ["-p", "use_sim_time:=false"])]


def point_recorder_args(exp: PointExperiment) -> list[str]:
    """What the recorder of an identification takes: only what the identification reads
    (each status carries the sample it answered, the reference, the excitation and the
    command) and diagnostics -- the recorder shares the two cores with the loop, and
    lockstep runs at the pace of the slowest process -- and the experiment's description."""
    return ["-p", f"topics:=[{topics.CONTROLLER_STATUS},{topics.DIAGNOSTICS}]",
            # the identification reads each status by its sequence, not by its log time:
            # on the wall clock the recorder does not take /clock, one message a period
            "-p", "use_sim_time:=false",
            "-p", "custom_data:=[" + ",".join(exp.custom_data()) + "]"]


def run_point_experiment(job: PointJob) -> tuple[Path, float, PointResult | None, float]:
    """One operating point's experiment on the simulated bench, and its analysis when
    ``job.analysis`` says; (bag directory, wall s, result or None, analysis wall s)."""
    exp = job.experiment
    point = exp.operating_point_gauge_bar
    name = f"point_{point:g}bar"
    bag_dir = job.out / "bags" / name
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    print(f"identify: {point:g} bar, {exp.duration_s:.1f} s simulated (domain "
          f"{job.domain_id})", flush=True)
    t0 = time.monotonic()
    run_session(
        point_nodes(exp), out=job.out / "runs" / name, bag_dir=bag_dir,
        params_files=list(job.plant_files),
        lockstep=True, duration_s=exp.duration_s,
        recorded_topics=[topics.CONTROLLER_STATUS],
        start_service="plant_sim/start", domain_id=job.domain_id,
        valve_owner=EXCITER_OWNER, recorder_args=point_recorder_args(exp),
        compose=job.compose, valve_side_stops=True,
        log=lambda m: print(f"[{point:g} bar] {m}", flush=True))
    wall_s = time.monotonic() - t0
    if job.analysis is None:
        return bag_dir, wall_s, None, 0.0
    a = job.analysis
    result = identify_bag(bag_dir, a.plant, order=a.order, q=a.q)
    return bag_dir, wall_s, result, time.monotonic() - t0 - wall_s


def run_experiments(experiments: list[PointExperiment], out: Path, plant_files: list[str],
                    *, domain_id: int | None = None,
                    parallel: int = 3, compose: bool = True,
                    analysis: Analysis | None = None
                    ) -> tuple[list[Path], dict[str, str], list[PointResult]]:
    """Every point's experiment (``parallel`` at a time, each in its own domain within
    1..101), each followed by its analysis in its process when ``analysis`` is given;
    (bag directories in the order of ``experiments``, wall-time table, the results in
    that order or [])."""
    first = choose_domain_id(domain_id)
    jobs = [PointJob(exp, Path(out), tuple(plant_files),
                     (first - 1 + i) % 101 + 1 if parallel > 1 else first, compose, analysis)
            for i, exp in enumerate(experiments)]
    t_all = time.monotonic()
    if parallel > 1:
        # each experiment in its own process: its own rclpy context and domain
        with ProcessPoolExecutor(max_workers=parallel,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            finished = list(pool.map(run_point_experiment, jobs))
    else:
        finished = [run_point_experiment(job) for job in jobs]
    timings = {}
    for job, (_bag, wall_s, _result, analysis_s) in zip(jobs, finished):
        point = job.experiment.operating_point_gauge_bar
        timings[f"experiment {point:g} bar (wall s)"] = f"{wall_s:.1f}"
        if analysis is not None:
            timings[f"analysis {point:g} bar (wall s)"] = f"{analysis_s:.1f}"
    timings["all experiments" + (" and analyses" if analysis else "") + " (wall s)"] = \
        f"{time.monotonic() - t_all:.1f}"
    results = [result for _bag, _wall, result, _a in finished if result is not None]
    return [bag for bag, *_rest in finished], timings, results
