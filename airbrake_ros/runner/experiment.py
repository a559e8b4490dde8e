"""The one experiment runner: a scenario on a valve side with a controller, into a folder.

Every node is its own process (the same executables and ``--ros-args`` a user would
type), Fast DDS on loopback with a private domain id, every publisher and subscriber
matched before the clock starts and every process stopped at the end (also on Ctrl-C or
failure). The valve side is the simulator (``plant_sim``) or the valve behind CAN
(``can_bridge`` + ``valve_emulator``, :class:`~airbrake_ros.runner.valve_side.ValveSide`);
controllers, reference generator and recorder are the same either way.

``out`` receives ``bag/`` (rosbag2 MCAP), ``metrics.json``, ``plot.png`` and ``logs/``.
``airbrake bench`` and ``airbrake compare`` print what :func:`run_experiment` returns;
tests and benchmarks call it directly.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from airbrake_ros.analysis import record as records
from airbrake_ros.core.metrics import StepMetrics
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics
from airbrake_ros.runner.bench_nodes import (
    COMPOSABLE,
    CONTROLLER_TOPICS,
    CONTROLLERS,
    bench_nodes,
)
from airbrake_ros.runner.session import BenchError, choose_domain_id, run_session
from airbrake_ros.runner.valve_side import ValveSide
from airbrake_ros.system import config as config_files

#: Parameter files every experiment starts from, before scenario, bench and the user's.
BASE_FILES = ("plant.yaml", "pid.yaml", "gs_mpc.yaml")


@dataclass
class ExperimentResult:
    """What one experiment produced (``interrupted``: stopped by Ctrl-C, nothing analysed)."""

    out: Path
    info: dict
    rows: list[StepMetrics] | None = None
    record: records.ExperimentRecord | None = None
    interrupted: bool = False

    @property
    def bag_dir(self) -> Path:
        return self.out / "bag"


def _prepare_out(out: Path, overwrite: bool) -> Path:
    bag_dir = out / "bag"
    if bag_dir.exists():
        if not overwrite:
            raise BenchError(f"{bag_dir} exists: choose another --out or pass --overwrite")
        shutil.rmtree(bag_dir)
    out.mkdir(parents=True, exist_ok=True)
    return bag_dir


def user_files(paths) -> list[str]:
    """The user's ``--params-file``s, resolved; a missing one is a :class:`BenchError`."""
    files = [str(Path(f).resolve()) for f in paths or ()]
    for f in files:
        if not Path(f).is_file():
            raise BenchError(f"--params-file {f}: no such file")
    return files


def experiment_files(scenario: str, valve: ValveSide, extra_files=()) -> list[str]:
    """The parameter files of an experiment, in the order in which later ones win: the
    base files, the scenario, the bench's files, the user's."""
    files = [str(config_files.path(f)) for f in BASE_FILES]
    files.append(str(config_files.scenario(scenario)))
    return files + valve.params_files + user_files(extra_files)


def run_experiment(scenario: str, out, *, controller: str = "pid", bench: str = "sim",
                   clock: str = "lockstep", params_files=(), domain_id: int | None = None,
                   overwrite: bool = False, startup_timeout_s: float = 60.0,
                   timeout_factor: float = 20.0, namespace: str = "/",
                   compose: bool = False, rt_priority: int = 0,
                   log: Callable[[str], None] = print) -> ExperimentResult:
    """Run ``scenario`` with ``controller`` on the ``bench`` valve side and analyse it.

    ``clock``: ``lockstep`` (the plant advances when every node has answered) or
    ``realtime``; the CAN bench is always realtime. ``namespace``: the bench's nodes and
    names under it (two benches in one domain). ``compose``: the nodes in one process
    (``bench_container``; the recorder in its own), for campaigns. ``rt_priority``
    (realtime clock only): SCHED_FIFO and locked memory for the loop's nodes. Raises
    :class:`BenchError` when the bench cannot be brought up or the run does not
    complete.
    """
    if controller not in CONTROLLERS:
        raise BenchError(f"unknown controller '{controller}'; known: "
                         + ", ".join(sorted(CONTROLLERS)))
    out = Path(out).resolve()
    valve = ValveSide(bench)
    files = experiment_files(scenario, valve, params_files)
    plant_params = load(PlantParameters, files, "plant_sim")
    duration_s = ReferenceProfile.from_parameters(
        load(ScenarioParameters, files, "reference_generator")).duration_s
    clock = valve.clock_mode(clock)
    lockstep = clock == "lockstep"
    if rt_priority and lockstep:
        raise BenchError("--rt-priority needs --clock realtime: a lockstep loop never "
                         "sleeps, and SCHED_FIFO would hold the cores")
    bag_dir = _prepare_out(out, overwrite)
    domain = choose_domain_id(domain_id)
    namespace = topics.normalize_namespace(namespace)
    log(f"bench: domain {domain}, {clock} clock, scenario {scenario} "
        f"({duration_s:.1f} s), controller {controller}")
    with valve.running(out / "logs"):        # starts/stops the CAN bench's loopback hub
        nodes = bench_nodes(controller, valve, clock)
        alone = [n.executable for n in nodes if n.executable not in COMPOSABLE]
        if compose and alone:
            raise BenchError(f"--compose: {', '.join(alone)} cannot be loaded into the "
                             "container (the sim bench's nodes can)")
        session = run_session(
            nodes, out=out, bag_dir=bag_dir, params_files=files, lockstep=lockstep,
            duration_s=duration_s,
            recorded_topics=[t for t in topics.RECORDED if lockstep or t != topics.CLOCK]
            + list(CONTROLLER_TOPICS[controller]),
            start_service="plant_sim/start" if lockstep else "reference_generator/start",
            domain_id=domain, valve_owner=controller, startup_timeout_s=startup_timeout_s,
            timeout_factor=timeout_factor, namespace=namespace, compose=compose,
            rt_priority=rt_priority, log=log)
    info = {"scenario": scenario, "controller": controller, "bench": valve.name,
            "clock_mode": clock, "composed": compose, "rt_priority": rt_priority,
            "domain_id": domain, "namespace": namespace,
            "supply_pressure_gauge_bar": plant_params.supply_pressure_gauge_pa / PA_PER_BAR,
            "params_files": files}
    if session.interrupted:
        return ExperimentResult(out, info, interrupted=True)
    record = records.load_record(bag_dir, plant_params.atmospheric_pressure_pa, namespace,
                                 until_s=duration_s if lockstep else None)
    rows = records.analyse(record, plant_params)
    sim_s = float(record.t_s[-1] - record.t_s[0])
    # the loop runs on until the valve side is deactivated after the end was seen: the
    # real-time factor counts the scenario's time, which is what wall_s covers
    looped_s = min(sim_s, duration_s)
    info.update({"samples": int(record.t_s.size), "simulated_s": sim_s,
                 "wall_s": session.wall_s,
                 "loop_cpu_s": session.loop_cpu_s,
                 "loop_cpu_ms_per_period": (
                     1e3 * sum(session.loop_cpu_s.values())
                     / (looped_s * (record.t_s.size - 1) / sim_s) if looped_s > 0 else None),
                 # in realtime mode the plant runs before the start too: no meaningful factor
                 "real_time_factor": (looped_s / session.wall_s
                                      if lockstep and session.wall_s > 0 else None)})
    records.write_metrics(out / "metrics.json", rows, info, record)
    records.plot(record, out / "plot.png",
                 f"{scenario}: {controller}, {clock}, supply "
                 f"{info['supply_pressure_gauge_bar']:.1f} bar")
    return ExperimentResult(out, info, rows, record)
