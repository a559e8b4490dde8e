"""The valve behind CAN, every component its own process, over the loopback CAN hub.

* A rig (hub, valve_emulator, can_bridge as processes; this test is the controller on
  ROS and a CAN client that watches the bus and asks the emulator for faults): normal
  operation; CRC errors, counter jumps and freezes, wrong DLC, unknown identifiers, out of
  range values, a sensor fault, a silent bus, the emulator killed and restarted, the hub
  (the bus) killed and restarted. Each fault must end with the safe state on the bus
  within three control periods of the fault and the right diagnostic, and the bridge
  must forward the controller again once the fault is gone.
* The bridge's DDS participant: UDP on 127.0.0.1 only, no shared memory (Fast DDS's
  shared-memory port check blocked its publishes, with the GIL, for 333 ms: doc/can.md).
* The same rig with the bridge on python-can's slcan interface, through a pseudo-terminal
  the hub serves as a USB-CAN adapter: normal operation, a fault, the bus lost and back.
* The swap: the PID on the 0 -> 4 bar step and on the complex profile through CAN, with
  metrics within the tolerance that the measured latency explains
  (:func:`airbrake_ros.analysis.latency.compare_with_simulator`) of plant_sim's.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

# Part of `make test`; select these alone with `pytest -m can_bench`.
pytestmark = pytest.mark.can_bench

from airbrake_ros.core.can import codec as cc

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config"
PERIOD_S = 0.01
SAFE_WITHIN_S = 3 * PERIOD_S      # the requirement: three control periods


def _domain(offset: int) -> int:
    return 20 + (os.getpid() * 7 + offset) % 81


def _kill(proc: subprocess.Popen, sig=signal.SIGINT, timeout=5.0) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, sig)
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


class Sniffer:
    """A CAN client of the hub: records every frame (hub time stamps), sends requests."""

    def __init__(self, port: int):
        from airbrake_ros.can.bus import CanBusSettings, open_bus
        from airbrake_ros.can.protocol import valve_protocol
        self.proto = valve_protocol()
        self.port = port
        self._open = lambda: open_bus(CanBusSettings(port=port))
        self.bus = self._open()
        self.frames: list[tuple[float, int, bytes]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        from airbrake_ros.can.bus import transport_alive
        while not self._stop.is_set():
            bus = self.bus
            if bus is None:
                time.sleep(0.05)
                continue
            try:
                m = bus.recv(0.05)
            except Exception:  # noqa: BLE001 - the hub went away
                m = None
            if m is None:
                if not transport_alive(bus):
                    self.bus = None
                continue
            with self._lock:
                self.frames.append((m.timestamp, m.arbitration_id, bytes(m.data)))

    def reopen(self):
        deadline = time.monotonic() + 10
        while True:
            try:
                self.bus = self._open()
                return
            except Exception:  # noqa: BLE001
                assert time.monotonic() < deadline, "hub did not come back"
                time.sleep(0.1)

    def since(self, t: float):
        with self._lock:
            return [f for f in self.frames if f[0] >= t]

    def request_fault(self, fault: str, percent: float = 100.0) -> float:
        from airbrake_ros.can.bus import make_message
        can_id, data = self.proto.encode_fault_request(cc.FaultRequest(fault, percent))
        t = time.time()
        self.bus.send(make_message(can_id, data))
        return t

    def send_raw(self, can_id: int, data: bytes, extended=True):
        from airbrake_ros.can.bus import make_message
        self.bus.send(make_message(can_id, data, extended))

    def commands(self, frames):
        """(time, mode, supply duty) of the VALVE_COMMAND frames among ``frames``."""
        msg = self.proto.messages["VALVE_COMMAND"]
        out = []
        for t, i, d in frames:
            if i == self.proto.ids["VALVE_COMMAND"] and len(d) == 8:
                v = msg.decode(d, decode_choices=False)
                out.append((t, int(v["VC_Mode"]), v["VC_SupplyDuty"] / 100.0))
        return out

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        if self.bus is not None:
            self.bus.shutdown()


class Rig:
    """Hub, emulator and bridge processes; a ROS controller node in this process."""

    def __init__(self, tmp: Path, domain: int, transport: str = "socketcand"):
        self.procs: dict[str, subprocess.Popen] = {}
        try:
            self._setup(tmp, domain, transport)
        except BaseException:
            for proc in self.procs.values():   # no process outlives a failed set-up
                _kill(proc)
            raise

    def _setup(self, tmp: Path, domain: int, transport: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.tmp = tmp
        # slcan: the bridge opens this pseudo-terminal link, the hub serves its other end
        self.slcan_link = str(tmp / "slcan0") if transport == "slcan" else None
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
        self.port_file = tmp / "hub.port"
        self.start_hub(0)
        self.port = int(self.port_file.read_text())
        self.files = []
        for f in ("plant.yaml", "can_bridge.yaml", "valve_emulator.yaml"):
            self.files += ["--params-file", str(CONFIG / f)]
        self.start_emulator()
        bus = ["-p", "interface:=slcan", "-p", f"channel:={self.slcan_link}"] \
            if self.slcan_link else []
        # armed from the start, with this test's controller ("test") as the command owner
        self.start("can_bridge", [str(BIN / "can_bridge"), "--ros-args", *self.files,
                                  "-p", f"port:={self.port}", "-p",
                                  "diagnostics_period_s:=0.1", "-p", "arm_at_start:=true",
                                  "-p", "command_owner:=test", *bus])
        self.sniffer = Sniffer(self.port)
        # the controller: a P law to 2 bar, one command per pressure sample
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("can_test_controller", context=self.context)
        from airbrake_msgs.msg import ValveCommand, ValveState
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import FluidPressure

        from airbrake_ros.core.pwm import duties_from_u
        from airbrake_ros.interface import topics
        from airbrake_ros.ros.qos import CONTROL_QOS
        self.ValveCommand = ValveCommand
        self.pub = self.node.create_publisher(ValveCommand, topics.VALVE_COMMAND,
                                              CONTROL_QOS)
        self.pressures: list[tuple[float, float]] = []
        self.supply: list[float] = []
        self.states: list = []
        self.diags: list = []
        self.brakes: list = []
        self.seq = 0
        self.lock = threading.Lock()

        def on_pressure(msg):
            p_bar = (msg.fluid_pressure - 101325.0) / 1e5
            u = max(-1.0, min(1.0, 0.8 * (2.0 - p_bar)))
            s, e = duties_from_u(u, 0.1)
            self.seq += 1
            self.pub.publish(ValveCommand(header=msg.header, sequence=self.seq, u=u,
                                          supply_duty=s, exhaust_duty=e, mode=0,
                                          controller="test"))
            with self.lock:
                self.pressures.append((time.time(), msg.fluid_pressure))

        def on_diag(msg):
            for st in msg.status:
                if st.name.startswith("can_bridge"):
                    level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                    with self.lock:
                        self.diags.append((time.time(), level, st.message,
                                           {kv.key: kv.value for kv in st.values}))

        self.node.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE, on_pressure,
                                      CONTROL_QOS)
        self.node.create_subscription(FluidPressure, topics.SUPPLY_PRESSURE,
                                      lambda m: self.supply.append(m.fluid_pressure),
                                      CONTROL_QOS)
        self.node.create_subscription(ValveState, topics.VALVE_STATE, self.states.append,
                                      CONTROL_QOS)
        self.node.create_subscription(FluidPressure, "/vehicle/brake_application_pressure",
                                      self.brakes.append, CONTROL_QOS)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spin = threading.Thread(target=self._spin_loop, daemon=True)
        self._spin.start()

    def _spin_loop(self):
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races
                if not self.context.ok():
                    return

    # --- processes
    def start(self, name, argv):
        log = open(self.tmp / f"{name}.log", "ab")
        self.procs[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL, env=self.env,
                                            process_group=0)
        log.close()
        return self.procs[name]

    def start_hub(self, port: int):
        self.port_file.unlink(missing_ok=True)
        slcan = ["--slcan-link", self.slcan_link] if self.slcan_link else []
        self.start("can_hub", [sys.executable, "-m", "airbrake_ros.cli.can_hub",
                               "--port", str(port), "--port-file", str(self.port_file),
                               "--rt-priority", "20", *slcan])
        deadline = time.monotonic() + 10
        while not self.port_file.is_file():
            assert time.monotonic() < deadline, "hub did not start"
            time.sleep(0.02)

    def start_emulator(self):
        self.start("valve_emulator", [str(BIN / "valve_emulator"), "--ros-args",
                                      *self.files, "-p", f"port:={self.port}"])

    def log(self, name):
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    # --- observations
    def last_diag(self):
        with self.lock:
            return self.diags[-1] if self.diags else None

    def wait_diag(self, pred, timeout=5.0, since=0.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                hits = [d for d in self.diags if d[0] >= since and pred(d)]
            if hits:
                return hits[0]
            assert self.procs["can_bridge"].poll() is None, self.log("can_bridge")
            time.sleep(0.01)
        raise AssertionError(f"no such diagnostic within {timeout} s; last: "
                             f"{self.last_diag()}")

    def wait_ok(self, timeout=10.0):
        t = time.time()
        d = self.wait_diag(lambda d: d[3].get("state") == "ok" and d[1] == 0, timeout,
                           since=t)
        # and the controller's commands are on the bus again
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            if any(mode == 0 for _t, mode, _s in self.sniffer.commands(
                    self.sniffer.since(max(t, d[0])))):
                return d
            time.sleep(0.01)
        raise AssertionError("no normal command frame after recovery")

    def close(self):
        try:
            self.sniffer.close()
        finally:
            for name in ("can_bridge", "valve_emulator", "can_hub"):
                if name in self.procs:
                    _kill(self.procs[name])
            self.context.try_shutdown()
            self._spin.join(timeout=2)


@pytest.fixture(scope="class")
def rig(tmp_path_factory):
    r = Rig(tmp_path_factory.mktemp("can_rig"), _domain(50))
    try:
        r.wait_ok(30.0)
        yield r
    finally:
        r.close()
    for name in ("can_bridge", "valve_emulator"):
        assert "Traceback" not in r.log(name), r.log(name)


def _module_frames(rig, frames):
    """Frames sent from the I/O module's source address (unknown identifiers too)."""
    return [f for f in frames if cc.parse_id(f[1]).source_address == cc.VALVE_IO_ADDRESS]


def _assert_commands_forwarded(rig, cmds):
    """About one command frame per 10 ms status cycle, the controller's (mode 0).

    The bridge's watchdog is right to send ``hold`` when the controller's command is
    late by more than command_timeout_s; a shared CI machine can starve the controller
    that long. So a few hold frames pass, but only if the bridge said why (its
    diagnostics or its log): an unexplained hold, or any other mode, fails.
    """
    modes = [mode for _t, mode, _s in cmds]
    assert len(cmds) >= 80, len(cmds)
    assert set(modes) <= {0, cc.MODE_HOLD}, modes
    held = modes.count(cc.MODE_HOLD)
    if held:
        assert held <= 0.1 * len(modes), (held, len(modes))
        with rig.lock:
            said = any("no controller command" in d[2] or int(d[3].get("rejected_stale", 0))
                       for d in rig.diags)
        said = said or "stood still" in rig.log("can_bridge") or \
            "not sent" in rig.log("can_bridge")
        assert said, (held, rig.log("can_bridge"))


def _first_safe_after(rig, t0):
    for t, mode, _s in rig.sniffer.commands(rig.sniffer.since(t0)):
        if mode == cc.MODE_HOLD:
            return t
    return None


class TestFaultsOverCan:
    """One rig for all: hub, emulator, bridge; torn down before the swap runs."""

    # --------------------------------------------------------------------------- normal

    def test_normal_operation_looks_like_plant_sim(self, rig):
        t0 = time.time()
        time.sleep(1.0)
        with rig.lock:
            p = [x for x in rig.pressures if x[0] >= t0]
        assert 80 <= len(p) <= 120                     # 100 Hz from the 10 ms status cycle
        assert abs(p[-1][1] - 101325.0 - 2.0e5) < 0.15e5  # the P law holds about 2 bar
        assert rig.supply[-1] == pytest.approx(101325.0 + 5.8e5, abs=50.0)
        st = rig.states[-1]
        assert st.mode == 0 and st.last_command_sequence > 0
        assert st.pilot_pressure_pa != st.pilot_pressure_pa   # NaN: not measured
        frames = rig.sniffer.since(t0)
        _assert_commands_forwarded(rig, rig.sniffer.commands(frames))
        d = rig.last_diag()
        assert d[1] == 0 and d[3]["state"] == "ok" and d[3]["frames_rejected"] == "0"
        # other ECUs' frames on the bus are no fault; PGN 65274 is decoded and published
        rig.sniffer.send_raw(cc.compose_id(6, cc.PGN_BRAKES, 0x0B), bytes([120, 200, 201]) +
                             b"\xff" * 5)
        rig.sniffer.send_raw(0x123, b"\x01\x02", extended=False)
        rig.sniffer.send_raw(cc.compose_id(6, 0xFEF1, 0x00), bytes(8))
        time.sleep(0.3)
        assert rig.brakes and rig.brakes[-1].fluid_pressure == pytest.approx(480e3 + 101325.0)
        d = rig.wait_diag(lambda d: int(d[3].get("frames_ignored_foreign", "0")) >= 2)
        assert d[1] == 0 and d[3]["state"] == "ok"


    # ---------------------------------------------------------------------------- faults

    @pytest.mark.parametrize("fault,fault_name,reason", [
        ("corrupt_crc", "bad_frames", "crc"),
        ("counter_jump", "bad_frames", "counter_jump"),
        ("freeze_counter", "bad_frames", "counter_repeated"),
        ("wrong_dlc", "bad_frames", "dlc"),
        ("unknown_id", "bad_frames", "unknown_id"),
        ("out_of_range", "bad_frames", "out_of_range"),
        ("sensor_fault", "module_fault", None),
        ("silent", "status_timeout", None),
    ])
    def test_fault_gives_safe_state_diagnostic_and_recovery(self, rig, fault, fault_name, reason):
        rig.wait_ok()
        t_req = rig.sniffer.request_fault(fault)
        d = rig.wait_diag(lambda d: d[3].get("fault") == fault_name, since=t_req)
        assert d[1] == 2 and "safe state hold" in d[2], d      # ERROR
        if reason is not None:
            assert d[3]["last_reject_reason"] == reason, d
            assert int(d[3][f"rejected_{reason}"]) >= 2
        time.sleep(0.15)
        if fault == "silent":
            # the fault begins when the first status frame is missing: one period after the
            # last one the emulator sent
            status = _module_frames(rig, rig.sniffer.since(t_req - 0.1))
            last = max(t for t, _i, _d in status if t <= t_req + 0.02)
            onset = last + PERIOD_S
            assert not [f for f in status if f[0] > last + 1e-6]
        else:
            # the fault begins with the first bad status frame (as the bridge would judge it)
            dec = cc.FrameDecoder(rig.sniffer.proto, cc.BRIDGE_RX)
            onset = None
            for t, i, data in _module_frames(rig, rig.sniffer.since(t_req - 0.05)):
                r = dec.decode(i, data)
                bad = r.rejected or (r.accepted and r.name == "VALVE_STATE"
                                     and r.value.sensor_fault)
                if t >= t_req and bad:
                    onset = t
                    break
            assert onset is not None, fault
        t_safe = _first_safe_after(rig, onset)
        assert t_safe is not None, "no safe-state command frame"
        print(f"{fault}: safe state on the bus {(t_safe - onset) * 1e3:.1f} ms after the "
              f"fault's first frame")
        assert t_safe - onset <= SAFE_WITHIN_S, (fault, t_safe - onset)
        # while the fault lasts the bridge keeps the valve in hold: no normal command frame
        held = rig.sniffer.commands(rig.sniffer.since(t_safe))
        assert held and all(mode == cc.MODE_HOLD for _t, mode, _s in held)
        rig.sniffer.request_fault("none")
        rig.wait_ok()


    def test_emulator_killed_and_restarted(self, rig):
        rig.wait_ok()
        proc = rig.procs["valve_emulator"]
        t_kill = time.time()
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        d = rig.wait_diag(lambda d: d[3].get("fault") == "status_timeout", since=t_kill)
        assert d[1] == 2
        status = _module_frames(rig, rig.sniffer.since(t_kill - 0.1))
        last = max(t for t, _i, _d in status)
        t_safe = _first_safe_after(rig, last)
        assert t_safe is not None
        print(f"emulator killed: safe state {(t_safe - last - PERIOD_S) * 1e3:.1f} ms after "
              "the first missing status frame")
        assert t_safe - (last + PERIOD_S) <= SAFE_WITHIN_S
        time.sleep(0.3)                     # the safe state keeps going out meanwhile
        held = rig.sniffer.commands(rig.sniffer.since(t_safe))
        assert len(held) >= 20 and all(mode == cc.MODE_HOLD for _t, mode, _s in held)
        rig.start_emulator()
        d = rig.wait_ok(15.0)
        assert d[3]["state"] == "ok"


    def test_bus_lost_and_back(self, rig):
        """The hub (the bus itself) dies: 'disconnected', reconnection with back-off, and
        the link comes back on its own once the hub is restarted on the same port."""
        rig.wait_ok()
        t_kill = time.time()
        _kill(rig.procs["can_hub"], signal.SIGKILL)
        d = rig.wait_diag(lambda d: d[3].get("state") == "disconnected", since=t_kill)
        assert d[1] == 2 and "safe state hold" in d[2]
        time.sleep(0.5)
        assert int(rig.last_diag()[3]["connect_failures"]) >= 1
        rig.start_hub(rig.port)
        rig.sniffer.reopen()
        d = rig.wait_ok(15.0)
        assert int(d[3]["connections"]) >= 2
        assert rig.procs["can_bridge"].poll() is None and rig.procs["valve_emulator"].poll() \
            is None


    def test_bad_parameters_stop_bridge_and_emulator_with_exit_2(self, rig):
        for exe, arg, name in (("can_bridge", "status_timeout_s:=0.0", "status_timeout_s"),
                               ("can_bridge", "safe_state:=open", "safe_state"),
                               ("valve_emulator", "fault:=meltdown", "fault"),
                               ("valve_emulator", "status_period_s:=0.0", "status_period_s")):
            r = subprocess.run([str(BIN / exe), "--ros-args", "-p", arg], capture_output=True,
                               text=True, timeout=30, env=rig.env)
            assert r.returncode == 2, (exe, r.stderr)
            last = r.stderr.strip().splitlines()[-1]
            assert last.startswith("error: parameter") and name in last, r.stderr
            assert "Traceback" not in r.stderr



    def test_bridge_talks_dds_over_loopback_udp_only(self, rig):
        """No shared memory (Fast DDS's port check stood the bridge still for 333 ms) and
        nothing but 127.0.0.1: the bridge's participant is the profile of dds_transport."""
        pid = rig.procs["can_bridge"].pid
        shm = [line for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
               if "/dev/shm/fastrtps" in line]
        assert not shm, shm[:3]
        sockets = _udp_sockets(pid)
        assert sockets, "no UDP socket: DDS is not running in the bridge?"
        assert all(table == "udp" and local.startswith("0100007F:")
                   for table, local in sockets), sockets
        assert "UDP on 127.0.0.1 only, no shared memory" in rig.log("can_bridge")
        d = rig.last_diag()     # and the controller of this test still talks to it
        assert d[1] == 0 and d[3]["state"] == "ok"
        assert int(d[3]["rx_loop_stalls_over_100ms"]) >= 0


def _udp_sockets(pid: int) -> list[tuple[str, str]]:
    """(table, local address) of the UDP sockets of a process (/proc/net/udp{,6})."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("udp", "udp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if len(fields) > 9 and fields[9] in inodes:
                out.append((table, fields[1]))
    return out


def test_dds_transport_choice():
    """udp_loopback only where it replaces rmw_fastrtps's LOCALHOST set-up one for one."""
    from airbrake_ros.nodes.can_bridge import configure_dds_transport
    from airbrake_ros.ros import dds_transport
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    dds_transport.configure(None, env)            # the default of every node: no change
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env["AIRBRAKE_DDS_TRANSPORT"] = "udp_loopback"   # what the CAN bench sets
    assert "no shared memory" in dds_transport.configure(None, env)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    profile = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text()
    assert "<type>UDPv4</type>" in profile and "SHM" not in profile
    assert profile.count("<address>127.0.0.1</address>") == 4
    assert "<useBuiltinTransports>false" in profile
    assert "no shared memory" in dds_transport.configure(None, env)   # twice: the same
    env = {"ROS_LOCALHOST_ONLY": "1"}
    dds_transport.configure("udp_loopback", env)
    assert "ROS_LOCALHOST_ONLY" not in env and "FASTRTPS_DEFAULT_PROFILES_FILE" in env
    local = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    for env in ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"},
                dict(local, RMW_IMPLEMENTATION="rmw_cyclonedds_cpp"),
                dict(local, ROS_STATIC_PEERS="10.0.0.2"),
                dict(local, FASTRTPS_DEFAULT_PROFILES_FILE="/etc/mine.xml"),
                dict(local, AIRBRAKE_DDS_TRANSPORT="rmw_default")):
        before = dict(env)
        dds_transport.configure("udp_loopback" if "AIRBRAKE_DDS_TRANSPORT" not in env
                                else None, env)
        assert env == before, (before, env)
    # the bridge: udp_loopback unless told otherwise; its parameter wins over the
    # environment, and is what executor.run then sees
    env = dict(local)
    assert "no shared memory" in configure_dds_transport(["can_bridge"], env)
    env = dict(local, AIRBRAKE_DDS_TRANSPORT="udp_loopback")
    configure_dds_transport(["can_bridge", "--ros-args", "-p",
                             "dds_transport:=rmw_default"], env)
    assert env == dict(local, AIRBRAKE_DDS_TRANSPORT="rmw_default")
    dds_transport.configure(None, env)
    assert env == dict(local, AIRBRAKE_DDS_TRANSPORT="rmw_default")


def test_can_bridge_executable_is_ours():
    """python-can ships a console script of the same name (can.bridge): the one next to
    this interpreter, which the bench and these tests start, must be this package's
    (tools/setup_env.sh installs airbrake_ros after the wheels; a colcon install puts
    ours in lib/airbrake_ros/, where python-can's never goes)."""
    from airbrake_ros.runner.processes import find_executable
    text = Path(find_executable("can_bridge")).read_text(errors="replace")
    assert "airbrake_ros.nodes.can_bridge" in text, text[:300]


# ---------------------------------------------------------------- slcan over a pty

@pytest.fixture(scope="class")
def slcan_rig(tmp_path_factory):
    r = Rig(tmp_path_factory.mktemp("can_rig_slcan"), _domain(49), transport="slcan")
    try:
        r.wait_ok(30.0)
        yield r
    finally:
        r.close()
    for name in ("can_bridge", "valve_emulator"):
        assert "Traceback" not in r.log(name), r.log(name)


class TestSlcanOverPty:
    """The bridge on python-can's slcan interface, the code path of a USB-CAN adapter:
    its serial device is a pseudo-terminal whose other end the hub serves (emulator and
    the test's sniffer stay on the hub's socketcand side)."""

    def test_normal_operation(self, slcan_rig):
        rig = slcan_rig
        assert os.path.realpath(rig.slcan_link).startswith("/dev/pts/")
        assert "slcan" in rig.log("can_bridge")
        t0 = time.time()
        time.sleep(1.0)
        with rig.lock:
            p = [x for x in rig.pressures if x[0] >= t0]
        assert 80 <= len(p) <= 120
        assert abs(p[-1][1] - 101325.0 - 2.0e5) < 0.15e5
        _assert_commands_forwarded(rig, rig.sniffer.commands(rig.sniffer.since(t0)))
        d = rig.last_diag()
        assert d[1] == 0 and d[3]["state"] == "ok" and d[3]["frames_rejected"] == "0"

    def test_bad_frames_give_safe_state(self, slcan_rig):
        rig = slcan_rig
        rig.wait_ok()
        t_req = rig.sniffer.request_fault("corrupt_crc")
        d = rig.wait_diag(lambda d: d[3].get("fault") == "bad_frames", since=t_req)
        assert d[1] == 2 and d[3]["last_reject_reason"] == "crc"
        time.sleep(0.15)
        dec = cc.FrameDecoder(rig.sniffer.proto, cc.BRIDGE_RX)
        onset = next(t for t, i, data in _module_frames(rig, rig.sniffer.since(t_req - 0.05))
                     if t >= t_req and dec.decode(i, data).rejected)
        t_safe = _first_safe_after(rig, onset)
        assert t_safe is not None and t_safe - onset <= SAFE_WITHIN_S, (onset, t_safe)
        rig.sniffer.request_fault("none")
        rig.wait_ok()

    def test_adapter_lost_and_back(self, slcan_rig):
        """The hub, and with it the adapter's end of the terminal, dies: disconnected; a
        new hub makes a new terminal behind the same link and the bridge reconnects."""
        rig = slcan_rig
        rig.wait_ok()
        t_kill = time.time()
        _kill(rig.procs["can_hub"], signal.SIGKILL)
        d = rig.wait_diag(lambda d: d[3].get("state") == "disconnected", since=t_kill)
        assert d[1] == 2 and "safe state hold" in d[2]
        rig.start_hub(rig.port)
        rig.sniffer.reopen()
        d = rig.wait_ok(15.0)
        assert int(d[3]["connections"]) >= 2


# -------------------------------------------------------------------------- the swap

_runs = iter(range(1000))

#: A bench process standing still this long is the machine, not CAN: another job holding
#: both cores (e.g. real-time priority processes of someone else's experiment). With the
#: nodes off shared memory nothing of the bench itself stands still for 0.1 s (measured:
#: the bridge's receive loop gaps were 12-62 ms over busy runs).
FROZEN_S = 0.15
#: ... and a command coming 5 control periods after its sample is a loaded machine too
#: (CAN and the emulator add 2-3 ms; measured over busy runs: up to 27 ms when this
#: machine was otherwise quiet, 45-77 ms while other jobs ran, and with 20-40 ms for half a
#: second the PID went into a limit cycle the latency replay only roughly reproduces).
LATE_COMMAND_MS = 50.0


def _can_run(out: Path, scenario: str):
    """The PID through CAN, every component its own process; (record, latencies)."""
    from airbrake_ros.analysis.latency import read_latency_file
    from airbrake_ros.runner.experiment import run_experiment
    out.mkdir(parents=True, exist_ok=True)
    lat = out / "latency_ms.txt"
    extra = out / "latency.yaml"
    extra.write_text(f"valve_emulator:\n  ros__parameters:\n    latency_file: {lat}\n")
    record = run_experiment(scenario, out / "can", bench="can", clock="realtime",
                            params_files=[str(extra)],
                            domain_id=_domain(51 + next(_runs) % 20),
                            log=lambda m: None).record
    return record, read_latency_file(lat)


def _reference_stamps(bag: Path) -> list[float]:
    """The header stamps of the reference messages in a bag, sorted."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import FluidPressure
    stamps = []
    for f in bag.glob("*.mcap"):
        with open(f, "rb") as stream:
            for _s, _c, m in make_reader(stream).iter_messages(
                    topics=["/brake/reference_pressure"]):
                h = deserialize_message(m.data, FluidPressure).header.stamp
                stamps.append(h.sec + h.nanosec * 1e-9)
    return sorted(stamps)


def _frozen(out: Path, scenario: str, record, sample_times, latencies) -> str | None:
    """Why a bench process stood still during this run's scenario (None: none did): the
    bridge's receive loop (its own warning) or the reference generator's timer held up
    over :data:`FROZEN_S`, or a command over :data:`LATE_COMMAND_MS`, during the scenario
    (what happens before it does not enter the metrics)."""
    import re

    from airbrake_ros.analysis.latency import scenario_window
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
    from airbrake_ros.system import config as config_files
    duration = ReferenceProfile.from_parameters(load(
        ScenarioParameters, [str(config_files.scenario(scenario))],
        "reference_generator")).duration_s
    _w, start = scenario_window(record, scenario, with_start=True)
    t0, t1 = start - 0.5, start + duration       # from just before the first step
    why = []
    text = (out / "can" / "logs" / "can_bridge.log").read_text(errors="replace")
    for ms, at in re.findall(r"receive loop stood still ([0-9.]+) ms at ([0-9.]+)", text):
        if float(ms) > FROZEN_S * 1e3 and t0 - 1.0 <= float(at) <= t1 + 1.0:
            why.append(f"can_bridge's receive loop stood still {ms} ms")
    stamps = [t for t in _reference_stamps(out / "can" / "bag") if t0 <= t <= t1]
    gap = max((b - a for a, b in zip(stamps, stamps[1:])), default=0.0)
    if gap > FROZEN_S:
        why.append(f"reference_generator published nothing for {gap * 1e3:.0f} ms")
    late = [d for t, d in zip(sample_times, latencies) if t0 <= t <= t1]
    if late and max(late) > LATE_COMMAND_MS:
        why.append(f"a command came {max(late):.0f} ms after its sample")
    return "; ".join(why) or None


def _unfrozen_can_run(tmp: Path, scenario: str, attempts: int = 3):
    """:func:`_can_run`, repeated when the machine froze the bench (see :func:`_frozen`):
    such a run measures the machine, not what CAN adds, and is not judged."""
    for i in range(attempts):
        out = tmp / f"run{i}"
        record, (sample_times, latencies) = _can_run(out, scenario)
        why = _frozen(out, scenario, record, sample_times, latencies)
        if why is None:
            return out, record, (sample_times, latencies)
        print(f"{scenario}: run {i + 1} not judged, the machine froze the bench: {why}")
    pytest.fail(f"{scenario}: the machine froze the bench in {attempts} runs in a row "
                f"(last: {why}); is another job holding the cores?")


@pytest.mark.parametrize("scenario", ["step_4bar", "complex_profile"])
def test_closed_loop_through_can_agrees_with_plant_sim(tmp_path, scenario):
    """The swap: the closed loop through CAN and the emulator against plant_sim, within
    the tolerance the run's own measured latency explains."""
    import json

    from airbrake_ros.analysis.latency import (
        _window_table,
        compare_with_simulator,
        latency_tolerances,
    )
    from airbrake_ros.runner.experiment import run_experiment
    d, record, (sample_times, latencies) = _unfrozen_can_run(tmp_path, scenario)
    assert len(latencies) > 200
    lat = sorted(latencies)
    # the latency the tolerance is made of: a few ms on these machines
    assert lat[len(lat) // 2] < 10.0, lat[len(lat) // 2]
    sim = None
    if scenario == "step_4bar":
        # plant_sim itself, lockstep, every node its own process (for the 22 s complex
        # profile the offline lockstep loop stands in: it is plant_sim sample for sample,
        # as this check and test_bench_pid show)
        sim = run_experiment(scenario, tmp_path / "sim", bench="sim", clock="lockstep",
                             domain_id=_domain(51 + next(_runs) % 20),
                             log=lambda m: None).record
        # the tolerance's zero-latency loop is plant_sim itself
        tol, steps = latency_tolerances(scenario, latencies)
        real = _window_table(sim, scenario, None, steps)
        for name, t in tol.items():
            if t is not None:  # (the process's record may lack the very last sample)
                assert real[name] == pytest.approx(t["lockstep"], rel=0.01, abs=1e-3), name
    rows = compare_with_simulator(record, scenario, latencies, sim_record=sim,
                                  sample_times_s=sample_times)
    (d / "comparison.json").write_text(json.dumps(rows, indent=1, default=str))
    compared = [r for r in rows if r["ok"] is not None]
    for r in compared:
        print(f"{scenario} {r['metric']:32s} sim {r['sim']:9.4f} can {r['can']:9.4f} "
              f"diff {r['difference']:+8.4f} accepted [{r['low']:+.4f}, {r['high']:+.4f}]")
    print(f"{scenario}: sample-to-command latency median {lat[len(lat) // 2]:.2f} ms, "
          f"p99 {lat[int(0.99 * len(lat))]:.2f} ms, max {lat[-1]:.2f} ms")
    bad = [r for r in compared if not r["ok"]]
    assert not bad, bad
    # what must be compared: every step core.metrics.step_metrics finds in the scenario
    # (a jump and the hold after it: 2 in the step, 8 in the complex profile, whose jumps
    # into its ramp and sine have no hold), each with rise time, IAE, overshoot and
    # steady-state error (a settling time may stay undefined), and the total IAE
    names = {r["metric"] for r in compared}
    steps = sorted({r["metric"].split(".")[0] for r in rows if r["metric"].startswith("step")})
    assert len(steps) == (2 if scenario == "step_4bar" else 8), steps
    for step in steps:
        assert {f"{step}.rise_time_s", f"{step}.iae_bar_s", f"{step}.overshoot_percent",
                f"{step}.steady_state_error_bar"} <= names, (step, names)
    assert "total.iae_bar_s" in names
