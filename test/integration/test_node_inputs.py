"""Nodes over DDS facing bad input: parameters at start-up and at run time, bad commands,
no commands."""

import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from airbrake_ros.interface import topics

BIN = Path(sys.executable).parent


def run_node(exe, *ros_args, timeout=30):
    return subprocess.run([str(BIN / exe), "--ros-args", *ros_args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("exe,arg,names", [
    ("plant_sim", "chamber_dead_volume_m3:=0.0", ["chamber_dead_volume_m3", "(0"]),
    ("plant_sim", "supply_pressure_gauge_pa:=-50000.0", ["supply_pressure_gauge_pa"]),
    ("plant_sim", "supply_solenoid_discharge_coefficient:=1.2",
     ["supply_solenoid_discharge_coefficient", "1.0]"]),
    ("plant_sim", "clock_mode:=fast", ["clock_mode", "'lockstep'"]),
    ("plant_sim", "chamber_volume:=1.0", ["chamber_volume", "unknown"]),
    ("pid_controller", "kp_per_bar:=fast", ["kp_per_bar", "number"]),
    ("reference_generator", "segment_kinds:=[jump]", ["segment_kinds", "hold"]),
])
def test_bad_parameter_stops_the_node_with_a_message(ros_domain_id, exe, arg, names):
    result = run_node(exe, "-p", arg)
    assert result.returncode == 2, result.stderr
    message = result.stderr.strip().splitlines()[-1]
    assert message.startswith("error: parameter"), result.stderr
    for name in names:
        assert name in message
    assert "Traceback" not in result.stderr


class PlantHarness:
    """plant_sim in realtime mode in its own process, armed, with this test as the command
    owner (controller "test"); commands are stamped now and may be 5 s old before they
    count as stale (a loaded machine delays them; freshness: test_valve_safety.py)."""

    def __init__(self, *params):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from airbrake_msgs.msg import ValveCommand, ValveState

        self.proc = subprocess.Popen(
            [str(BIN / "plant_sim"), "--ros-args", "-p", "clock_mode:=realtime",
             "-p", "diagnostics_period_s:=0.1", "-p", "arm_at_start:=true",
             "-p", "command_owner:=test", "-p", "max_command_age_s:=5.0", *params],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        rclpy.init(args=[])
        self.rclpy = rclpy
        self.node = rclpy.create_node("test_controller")
        self.ValveCommand = ValveCommand
        self.pub = self.node.create_publisher(ValveCommand, topics.VALVE_COMMAND, 10)
        self.states, self.diags = [], []
        self.node.create_subscription(ValveState, topics.VALVE_STATE,
                                      self.states.append, 100)
        self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS,
            lambda m: self.diags.extend(s for s in m.status if s.name.startswith("plant_sim")),
            100)
        self.seq = 0
        self.spin_until(lambda: self.pub.get_subscription_count() > 0 and self.states, 30)

    def spin_until(self, cond, timeout):
        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, "timed out"
            assert self.proc.poll() is None, self.proc.stdout.read().decode()
            self.rclpy.spin_once(self.node, timeout_sec=0.02)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.01)

    def send(self, u, supply, exhaust, mode=0):
        self.seq += 1
        msg = self.ValveCommand(sequence=self.seq, u=u, supply_duty=supply,
                                exhaust_duty=exhaust, mode=mode, controller="test")
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()
        self.proc.send_signal(2)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture
def plant(ros_domain_id):
    h = PlantHarness("-p", "command_timeout_s:=0.3", "-p", "safe_state:=vent")
    yield h
    h.close()


def test_bad_commands_are_rejected_counted_and_reported(plant):
    for _ in range(20):  # charge for 0.2 s
        plant.send(1.0, 1.0, 0.0)
        plant.spin_for(0.01)
    for bad in [(math.nan, 0.0, 0.0), (math.inf, 1.0, 0.0), (2.0, 1.0, 0.0),
                (0.5, 0.5, 0.5)]:
        plant.send(*bad)
    plant.spin_until(lambda: plant.states[-1].rejected_commands >= 4, 5)
    # the first rejection is reported at once (a change of level), the count follows
    plant.spin_until(lambda: any("rejected" in d.message and any(
        kv.key == "rejected_commands" and int(kv.value) >= 4 for kv in d.values)
        for d in plant.diags[-3:]), 5)
    last = plant.diags[-1]
    values = {kv.key: kv.value for kv in last.values}
    assert values["rejected_not_finite"] == "2"
    assert values["rejected_u_out_of_range"] == "1"
    assert values["rejected_both_solenoids_open"] == "1"
    assert plant.states[-1].mode == 0  # still the last valid command, not a bad one


def test_command_timeout_applies_the_safe_state_and_reports_it(plant):
    for _ in range(30):
        plant.send(1.0, 1.0, 0.0)
        plant.spin_for(0.01)
    pressure_before = plant.states[-1].pilot_pressure_pa
    plant.spin_for(0.6)  # no command for twice the timeout
    plant.spin_until(lambda: plant.states[-1].mode == 2, 5)  # MODE_VENT
    plant.spin_until(lambda: plant.diags and "timeout" in plant.diags[-1].message, 5)
    assert plant.diags[-1].level == b"\x02"  # DiagnosticStatus.ERROR (a byte)
    assert plant.states[-1].exhaust_opening > 0.9
    plant.spin_for(0.3)
    assert plant.states[-1].pilot_pressure_pa < pressure_before  # venting
    plant.send(0.0, 0.0, 0.0)  # a valid command ends the safe state
    plant.spin_until(lambda: plant.states[-1].mode == 0, 5)


class PidHarness:
    """pid_controller on wall time in its own process; this test is plant, reference and
    parameter client. The error is 1 bar, so the command is Kp (Ki = Kd = 0)."""

    def __init__(self, *params):
        import rclpy
        from rcl_interfaces.srv import GetParameters, SetParameters
        from sensor_msgs.msg import FluidPressure

        from airbrake_msgs.msg import ValveCommand
        from airbrake_ros.ros.qos import CONTROL_QOS

        # samples may arrive late on a loaded machine: this harness is about gains, not
        # about freshness (test_valve_safety.py, test_peer_liveness.py)
        self.proc = subprocess.Popen([str(BIN / "pid_controller"), "--ros-args", "-p",
                                      "max_sample_age_s:=10.0", *params],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        rclpy.init(args=[])
        self.rclpy = rclpy
        self.node = rclpy.create_node("test_pid_plant")
        self.FluidPressure = FluidPressure
        self.pressure = self.node.create_publisher(FluidPressure, topics.CHAMBER_PRESSURE,
                                                   CONTROL_QOS)
        self.reference = self.node.create_publisher(FluidPressure, topics.REFERENCE_PRESSURE,
                                                    CONTROL_QOS)
        self.commands = []
        self.node.create_subscription(ValveCommand, topics.VALVE_COMMAND,
                                      self.commands.append, CONTROL_QOS)
        self.set_client = self.node.create_client(SetParameters,
                                                  "/pid_controller/set_parameters")
        self.get_client = self.node.create_client(GetParameters,
                                                  "/pid_controller/get_parameters")
        self.SetParameters, self.GetParameters = SetParameters, GetParameters
        self.spin_until(lambda: self.pressure.get_subscription_count() > 0
                        and self.reference.get_subscription_count() > 0
                        and self.set_client.service_is_ready()
                        and self.get_client.service_is_ready(), 30)

    def spin_until(self, cond, timeout):
        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, "timed out"
            assert self.proc.poll() is None, self.proc.stdout.read().decode()
            self.rclpy.spin_once(self.node, timeout_sec=0.02)

    def command_for_one_bar_of_error(self) -> float:
        """Reference 1 bar above the sample; the command the controller answers with."""
        stamp = self.node.get_clock().now().to_msg()
        atm = 101325.0
        for pub, value in ((self.reference, atm + 1.0e5), (self.pressure, atm)):
            msg = self.FluidPressure(fluid_pressure=value)
            msg.header.stamp = stamp
            pub.publish(msg)
        self.spin_until(lambda: any(c.header.stamp == stamp for c in self.commands), 10)
        return next(c.u for c in self.commands if c.header.stamp == stamp)

    def _call(self, client, request):
        future = client.call_async(request)
        self.spin_until(future.done, 10)
        return future.result()

    def set(self, name: str, value: float):
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        request = self.SetParameters.Request(parameters=[Parameter(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                            double_value=value))])
        (result,) = self._call(self.set_client, request).results
        return result

    def get(self, name: str) -> float:
        (value,) = self._call(self.get_client,
                              self.GetParameters.Request(names=[name])).values
        return value.double_value

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()
        self.proc.send_signal(2)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def test_a_rejected_gain_change_keeps_the_old_gain_and_an_accepted_one_is_applied(
        ros_domain_id):
    pid = PidHarness("-p", "kp_per_bar:=0.5", "-p", "synchronize_reference:=always")
    try:
        assert pid.command_for_one_bar_of_error() == pytest.approx(0.5)
        rejected = pid.set("kp_per_bar", -1.0)    # outside [0, +inf): the core's check
        assert not rejected.successful
        assert "kp_per_bar" in rejected.reason and "outside" in rejected.reason
        assert pid.get("kp_per_bar") == 0.5
        assert pid.command_for_one_bar_of_error() == pytest.approx(0.5)
        accepted = pid.set("kp_per_bar", 0.8)
        assert accepted.successful, accepted.reason
        assert pid.get("kp_per_bar") == 0.8
        assert pid.command_for_one_bar_of_error() == pytest.approx(0.8)
    finally:
        pid.close()


def test_a_change_is_applied_only_once_every_on_set_callback_accepted_it(ros_domain_id):
    """ROS 2: on-set callbacks only validate; the post-set callback applies. A change that
    the parameter set accepts but a later on-set callback rejects is not applied."""
    import rclpy
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.parameter import Parameter

    from airbrake_ros.core.control.pid import PidParameters
    from airbrake_ros.ros import params as ros_params

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node("test_parameter_sets", context=context)
    try:
        veto = {"on": False}
        # registered first, so called after the parameter set's own on-set callback
        node.add_on_set_parameters_callback(
            lambda ps: SetParametersResult(successful=not veto["on"], reason="vetoed"))
        applied = []
        gains = ros_params.DeclaredParameters(node, PidParameters, dynamic=True,
                                              on_change=applied.append)
        veto["on"] = True
        result = node.set_parameters([Parameter("kp_per_bar", value=0.8)])[0]
        assert not result.successful and result.reason == "vetoed"
        assert gains.value.kp_per_bar == 2.5 and applied == []
        veto["on"] = False
        assert node.set_parameters([Parameter("kp_per_bar", value=0.8)])[0].successful
        assert gains.value.kp_per_bar == 0.8 and [a.kp_per_bar for a in applied] == [0.8]
        rejected = node.set_parameters([Parameter("u_max", value=-0.5)])[0]  # range [0, 1]
        assert not rejected.successful and "u_max" in rejected.reason
        assert gains.value.u_max == 1.0 and len(applied) == 1
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
