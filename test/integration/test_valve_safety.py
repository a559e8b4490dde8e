"""The valve side's protection over DDS (doc/safety.md): plant_sim in its own process,
this test as the operator and as the controllers. Arming, one command owner (a second
publisher is rejected and named), the owner switch service, the emergency stop (service
and latched topic), the pressure envelope, and the lockstep rule that only the owner's
answer advances the simulated time."""

import math
import time

import pytest
from dds_harness import TestNode, start_node, stop_processes

from airbrake_ros.interface import topics

ATM = 101325.0
PERIOD_S = 0.01


class Valve(TestNode):
    """plant_sim in its own process; this process: operator tool and controllers."""

    def __init__(self, *params, clock_mode="realtime"):
        from airbrake_msgs.msg import EmergencyStop, ValveCommand, ValveOwner, ValveState
        from airbrake_msgs.srv import SwitchValveOwner
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import FluidPressure
        from std_srvs.srv import SetBool, Trigger

        from airbrake_ros.ros.qos import CONTROL_QOS, LATCHED_QOS

        self.proc = start_node("plant_sim", "-p", f"clock_mode:={clock_mode}",
                               "-p", "diagnostics_period_s:=0.2", *params)
        super().__init__("test_operator", [self.proc])
        self.ValveCommand, self.EmergencyStop = ValveCommand, EmergencyStop
        self.SwitchValveOwner = SwitchValveOwner
        self.commands = self.node.create_publisher(ValveCommand, topics.VALVE_COMMAND,
                                                   CONTROL_QOS)
        self.estop = self.node.create_publisher(EmergencyStop, topics.EMERGENCY_STOP,
                                                LATCHED_QOS)
        self.states, self.pressures, self.owners, self.diags = [], [], [], []
        self.node.create_subscription(ValveState, topics.VALVE_STATE, self.states.append,
                                      CONTROL_QOS)
        self.node.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE,
                                      self.pressures.append, CONTROL_QOS)
        self.node.create_subscription(ValveOwner, topics.VALVE_OWNER, self.owners.append,
                                      LATCHED_QOS)
        self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS,
            lambda m: self.diags.extend(s for s in m.status if s.name.startswith("plant_sim")),
            100)
        self.clients = {
            "arm": self.node.create_client(SetBool, topics.VALVE_ARM),
            "switch": self.node.create_client(SwitchValveOwner, topics.VALVE_SWITCH_OWNER),
            "stop": self.node.create_client(Trigger, topics.VALVE_EMERGENCY_STOP),
            "reset": self.node.create_client(Trigger, topics.VALVE_RESET)}
        self.SetBool, self.Trigger = SetBool, Trigger
        self.sequences: dict[str, int] = {}
        self.spin_until(lambda: self.commands.get_subscription_count() > 0 and self.owners
                        and all(c.service_is_ready() for c in self.clients.values()), 30)

    # --- the operator
    def call(self, name, request):
        return super().call(self.clients[name], request)

    def arm(self, on=True):
        return self.call("arm", self.SetBool.Request(data=on))

    def switch(self, activate, deactivate="", strictness=2):
        return self.call("switch", self.SwitchValveOwner.Request(
            activate_controller=activate, deactivate_controller=deactivate,
            strictness=strictness))

    def stop(self):
        return self.call("stop", self.Trigger.Request())

    def reset(self):
        return self.call("reset", self.Trigger.Request())

    def press(self, pressed, source="test_panel"):
        self.estop.publish(self.EmergencyStop(source=source, pressed=pressed,
                                              reason="integration test"))

    # --- controllers
    def send(self, controller, u, mode=0, stamp=None):
        seq = self.sequences.get(controller, 0) + 1
        self.sequences[controller] = seq
        supply, exhaust = (max(u, 0.0), max(-u, 0.0)) if abs(u) > 0.1 else (0.0, 0.0)
        msg = self.ValveCommand(sequence=seq, u=u, supply_duty=supply, exhaust_duty=exhaust,
                                mode=mode, controller=controller)
        msg.header.stamp = stamp or self.node.get_clock().now().to_msg()
        self.commands.publish(msg)

    def drive(self, seconds, *senders):
        """Every control period, each (controller, u) of ``senders`` sends a command."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for controller, u in senders:
                self.send(controller, u)
            self.spin_for(PERIOD_S)

    # --- observations
    def gauge_bar(self):
        return (self.pressures[-1].fluid_pressure - ATM) / 1e5

    def diag(self, pred, timeout=15.0):
        self.spin_until(lambda: any(pred(d) for d in self.diags[-5:]), timeout)
        d = next(d for d in reversed(self.diags) if pred(d))
        return d, values_of(d)

    def close(self):
        super().close()
        stop_processes([self.proc])
        log = self.proc.stdout.read().decode()
        assert "Traceback" not in log, log


def values_of(d) -> dict:
    return {kv.key: kv.value for kv in d.values}


def level(d) -> int:
    return d.level[0] if isinstance(d.level, bytes) else int(d.level)


@pytest.fixture
def valve(domain):
    v = Valve("-p", "initial_chamber_pressure_gauge_pa:=200000.0")
    yield v
    v.close()


def test_nothing_is_applied_before_arming_and_the_owner_alone_after(valve):
    assert valve.owners[-1].owner == "" and not valve.owners[-1].armed
    valve.drive(0.3, ("pid", 1.0))
    assert valve.states[-1].supply_opening == 0.0 and valve.states[-1].mode == 1  # hold
    sent = valve.sequences["pid"]     # how many a loaded machine got out in 0.3 s
    assert sent >= 3
    valve.diag(lambda d: "disarmed" in d.message
               and int(values_of(d).get("rejected_disarmed", 0)) == sent)
    assert valve.arm().success
    valve.spin_until(lambda: valve.owners[-1].armed, 5)
    d, values = valve.diag(lambda d: "no command owner" in d.message)
    switched = valve.switch("pid")
    assert switched.ok and switched.owner == "pid" and not switched.has_applied_command
    assert switched.measured_pressure_pa == pytest.approx(ATM + 2.0e5, abs=0.05e5)
    valve.drive(0.2, ("pid", 0.5))
    assert valve.states[-1].mode == 0 and valve.states[-1].supply_opening > 0.3
    assert valve.arm(False).success
    valve.spin_until(lambda: valve.states[-1].mode == 1
                     and valve.states[-1].supply_opening < 0.05, 5)


def test_a_second_publisher_is_rejected_and_named_in_diagnostics(valve):
    assert valve.switch("pid").ok and valve.arm().success
    valve.drive(0.5, ("pid", 0.0))
    p0 = valve.gauge_bar()
    valve.drive(1.0, ("pid", 0.0), ("rogue", 1.0))   # full supply from another process
    assert abs(valve.gauge_bar() - p0) < 0.05        # the owner's hold is what is applied
    sent = valve.sequences["rogue"]                  # every one rejected and counted
    d, values = valve.diag(lambda d: int(values_of(d).get("rejected_sender:rogue", 0)) == sent)
    assert sent >= 20 and any(level(d) == 1 and "commands of rogue rejected: the owner is "
                              "pid" in d.message for d in valve.diags)
    assert int(values["rejected_not_owner"]) == int(values["rejected_sender:rogue"])
    # a stale command (a sample 1 s old) of the owner is rejected too, and counted
    old = valve.node.get_clock().now().nanoseconds - 1_000_000_000
    from builtin_interfaces.msg import Time
    valve.send("pid", 1.0, stamp=Time(sec=old // 10**9, nanosec=old % 10**9))
    valve.diag(lambda d: int(values_of(d).get("rejected_stale", 0)) >= 1)


def test_emergency_stop_service_vents_within_a_period_and_needs_reset_and_arming(valve):
    assert valve.switch("pid").ok and valve.arm().success
    valve.drive(0.3, ("pid", 0.0))
    t0 = time.monotonic()
    n = len(valve.states)
    assert valve.stop().success
    answered_ns = time.time_ns()                       # the plant stamps on this clock
    valve.spin_until(lambda: any(s.mode == 2 for s in valve.states[n:]), 2)
    stopped_after = time.monotonic() - t0
    first = next(s for s in valve.states[n:] if s.mode == 2)
    # applied and shown with the answer (not at a later sample); by the stamps, not by
    # the count of states this test had not taken yet when it called
    first_ns = first.header.stamp.sec * 10**9 + first.header.stamp.nanosec
    assert first_ns <= answered_ns + 2 * PERIOD_S * 1e9
    assert stopped_after < 0.5                         # wall time, on a loaded machine
    d, values = valve.diag(lambda d: "emergency stop" in d.message)
    assert level(d) == 2
    valve.drive(0.3, ("pid", 1.0))
    assert valve.states[-1].mode == 2 and valve.gauge_bar() < 1.0   # venting
    assert not valve.arm().success                     # reset first
    assert valve.reset().success
    valve.drive(0.2, ("pid", 1.0))
    assert valve.states[-1].mode != 0                  # reset does not restart it
    assert valve.arm().success
    valve.drive(0.2, ("pid", 1.0))
    assert valve.states[-1].mode == 0


def test_emergency_stop_topic_latches_and_refuses_the_reset_while_pressed(valve):
    assert valve.switch("pid").ok and valve.arm().success
    valve.press(True)
    valve.spin_until(lambda: not valve.owners[-1].armed, 5)
    d, _ = valve.diag(lambda d: "test_panel" in d.message)
    refused = valve.reset()
    assert not refused.success and "test_panel" in refused.message
    valve.press(False)
    valve.spin_for(0.2)
    assert valve.reset().success and valve.arm().success


def test_owner_switch_is_strict_bumpless_and_latched(domain):
    # the driver's command timeout (0.1 s) is not under test: two service calls on a
    # loaded machine may take longer, and the hold it applies then is no bumpless switch
    valve = Valve("-p", "initial_chamber_pressure_gauge_pa:=200000.0",
                  "-p", "command_timeout_s:=2.0")
    try:
        _switch_owner(valve)
    finally:
        valve.close()


def _switch_owner(valve):
    assert valve.switch("pid").ok and valve.arm().success
    valve.drive(0.3, ("pid", 0.4))
    valve.spin_for(0.05)     # the last command in flight arrives before the switch
    refused = valve.switch("gs_mpc", deactivate="prbs")
    assert not refused.ok and refused.owner == "pid"
    switched = valve.switch("gs_mpc", deactivate="pid")
    assert switched.ok and switched.previous_owner == "pid" and switched.owner == "gs_mpc"
    assert switched.has_applied_command and switched.last_applied_u == 0.4
    assert switched.last_applied_sequence == valve.sequences["pid"]
    assert math.isfinite(switched.measured_pressure_pa)
    valve.spin_until(lambda: valve.owners[-1].owner == "gs_mpc", 5)
    latched = valve.owners[-1]
    assert latched.previous_owner == "pid" and latched.last_applied_u == 0.4
    # until the incoming owner commands, the valve keeps the last applied command
    assert valve.states[-1].mode == 0 and valve.states[-1].supply_opening > 0.3
    valve.drive(0.3, ("pid", 1.0), ("gs_mpc", 0.0))
    assert valve.states[-1].supply_opening < 0.05
    valve.diag(lambda d: "pid" in d.message and "gs_mpc" in d.message
               and int(values_of(d).get("rejected_sender:pid", 0)) > 10)


def test_the_envelope_vents_latches_and_refuses_arming_until_reset(domain):
    valve = Valve("-p", "supply_pressure_gauge_pa:=700000.0",
                  "-p", "max_chamber_pressure_gauge_pa:=400000.0",
                  "-p", "arm_at_start:=true", "-p", "command_owner:=pid")
    try:
        valve.drive(1.5, ("pid", 1.0))
        d, values = valve.diag(lambda d: "over-pressure fault latched" in d.message
                               and int(values_of(d).get("rejected_over_pressure", 0)) > 10)
        assert level(d) == 2 and values["over_pressure_trips"] == "1"
        peak = max((p.fluid_pressure - ATM) / 1e5 for p in valve.pressures)
        assert 4.0 < peak < 4.7
        assert abs(valve.gauge_bar() - 3.8) < 0.15   # held at the limit minus hysteresis
        assert int(values["rejected_over_pressure"]) > 10
        valve.arm(False)
        assert not valve.arm().success               # the latched fault first
        assert valve.reset().success and valve.arm().success
        valve.drive(0.3, ("pid", -1.0))
        assert valve.gauge_bar() < 3.0
    finally:
        valve.close()


def test_in_lockstep_only_the_owners_answer_advances_the_time(domain):
    """A rogue controller answers every sample first with full supply; the plant waits for
    the owner's answer (u = 0) and the chamber keeps its pressure."""
    valve = Valve("-p", "initial_chamber_pressure_gauge_pa:=200000.0",
                  "-p", "arm_at_start:=true", "-p", "command_owner:=pid",
                  "-p", "autostart:=true", "-p", "start_min_subscribers:=1",
                  clock_mode="lockstep")
    try:
        answered = set()

        def answer():
            for p in valve.pressures:
                key = (p.header.stamp.sec, p.header.stamp.nanosec)
                if key not in answered:
                    answered.add(key)
                    valve.send("rogue", 1.0, stamp=p.header.stamp)
                    valve.send("pid", 0.0, stamp=p.header.stamp)

        deadline = time.monotonic() + 30
        while len(answered) < 100:
            assert time.monotonic() < deadline
            answer()
            valve.executor.spin_once(timeout_sec=0.01)
        last = valve.pressures[-1]
        assert last.header.stamp.sec * 1e9 + last.header.stamp.nanosec >= 0.99e9 - 1
        assert all(abs(p.fluid_pressure - ATM - 2.0e5) < 100.0 for p in valve.pressures)
        valve.diag(lambda d: int(values_of(d).get("rejected_sender:rogue", 0)) >= 99)
    finally:
        valve.close()


def test_a_controller_refuses_references_above_the_envelope(domain):
    """pid_controller with a 3 bar envelope: a 4 bar reference gets the safe command while
    no reference was accepted, then the last accepted one (2 bar) is kept."""
    from airbrake_msgs.msg import ControllerStatus
    from sensor_msgs.msg import FluidPressure

    from airbrake_ros.ros.qos import CONTROL_QOS

    proc = start_node("pid_controller", "-p", "max_chamber_pressure_gauge_pa:=300000.0",
                      "-p", "synchronize_reference:=always",
                      # not about freshness: a loaded machine may take longer than 0.1 s
                      # to deliver a sample, which is then skipped
                      "-p", "max_sample_age_s:=60.0")
    test = TestNode("test_references", [proc])
    node, spin_until = test.node, test.spin_until
    try:
        pub = {t: node.create_publisher(FluidPressure, t, CONTROL_QOS)
               for t in (topics.CHAMBER_PRESSURE, topics.REFERENCE_PRESSURE)}
        statuses = []
        status_sub = node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS,
                                              statuses.append, CONTROL_QOS)

        # both ways matched: the first status is not published before it is heard
        spin_until(lambda: all(p.get_subscription_count() for p in pub.values())
                   and status_sub.get_publisher_count())

        def step(reference_bar):
            # a fresh sample again when none was answered: right after matching, one side
            # of the discovery may not be complete yet and the first messages go unheard
            for _attempt in range(5):
                stamp = node.get_clock().now().to_msg()
                for topic, value in ((topics.REFERENCE_PRESSURE, ATM + reference_bar * 1e5),
                                     (topics.CHAMBER_PRESSURE, ATM + 1.0e5)):
                    msg = FluidPressure(fluid_pressure=value)
                    msg.header.stamp = stamp
                    pub[topic].publish(msg)
                try:
                    spin_until(lambda: any(s.header.stamp == stamp for s in statuses), 4.0)
                except AssertionError:
                    assert proc.poll() is None
                    continue
                return next(s for s in statuses if s.header.stamp == stamp)
            raise AssertionError("pid_controller answered none of 5 samples")

        refused = step(4.0)
        assert refused.status == ControllerStatus.STATUS_WAITING and math.isnan(
            refused.reference_pa)
        assert step(2.0).reference_pa == ATM + 2.0e5
        kept = step(4.0)
        assert kept.reference_pa == ATM + 2.0e5 and kept.status != ControllerStatus.STATUS_WAITING
    finally:
        test.close()
        stop_processes([proc])
    log = proc.stdout.read().decode()
    assert "above the pressure envelope" in log and "Traceback" not in log
