"""DDS's own liveness watch over the bench (issue 12, section 2; doc/safety.md section 7):
realtime plant_sim and pid_controller in their own processes, this test the reference
generator and the observer. A frozen controller (SIGSTOP) is caught by the valve side's
deadline on the commands and a killed valve side (SIGKILL) by the controller's liveliness
and deadline on the samples, each within a few control periods, far sooner than the
100 ms command watchdog."""

import os
import signal
import time

import pytest
from dds_harness import TestNode, start_node, stop_processes

from airbrake_ros.interface import topics

ATM = 101325.0


class Bench(TestNode):
    def __init__(self):
        from airbrake_msgs.msg import ValveCommand, ValveState
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import FluidPressure

        from airbrake_ros.ros.qos import CONTROL_QOS
        self.plant = start_node("plant_sim", "-p", "clock_mode:=realtime", "-p",
                                "arm_at_start:=true", "-p", "command_owner:=pid", "-p",
                                "initial_chamber_pressure_gauge_pa:=300000.0")
        self.pid = start_node("pid_controller", "-p", "use_sim_time:=false")
        # the tests kill and freeze these: a wait must not fail on that
        super().__init__("liveness_observer")
        self.commands, self.states, self.diags, self.samples = [], [], [], []
        self.node.create_subscription(
            ValveCommand, topics.VALVE_COMMAND,
            lambda m: self._add(self.commands, (time.time(), m)), CONTROL_QOS)
        self.node.create_subscription(
            ValveState, topics.VALVE_STATE, lambda m: self._add(self.states, m), CONTROL_QOS)
        self.node.create_subscription(
            FluidPressure, topics.CHAMBER_PRESSURE,
            lambda m: self._add(self.samples, _stamp_s(m.header.stamp)), CONTROL_QOS)
        self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS,
            lambda m: [self._add(self.diags, (time.time(), s)) for s in m.status], 100)
        self.reference = self.node.create_publisher(FluidPressure, topics.REFERENCE_PRESSURE,
                                                    CONTROL_QOS)
        self.FluidPressure = FluidPressure
        self.node.create_timer(0.01, self._publish_reference)
        self.spin_in_background()

    def _add(self, where, item):
        with self.lock:
            where.append(item)

    def _publish_reference(self):
        msg = self.FluidPressure(fluid_pressure=ATM + 3.0e5)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.reference.publish(msg)

    def wait(self, cond, timeout_s=30.0):
        super().wait(cond, timeout_s)

    def close(self):
        super().close()
        stop_processes((self.pid, self.plant))


def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


@pytest.fixture
def bench(domain):
    b = Bench()
    try:
        b.wait(lambda: len(b.commands) > 200 and b.states and b.states[-1].mode == 0)
        yield b
    finally:
        b.close()


def test_a_frozen_controller_is_caught_by_the_valve_sides_deadline(bench):
    os.killpg(bench.pid.pid, signal.SIGSTOP)
    t_stop = time.time()
    bench.wait(lambda: any(_stamp_s(s.header.stamp) > t_stop and s.mode == 1
                           for s in bench.states), 5)
    with bench.lock:
        last_command = max(t for t, _m in bench.commands)
        held = next(s for s in bench.states if _stamp_s(s.header.stamp) > t_stop
                    and s.mode == 1)
    safe_after = _stamp_s(held.header.stamp) - last_command
    print(f"frozen controller: hold {safe_after * 1e3:.0f} ms after its last command")
    # three control periods of deadline plus at most one sample period until the state
    # shows it; on a loaded machine the executor may add a little: far below the 100 ms
    # watchdog either way
    assert safe_after < 0.08, safe_after
    bench.wait(lambda: any(d.name.startswith("plant_sim") and d.level == b"\x02"
                           and "valve_command" in d.message for _t, d in bench.diags), 2)
    os.killpg(bench.pid.pid, signal.SIGCONT)
    # its queue of old samples is answered with stale commands, which are rejected, and
    # the loop resumes by itself
    n = len(bench.states)
    bench.wait(lambda: any(s.mode == 0 for s in bench.states[n:]), 10)


def test_the_hold_is_applied_and_shown_at_the_instant_the_watch_fires(bench):
    """Whichever watch fires first (plant_sim's own 25 ms timer after the last accepted
    command, or DDS's 30 ms deadline), the hold starts at that instant and the valve
    state saying so is published then, stamped between two samples, not with the next
    sample (before session 5 up to a period later); the diagnostics name the topic."""
    os.killpg(bench.pid.pid, signal.SIGSTOP)
    t_stop = time.time()
    bench.wait(lambda: any(_stamp_s(s.header.stamp) > t_stop and s.mode == 1
                           for s in bench.states), 5)
    bench.wait(lambda: any(t > t_stop and d.name.startswith("plant_sim")
                           and d.level == b"\x02" and "valve_command" in d.message
                           for t, d in bench.diags), 5)
    with bench.lock:
        held = next(s for s in bench.states if _stamp_s(s.header.stamp) > t_stop
                    and s.mode == 1)
        samples = set(bench.samples)
    assert _stamp_s(held.header.stamp) not in samples
    os.killpg(bench.pid.pid, signal.SIGCONT)


def test_a_killed_valve_side_is_caught_by_the_controllers_watch(bench):
    os.killpg(bench.plant.pid, signal.SIGKILL)
    t_kill = time.time()
    def reported():
        return [(t, d) for t, d in bench.diags if d.name.startswith("pid_controller")
                and d.level == b"\x02" and "valve side" in d.message]
    bench.wait(lambda: reported(), 5)
    with bench.lock:
        t_report, report = reported()[0]
    after = t_report - t_kill      # as it reached this observer
    print(f"killed valve side: the controller reported '{report.message}' "
          f"{after * 1e3:.0f} ms after the kill")
    assert "chamber_pressure" in report.message
    assert after < 0.1, after
