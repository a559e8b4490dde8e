"""Managed nodes (doc/safety.md, "Managed nodes"), driven with the real ``ros2 lifecycle``.

``plant_sim`` (realtime, armed for ``pid`` at activation) and ``pid_controller`` start
with ``lifecycle_autostart`` false, each in its own process; this test is the operator
(the reference, the observations, the timed transitions). ``ros2 lifecycle get`` reports
the states, a transition the state machine does not offer is refused (and the node stays
where it was), a configure with a bad parameter fails cleanly, ``ros2 lifecycle set``
configures and activates both and the loop tracks the reference; deactivating
``plant_sim`` applies its safe state at once (hold: the chamber stays where it was; vent:
it releases), and a deactivated controller sends nothing.

Domain: ``ROS_DOMAIN_ID`` of the environment when set, else 141.
"""
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from airbrake_ros.interface import topics
from airbrake_ros.system import config as config_files

BIN = Path(sys.executable).parent
ROS2 = BIN / "ros2"
ATM = 101325.0
CLI = "--no-daemon --spin-time 5"   # discovery: a loaded machine needs more than 0.5 s
REFERENCE_BAR = 2.0


def _env() -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID") or "141",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [sys.prefix] + [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                        if p and p != sys.prefix])
    return env


def _ros2(env, *lines: str) -> list[tuple[str, int]]:
    """Run ``ros2 <line>`` for every line at once: (output, exit code) of each.

    Each call spins its own discovery for the spin time (a ``set`` twice): the calls of
    one round are independent, so they wait side by side, not one after the other.
    """
    procs = [subprocess.Popen([str(ROS2), *shlex.split(line)], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
             for line in lines]
    answers = []
    for proc in procs:
        try:
            out, _ = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        answers.append((out, proc.returncode))
    return answers


def values_of(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


class Operator:
    """This process's node: the reference, the observations, the lifecycle clients."""

    def __init__(self, env):
        import rclpy
        from airbrake_msgs.msg import ValveCommand
        from diagnostic_msgs.msg import DiagnosticArray
        from lifecycle_msgs.msg import TransitionEvent
        from lifecycle_msgs.srv import ChangeState, GetState
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import FluidPressure

        from airbrake_ros.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("lifecycle_operator", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.FluidPressure, self.ChangeState, self.GetState = FluidPressure, ChangeState, GetState
        self.SetParameters = SetParameters
        self.reference = self.node.create_publisher(FluidPressure, topics.REFERENCE_PRESSURE,
                                                    CONTROL_QOS)
        self.pressures, self.commands, self.diags, self.events = [], [], [], []
        self.diag_stamps = {}    # id(status) -> its array's header stamp, s (wall clock)
        now = self._now
        self.node.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE,
                                      lambda m: self.pressures.append((now(), m)),
                                      CONTROL_QOS)
        self.node.create_subscription(ValveCommand, topics.VALVE_COMMAND,
                                      lambda m: self.commands.append((now(), m)),
                                      CONTROL_QOS)
        self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS,
            self._on_diagnostics, DIAGNOSTICS_QOS)
        self.node.create_subscription(TransitionEvent, "/plant_sim/transition_event",
                                      lambda m: self.events.append((now(), m)), 10)
        self._clients = {}
        self.reference_bar = None
        self.node.create_timer(0.02, self._publish_reference)

    def _on_diagnostics(self, msg) -> None:
        stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        for status in msg.status:
            self.diag_stamps[id(status)] = stamp_s
            self.diags.append((self._now(), status))

    @staticmethod
    def _now() -> float:
        return time.monotonic()

    def _publish_reference(self) -> None:
        if self.reference_bar is None:
            return
        msg = self.FluidPressure(fluid_pressure=ATM + self.reference_bar * 1e5)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.reference.publish(msg)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def spin_until(self, cond, timeout: float, what: str, procs=()) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            for p in procs:
                assert p.poll() is None, f"a node exited while waiting for {what}"
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, service: str, srv_type, request, timeout: float = 30.0):
        if service not in self._clients:
            self._clients[service] = self.node.create_client(srv_type, service)
        client = self._clients[service]
        self.spin_until(client.service_is_ready, timeout, service)
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"{service} to answer")
        return future.result()

    def change_state(self, node: str, transition_id: int) -> bool:
        from lifecycle_msgs.msg import Transition
        return self.call(f"/{node}/change_state", self.ChangeState,
                         self.ChangeState.Request(transition=Transition(id=transition_id))
                         ).success

    def state(self, node: str) -> str:
        return self.call(f"/{node}/get_state", self.GetState,
                         self.GetState.Request()).current_state.label

    def set_parameter(self, node: str, name: str, value):
        from rclpy.parameter import Parameter
        request = self.SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.call(f"/{node}/set_parameters", self.SetParameters,
                         request).results[0]

    def plant_diag(self, since: float, pred):
        return [(t, s) for t, s in self.diags if t >= since
                and s.name.startswith("plant_sim") and pred(s)]

    def chamber_bar(self, since: float = 0.0) -> list[float]:
        return [(m.fluid_pressure - ATM) / 1e5 for t, m in self.pressures if t >= since]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def _start(env, tmp_path, name, files, *params):
    args = [a for f in files for a in ("--params-file", str(config_files.path(f)))]
    log = open(tmp_path / f"{name}.log", "wb")
    proc = subprocess.Popen([str(BIN / name), "--ros-args", *args,
                             "-p", "lifecycle_autostart:=false", *params],
                            env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    log.close()
    return proc


def _stop(procs) -> None:
    import signal
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
    for proc in procs:
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_managed_plant_and_pid_with_ros2_lifecycle(tmp_path):
    if not ROS2.exists():
        pytest.skip("the ros2 CLI is not installed in the venv (make env installs it from "
                    "../shared/ros2-tools when that folder is there)")
    from lifecycle_msgs.msg import Transition
    env = _env()
    procs = [
        _start(env, tmp_path, "plant_sim", ["plant.yaml"], "-p", "clock_mode:=realtime",
               "-p", "arm_at_start:=true", "-p", "command_owner:=pid",
               "-p", "diagnostics_period_s:=0.2", "-p", "safe_state:=hold",
               "-p", "max_command_age_s:=1.0"),      # this test is not about freshness:
        _start(env, tmp_path, "pid_controller", ["plant.yaml", "pid.yaml"],   # a loaded
               "-p", "diagnostics_period_s:=0.2", "-p", "max_sample_age_s:=1.0"),  # machine
    ]
    op = None
    try:
        op = Operator(env)
        # unconfigured: nothing published, and every parameter may be set; a configure
        # that the parameters' relations refuse fails cleanly and leaves it unconfigured
        assert op.state("plant_sim") == "unconfigured"
        assert op.state("pid_controller") == "unconfigured"
        assert not op.change_state("plant_sim", Transition.TRANSITION_ACTIVATE)
        assert op.state("plant_sim") == "unconfigured"
        assert op.set_parameter("plant_sim", "initial_chamber_pressure_gauge_pa",
                                9.0e5).successful        # above the 5.8 bar supply
        assert not op.change_state("plant_sim", Transition.TRANSITION_CONFIGURE)
        assert op.state("plant_sim") == "unconfigured"
        assert op.set_parameter("plant_sim", "initial_chamber_pressure_gauge_pa",
                                0.0).successful
        assert not op.pressures

        # three rounds of calls; the order within a node is the lifecycle's
        rounds = [["lifecycle get " + CLI,
                   "lifecycle set " + CLI + " /plant_sim activate"],
                  ["lifecycle set " + CLI + " /plant_sim configure",
                   "lifecycle set " + CLI + " /pid_controller configure"],
                  ["lifecycle set " + CLI + " /pid_controller activate",
                   "lifecycle set " + CLI + " /plant_sim activate"]]
        t_cli = time.monotonic()
        lines, answers = [], []
        for calls in rounds:
            lines += calls
            answers += _ros2(env, *calls)
        cli_s = time.monotonic() - t_cli
        out = "\n".join(f"{line}: {a}" for line, a in zip(lines, answers))
        got = answers[0][0]
        assert "/plant_sim: unconfigured [1]" in got, out
        assert "/pid_controller: unconfigured [1]" in got, out
        # activate from unconfigured: the state machine does not offer it
        assert answers[1][1] != 0, out
        assert "Unknown transition requested" in answers[1][0], out
        for text, _rc in answers[2:6]:
            assert "Transitioning successful" in text, out
        assert op.state("plant_sim") == "active" and op.state("pid_controller") == "active"

        # (1) the loop tracks the reference
        op.reference_bar = REFERENCE_BAR
        op.spin_until(lambda: len(op.pressures) > 10, 30, "samples", procs)
        t_step = time.monotonic()

        def tracking() -> bool:
            settled = op.chamber_bar(since=time.monotonic() - 1.0)
            return len(settled) > 30 and abs(sum(settled) / len(settled) - REFERENCE_BAR) \
                < 0.1 and time.monotonic() - t_step > 1.0
        # loose: on a loaded machine late samples and commands are skipped and rejected
        op.spin_until(tracking, 40, f"the chamber to track {REFERENCE_BAR} bar (last: "
                      f"{op.chamber_bar()[-1:]})", procs)
        tracked_s = time.monotonic() - t_step
        assert any(m.controller == "pid" and m.u != 0.0 for t, m in op.commands
                   if t >= t_step)

        # (2) plant_sim deactivated: the safe state (hold) at once, the samples stop, the
        # chamber stays where it was (the valve side's holding loop; the physics goes on)
        held_from = op.chamber_bar()[-1]
        t0, t0_wall = time.monotonic(), time.time()
        assert op.change_state("plant_sim", Transition.TRANSITION_DEACTIVATE)
        answered_s = time.monotonic() - t0
        op.spin_until(lambda: op.plant_diag(t0, lambda s: "inactive" in s.message), 5,
                      "the inactive valve side's diagnostics", procs)
        t_diag, first = op.plant_diag(t0, lambda s: "inactive" in s.message)[0]
        assert values_of(first)["mode"] == "hold" and values_of(first)["armed"] == "False"
        assert values_of(first)["lifecycle"] == "inactive"
        applied_s = op.diag_stamps[id(first)] - t0_wall   # stamped by plant_sim, applied
        assert applied_s < 1.0, applied_s                # loose: a loaded 2-core machine
        op.spin_for(2.0)
        # no sample stamped after the safe state (by plant_sim's clock; some in flight may
        # arrive later on a loaded machine)
        inactive_from = op.diag_stamps[id(first)]
        after = [m for t, m in op.pressures
                 if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 > inactive_from]
        assert not after, f"an inactive valve side published {len(after)} samples"
        chamber = [float(values_of(s)["chamber_pressure_gauge_bar"])
                   for _, s in op.plant_diag(t0, lambda s: "inactive" in s.message)]
        assert len(chamber) >= 5, chamber            # 0.2 s period: the physics runs
        # held where the hold began (the first inactive status); the last sample this test
        # took before the call is the loop's pressure a few periods earlier, with the
        # PID's ripple (0.10 bar off it, once, at load 8 with the EventsExecutor)
        assert abs(chamber[0] - held_from) < 0.25, (held_from, chamber)
        held_from = chamber[0]
        assert max(abs(c - held_from) for c in chamber) < 0.1, (held_from, chamber)
        # transition_event: active -> deactivating -> inactive
        goals = [m.goal_state.label for t, m in op.events if t >= t0]
        assert goals[:2] == ["deactivating", "inactive"], goals
        # the controller saw the valve side fall silent (DDS deadline) and says so
        op.spin_until(lambda: any(s.name.startswith("pid_controller")
                                  and "valve side" in s.message and t > t0
                                  for t, s in op.diags), 5, "pid's valve-side fault", procs)
        print(f"\nros2 lifecycle: 6 calls in 3 rounds in {cli_s:.1f} s; tracking "
              f"{REFERENCE_BAR} bar "
              f"after {tracked_s:.1f} s; deactivate of plant_sim: safe "
              f"state (hold) applied and stamped {applied_s * 1e3:.1f} ms after the call, "
              f"answered after {answered_s * 1e3:.1f} ms, inactive diagnostics received "
              f"after {(t_diag - t0) * 1e3:.1f} ms; chamber {held_from:.3f} bar held within "
              f"{max(abs(c - held_from) for c in chamber):.4f} bar over {len(chamber)} "
              "diagnostics")

        # activate again (arm_at_start arms it) and the loop goes on; then vent as the
        # configured safe state (a dynamic parameter): deactivating releases the brake
        assert op.change_state("plant_sim", Transition.TRANSITION_ACTIVATE)
        t1 = time.monotonic()
        op.spin_until(lambda: len(op.chamber_bar(since=t1)) > 50, 20, "samples again",
                      procs)
        op.spin_until(lambda: abs(op.chamber_bar()[-1] - REFERENCE_BAR) < 0.2, 20,
                      "the loop again", procs)
        assert op.set_parameter("plant_sim", "safe_state", "vent").successful
        refused = op.set_parameter("plant_sim", "supply_pressure_gauge_pa", 6.0e5)
        assert not refused.successful, refused       # read at configure: the way to set it
        assert "ros2 lifecycle set /plant_sim deactivate" in refused.reason, refused.reason
        assert "cleanup" in refused.reason and "configure" in refused.reason
        t2 = time.monotonic()
        assert op.change_state("plant_sim", Transition.TRANSITION_DEACTIVATE)
        op.spin_for(2.0)
        vented = [float(values_of(s)["chamber_pressure_gauge_bar"])
                  for _, s in op.plant_diag(t2, lambda s: "inactive" in s.message)]
        assert vented and vented[-1] < 0.3 and all(
            values_of(s)["mode"] == "vent"
            for _, s in op.plant_diag(t2, lambda s: "inactive" in s.message)), vented

        # (3) a deactivated controller sends nothing
        assert op.change_state("plant_sim", Transition.TRANSITION_ACTIVATE)
        op.spin_until(lambda: any(m.controller == "pid" for t, m in op.commands
                                  if t > time.monotonic() - 0.2), 20, "pid commands",
                      procs)
        t3 = time.monotonic()
        assert op.change_state("pid_controller", Transition.TRANSITION_DEACTIVATE)
        op.spin_for(1.0)
        late = [m for t, m in op.commands if t > t3 + 0.2]
        assert not late, f"{len(late)} commands of an inactive controller"
        assert any(s.name.startswith("plant_sim") and "valve_command" in s.message
                   for t, s in op.diags if t > t3), "plant_sim did not see the silence"

        # (4) ros2 lifecycle get reports the states
        final = ["lifecycle get " + CLI, "lifecycle nodes " + CLI,
                 "lifecycle list " + CLI + " /plant_sim"]
        (got, _), (nodes, _), (listed, _) = _ros2(env, *final)
        assert "/plant_sim: active [3]" in got and "/pid_controller: inactive [2]" in got, got
        assert "/plant_sim" in nodes and "/pid_controller" in nodes, nodes
        assert "deactivate [4]" in listed and "shutdown [7]" in listed, listed
        for proc in procs:
            assert proc.poll() is None
    finally:
        if op is not None:
            op.close()
        _stop(procs)
    for name in ("plant_sim", "pid_controller"):
        log = (tmp_path / f"{name}.log").read_text(errors="replace")
        assert "Traceback" not in log, log[-3000:]
        assert "configured (inactive)" in log and "active" in log, log[-3000:]
    plant_log = (tmp_path / "plant_sim.log").read_text(errors="replace")
    assert "configure failed: parameter 'initial_chamber_pressure_gauge_pa'" in plant_log, plant_log
