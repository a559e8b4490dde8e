"""The valve side's protection behind CAN (doc/safety.md): hub, valve_emulator and
can_bridge in their own processes; this test is the operator, the controllers (one
owner, one rogue) and a listener on the bus. Disarmed, the bus carries hold frames only;
armed, the owner's commands and never the rogue's; an emergency stop puts vent frames on
the bus at once, and only the reset and arming bring the owner's commands back."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import pytest
from dds_harness import TestNode, start_node, start_process, stop_processes

from airbrake_ros.interface import topics

pytestmark = pytest.mark.can_bench

CONFIG = Path(__file__).resolve().parents[2] / "config"


class BusListener:
    """(time, mode, supply duty) of every VALVE_COMMAND frame on the hub."""

    def __init__(self, port: int):
        from airbrake_ros.can.bus import CanBusSettings, open_bus
        from airbrake_ros.can.protocol import valve_protocol
        self.proto = valve_protocol()
        self.bus = open_bus(CanBusSettings(port=port))
        self.commands: list[tuple[float, int, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        msg_def = self.proto.messages["VALVE_COMMAND"]
        command_id = self.proto.ids["VALVE_COMMAND"]
        while not self._stop.is_set():
            m = self.bus.recv(0.05)
            if m is not None and m.arbitration_id == command_id and len(m.data) == 8:
                v = msg_def.decode(bytes(m.data), decode_choices=False)
                self.commands.append((time.time(), int(v["VC_Mode"]),
                                      v["VC_SupplyDuty"] / 100.0))

    def since(self, t):
        return [c for c in list(self.commands) if c[0] >= t]

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.bus.shutdown()


class CanValve(TestNode):
    def __init__(self, tmp: Path):
        from airbrake_msgs.msg import ValveCommand
        from airbrake_msgs.srv import SwitchValveOwner
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import FluidPressure
        from std_srvs.srv import SetBool, Trigger

        from airbrake_ros.ros.qos import CONTROL_QOS, PROMISED_QOS
        port_file = tmp / "hub.port"
        procs = [start_process([sys.executable, "-m", "airbrake_ros.cli.can_hub", "--port",
                                "0", "--port-file", str(port_file)], tmp / "hub.log")]
        deadline = time.monotonic() + 10
        while not port_file.is_file():
            assert time.monotonic() < deadline, "hub did not start"
            time.sleep(0.02)
        port = int(port_file.read_text())
        files = [a for f in ("plant.yaml", "can_bridge.yaml", "valve_emulator.yaml")
                 for a in ("--params-file", str(CONFIG / f))]
        procs.append(start_node("valve_emulator", *files, "-p", f"port:={port}",
                                log=tmp / "emulator.log"))
        procs.append(start_node("can_bridge", *files, "-p", f"port:={port}", "-p",
                                "diagnostics_period_s:=0.1", log=tmp / "bridge.log"))
        super().__init__("can_safety_test", procs)
        self.bus = BusListener(port)
        self.ValveCommand, self.SwitchValveOwner = ValveCommand, SwitchValveOwner
        self.SetBool, self.Trigger = SetBool, Trigger
        self.pub = self.node.create_publisher(ValveCommand, topics.VALVE_COMMAND,
                                              PROMISED_QOS)
        self.u = {"pid": 0.5}           # controller -> u answered to every sample
        self.seq: dict[str, int] = {}
        self.diags = []

        def on_pressure(msg):
            with self.lock:
                senders = dict(self.u)
            for controller, u in senders.items():
                self.seq[controller] = self.seq.get(controller, 0) + 1
                self.pub.publish(ValveCommand(header=msg.header, sequence=self.seq[controller],
                                              u=u, supply_duty=max(u, 0.0),
                                              exhaust_duty=max(-u, 0.0), mode=0,
                                              controller=controller))

        self.node.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE, on_pressure,
                                      CONTROL_QOS)
        self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS,
            lambda m: self.diags.extend(s for s in m.status if s.name.startswith(
                "can_bridge")), 100)
        self.clients = {n: self.node.create_client(t, s) for n, t, s in (
            ("arm", SetBool, topics.VALVE_ARM),
            ("switch", SwitchValveOwner, topics.VALVE_SWITCH_OWNER),
            ("stop", Trigger, topics.VALVE_EMERGENCY_STOP),
            ("reset", Trigger, topics.VALVE_RESET))}
        self.spin_in_background()
        self.wait(lambda: all(c.service_is_ready() for c in self.clients.values())
                  and len(self.bus.commands) > 10, 30)

    def call(self, name, request):
        return super().call(self.clients[name], request)

    def close(self):
        super().close()
        self.bus.close()
        stop_processes(reversed(self.processes))


def test_the_bridge_forwards_only_the_armed_owner_and_stops_at_once(tmp_path, domain):
    valve = CanValve(tmp_path)
    try:
        t0 = time.time()
        time.sleep(0.5)
        disarmed = valve.bus.since(t0)
        assert len(disarmed) >= 20 and all(mode == 1 for _t, mode, _s in disarmed)
        assert valve.call("switch", valve.SwitchValveOwner.Request(
            activate_controller="pid")).ok
        assert valve.call("arm", valve.SetBool.Request(data=True)).success
        with valve.lock:
            valve.u["rogue"] = 1.0       # full supply from a second controller
        t1 = time.time()
        time.sleep(0.5)
        armed = [c for c in valve.bus.since(t1) if c[0] > t1 + 0.05]
        assert len(armed) >= 20
        assert all(mode == 0 and abs(s - 0.5) < 1e-3 for _t, mode, s in armed), armed[:5]
        valve.wait(lambda: any("rogue" in d.message for d in valve.diags[-5:]))
        t_stop = time.time()
        assert valve.call("stop", valve.Trigger.Request()).success
        valve.wait(lambda: any(mode == 2 for _t, mode, _s in valve.bus.since(t_stop)))
        first_vent = next(t for t, mode, _s in valve.bus.since(t_stop) if mode == 2)
        print(f"emergency stop: vent frame on the bus {(first_vent - t_stop) * 1e3:.1f} ms "
              "after the service call")
        assert first_vent - t_stop < 0.03
        time.sleep(0.3)
        stopped = valve.bus.since(first_vent)
        assert len(stopped) >= 20 and all(mode == 2 for _t, mode, _s in stopped)
        assert valve.call("reset", valve.Trigger.Request()).success
        assert valve.call("arm", valve.SetBool.Request(data=True)).success
        t2 = time.time()
        valve.wait(lambda: any(mode == 0 for _t, mode, _s in valve.bus.since(t2)))
    finally:
        valve.close()
    log = (tmp_path / "bridge.log").read_text()
    assert "Traceback" not in log, log
