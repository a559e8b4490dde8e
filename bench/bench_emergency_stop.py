"""How fast the valve side applies an emergency stop: realtime ``plant_sim`` in its own
process (armed, holding its initial pressure), this process calls the e-stop service,
waits for the vent state, resets, arms, and repeats.

Usage::

    python bench/bench_emergency_stop.py [--trials 20] [--realtime-priority 20]

Prints, per trial and as median / max: from the call to the stop being applied (the stamp
of the valve state ``plant_sim`` publishes at the instant it applies it, by the same wall
clock), to that state's arrival here, and to the service's response. Issue 12 asks for
the stop within one control period (10 ms). ``--realtime-priority 0`` runs plant_sim under
normal scheduling (the machine's load then shows); run it with ``nice`` to see a loaded
bench.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import time


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--realtime-priority", type=int, default=20)
    args = parser.parse_args()

    import rclpy
    from airbrake_msgs.msg import ValveState
    from std_srvs.srv import SetBool, Trigger

    from airbrake_ros.interface import topics
    from airbrake_ros.ros.qos import CONTROL_QOS

    exe = shutil.which("plant_sim") or os.path.join(os.path.dirname(os.sys.executable),
                                                     "plant_sim")
    proc = subprocess.Popen(
        [exe, "--ros-args", "-p", "clock_mode:=realtime", "-p", "arm_at_start:=true",
         "-p", "command_owner:=pid", "-p", "initial_chamber_pressure_gauge_pa:=200000.0",
         "-p", f"realtime_priority:={args.realtime_priority}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("bench_emergency_stop")
    states: list[tuple[float, float, int]] = []     # (arrival, stamp, mode)
    node.create_subscription(ValveState, topics.VALVE_STATE, lambda m: states.append(
        (time.time(), m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.mode)),
        CONTROL_QOS)
    clients = {name: node.create_client(kind, srv) for name, kind, srv in (
        ("stop", Trigger, topics.VALVE_EMERGENCY_STOP), ("reset", Trigger, topics.VALVE_RESET),
        ("arm", SetBool, topics.VALVE_ARM))}

    def call(name, request):
        future = clients[name].call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=5.0)
        return future.result()

    applied, seen, answered = [], [], []
    try:
        for c in clients.values():
            if not c.wait_for_service(timeout_sec=30.0):
                raise SystemExit("plant_sim did not come up")
        for _ in range(args.trials):
            rclpy.spin_once(node, timeout_sec=0.3)
            states.clear()
            t_call = time.time()
            call("stop", Trigger.Request())
            t_answer = time.time()
            deadline = time.monotonic() + 2.0
            while not any(m == 2 for _a, _s, m in states) and time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.01)
            vent = next(((a, s) for a, s, m in states if m == 2), None)
            if vent is not None:
                applied.append((vent[1] - t_call) * 1e3)
                seen.append((vent[0] - t_call) * 1e3)
                answered.append((t_answer - t_call) * 1e3)
                print(f"applied {applied[-1]:6.1f} ms  seen {seen[-1]:6.1f} ms  "
                      f"answered {answered[-1]:6.1f} ms", flush=True)
            call("reset", Trigger.Request())
            call("arm", SetBool.Request(data=True))
    finally:
        node.destroy_node()
        rclpy.shutdown()
        os.killpg(proc.pid, 2)
        proc.wait(timeout=10)
    for name, values in (("applied", applied), ("seen", seen), ("answered", answered)):
        if values:
            print(f"{name:9s} median {statistics.median(values):6.1f} ms, max "
                  f"{max(values):6.1f} ms ({len(values)} trials)")
    print(f"load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
