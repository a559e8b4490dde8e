"""What the CAN bus shows, independent of ROS: the fault campaign's eye on the CAN bench.

When ``can_bridge`` is killed, nothing about the valve is on DDS any more, but the bus
still carries the I/O module's frames: :class:`BusWatch` is one more client of the bus
(the loopback hub) that records, with the wall time it received them, the module's chamber
pressure (``VALVE_PRESSURES``), the mode the module applies (``VALVE_STATE``: normal,
hold, vent) and the mode of every ``VALVE_COMMAND`` the bridge sends. It only listens.
"""

from __future__ import annotations

import threading
import time

from airbrake_ros.can.bus import CanBusSettings, open_bus, transport_alive
from airbrake_ros.can.protocol import valve_protocol
from airbrake_ros.core.can import codec as cc


class BusWatch:
    def __init__(self, settings: CanBusSettings):
        self.protocol = valve_protocol()
        self._settings = settings
        self._ids = {self.protocol.ids[n]: n for n in
                     ("VALVE_PRESSURES", "VALVE_STATE", "VALVE_COMMAND")}
        self.lock = threading.Lock()
        self.pressures: list[tuple[float, float]] = []      # (wall s, chamber Pa abs)
        self.module_modes: list[tuple[float, int]] = []     # (wall s, VS_Mode)
        self.command_modes: list[tuple[float, int]] = []    # (wall s, VC_Mode)
        self._bus = open_bus(settings)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bus-watch", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self._bus.recv(0.05)
            except Exception:  # noqa: BLE001 - the hub went away: the campaign says so
                frame = None
            if frame is None:
                if not transport_alive(self._bus):
                    return
                continue
            self._record(time.time(), frame.arbitration_id, bytes(frame.data))

    def _record(self, now: float, can_id: int, data: bytes) -> None:
        name = self._ids.get(can_id)
        if name is None or len(data) != 8:
            return
        values = self.protocol.messages[name].decode(data, decode_choices=False)
        with self.lock:
            if name == "VALVE_PRESSURES":
                self.pressures.append((now, values["VP_ChamberPressure"] * cc.KPA))
            elif name == "VALVE_STATE":
                self.module_modes.append((now, int(values["VS_Mode"])))
            else:
                self.command_modes.append((now, int(values["VC_Mode"])))

    def snapshot(self) -> dict:
        with self.lock:
            return {"bus_pressures": list(self.pressures),
                    "bus_module_modes": list(self.module_modes),
                    "bus_command_modes": list(self.command_modes)}

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self._bus.shutdown()
        except Exception:  # noqa: BLE001 - already closed by the hub
            pass
