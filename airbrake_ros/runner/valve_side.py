"""The valve side of a bench experiment: the simulator or the valve behind CAN.

``airbrake bench --bench sim`` (``config/bench_sim.yaml``) runs ``plant_sim``;
``--bench can`` (``config/bench_can.yaml``) runs ``can_bridge`` in its place and, behind
it, the ``valve_emulator`` on a loopback CAN bus (:class:`~airbrake_ros.can.socketcand_hub.
SocketcandHub`, its own process: :mod:`airbrake_ros.cli.can_hub`) -- or, with the hub and
emulator switched off in a copy of the file, the real valve on the bench's bus.
Controllers, reference generator and recorder are the same processes with the same
parameters either way.

A bench file is a ROS 2 parameter file whose ``airbrake_bench`` section (the bench
process's node name; every node ignores it) holds :class:`BenchSelection`.

Use (what :func:`airbrake_ros.runner.experiment.run_experiment` does)::

    valve = ValveSide("can")                       # or "sim", or a file
    files = base_files + valve.params_files + user_files
    clock = valve.clock_mode(args.clock)           # the CAN bench is realtime only
    with valve.running(out / "logs"):              # starts (and stops) the CAN hub
        nodes = valve.nodes(plant_args) + controller_and_reference_nodes
        run_session(nodes, ...)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from airbrake_ros.core.parameters import ParameterError, ParameterSet, load, param
from airbrake_ros.runner.session import BenchError, NodeSpec
from airbrake_ros.system import config as config_files

SECTION = "airbrake_bench"
BENCH_FILES = {"sim": "bench_sim.yaml", "can": "bench_can.yaml"}


@dataclass(frozen=True)
class BenchSelection(ParameterSet):
    valve: str = param("sim", "valve side: sim (plant_sim) or can (can_bridge, with "
                       "valve_emulator and the loopback hub when enabled)",
                       choices=("sim", "can"))
    params_files: list = param([], "further parameter files of the valve side "
                               "(relative to config/ or absolute)", item=str)
    start_can_hub: bool = param(True, "can: start the loopback socketcand hub")
    hub_port: int = param(0, "can: the hub's TCP port on 127.0.0.1 (0: any free port)",
                          low=0, high=65535)
    hub_rt_priority: int = param(0, "can: SCHED_FIFO priority of the hub (the bus: its "
                                 "timing is not the bench computer's); 0: normal",
                                 low=0, high=99)
    start_valve_emulator: bool = param(True, "can: start valve_emulator behind the bridge")
    dds_transport: str = param(
        "udp_loopback", "can: DDS transport of every node of the bench "
        "(AIRBRAKE_DDS_TRANSPORT): udp_loopback (UDP on 127.0.0.1, no shared memory, whose "
        "port check stalled publishes 333 ms, doc/can.md) or rmw_default",
        choices=("udp_loopback", "rmw_default"))
    bridge_transport: str = param(
        "socketcand", "can, with the hub: how can_bridge reaches the bus: socketcand (a "
        "TCP client of the hub) or slcan (python-can's slcan interface on a "
        "pseudo-terminal whose other end the hub serves as a USB-CAN adapter, the code "
        "path of a real slcan adapter; the link is logs/slcan0)",
        choices=("socketcand", "slcan"))


def bench_file(name_or_path: str) -> Path:
    """``sim``/``can`` (config/bench_*.yaml) or a bench file's path."""
    if name_or_path in BENCH_FILES:
        return config_files.path(BENCH_FILES[name_or_path])
    p = Path(name_or_path)
    if p.is_file():
        return p.resolve()
    raise FileNotFoundError(f"unknown bench '{name_or_path}': use sim, can or a bench "
                            "parameter file")


class ValveSide:
    """What a bench file selects: parameter files, valve-side nodes, clock, hub."""

    def __init__(self, bench: str = "sim"):
        self.file = bench_file(bench)
        try:
            self.selection = load(BenchSelection, [self.file], SECTION)
        except ParameterError as exc:
            raise BenchError(f"{self.file}: {exc}") from None
        self.name = self.selection.valve
        files = [str(self.file)]
        for f in self.selection.params_files:
            if not f:
                continue
            p = Path(f) if os.path.isabs(f) else config_files.config_dir() / f
            if not p.is_file():
                raise BenchError(f"{self.file}: params_files: {p}: no such file")
            files.append(str(p.resolve()))
        self.params_files = files
        self.hub_port: int | None = None
        self.slcan_link: str | None = None
        self._hub: subprocess.Popen | None = None

    @property
    def is_can(self) -> bool:
        return self.name == "can"

    def clock_mode(self, requested: str) -> str:
        """The clock the experiment runs with: the CAN bench is realtime whatever asked."""
        return "realtime" if self.is_can else requested

    def nodes(self, plant_args: list[str] | None = None) -> list[NodeSpec]:
        """The valve-side node processes (in the place of ``plant_sim``)."""
        if not self.is_can:
            return [NodeSpec("plant_sim", "plant_sim", list(plant_args or []))]
        port_args = []
        if self.selection.start_can_hub:
            if self.hub_port is None:
                raise BenchError("the CAN hub is not running: call nodes() inside "
                                 "ValveSide.running()")
            port_args = ["-p", f"port:={self.hub_port}"]
        bridge_args = list(port_args)
        if self.slcan_link:
            bridge_args += ["-p", "interface:=slcan", "-p", f"channel:={self.slcan_link}"]
        out = [NodeSpec("can_bridge", "can_bridge", bridge_args)]
        if self.selection.start_valve_emulator:
            out.append(NodeSpec("valve_emulator", "valve_emulator", list(port_args)))
        return out

    @contextmanager
    def running(self, log_dir: Path, startup_timeout_s: float = 10.0):
        """Start the loopback CAN hub (when the bench has one) for the ``with`` block; the
        nodes started in it get ``AIRBRAKE_DDS_TRANSPORT`` (the bench's ``dds_transport``)."""
        if not self.is_can:
            yield self
            return
        before = os.environ.get("AIRBRAKE_DDS_TRANSPORT")
        os.environ["AIRBRAKE_DDS_TRANSPORT"] = self.selection.dds_transport
        try:
            if not self.selection.start_can_hub:
                yield self
                return
            self.start_hub(Path(log_dir), startup_timeout_s)
            try:
                yield self
            finally:
                self.stop_hub()
        finally:
            if before is None:
                os.environ.pop("AIRBRAKE_DDS_TRANSPORT", None)
            else:
                os.environ["AIRBRAKE_DDS_TRANSPORT"] = before

    def start_hub(self, log_dir: Path, startup_timeout_s: float = 10.0) -> int:
        from airbrake_ros.runner.processes import _die_with_parent
        log_dir.mkdir(parents=True, exist_ok=True)
        port_file = log_dir / "can_hub.port"
        port_file.unlink(missing_ok=True)
        log = open(log_dir / "can_hub.log", "wb")
        argv = [sys.executable, "-m", "airbrake_ros.cli.can_hub", "--host", "127.0.0.1",
                "--port", str(self.selection.hub_port), "--port-file", str(port_file),
                "--rt-priority", str(self.selection.hub_rt_priority)]
        self.slcan_link = None
        if self.selection.bridge_transport == "slcan":
            self.slcan_link = str((log_dir / "slcan0").resolve())
            argv += ["--slcan-link", self.slcan_link]
        self._hub = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, process_group=0,
                                     preexec_fn=_die_with_parent,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        log.close()  # the child has its own descriptor
        deadline = time.monotonic() + startup_timeout_s
        while not port_file.is_file():
            if self._hub.poll() is not None:
                text = (log_dir / "can_hub.log").read_text(errors="replace")
                raise BenchError(f"the CAN hub exited with {self._hub.returncode}:\n{text}")
            if time.monotonic() > deadline:
                self.stop_hub()
                raise BenchError("the CAN hub did not start")
            time.sleep(0.02)
        self.hub_port = int(port_file.read_text().strip())
        return self.hub_port

    def stop_hub(self) -> int | None:
        proc, self._hub = self._hub, None
        if proc is None:
            return None
        for sig, wait in ((signal.SIGINT, 3.0), (signal.SIGKILL, 3.0)):
            if proc.poll() is not None:
                break
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                pass
        return proc.wait()
